"""A run folder's ``manifest.json``: the arguments, versions, protocol, git commit, machine,
where each planner comes from, and what was skipped; a resume refuses a planner whose
source changed since the records on file were made."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
from collections.abc import Iterable
from datetime import datetime, timezone
from pathlib import Path

from cotograsp_gym.benchmarks.harness import run_folder

REPO_ROOT = Path(__file__).resolve().parents[2]  # the checkout holding benchmarks/ (for git_sha)


def _git_sha() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("cotograsp-gym", "mujoco", "numpy", "gymnasium", "torch", "stable-baselines3", "trimesh"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "absent"
    return out


def write_manifest(out: Path, args: argparse.Namespace, n_episodes: int) -> None:
    from cotograsp_gym.records import SCHEMA_VERSION
    from cotograsp_gym.sim.shake import get_protocol

    manifest_path = out / "manifest.json"
    previous = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
    sources = _planner_sources(getattr(args, "planner_names", []))  # score.py: no planners
    for name, then in (previous.get("planner_sources") or {}).items():
        if name in sources and _identity(sources[name]) != _identity(then):  # e.g. another version of its package
            raise run_folder.ResumeMismatchError(
                f"cannot resume {out}: planner {name!r} was {then} for the records on file and "
                f"is {sources[name]} now; install what made them or start a new run folder"
            )
    manifest = {
        "args": {k: v for k, v in vars(args).items() if k not in ("out", "skipped_objects", "skipped_planner_hands")},
        "protocol": dataclasses.asdict(get_protocol(args.protocol)),
        "versions": _versions(),
        "git_sha": _git_sha(),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "n_episodes_planned": n_episodes,
        "planner_sources": sources,
        "record_schema_version": SCHEMA_VERSION,
        "skipped_objects": args.skipped_objects,
        # objects whose mesh units were guessed or given (id -> note): the 1/1000 of a
        # millimetre scan is part of what the run measured
        "object_units": _object_units(getattr(args, "object_ids", [])),
        "skipped_planner_hands": getattr(args, "skipped_planner_hands", []),
        "started_utc": previous.get("started_utc", datetime.now(timezone.utc).isoformat(timespec="seconds")),
        "resumed_utc": previous.get("resumed_utc", []) + ([datetime.now(timezone.utc).isoformat(timespec="seconds")] if previous else []),
    }
    manifest_path.write_text(json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n")


def _identity(source: dict) -> dict:
    """What must not change for a resume to go on: the whole source of an installed planner
    or class spec; for a built-in one its kind only (the module it lives in may move
    between commits of ours; the manifest's git commit says which code made the records)."""
    if isinstance(source, dict) and source.get("kind") == "built-in":
        return {"kind": "built-in"}
    return source


def _planner_sources(names: Iterable[str]) -> dict[str, dict[str, str | None]]:
    """Per planner of the run, where it comes from (built-in, entry point with its
    distribution and version, or class spec), as the manifest records it."""
    from cotograsp_gym import planners

    return {name: planners.planner_source(name).to_json_dict() for name in names}


def _object_units(object_ids: list[str]) -> dict[str, str]:
    """Object id -> its units note, for the mesh objects not read as metres (a millimetre
    mesh scaled by 1/1000, a URDF's scale): the manifest records what the run assumed."""
    from cotograsp_gym.objects import get_object

    notes = {}
    for object_id in object_ids:
        meta = getattr(get_object(object_id), "meta", None) or {}
        note = meta.get("units_warning") or str(meta.get("units_note", ""))
        if note and not note.startswith("units: metres"):
            notes[object_id] = note
    return notes


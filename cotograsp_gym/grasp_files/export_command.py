"""``python -m cotograsp_gym export``: write the robot export of one grasp (``docs/robot_export.md``).

    python -m cotograsp_gym export --run FOLDER --episode-key KEY --out grasp.json
    python -m cotograsp_gym export --hand shadow --object primitives/can --grasp grasp.json --out export.json

The grasp is either an episode record of a run folder (what ``benchmarks/run.py`` or
``cotograsp-score`` wrote: its hand, object and grasp as scored; the record's own verdict is
kept in the export's ``source``), or a JSON grasp (the ``grasp`` field of a record,
:meth:`cotograsp_gym.grasp.Grasp.to_record`: ``rotation``, ``translation_m``,
``joint_angles_rad``, optional ``pregrasp_joints_rad`` / ``squeeze_joints_rad``) of a hand
and a registered object. The grasp is scored under the lift protocol (``--no-score``: not)
and the export written; the verdict is printed.
"""

from __future__ import annotations

import argparse
import difflib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cotograsp_gym.errors import CoToGraspError


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    from cotograsp_gym.sim.protocols import PROTOCOLS, LiftProtocol

    lifts = [name for name, protocol in PROTOCOLS.items() if isinstance(protocol, LiftProtocol)]
    parser = argparse.ArgumentParser(prog="python -m cotograsp_gym export", description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, help="a run folder: export the grasp of one of its records")
    parser.add_argument("--episode-key", help="with --run: the record's episode_key")
    parser.add_argument("--grasp", type=Path, help="a JSON grasp (a record's 'grasp' field); needs --hand, --object")
    parser.add_argument("--hand", help="with --grasp: the hand id")
    parser.add_argument("--object", help="with --grasp: a registered object id (the grasp is in its frame)")
    parser.add_argument("--protocol", default="lift", choices=lifts, help="the lift protocol of the waypoints")
    parser.add_argument("--no-score", action="store_true", help="write the waypoints without scoring the grasp")
    parser.add_argument("--out", type=Path, required=True, help="the export file to write (.json)")
    args = parser.parse_args(list(argv) if argv is not None else None)
    if (args.run is None) == (args.grasp is None):
        parser.error("give either --run FOLDER --episode-key KEY or --grasp FILE --hand HAND --object ID")
    needed = ("episode_key",) if args.run is not None else ("hand", "object")
    other = ("hand", "object") if args.run is not None else ("episode_key",)
    missing = [f"--{name.replace('_', '-')}" for name in needed if getattr(args, name) is None]
    extra = [f"--{name.replace('_', '-')}" for name in other if getattr(args, name) is not None]
    if missing or extra:
        mode = "--run" if args.run is not None else "--grasp"
        parser.error(f"{mode} needs {' and '.join(needed)}" + (f"; {', '.join(extra)} goes with the other mode"
                                                               if extra else ""))
    return args


def record_of(folder: Path, episode_key: str) -> dict[str, Any]:
    """The episode record ``episode_key`` of a run folder (either layout; a re-scoring stored
    as differences is joined to its source).

    Raises:
        CoToGraspError: no records file, or no record with that key (naming close ones).
    """
    from cotograsp_gym import record_files

    path = record_files.records_file(folder)
    if not path.is_file():
        raise CoToGraspError(f"{folder}: no episode records ({record_files.PLAIN} or {record_files.COMPACT})")
    parsed = record_files.parse(path)
    records = [v for _, v in parsed.values if isinstance(v, dict) and isinstance(v.get("episode_key"), str)]
    records = record_files.join_rescored(parsed.path.parent, records)
    by_key = {r["episode_key"]: r for r in records}
    if episode_key not in by_key:
        close = difflib.get_close_matches(episode_key, list(by_key), n=3)
        raise CoToGraspError(f"{path}: no record with episode_key {episode_key!r} ({len(by_key)} records)"
                             + (f"; close: {', '.join(map(repr, close))}" if close else ""))
    return by_key[episode_key]


def _from_run(folder: Path, key: str) -> tuple[str, str, Any, dict[str, Any]]:
    from cotograsp_gym.grasp import Grasp

    record = record_of(folder, key)
    if not isinstance(record.get("grasp"), dict):
        raise CoToGraspError(f"{folder}: record {key!r} has no grasp (status {record.get('status')!r}): "
                             "nothing to export")
    source = {"run": str(folder), "episode_key": key, "planner": record.get("planner"),
              "protocol": record.get("protocol"), "success": record.get("is_success"),
              "failure_reason": record.get("failure_reason"), "displacement_m": record.get("displacement_m")}
    try:
        grasp = Grasp.from_record(record["grasp"])
    except ValueError as error:
        raise CoToGraspError(f"{folder}: record {key!r}: {error}") from None
    return record["hand"], record["object"], grasp, source


def _from_file(path: Path) -> Any:
    from cotograsp_gym.grasp import Grasp

    try:
        return Grasp.from_record(json.loads(path.read_text(encoding="utf-8")))
    except OSError as error:
        raise CoToGraspError(f"{path}: cannot read the grasp ({error})") from None
    except ValueError as error:  # not JSON, or not a grasp record
        raise CoToGraspError(f"{path}: not a JSON grasp record ({error})") from None


def main(argv: Sequence[str] | None = None) -> int:
    """The ``export`` command; returns the exit code (0: written)."""
    from cotograsp_gym.grasp_files.robot_export import export_grasp, write_robot_export

    args = parse_args(argv)
    try:
        if args.run is not None:
            hand, obj, grasp, source = _from_run(args.run, args.episode_key)
        else:
            hand, obj, grasp, source = args.hand, args.object, _from_file(args.grasp), None
        export = export_grasp(hand, obj, grasp, args.protocol, score=not args.no_score, source=source)
        path = write_robot_export(args.out, export)
    except CoToGraspError as error:
        raise SystemExit(f"python -m cotograsp_gym export: error: {error}") from None
    verdict = export["verdict"]
    if verdict is None:
        said = "not scored"
    elif verdict["success"]:
        said = f"success under {verdict['protocol']}"
    else:
        said = f"failure under {verdict['protocol']}: {verdict['failure_reason']}"
    print(f"{path}: {export['hand']} on {export['object']['id']}, {said}")
    return 0

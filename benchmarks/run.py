"""The benchmark harness: planners x hands x objects x topologies, scored in CoToGrasp-v1.

    python benchmarks/run.py --planners all|NAME|package.module:Class,... [--hands shadow,allegro] [--objects SET|ID,...]
        [--topologies all|m1,m4] [--attempts 20] [--protocol paper] [--seed 0]
        [--workers N] [--backend local|ray] [--quick | --quick-full] [--resume] [--out DIR]

The unit of work is (planner, hand, object): the planner answers all of the unit's
(topology, attempt) requests in one ``plan_unit`` call (``cotograsp_gym.planners.base``) and the env's
scoring engine scores them in one batch (``CoToGraspEnv.score_grasps``). Every grasp is one
episode record appended to ``<out>/episodes.jsonl.gz`` when its unit finishes (one gzip
member per unit, fsync'd; ``cotograsp_gym.record_files``): a killed run loses at most the
units in flight and ``--resume`` skips every episode already on file (a torn last member is
dropped and its unit runs again; an older run's plain ``episodes.jsonl`` is resumed in its own
layout). Each episode has its own seed, derived from (run seed, episode key), and a
unit's grasps depend only on its requests: a partly done unit is re-planned whole and only
its missing episodes are scored, so the records do not depend on the number of workers, on
the order units finish in, or on how often the run was resumed. Planner errors, bad objects and simulator errors are recorded per episode and the run
goes on; objects whose meshes cannot be used are skipped with their reason (listed in
``manifest.json``); the exit code is 1 if any episode of the run folder failed to run or any
object was skipped (0 otherwise).
``manifest.json`` records the arguments, versions, protocol and git commit; at the end the
report (``benchmarks/report.py``) writes the tables and plots.

Conditioned planners get ``--attempts`` grasps per (object, topology); unconditioned ones
the same number of grasps per object in total (attempts x topologies), with no topology.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import time
import traceback
import zlib
from collections.abc import Iterable, Iterator
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from cotograsp_gym.benchmarks.harness import run_folder
from cotograsp_gym.benchmarks.harness.run_folder import read_records  # importable from here, as before

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_RESULTS = REPO_ROOT / "results"
DEFAULT_ATTEMPTS = 20  # grasps per (object, topology): the paper's protocol
# --quick: the README's first run, every planner on both hands in about a minute of CPU on
# 2 cores (the whole first command, installs included, measured in
# results/reference/quick_first_run/README.md): one convex default object and the two
# topologies the README names, the tripod m4 (precision) and the power wrap m21 (power, palm).
QUICK = {
    "objects": "default/cube_01",
    "topologies": "m4,m21",
    "attempts": 1,
}
# --quick-full: the former quick preset, minutes per planner. Four default-quick objects
# spanning convexity (cube 1.0, can 1.0, mug 0.28, hammer 0.45) and six topologies covering the
# three functional groups and both palm modes (precision m3 m4 m12, object-specific m9,
# power m18 m21).
QUICK_FULL = {
    "objects": "default/cube_01,default/can_01,default/mug_01,default/hammer_01",
    "topologies": "m3,m4,m9,m12,m18,m21",
    "attempts": 1,
}


@dataclasses.dataclass(frozen=True)
class Episode:
    """One grasp to plan and score."""

    key: str
    planner: str
    hand: str
    object: str
    topology: str | None  # None for unconditioned planners
    attempt: int
    seed: int


def episode_seed(run_seed: int, key: str) -> int:
    """Per-episode seed from (run seed, key): independent of workers and order."""
    return int(np.random.SeedSequence([run_seed, zlib.crc32(key.encode())]).generate_state(1)[0])


def plan_episodes(args: argparse.Namespace) -> list[Episode]:
    """Every episode of the run, ordered by (planner, hand, object) so workers reuse scenes."""
    from cotograsp_gym import planners
    from cotograsp_gym.hands import load_hand

    episodes = []
    args.skipped_planner_hands = []
    for planner_name in args.planner_names:
        planner_class = planners.planner_class(planner_name)
        conditioned = planner_class.conditioned
        for hand_id in args.hand_ids:
            if not planner_class.supports(hand_id):  # e.g. no trained checkpoint for this hand
                args.skipped_planner_hands.append(f"{planner_name}|{hand_id}")
                continue
            library = load_hand(hand_id).topology_ids
            topologies = [t for t in library if args.topology_ids is None or t in args.topology_ids]
            for object_id in args.object_ids:
                if conditioned:
                    work = [(t, a) for t in topologies for a in range(args.attempts)]
                else:
                    work = [(None, a) for a in range(args.attempts * len(topologies))]
                for topology, attempt in work:
                    key = f"{planner_name}|{hand_id}|{object_id}|{topology or '-'}|{attempt}"
                    episodes.append(
                        Episode(key, planner_name, hand_id, object_id, topology, attempt,
                                episode_seed(args.seed, key))
                    )
    return episodes


# ------------------------------------------------------------------------- worker side

_WORKER_CACHE: dict[tuple, Any] = {}


def _worker_setup(protocol: str, objects_spec: str | None = None) -> None:
    """Per-process set-up: one torch thread (processes are the parallelism), and the object
    folder registered (``folder:NAME/...`` ids are per-process names). Only registered:
    the main process has opened and judged every file, and a worker opens an object on
    its first unit (opening the whole set here judged each rejected file again in every
    worker)."""
    _WORKER_CACHE["protocol"] = protocol
    for item in _object_items(objects_spec or ""):
        if _is_object_folder(item):
            from cotograsp_gym.objects import register_object_folder

            register_object_folder(item)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def _env(episode: Episode):
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv

    protocol = _WORKER_CACHE.get("protocol", "paper")
    env_key = ("env", episode.hand, episode.object, protocol)
    if env_key not in _WORKER_CACHE:
        _WORKER_CACHE[env_key] = CoToGraspEnv(hand=episode.hand, objects=[episode.object], protocol=protocol)
    return _WORKER_CACHE[env_key]


def _planner(episode: Episode):
    from cotograsp_gym import planners

    planner_key = ("planner", episode.planner, episode.hand)
    if planner_key not in _WORKER_CACHE:
        _WORKER_CACHE[planner_key] = planners.make(episode.planner, hand=episode.hand)
    return _WORKER_CACHE[planner_key]


def _base_record(episode: Episode, protocol: str) -> dict[str, Any]:
    from cotograsp_gym import planners
    from cotograsp_gym.hands import load_hand
    from cotograsp_gym.records import EpisodeRecord
    from cotograsp_gym.sim.shake import get_protocol
    from cotograsp_gym.taxonomy import get_topology

    return EpisodeRecord(
        episode_key=episode.key,
        planner=episode.planner,
        conditioned=bool(planners.planner_class(episode.planner).conditioned),
        hand=episode.hand,
        n_templates=len(load_hand(episode.hand).library),
        object=episode.object,
        requested_topology=episode.topology,
        group=get_topology(episode.topology).group if episode.topology else None,
        attempt=episode.attempt,
        seed=episode.seed,
        protocol=protocol,
        squeeze_rule=get_protocol(protocol).squeeze.rule,
    ).to_json_dict()


def _scored_record(record: dict[str, Any], episode: Episode, info: dict[str, Any]) -> dict[str, Any]:
    from cotograsp_gym.records import score_fields

    record.update(score_fields(info, episode.topology))
    return record


def _failed(records: list[dict[str, Any]], stage: str, error: Exception) -> list[dict[str, Any]]:
    for record in records:
        if record["status"] == "ok":
            record["status"] = stage
            record["error"] = f"{type(error).__name__}: {error}"
            record["traceback"] = traceback.format_exc(limit=4)
    return records


def run_unit(unit: tuple[list[Episode], frozenset[str]]) -> list[dict[str, Any]]:
    """Plan and score one unit: every episode of one (planner, hand, object).

    The planner answers all of the unit's requests in one ``plan_unit`` call and the grasps
    are scored in one batch, so the grasps depend on the whole unit: a unit is always planned
    complete (the same requests in the same order, whatever is already on file), and only its
    episodes not in ``done`` are scored and returned. Never raises: errors become each
    record's status. ``planner_time_s`` / ``sim_time_s`` are the unit's seconds divided by its
    number of planned / scored episodes.

    Args:
        unit: (the unit's episodes in plan order, keys already on file).
    """
    from cotograsp_gym.records import finite_or_none
    from cotograsp_gym.planners.base import PlanRequest, as_unit_plan

    episodes, done = unit
    protocol = _WORKER_CACHE.get("protocol", "paper")
    records = [_base_record(e, protocol) for e in episodes]
    stage = "object_error"
    try:
        env = _env(episodes[0])
        requests, topologies = [], []
        for episode, record in zip(episodes, records):
            options = {"object": episode.object}
            if episode.topology is not None:
                options["topology"] = episode.topology
            obs, reset_info = env.reset(seed=episode.seed, options=options)
            requests.append(PlanRequest(obs, episode.seed, 1))
            topologies.append(reset_info["requested_topology"])
            record["object_convexity"] = finite_or_none(getattr(env.current_object, "convexity", 1.0))
        stage = "planner_error"
        planner = _planner(episodes[0])
        start = time.perf_counter()
        answers = as_unit_plan(planner.plan_unit(requests)).grasps  # built-in: UnitPlan; installed: lists
        planner_s = (time.perf_counter() - start) / len(episodes)
        if len(answers) != len(requests):
            raise RuntimeError(f"planner {episodes[0].planner} answered {len(answers)} of {len(requests)} requests")
    except Exception as error:  # recorded, the run goes on
        return [r for r, e in zip(_failed(records, stage, error), episodes) if e.key not in done]
    todo, grasps = [], []
    for i, (episode, record, answer) in enumerate(zip(episodes, records, answers)):
        record["planner_time_s"] = planner_s
        record["planner_batch_size"] = len(episodes)
        if episode.key in done:
            continue
        if not answer:
            record["status"] = "planner_error"
            record["error"] = f"RuntimeError: planner {episode.planner} returned no grasp"
            continue
        record["grasp"] = answer[0].to_record()
        todo.append(i)
        grasps.append(answer[0])
    try:
        start = time.perf_counter()
        infos = env.unwrapped.score_grasps(grasps, [topologies[i] for i in todo]) if grasps else []
        sim_s = (time.perf_counter() - start) / max(1, len(grasps))
    except Exception as error:  # recorded, the run goes on
        _failed([records[i] for i in todo], "sim_error", error)
    else:
        for i, info in zip(todo, infos):
            records[i]["sim_time_s"] = sim_s
            _scored_record(records[i], episodes[i], info)
    return [r for r, e in zip(records, episodes) if e.key not in done]


def plan_units(episodes: list[Episode], done: set[str]) -> list[tuple[list[Episode], frozenset[str]]]:
    """The units (planner, hand, object) that still have an episode to run, each complete.

    Args:
        episodes: every episode of the run, in plan order.
        done: keys of the episodes already on file.

    Returns:
        Per unit with missing episodes: (all its episodes in plan order, its keys on file).
    """
    units: dict[tuple[str, str, str], list[Episode]] = {}
    for episode in episodes:
        units.setdefault((episode.planner, episode.hand, episode.object), []).append(episode)
    out = []
    for members in units.values():
        on_file = frozenset(e.key for e in members if e.key in done)
        if len(on_file) < len(members):
            out.append((members, on_file))
    return out


# ------------------------------------------------------------------------- parent side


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
        if name in sources and sources[name] != then:  # e.g. another version of its package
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


def execute(
    units: list[tuple[list[Episode], frozenset[str]]],
    workers: int,
    backend: str,
    protocol: str,
    objects_spec: str | None = None,
) -> Iterator[list[dict[str, Any]]]:
    """Records of each unit (:func:`plan_units`) as the units finish (any order)."""
    if backend == "ray":
        yield from _execute_ray(units, workers, protocol, objects_spec)
        return
    if workers <= 1:
        _worker_setup(protocol, objects_spec)
        for unit in units:
            yield run_unit(unit)
        return
    import multiprocessing

    context = multiprocessing.get_context("spawn")  # no forked MuJoCo/torch state
    with context.Pool(workers, initializer=_worker_setup, initargs=(protocol, objects_spec)) as pool:
        yield from pool.imap_unordered(run_unit, units, chunksize=1)


def _execute_ray(
    units: list[tuple[list[Episode], frozenset[str]]], workers: int, protocol: str, objects_spec: str | None
) -> Iterator[list[dict[str, Any]]]:
    try:
        import ray
    except ImportError as error:
        raise SystemExit("--backend ray needs Ray: pip install 'cotograsp-gym[ray]'") from error
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)

    @ray.remote(num_cpus=1)
    def remote_unit(unit) -> list[dict[str, Any]]:
        if _WORKER_CACHE.get("protocol") != protocol:
            _worker_setup(protocol, objects_spec)
        return run_unit(unit)

    try:
        pending = [remote_unit.remote(u) for u in units]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started_here:
            ray.shutdown()


def parse_args(argv: Iterable[str] | None = None) -> argparse.Namespace:
    """The run's arguments, checked and resolved (planner names, hand ids, object ids,
    topology ids, the run folder); a bad value exits with a message naming it and the valid
    choices."""
    parser = _parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    preset = QUICK if args.quick else QUICK_FULL if args.quick_full else None
    if args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out} is a file; give a run folder (new, or existing with --resume)")
    _resolve_planners_and_hands(parser, args)
    _resolve_objects(parser, args, preset)
    _resolve_topologies(parser, args, preset)
    if args.out is None:
        if args.resume:
            parser.error("--resume needs --out RUN_DIR")
        suffix = "-quick" if args.quick else "-quick-full" if args.quick_full else ""
        run_id = datetime.now().strftime("%Y%m%d-%H%M%S") + suffix
        args.out = DEFAULT_RESULTS / run_id
    return args


def _parser() -> argparse.ArgumentParser:
    from cotograsp_gym import planners

    parser = argparse.ArgumentParser(description="Run the cotograsp-gym benchmark.")
    parser.add_argument(
        "--planners", default="all",
        help=f"comma list of planners: 'all' (every built-in one), names ({', '.join(planners.available())}), "
             "or package.module:Class for a planner class importable from sys.path (docs/write_a_planner.md)",
    )
    parser.add_argument("--hands", default="shadow,allegro")
    parser.add_argument("--objects", default=None, help="comma list of object set names, folders of meshes and object ids")
    parser.add_argument("--topologies", default=None, help="'all' or a comma list (default all; --quick: 2, --quick-full: 6)")
    parser.add_argument("--attempts", type=int, default=None, help=f"grasps per (object, topology); default {DEFAULT_ATTEMPTS}")
    parser.add_argument("--protocol", default="paper")
    parser.add_argument("--seed", type=int, default=0, help="run seed, >= 0")
    parser.add_argument("--workers", type=int, default=1, help=">= 1")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    presets = parser.add_mutually_exclusive_group()
    presets.add_argument("--quick", action="store_true", help="the first run: 1 object, 2 topologies, 1 attempt")
    presets.add_argument("--quick-full", action="store_true", help="a larger quick run: 4 objects, 6 topologies, 1 attempt")
    parser.add_argument("--resume", action="store_true", help="continue the run folder given by --out")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default results/<run-id>)")
    parser.add_argument("--no-report", action="store_true")
    return parser


def _resolve_planners_and_hands(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``args.planner_names`` and ``args.hand_ids``, each known, unique, and at least one
    planner supporting one hand."""
    from cotograsp_gym import planners
    from cotograsp_gym.hands import available_hands, load_hand

    args.planner_names = _planner_names(args.planners)
    if not args.planner_names:
        parser.error(f"--planners {args.planners!r} names no planner; valid: all, {', '.join(planners.available())}, "
                     "or package.module:Class")
    for name in args.planner_names:
        planners.planner_class(name)  # raises with the valid names and forms
    args.planner_names = run_folder.unique(args.planner_names, "--planners")
    args.hand_ids = [h.strip() for h in args.hands.split(",") if h.strip()]
    if not args.hand_ids:
        parser.error(f"--hands {args.hands!r} names no hand; valid: {', '.join(available_hands())}")
    for hand_id in args.hand_ids:
        load_hand(hand_id)
    args.hand_ids = run_folder.unique(args.hand_ids, "--hands")
    if not any(planners.planner_class(p).supports(h) for p in args.planner_names for h in args.hand_ids):
        parser.error(f"no planner of --planners {','.join(args.planner_names)} supports --hands "
                     f"{','.join(args.hand_ids)} as installed (e.g. no trained checkpoint), so nothing would be planned")


def _resolve_objects(parser: argparse.ArgumentParser, args: argparse.Namespace, preset: dict | None) -> None:
    """``args.attempts``, ``args.object_ids`` (unique, at least one usable) and
    ``args.skipped_objects``, from the flags or the preset."""
    if args.objects is None:
        args.objects = preset["objects"] if preset else _default_objects()
    if args.attempts is None:
        args.attempts = preset["attempts"] if preset else DEFAULT_ATTEMPTS
    if args.attempts < 1:
        parser.error("--attempts must be >= 1")
    args.object_ids, args.skipped_objects = _object_ids(args.objects, args.workers)
    args.object_ids = run_folder.unique(args.object_ids, "--objects")  # one key per episode
    if not args.object_ids:
        skipped = f" ({len(args.skipped_objects)} skipped, see their reasons above)" if args.skipped_objects else ""
        for item in args.skipped_objects:
            print(f"object {item['id']} skipped ({item['file']}): {item['reason']}", file=sys.stderr)
        parser.error(f"--objects {args.objects!r} gives no usable object{skipped}")


def _resolve_topologies(parser: argparse.ArgumentParser, args: argparse.Namespace, preset: dict | None) -> None:
    """``args.topology_ids``: None for all, else known, unique ids of which every hand's
    library has at least one."""
    from cotograsp_gym.hands import load_hand
    from cotograsp_gym.taxonomy import get_topology, topology_ids

    if args.topologies is None:
        args.topologies = preset["topologies"] if preset else "all"
    if args.topologies == "all":
        args.topology_ids = None
        return
    args.topology_ids = [get_topology(t.strip()).id for t in args.topologies.split(",") if t.strip()]
    if not args.topology_ids:
        parser.error(f"--topologies {args.topologies!r} names no topology; valid: all, {', '.join(topology_ids())}")
    args.topology_ids = run_folder.unique(args.topology_ids, "--topologies")
    for hand_id in args.hand_ids:
        library = load_hand(hand_id).topology_ids
        if not set(args.topology_ids) & set(library):
            parser.error(
                f"--topologies {','.join(args.topology_ids)}: hand {hand_id}'s library has none of "
                f"them, so nothing would be planned for it; its library: {', '.join(library)}"
            )


def _planner_names(spec: str) -> list[str]:
    """The planners of ``--planners``: a comma list of names and ``package.module:Class``
    specs, where ``all`` stands for every built-in planner. Installed (third-party) planners
    run only when named: what ``all`` means must not change with what else is installed,
    or the same command would run other planners on another machine and a resumed run
    would no longer match its records."""
    from cotograsp_gym import planners

    names = []
    for item in (p.strip() for p in spec.split(",")):
        if item == "all":
            names.extend(planners.available(installed=False))
        elif item:
            names.append(item)
    return names


def _planner_sources(names: Iterable[str]) -> dict[str, dict[str, str | None]]:
    """Per planner of the run, where it comes from (built-in, entry point with its
    distribution and version, or class spec), as the manifest records it."""
    from cotograsp_gym import planners

    return {name: planners.planner_source(name).to_json_dict() for name in names}


def _default_objects() -> str:
    from cotograsp_gym.objects import available_object_sets

    return "default" if "default" in available_object_sets() else "primitives"


def _is_object_folder(spec: str) -> bool:
    from cotograsp_gym.objects import available_object_sets

    return spec not in available_object_sets() and Path(spec).expanduser().is_dir()


def _object_items(spec: str) -> list[str]:
    """The items of ``--objects``: a set name or a folder as a whole (a folder path may hold
    a comma), else its comma-separated items."""
    if _is_object_set_or_folder(spec):
        return [spec]
    return [item.strip() for item in spec.split(",") if item.strip()]


def _is_object_set_or_folder(spec: str) -> bool:
    from cotograsp_gym.objects import available_object_sets

    return spec in available_object_sets() or _is_object_folder(spec)


def _object_ids(spec: str, workers: int = 1) -> tuple[list[str], list[dict[str, str]]]:
    """(usable object ids, skipped objects with their reasons) of ``--objects``: a comma list
    of set names, folders of meshes and object ids, in any mix.

    A set name or a folder of meshes opens the whole set (bad meshes are skipped with a
    reason, never stopping the run; objects not yet in the cache are built in ``workers``
    processes); any other item is an object id.

    Raises:
        AssetNotFoundError: an item that is neither an id of a known set nor an existing
            folder ("meshes/nope"): says the folder does not exist, not every id.
        UnknownObjectError: a mistyped id of a known set (with a close match).
    """
    from cotograsp_gym.objects import get_object, load_object_set, open_object_set

    ids: list[str] = []
    skipped: list[dict[str, str]] = []
    for item in _object_items(spec):
        if _is_object_set_or_folder(item):
            opened = open_object_set(item, workers=workers)
            load_object_set(item)  # registers a folder's ids in this process
            skipped += [{"id": s.id, "file": s.file, "reason": s.reason} for s in opened.skipped]
            ids += [o.id for o in opened.objects]
        else:
            _refuse_missing_folder(item)
            ids.append(get_object(item).id)
    return ids, skipped


def _refuse_missing_folder(item: str) -> None:
    """An item whose set part names no object set and is close to none ("meshes/nope") is
    a folder path that does not exist: say so, rather than list every object id."""
    import difflib

    from cotograsp_gym.errors import AssetNotFoundError
    from cotograsp_gym.objects import available_object_sets

    set_name = item.rpartition("/")[0]
    sets = list(available_object_sets())
    if not set_name or set_name in sets or set_name.startswith("folder:") or difflib.get_close_matches(set_name, sets, n=1):
        return  # a bare name, an id of a known set, or a typo of one (the id error suggests it)
    raise AssetNotFoundError(
        f"--objects: {item!r} is neither an object id (there is no object set {set_name!r}; sets: "
        f"{', '.join(sets)}) nor a folder ({Path(item).expanduser().resolve()} does not exist)"
    )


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


def headline(out: Path) -> str:
    """The run's result table (SR / TC / H_SR / H_TC per planner x hand, no filter) as text,
    read from the report's ``metrics.csv``."""
    import csv

    path = out / "metrics.csv"
    if not path.is_file():
        return f"no metrics in {out}"
    rows = [r for r in csv.DictReader(path.open()) if r.get("Filter") == "none"]

    def pct(value: str) -> str:
        return f"{100 * float(value):6.1f}" if value not in ("", "nan") else "     -"

    def ent(value: str) -> str:
        return f"{float(value):6.3f}" if value not in ("", "nan") else "     -"

    def interval(name: str, r: dict) -> str:
        if r.get(f"{name}_lo", "") in ("", "nan"):
            return f"{pct(r[name])}              "
        return f"{pct(r[name])} [{100 * float(r[name + '_lo']):4.1f}, {100 * float(r[name + '_hi']):4.1f}]"

    lines = [
        f"{'planner':26s} {'hand':8s} {'grasps':>6s} {'SR %':>6s} {'TC/attempt % [95% CI]':>21s} "
        f"{'TC paper % [95% CI]':>21s} {'H_SR':>6s} {'H_TC':>6s} {'s/grasp':>8s}"
    ]
    for r in sorted(rows, key=lambda r: (r["hand"], r["planner"])):
        # TC and H_SR exist where any grasp requested a topology (scored outside grasps may
        # mix requested and unrequested ones; a conditioned planner's all request one)
        conditioned = r["conditioned"] == "True" or float(r.get("n_topologies") or 0) > 0
        blank = f"{'-':>21s}"
        lines.append(
            f"{r['planner']:26s} {r['hand']:8s} {int(float(r['n_episodes'])):6d} {pct(r['SR'])} "
            f"{interval('TC', r) if conditioned else blank} {interval('TC_paper', r) if conditioned else blank} "
            f"{ent(r['H_SR']) if conditioned else '     -'} "
            f"{ent(r['H_TC'])} {float(r['speed_s']) if r['speed_s'] not in ('', 'nan') else float('nan'):8.3f}"
        )
    lines.append("TC/attempt = type-compliant successes per attempt (ours); TC paper = type-compliant / "
                 "successful per topology (the paper's reported TC); [95% CI] topology-stratified "
                 "bootstrap; H_* normalised entropies; s/grasp = planner seconds per grasp in the harness "
                 "(summary.md has every table)")
    return "\n".join(lines)


def main(argv: Iterable[str] | None = None) -> int:
    args = parse_args(argv)
    out: Path = run_folder.open_out(args.out, args.resume)
    with run_folder.RunFolderLock(out):  # one writer per run folder (a second one is refused)
        return _run_locked(args)


def _run_locked(args: argparse.Namespace) -> int:
    out: Path = args.out
    episodes_path = run_folder.writer_path(out)
    on_file = run_folder.read_episode_file(episodes_path)
    existing = on_file.records
    run_folder.check_resume(out, vars(args), existing, lambda key: episode_seed(args.seed, key))
    if on_file.skipped:
        print(on_file.skipped_message(episodes_path))
    run_folder.tidy_for_resume(episodes_path, on_file)
    done = {r["episode_key"] for r in existing}
    episodes = plan_episodes(args)
    todo = [e for e in episodes if e.key not in done]
    write_manifest(out, args, len(episodes))
    print(f"{out}: {len(episodes)} episodes, {len(done)} on file, {len(todo)} to run")
    for skipped in args.skipped_objects:
        print(f"object {skipped['id']} skipped ({skipped['file']}): {skipped['reason']}")
    for pair in args.skipped_planner_hands:
        print(f"planner|hand {pair} skipped: the planner does not support this hand as installed")
    from tqdm import tqdm
    units = plan_units(episodes, done)
    with tqdm(total=len(todo), unit="grasp") as bar:
        for unit_records in execute(units, args.workers, args.backend, args.protocol, args.objects):
            run_folder.append_unit(episodes_path, unit_records)  # one fsync'd gzip member per unit
            bar.update(len(unit_records))
    failed = say_failures(read_records(episodes_path), "episodes did not run cleanly")
    if args.skipped_objects:
        print(f"{len(args.skipped_objects)} objects skipped (listed in manifest.json)")
    if not args.no_report:
        report_and_headline(out)
    return 1 if failed or args.skipped_objects else 0


def say_failures(records: list[dict[str, Any]], what: str) -> list[dict[str, Any]]:
    """The records whose ``status`` is not "ok", said in one line with the first error."""
    failed = [r for r in records if r.get("status") != "ok"]
    if failed:
        print(f"{len(failed)} of {len(records)} {what}; first error: {failed[0].get('error')}")
    return failed


def report_and_headline(out: Path, also: str = "") -> None:
    """Write the run folder's report (``report.write_report``) and print its headline;
    without the ``report`` extra, say that the report was skipped and why."""
    try:
        from cotograsp_gym.benchmarks.report import write_report
    except ImportError as error:
        print(f"report skipped: {error}")
        return
    written = write_report(out)
    print(headline(out))
    print(f"{len(written)} report files (summary.md, CSVs, plots){also} in {out}")


def cli(argv: list[str] | None = None) -> int:
    """The command line: :func:`main`, with a user error (an unknown name, a busy or
    mismatched run folder) as one line instead of a traceback."""
    from cotograsp_gym.errors import CoToGraspError

    try:
        return main(argv)
    except CoToGraspError as error:
        raise SystemExit(f"run.py: error: {error}") from None


if __name__ == "__main__":
    raise SystemExit(cli())

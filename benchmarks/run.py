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
import sys
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path
from typing import Any

from cotograsp_gym.benchmarks.harness import object_specs, run_folder
from cotograsp_gym.benchmarks.harness.episodes import episode_seed, plan_episodes, plan_units
from cotograsp_gym.benchmarks.harness.manifest import write_manifest
from cotograsp_gym.benchmarks.harness.units import execute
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


# ------------------------------------------------------------------------- worker side


# ------------------------------------------------------------------------- parent side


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
    _check_protocol(parser, args.protocol)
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
    from cotograsp_gym.sim.protocols import PROTOCOLS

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
    parser.add_argument("--protocol", default="paper", help=f"one of {', '.join(PROTOCOLS)}")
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


def _check_protocol(parser: argparse.ArgumentParser, protocol: str) -> None:
    """Exit naming the valid protocols (and the closest) if ``protocol`` is none of them."""
    from cotograsp_gym.sim.protocols import UnknownProtocolError, get_protocol

    try:
        get_protocol(protocol)
    except UnknownProtocolError as error:
        parser.error(f"--protocol: {error}")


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
        args.objects = preset["objects"] if preset else object_specs.default_objects()
    if args.attempts is None:
        args.attempts = preset["attempts"] if preset else DEFAULT_ATTEMPTS
    if args.attempts < 1:
        parser.error("--attempts must be >= 1")
    args.object_ids, args.skipped_objects = object_specs.object_ids(args.objects, args.workers)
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

"""Score a file of grasps made elsewhere: a run folder like the harness's, from any grasp file.

    cotograsp-score GRASPS [--format auto|cotograsp|dexgraspnet|dexgraspbench] [--allow-pickle]
        [--limits MODE] [--protocol paper] [--hand shadow] [--out DIR] [--workers N]
        [--resume] [--label NAME] [--chunk 50] [--cache-dir DIR] [--no-report]
    python -m cotograsp_gym score ...   (the same)

The grasps are read into a :class:`~cotograsp_gym.grasp_files.GraspTable`
(:func:`cotograsp_gym.grasp_files.formats.read_grasps`) and scored object by object by
:mod:`cotograsp_gym.grasp_files.scoring`: a unit of work is up to ``--chunk`` grasps of one
object, scored in one batch by ``CoToGraspEnv.score_grasps`` (the harness's call per unit).
Each unit's records are appended to ``<out>/episodes.jsonl.gz`` when it finishes (one fsync'd
gzip member, as the harness writes them), so a
killed run loses at most the units in flight, and ``--resume`` scores only the grasps not on
file.

The run folder is the harness's (``benchmarks/run.py``), made with its code: the records are
:class:`~cotograsp_gym.records.EpisodeRecord` s, ``manifest.json`` is the harness's manifest
(its ``args`` name the grasp file, its sha256, format, protocol, hand and label), the folder
lock and the resume check are :mod:`cotograsp_gym.benchmarks.harness.run_folder`'s, and
``summary.md``, the CSVs and the plots are the report's (``benchmarks/report.py``); the
headline is printed at the end. ``grasp_notes.jsonl`` holds, per grasp, what the reader or
importer noted and the joints the simulation held at their limits. The exit code is 1 if any
grasp did not score cleanly (``grasp_error``, ``object_error``, ``sim_error``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from cotograsp_gym.grasp_files.scoring import (
    DEFAULT_CHUNK,
    check_table,
    episode_key,
    object_label,
    score_table,
)

NOTES = "grasp_notes.jsonl"


# ------------------------------------------------------------------------- command line


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for item in files:
        digest.update(item.read_bytes())
    return digest.hexdigest()


def parse_args(argv: Iterable[str] | None = None) -> argparse.Namespace:
    from cotograsp_gym.grasp_files.formats import FORMATS
    from cotograsp_gym.sim.protocols import PROTOCOLS

    parser = argparse.ArgumentParser(prog="cotograsp-score", description=__doc__.split("\n\n")[0])
    parser.add_argument("grasps", type=Path, help="grasp file (or DexGraspBench folder)")
    parser.add_argument("--format", default="auto", choices=FORMATS)
    parser.add_argument("--allow-pickle", action="store_true",
                        help="let an importer unpickle its .npy object arrays (DexGraspNet, DexGraspBench); "
                             "only for files you trust: a pickle can run code")
    parser.add_argument("--limits", default=None, help="importers: what to do with joints beyond our limits")
    parser.add_argument("--protocol", default="paper", help=f"one of {', '.join(PROTOCOLS)}")
    parser.add_argument("--hand", default=None, help="the file's hand (checked); default: the file's")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default: GRASPS.score beside the file)")
    parser.add_argument("--workers", type=int, default=1, help=">= 1")
    parser.add_argument("--resume", action="store_true", help="continue the run folder given by --out")
    parser.add_argument("--label", default=None, help="the 'planner' of the records (default: the file's stem)")
    parser.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help="grasps per unit of work (>= 1)")
    parser.add_argument("--cache-dir", default=None, help="object cache root (default: the user cache)")
    parser.add_argument("--no-report", action="store_true")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(list(argv) if argv is not None else None)
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    if args.chunk < 1:
        parser.error(f"--chunk must be >= 1, got {args.chunk}")
    if args.protocol not in PROTOCOLS:
        parser.error(f"--protocol {args.protocol!r} is not one of {', '.join(PROTOCOLS)}")
    args.grasps = args.grasps.expanduser().resolve()
    if not args.grasps.exists():
        parser.error(f"grasp file {args.grasps} does not exist")
    if args.out is None:
        args.out = args.grasps.parent / f"{args.grasps.stem}.score"
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out} is a file; give a run folder (new, or existing with --resume)")
    args.label = args.label or args.grasps.stem
    if "|" in args.label:
        parser.error(f"--label {args.label!r} must not contain '|' (the episode key separator)")
    return args


def main(argv: Iterable[str] | None = None) -> int:
    """The ``score`` command; returns the exit code (1 if any grasp did not score cleanly)."""
    from cotograsp_gym.errors import CoToGraspError

    args = parse_args(argv)
    try:
        return _main(args)
    except CoToGraspError as error:
        raise SystemExit(f"cotograsp-score: error: {error}") from None


def _main(args: argparse.Namespace) -> int:
    from cotograsp_gym.benchmarks.harness import run_folder
    from cotograsp_gym.benchmarks.harness.manifest import write_manifest
    from cotograsp_gym.benchmarks.run import report_and_headline, say_failures

    from cotograsp_gym.grasp_files.formats import detect_format, read_grasps

    fmt = detect_format(args.grasps) if args.format == "auto" else args.format
    options: dict[str, Any] = {}
    if args.allow_pickle:
        options["allow_pickle"] = True
    if args.limits is not None:
        options["limits"] = args.limits
    table = read_grasps(args.grasps, fmt, **options)
    check_table(table, args.hand)
    # What the manifest records and a resume compares: the run's meaning (file, its content,
    # format, protocol, hand, label) plus the harness's free arguments (workers, resume, out).
    run_args = argparse.Namespace(
        grasps=str(args.grasps), grasps_sha256=_sha256(args.grasps), format=fmt,
        allow_pickle=args.allow_pickle, limits=args.limits, protocol=args.protocol, hand=table.hand,
        label=args.label, n_grasps=len(table), workers=args.workers, resume=args.resume, out=args.out,
        skipped_objects=[],
    )
    out = run_folder.open_out(args.out, args.resume)
    with run_folder.RunFolderLock(out):
        # the harness's records file: episodes.jsonl.gz, one fsync'd gzip member per unit
        # (a plain episodes.jsonl of an older folder being resumed keeps its layout)
        episodes_path, notes_path = run_folder.writer_path(out), out / NOTES
        on_file = run_folder.read_episode_file(episodes_path)
        existing = on_file.records
        run_folder.check_resume(out, vars(run_args), existing, lambda key: None)
        if on_file.skipped:
            print(on_file.skipped_message(episodes_path))
        run_folder.tidy_for_resume(episodes_path, on_file)  # drop a cut last line or torn member
        done = frozenset(r["episode_key"] for r in existing)
        write_manifest(out, run_args, len(table))
        print(f"{out}: {len(table)} grasps ({fmt}, hand {table.hand}), {len(done)} on file, "
              f"{len(table) - len(done & _all_keys(table, args.label))} to score")
        with open(notes_path, "a") as notes_sink:
            for results in score_table(table, protocol=args.protocol, workers=args.workers, label=args.label,
                                       chunk=args.chunk, progress=not args.no_progress,
                                       cache_dir=args.cache_dir, done=done):
                for _, note in results:  # notes first: a kill between the two repeats a note, never loses one
                    notes_sink.write(json.dumps(note, sort_keys=True) + "\n")
                notes_sink.flush()
                run_folder.append_unit(episodes_path, [record for record, _ in results])
        failed = say_failures(run_folder.read_records(episodes_path), "grasps did not score cleanly")
        if not args.no_report:
            report_and_headline(out, also=f" and {NOTES}")
    return 1 if failed else 0


def _all_keys(table, label: str) -> frozenset[str]:
    names = [object_label(ref) for ref in table.objects]
    return frozenset(episode_key(label, table.hand, names[int(i)], t, r)
                     for r, (i, t) in enumerate(zip(table.object_index, table.topologies)))


if __name__ == "__main__":
    raise SystemExit(main())

"""The resumable loop of the tools that turn a committed run's units into new records
(``final_residual.py``, ``replan.py``): open the output folder (``--resume`` tidies a half-written
file and says which episodes are on file), log the command, work the units in a process pool
(or in this process for one worker), append each unit's records as it finishes, and write the
folder's report at the end."""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from cotograsp_gym.benchmarks.harness import run_folder
from cotograsp_gym.records import RECORDED

SCORE_KEYS = frozenset(recorded.key for _, recorded in RECORDED)  # a new record's own; never carried over from its source


def new_key(record: dict[str, Any], name: str) -> str:
    """The episode key of a record made from ``record`` for planner ``name``: the source key
    with the planner's name replaced (an error names a key that does not start with its planner)."""
    planner, sep, rest = record["episode_key"].partition("|")
    if planner != record["planner"] or not sep:
        raise ValueError(f"episode key {record['episode_key']!r} does not start with its planner {record['planner']!r}")
    return f"{name}|{rest}"


def open_resumable(out: Path, resume: bool) -> tuple[Path, Path, set[str]]:
    """(the folder, its episode file, the episode keys already on file); a folder that exists
    without ``resume`` is refused (:func:`run_folder.open_out`)."""
    out = run_folder.open_out(out, resume)
    path = run_folder.writer_path(out)
    found = run_folder.read_episode_file(path) if path.is_file() else None
    if found is not None:
        run_folder.tidy_for_resume(path, found)
    return out, path, {r["episode_key"] for r in (found.records if found else [])}


def log_command(out: Path, script: str, argv: Sequence[str]) -> None:
    """Append the command to ``<out>/command.txt``: every command that added to the folder, in order."""
    with open(out / "command.txt", "a", encoding="utf-8") as log:
        log.write(" ".join(["python", script, *argv]) + "\n")


def work_units(path: Path, units: Sequence[Any], work: Callable[[Any], list[dict[str, Any]]], workers: int,
               done: set[str], verb: str) -> int:
    """Run ``work`` on every unit (``workers`` > 1: a spawned pool, any order) and append the
    records not already in ``done`` to ``path`` as each unit finishes; returns how many records."""
    from cotograsp_gym.benchmarks.rescoring.rescore import _Inline  # the one-process stand-in for a Pool

    start, n = time.perf_counter(), 0
    context = multiprocessing.get_context("spawn")
    with context.Pool(workers) if workers > 1 else _Inline() as pool:
        for records in pool.imap_unordered(work, units):
            run_folder.append_unit(path, [r for r in records if r["episode_key"] not in done], sort_keys=False)
            n += len(records)
            print(f"\r{n} {verb} ({n / max(time.perf_counter() - start, 1e-9):.2f}/s)", end="", flush=True)
    print()
    return n


def write_summary(out: Path) -> None:
    """The folder's report (``benchmarks/report.py``, no plots), and the start of its summary printed."""
    from cotograsp_gym.benchmarks.report import write_report

    write_report(out, plots=False)
    print((out / "summary.md").read_text()[:3000])

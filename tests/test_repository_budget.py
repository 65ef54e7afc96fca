"""The repository's size: the tracked tree stays under a budget and no tracked file is large.

Sizes are those of the tracked files in the working tree (``git ls-files``), in bytes. Why
each number (docs/results.md, "How large the repository may grow"):

- :data:`TREE_BUDGET_BYTES`: the tracked tree was 406,348,541 bytes before the record
  conversion (``results/`` 392.9 MB of it, 374 MB of them plain ``episodes.jsonl`` text).
  Every committed run is now stored compactly (``episodes.jsonl.gz``) and every re-scoring
  as differences from its source (``rescored_from.json``): the last part of the conversion
  turned 176,784,931 bytes of plain records into 34,769,409 bytes and left a tree of
  78,316,820 bytes (``results/`` 60,190,126 of it). The budget is that plus about 3.7 MB of
  headroom for code and documentation: a new plain-layout run of the default set (8-28 MB)
  does not fit, a compact one (2-6 MB) is a decision to make by lowering something else or
  raising the budget here with the reason. The lift campaign (2026-12-24: two compact
  planned runs of the default set, 1.5 and 1.7 MB, four lift re-scorings, 0.8 MB, and their
  reproduction report, 0.9 MB) made it 83,498,571 bytes. The learned baselines (2026-12-25:
  two compact planned runs of the default set, 2.2 and 2.0 MB, their reference re-scorings,
  0.3 MB, their checkpoints, 2.5 MB, the two grasp datasets, 0.3 MB, and the report's new
  plots, 2.1 MB) made it 92,941,709 bytes. The new ``cotograsp-rl`` (2026-12-25: its
  whole-default run of both hands, 2.8 MB, in place of the old Shadow-only 1.2 MB, its
  reference re-scoring, its training starts, 0.7 MB, six policies with their curves, 0.5 MB,
  and the report's plots) made it 97,362,767 bytes; the budget is that plus the same ~3.5 MB
  of headroom.
- :data:`FILE_LIMIT_BYTES`: 8 MB. The largest run on file, ``paper_baselines`` (3 planners x
  5,248 grasps), is 27.8 MB plain and 6.2 MB compact, so every compact record file fits,
  while a plain-layout run of the default set (8-28 MB) does not.
- No tracked ``episodes.jsonl`` (plain layout) under ``results/``: the readers still read
  it (``tests/test_records_layout.py`` keeps that working on fixtures it writes), but a
  committed run is stored compactly.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TREE_BUDGET_BYTES = 100_900_000  # 97,362,767 measured after the new cotograsp-rl + ~3.5 MB (docstring)
FILE_LIMIT_BYTES = 8_000_000  # a compact record file of the default set fits, a plain run does not


def tracked_sizes() -> dict[str, int]:
    """Path -> size in bytes of every tracked file present in the working tree."""
    try:
        listed = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as error:
        pytest.skip(f"not a git checkout ({error}): the budget is of the repository's tracked tree")
    sizes = {}
    for name in listed.decode("utf-8").split("\0"):
        path = REPO / name
        if name and path.is_file() and not path.is_symlink():
            sizes[name] = path.stat().st_size
    return sizes


def test_tracked_tree_stays_under_its_budget():
    sizes = tracked_sizes()
    total = sum(sizes.values())
    largest = sorted(sizes.items(), key=lambda item: -item[1])[:5]
    assert total <= TREE_BUDGET_BYTES, (
        f"the tracked tree is {total:,} bytes, over its budget of {TREE_BUDGET_BYTES:,} "
        f"(tests/test_repository_budget.py says why); largest files: "
        + ", ".join(f"{name} ({size:,})" for name, size in largest)
        + ". Store records compactly (benchmarks/harness/convert_records.py) or keep the run out of git"
    )


def test_no_tracked_file_is_over_the_limit():
    sizes = tracked_sizes()
    over = {name: size for name, size in sizes.items() if size > FILE_LIMIT_BYTES}
    assert not over, (
        f"tracked files over {FILE_LIMIT_BYTES:,} bytes: "
        + ", ".join(f"{name} ({size:,})" for name, size in sorted(over.items()))
        + "; a run's records belong in episodes.jsonl.gz (benchmarks/run.py writes it; "
        "benchmarks/harness/convert_records.py converts an older folder)"
    )


def test_committed_runs_store_their_records_compactly():
    plain = sorted(name for name in tracked_sizes()
                   if name.startswith("results/") and Path(name).name == "episodes.jsonl")
    assert not plain, (
        f"plain-layout record files committed: {plain}; convert them "
        "(python benchmarks/harness/convert_records.py FOLDER) before committing"
    )

"""The repository's size: the tracked tree stays under a budget and no tracked file is large.

Sizes are those of the tracked files in the working tree (``git ls-files``), in bytes. Why
each number (docs/results.md, "How large the repository may grow"):

- :data:`TREE_BUDGET_BYTES`: the tracked tree was 406,348,541 bytes before the record
  conversion (``results/`` 392.9 MB of it, 374 MB of them plain ``episodes.jsonl`` text) and
  247,996,272 bytes after the first part of it (every ``full_default`` re-scoring under
  ``reference_*`` and ``reference-protocol-only_*`` stored as differences from its source:
  160,877,301 bytes of plain records became 2,502,978 bytes), and 252,619,322 bytes once the
  work landing beside it was in (the five real YCB test scans of ``tests/data/meshes/ycb``
  are 4.1 MB of that). The second part (the ``full_default/bench_*`` and
  ``cotograsp_verify/subset16_qs`` re-scorings as differences: 32,766,411 bytes of plain
  records became 461,630 bytes) left 220,326,322 bytes. The budget is that plus about 4.7 MB
  of headroom for code and documentation; no plain-layout run of the default set fits in it
  (one planner's is 8-10 MB). The next target, once the rest is converted (the
  ``protocols/`` re-scorings to differences, 38.8 MB of plain text to about 0.6 MB at the
  ratio measured above; every other plain ``episodes.jsonl``, 139.0 MB, to the compact
  layout at the 4.26x measured on ``results/reference/acceptance``, about 32.6 MB), is about
  75 MB: lower the budget then.
- :data:`FILE_LIMIT_BYTES`: 8 MB. The largest run on file, ``paper_baselines`` (3 planners x
  5,248 grasps), is 27.8 MB plain and about 6.5 MB compact, so every compact record file
  fits, while a new plain-layout run of the default set (8-28 MB) does not.
- :data:`NOT_YET_CONVERTED`: the files above the limit today, each a plain ``episodes.jsonl``
  that the next conversion turns into a compact or a difference-form file; each is listed
  with its size, may not grow, and must leave the list once converted.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TREE_BUDGET_BYTES = 225_000_000  # 220,326,322 measured (two conversions + real scans) + ~4.7 MB (docstring)
FILE_LIMIT_BYTES = 8_000_000  # a compact record file of the default set fits, a plain run does not
NOT_YET_CONVERTED = {  # path -> its size in bytes (plain episodes.jsonl; the next conversion)
    "results/reference/full_default/paper_baselines/episodes.jsonl": 27_750_530,
    "results/reference/full_default/paper_cotograsp-no-verify/episodes.jsonl": 10_268_527,
    "results/reference/full_default/paper_cotograsp-no-label-check/episodes.jsonl": 10_190_573,
    "results/reference/full_default/paper_cotograsp-no-fc/episodes.jsonl": 10_161_378,
    "results/reference/full_default/paper_cotograsp/episodes.jsonl": 10_136_417,
    "results/reference/full_default/paper_cotograsp-no-check/episodes.jsonl": 10_004_836,
    "results/reference/acceptance/episodes.jsonl": 9_337_840,
    "results/reference/dexonomy_style/default/episodes.jsonl": 9_210_783,
    "results/reference/full_default/paper_dfc/episodes.jsonl": 8_506_573,
}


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
        + ". Store records compactly (benchmarks/convert_records.py) or keep the run out of git"
    )


def test_no_tracked_file_is_over_the_limit_except_those_still_to_convert():
    sizes = tracked_sizes()
    over = {name: size for name, size in sizes.items() if size > FILE_LIMIT_BYTES}
    new = {name: size for name, size in over.items() if name not in NOT_YET_CONVERTED}
    assert not new, (
        f"tracked files over {FILE_LIMIT_BYTES:,} bytes: "
        + ", ".join(f"{name} ({size:,})" for name, size in sorted(new.items()))
        + "; a run's records belong in episodes.jsonl.gz (benchmarks/run.py writes it; "
        "benchmarks/convert_records.py converts an older folder)"
    )
    grown = {name: (sizes[name], NOT_YET_CONVERTED[name]) for name in over if name in NOT_YET_CONVERTED
             and sizes[name] > NOT_YET_CONVERTED[name]}
    assert not grown, f"files still to convert grew (now, listed): {grown}"
    gone = sorted(name for name in NOT_YET_CONVERTED if name not in over)
    assert not gone, (
        f"{gone} are no longer over the limit (converted or removed): take them off NOT_YET_CONVERTED "
        "and lower TREE_BUDGET_BYTES to the new tree size"
    )

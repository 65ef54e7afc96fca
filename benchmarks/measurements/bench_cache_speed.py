"""Object cache and SDF speed against the budgets the tests used to assert on wall time.

    python benchmarks/measurements/bench_cache_speed.py [--set default-quick] [--cache-dir DIR] [--check]

Wall-clock limits fail on a loaded machine, so they live here and not in the test suite. Builds the set into the cache (a fresh temporary one unless
``--cache-dir`` is given), then measures in this process:

- a cache hit: ``build_object_set`` again with every entry present and the in-process
  object memo emptied (budget: ``CACHE_HIT_BUDGET_S`` for the whole set);
- a 50,000-point ``signed_distance_m`` query on each object's SDF grid, mean of 5 after one
  warm-up (budget: ``SDF_QUERY_BUDGET_S`` per query).

Prints one line per measurement; ``--check`` exits 1 when a budget is exceeded.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cotograsp_gym.objects import build_object_set, load_object_set
from cotograsp_gym.objects import sources as objects_module

CACHE_HIT_BUDGET_S = 5.0  # the whole default-quick set from a warm cache
SDF_QUERY_BUDGET_S = 0.05  # one 50k-point query (~5 ms on the development machine)
QUERY_POINTS = 50_000
REPEATS = 5


def cache_hit_s(set_name: str, cache_dir: Path) -> float:
    """Seconds to open a fully cached set with the in-process memo emptied."""
    memo = dict(objects_module._OBJECT_MEMO)
    objects_module._OBJECT_MEMO.clear()
    try:
        started = time.perf_counter()
        records = build_object_set(set_name, cache_dir=cache_dir)
        seconds = time.perf_counter() - started
    finally:
        objects_module._OBJECT_MEMO.update(memo)
    missed = [r.id for r in records if not r.cached or r.error]
    if missed:
        raise RuntimeError(f"not a cache hit for {missed}")
    return seconds


def sdf_query_s(obj, rng: np.random.Generator) -> float:
    """Mean seconds of a 50k-point signed-distance query (after one warm-up)."""
    many = rng.uniform(-0.1, 0.1, (QUERY_POINTS, 3))
    obj.signed_distance_m(many)
    started = time.perf_counter()
    for _ in range(REPEATS):
        obj.signed_distance_m(many)
    return (time.perf_counter() - started) / REPEATS


def measure(set_name: str, cache_dir: Path) -> list[tuple[str, float, float]]:
    """(what, seconds, budget) of every measurement."""
    build_object_set(set_name, cache_dir=cache_dir)  # fill the cache (a no-op when warm)
    rows = [(f"cache hit, {set_name}", cache_hit_s(set_name, cache_dir), CACHE_HIT_BUDGET_S)]
    rng = np.random.default_rng(3)
    for obj in load_object_set(set_name, cache_dir=cache_dir):
        rows.append((f"sdf query {QUERY_POINTS} points, {obj.id}", sdf_query_s(obj, rng), SDF_QUERY_BUDGET_S))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", default="default-quick", help="object set to measure")
    parser.add_argument("--cache-dir", type=Path, default=None, help="cache root (default: a fresh temporary one)")
    parser.add_argument("--check", action="store_true", help="exit 1 if a budget is exceeded")
    args = parser.parse_args(argv)
    if args.cache_dir is not None and args.cache_dir.exists() and not args.cache_dir.is_dir():
        parser.error(f"--cache-dir {args.cache_dir} is a file; give a folder")
    with tempfile.TemporaryDirectory(prefix="cotograsp-cache-") as scratch:
        rows = measure(args.set, args.cache_dir or Path(scratch))
    over = 0
    for what, seconds, budget in rows:
        verdict = "ok" if seconds <= budget else "OVER BUDGET"
        over += seconds > budget
        print(f"{what}: {seconds * 1e3:.1f} ms (budget {budget * 1e3:.0f} ms) {verdict}")
    return 1 if args.check and over else 0


if __name__ == "__main__":
    sys.exit(main())

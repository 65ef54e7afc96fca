"""Object pipeline timings: build a set from scratch, load it from the cache, query SDFs.

    python benchmarks/bench_objects.py [--set default] [--workers 1] [--cache-dir DIR]

Without ``--cache-dir`` the build goes into a fresh temporary cache (so "from scratch" is
true) that is deleted afterwards. Prints the per-object build time, the totals from
scratch and from the cache (in a fresh process, as a benchmark worker would load them),
the convexity range, the SDF accuracy recorded at build time, and the speed of a 50k-point
signed-distance query.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cotograsp_gym.objects import build_object_set, load_object_set

_LOAD_SNIPPET = """
import json, sys, time
started = time.perf_counter()
from cotograsp_gym.objects import load_object_set
objects = load_object_set(sys.argv[1], cache_dir=sys.argv[2])
loaded = time.perf_counter() - started
for obj in objects:
    obj.surface_pool, obj.sdf  # what an episode touches
print(json.dumps({"load_s": loaded, "all_s": time.perf_counter() - started, "n": len(objects)}))
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", default="default")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--cache-dir", default=None, help="reuse this cache (default: fresh)")
    args = parser.parse_args()

    temporary = None
    cache = args.cache_dir
    if cache is None:
        temporary = tempfile.TemporaryDirectory(prefix="cotograsp-objects-")
        cache = temporary.name
    try:
        started = time.perf_counter()
        records = build_object_set(args.set, cache_dir=cache, workers=args.workers)
        scratch_s = time.perf_counter() - started
        objects = {o.id: o for o in load_object_set(args.set, cache_dir=cache)}
        print(
            f"{'object':32s} {'build s':>8s} {'pieces':>6s} {'c':>5s} {'sdf h mm':>8s} "
            f"{'err max mm':>10s} {'err p99 mm':>10s}"
        )
        for record in records:
            if record.error:
                print(f"{record.id:32s} SKIPPED: {record.error}")
                continue
            meta = objects[record.id].meta
            state = " (cached)" if record.cached else ""
            print(
                f"{record.id:32s} {record.seconds:8.2f} {meta['n_pieces']:6d} "
                f"{meta['convexity']:5.2f} {1e3 * meta['sdf_spacing_m']:8.2f} "
                f"{1e3 * meta['sdf_error_max_m']:10.3f} {1e3 * meta['sdf_error_p99_m']:10.3f}{state}"
            )
        built = [r for r in records if not r.cached and not r.error]
        print(
            f"\nfrom scratch: {scratch_s:.1f} s for {len(records)} objects "
            f"({len(built)} built, workers={args.workers}; "
            f"median {np.median([r.seconds for r in built] or [0]):.2f} s, "
            f"max {max([r.seconds for r in built] or [0]):.2f} s per object)"
        )
        out = subprocess.run(
            [sys.executable, "-c", _LOAD_SNIPPET, args.set, cache],
            capture_output=True,
            text=True,
            check=True,
        )
        cached = json.loads(out.stdout.strip().splitlines()[-1])
        print(
            f"from cache (fresh process): {cached['load_s']:.2f} s to load {cached['n']} objects, "
            f"{cached['all_s']:.2f} s with every pool and SDF grid"
        )
        convexity = [o.convexity for o in objects.values()]
        errors = [o.meta["sdf_error_max_m"] for o in objects.values()]
        print(
            f"convexity: {min(convexity):.3f} .. {max(convexity):.3f} "
            f"({sum(c < 0.4 for c in convexity)} objects below 0.4)"
        )
        print(
            f"SDF error within 1 cm outside the surface: max {1e3 * max(errors):.3f} mm "
            f"(worst object), median of per-object maxima {1e3 * np.median(errors):.3f} mm"
        )
        rng = np.random.default_rng(0)
        timings = []
        for obj in objects.values():
            points = rng.uniform(-1.2, 1.2, (50_000, 3)) * obj.half_extent_m
            obj.signed_distance_m(points)
            started = time.perf_counter()
            for _ in range(5):
                obj.signed_distance_m(points)
            timings.append((time.perf_counter() - started) / 5)
        print(
            f"SDF query, 50k points: median {1e3 * np.median(timings):.2f} ms, "
            f"max {1e3 * max(timings):.2f} ms"
        )
    finally:
        if temporary is not None:
            temporary.cleanup()
    print(f"cache: {Path(cache)}" + (" (deleted)" if temporary is not None else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

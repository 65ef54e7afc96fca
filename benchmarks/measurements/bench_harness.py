"""Benchmark of the harness's parallelism: the same suite with 1 and with 2 workers.

Runs ``benchmarks/run.py`` twice on a fixed small suite (template + random planners, Shadow,
4 primitives, 3 topologies, 10 attempts: 240 grasps), prints the wall time of each, the speed-up, and
checks that both runs wrote the same episode records (same seeds, any worker count).

    python benchmarks/measurements/bench_harness.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cotograsp_gym.benchmarks.harness import run_folder

RUN = Path(__file__).resolve().parents[1] / "run.py"
SUITE = ["--planners", "random,template", "--hands", "shadow", "--objects",
         "primitives/can,primitives/box_3cm,primitives/ball_7cm,primitives/flat_box",
         "--topologies", "m3,m12,m21", "--attempts", "10", "--no-report"]


def records(out: Path) -> dict:
    rows = run_folder.read_records(out)
    return {r["episode_key"]: {k: v for k, v in r.items() if not k.endswith("_time_s")} for r in rows}


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        times = {}
        for workers in (1, 2):
            out = Path(tmp) / f"w{workers}"
            start = time.perf_counter()
            subprocess.run([sys.executable, str(RUN), *SUITE, "--workers", str(workers), "--out", str(out)],
                           check=True, capture_output=True)
            times[workers] = time.perf_counter() - start
            print(f"--workers {workers}: {times[workers]:.1f} s for {len(records(out))} grasps")
        same = records(Path(tmp) / "w1") == records(Path(tmp) / "w2")
        print(f"speed-up {times[1] / times[2]:.2f}x; identical records: {same}")


if __name__ == "__main__":
    main()

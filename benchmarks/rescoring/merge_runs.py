"""Merge finished run folders of one protocol into one folder (episodes concatenated).

    python benchmarks/rescoring/merge_runs.py OUT RUN_A RUN_B [...]

The runs must share the protocol; an episode key (``episode_key``: planner, hand, object,
topology, attempt) may appear in one run only. ``OUT/manifest.json`` is the first run's manifest with the
planners of all runs in ``args`` and ``planner_sources`` (a planner name must come from the
same place, e.g. one version of its package, in every run) and every run's arguments and git
sha under ``merged_from``. Then ``python benchmarks/report.py OUT`` writes the tables. The runs
may be of either record layout (``cotograsp_gym.record_files``); ``OUT`` gets the compact one
(``episodes.jsonl.gz``, each record's JSON text as in its run).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cotograsp_gym import record_files
from cotograsp_gym.benchmarks.harness import run_folder


def merge(out: Path, runs: list[Path]) -> int:
    manifests = [json.loads((run / "manifest.json").read_text()) for run in runs]
    protocols = {json.dumps(m["protocol"], sort_keys=True) for m in manifests}
    if len(protocols) != 1:
        raise SystemExit(f"runs {', '.join(map(str, runs))} use different protocols; not merged")
    sources: dict = {}  # planner -> where it came from (built-in, entry point, class spec)
    for m, run in zip(manifests, runs):
        for name, source in (m.get("planner_sources") or {}).items():
            if sources.setdefault(name, source) != source:
                raise SystemExit(f"planner {name!r} is {sources[name]} in one run and {source} in "
                                 f"{run}; not merged")
    out.mkdir(parents=True, exist_ok=True)
    seen, records = set(), []
    for run in runs:
        for record in run_folder.read_records_strict(run):
            key = record["episode_key"]
            if key in seen:
                raise SystemExit(f"episode {key} appears in more than one run; not merged")
            seen.add(key)
            records.append(record)
    record_files.write_records(out / record_files.COMPACT, records, sort_keys=False)
    manifest = dict(manifests[0])
    names = [p for m in manifests for p in m["args"]["planner_names"]]
    manifest["args"] = dict(manifest["args"], planner_names=names, planners=",".join(names))
    manifest["n_episodes_planned"] = sum(int(m["n_episodes_planned"]) for m in manifests)
    manifest["planner_sources"] = sources
    manifest["merged_from"] = [
        {"args": m["args"], "folder": run.name, "git_sha": m.get("git_sha")} for m, run in zip(manifests, runs)
    ]
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return len(records)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("runs", type=Path, nargs="+")
    args = parser.parse_args()
    print(f"{merge(args.out, args.runs)} episodes -> {args.out}")


if __name__ == "__main__":
    main()

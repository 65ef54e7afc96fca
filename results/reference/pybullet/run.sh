#!/usr/bin/env bash
# Issue 21's second object family: the 40 pybullet_data random_urdfs shapes of
# objects/pybullet.toml (needs `pip install -e ".[pybullet]"`), which no planner was tuned on
# (every planner default was chosen on the default set). Paper protocol, Shadow (the paper's
# hand), every topology; cotograsp against the strongest conditioned baseline on the default
# set (dexonomy-style). One attempt per (object, topology): the budget of the session that
# ran it (README.md beside this file); `--attempts 2 --resume` is not allowed on a folder of
# one attempt, so a longer run goes to a new folder.
#
#     bash results/reference/pybullet/run.sh          # from the repository root; resumes
set -euo pipefail
cd "$(dirname "$0")/../../.."
out=results/reference/pybullet/paper_shadow
resume=()
[[ -f $out/manifest.json ]] && resume=(--resume)
python benchmarks/run.py --planners cotograsp,dexonomy-style --hands shadow --objects pybullet \
  --topologies all --attempts 1 --protocol paper --workers 2 --out "$out" "${resume[@]}"
# the reproduction report of this family alone (claims (b)-(e) that these two planners test)
python -m benchmarks.reproduction results/reference/pybullet/report "$out"

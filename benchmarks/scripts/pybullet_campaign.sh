#!/usr/bin/env bash
# The second object family: the 40 pybullet_data random_urdfs shapes of
# objects/pybullet.toml (needs `pip install -e ".[pybullet]"`), which no planner was tuned on
# (every planner default was chosen on the default set). Paper protocol, every topology, one
# attempt per (object, topology) (the budget of the sessions that ran it:
# results/reference/pybullet/README.md; `--attempts 2 --resume` is not allowed on a folder of one attempt, so a longer
# run goes to a new folder). Run folders:
#   paper_shadow/                cotograsp and the strongest conditioned baseline of the
#                                default set (dexonomy-style), Shadow (the paper's hand)
#   paper_shadow_unconditioned/  goag and dfc, Shadow: claim (a) on this family
#   paper_allegro/               cotograsp and dexonomy-style, Allegro
#
#     bash benchmarks/scripts/pybullet_campaign.sh [FOLDER ...]   # from anywhere; resumes
set -euo pipefail
cd "$(dirname "$0")/../.."  # the repository root
root=results/reference/pybullet

run() {  # folder planners hand
  local out=$root/$1 resume=()
  [[ -f $out/manifest.json ]] && resume=(--resume)
  echo "$(date -u +%FT%T) $2 on $3 -> $out"
  local rc=0
  python benchmarks/run.py --planners "$2" --hands "$3" --objects pybullet \
    --topologies all --attempts 1 --protocol paper --workers 2 --out "$out" "${resume[@]}" || rc=$?
  # exit code 1 = an episode failed or an object was skipped; pybullet/002 always is (two
  # disconnected parts, manifest.json), so go on only if every episode ran cleanly
  if [[ $rc -eq 1 ]]; then
    python - "$out" <<'PY' || exit 1
import sys
from pathlib import Path
from cotograsp_gym.benchmarks.harness.run_folder import read_records
bad = [r for r in read_records(Path(sys.argv[1])) if r.get("status") != "ok"]
if bad:
    sys.exit(f"{len(bad)} episodes did not run cleanly in {sys.argv[1]}")
PY
  elif [[ $rc -ne 0 ]]; then exit "$rc"; fi
}

folders=("$@")
[[ ${#folders[@]} -eq 0 ]] && folders=(paper_shadow paper_shadow_unconditioned paper_allegro)
for f in "${folders[@]}"; do
  case $f in
    paper_shadow) run paper_shadow cotograsp,dexonomy-style shadow ;;
    paper_shadow_unconditioned) run paper_shadow_unconditioned goag,dfc shadow ;;
    paper_allegro) run paper_allegro cotograsp,dexonomy-style allegro ;;
    *) echo "unknown folder $f; folders: paper_shadow paper_shadow_unconditioned paper_allegro" >&2; exit 2 ;;
  esac
done
# the reproduction report of this family alone, from every folder that exists
shopt -s nullglob
python -m cotograsp_gym.benchmarks.reproduction "$root/report" "$root"/paper_*

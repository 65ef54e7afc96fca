#!/usr/bin/env bash
# The whole-default-set campaign: every planner x both hands x the 64
# default objects x every topology x 2 attempts under the paper protocol, then the same
# grasps re-scored under the reference protocol (and bench for the three strongest).
#
#     bash benchmarks/scripts/full_default_campaign.sh [STEP ...]   # from anywhere
#
# Every step is resumable: a run folder that exists is continued (--resume), so a killed
# campaign (or a session that ends) loses only the units in flight. Steps, in the order they
# run (their planning cost measured on the 2-core CPU box: results/reference/full_default/README.md):
#   cotograsp        paper_cotograsp/                 the method (Q_s* supplied, verify 3)
#   baselines        paper_baselines/                 dexonomy-style, template, random
#   reference        reference_cotograsp/, reference_baselines/  (re-scored, no re-planning)
#   no-check         paper_cotograsp-no-check/
#   goag             paper_goag/                      the unconditioned planners, one folder each
#   dfc              paper_dfc/                       (so each one's claim-(a) rows land on their own)
#   gendexgrasp      paper_gendexgrasp-style/         the two learned baselines (trained on the
#   dro              paper_dro-style/                 training set's dfc grasps, planners/grasp_dataset)
#   no-label-check   paper_cotograsp-no-label-check/  the ablations, one folder each (so each
#   no-fc            paper_cotograsp-no-fc/           lands whole, and claim (c) can compare
#   no-verify        paper_cotograsp-no-verify/       the first ones to land while the rest run);
#   rl               paper_cotograsp-rl/              `ablations` runs all four in this order; rl is
#                                                     paper_cotograsp's grasps corrected by the shipped
#                                                     final-residual policies (seed 0) and re-scored
#                                                     (benchmarks/rescoring/final_residual.py), then
#                                                     the three seeds against cotograsp (rl_seeds/summary.md;
#                                                     seeds 1 and 2 keep only their summaries)
#   reference-rest   reference_<rest>/                every other paper run re-scored, and every
#                    reference-protocol-only_<run>/   run's squeeze-supplying planners re-scored
#                                                     with that squeeze dropped (the reference
#                                                     code's path; the campaign's README.md)
#   bench            bench_<source>/                  the three planners with the highest SR
#   report           report/                          python -m cotograsp_gym.benchmarks.reproduction
#   additions        additions.md                     what our verification changes (full_default_additions.py)
#   lift             lift_<run>/, lift_dexonomy-style_table/, lift_summary.md, report_lift/
#                                                     the tabletop lift: every grasp of cotograsp,
#                                                     the baselines, goag and dfc re-scored; dexonomy-style
#                                                     and cotograsp planned with the table shown (1 attempt); the
#                                                     summary (lift_summary.py); the reproduction report
#                                                     of the four paper runs beside their lift
#                                                     re-scorings (report_lift/). Not in the default steps.
set -euo pipefail
cd "$(dirname "$0")/../.."  # the repository root
ROOT=results/reference/full_default
RL_POLICIES=planners/rl/checkpoints/final_residual
COMMON=(--hands shadow,allegro --objects default --topologies all --attempts 2 --protocol paper --workers 2)

paper_run() {  # planners folder
  local out=$ROOT/$2 resume=()
  [[ -f $out/manifest.json ]] && resume=(--resume)
  echo "$(date -u +%FT%T) paper $1 -> $out"
  python benchmarks/run.py --planners "$1" "${COMMON[@]}" --out "$out" "${resume[@]}"
}

rescore_run() {  # source-folder protocol out [planners [squeeze-rule]]
  local out=$ROOT/$3 resume=()
  [[ -d $out ]] && resume=(--resume)
  echo "$(date -u +%FT%T) re-score $1 under $2 -> $out"
  python benchmarks/rescoring/rescore.py --records "$ROOT/$1" --protocols "$2" --squeeze-rules "${5:-own}" \
    --planners "${4:-all}" --workers 2 --out "$out" "${resume[@]}"
}

strongest() {  # the three planners with the highest paper-protocol SR (mean of the two hands)
  python - "$ROOT" <<'EOF'
import sys
from pathlib import Path
from cotograsp_gym.benchmarks.harness.run_folder import read_records
from cotograsp_gym import metrics
records = [r for p in sorted(Path(sys.argv[1]).glob("paper_*")) for r in read_records(p)]
sr = metrics.summarise(records).groupby("planner")["SR"].mean()
sr = sr[[p for p in sr.index if not p.startswith("cotograsp-")]]  # planners, not ablations
print(",".join(sr.sort_values(ascending=False).index[:3]))
EOF
}

among() {  # planners (comma list) folder: those of the planners that have records in the folder
  python - "$1" "$2" <<'EOF'
import sys
from pathlib import Path
from cotograsp_gym.benchmarks.harness.run_folder import read_records
present = {r["planner"] for r in read_records(Path(sys.argv[2]))}
print(",".join(p for p in sys.argv[1].split(",") if p in present))
EOF
}

squeezing() {  # folder: the planners whose grasps there carry a planner-supplied squeeze (comma list)
  python - "$1" <<'EOF'
import sys
from pathlib import Path
from cotograsp_gym.benchmarks.harness.run_folder import read_records
print(",".join(sorted({r["planner"] for r in read_records(Path(sys.argv[1])) if r.get("squeeze_source") == "planner"})))
EOF
}

reference_runs() {  # the reference-protocol folders of the report: per paper run, its planners'
  # re-scoring with the planner squeeze dropped where there is one, the plain one for the rest
  local f src only rest
  for f in "$ROOT"/paper_*; do src=${f##*/paper_}
    [[ -d $ROOT/reference_$src/reference__own ]] || continue
    if [[ -d $ROOT/reference-protocol-only_$src/reference__protocol-only ]]; then
      only=$ROOT/reference-protocol-only_$src/reference__protocol-only
      echo "$only"
      rest=$(python - "$ROOT/reference_$src/reference__own" "$only" <<'EOF'
import sys
from pathlib import Path
from cotograsp_gym.benchmarks.harness.run_folder import read_records
dropped = {r["planner"] for r in read_records(Path(sys.argv[2]))}
print(",".join(sorted({r["planner"] for r in read_records(Path(sys.argv[1]))} - dropped)))
EOF
)
      if [[ -n $rest ]]; then echo "$ROOT/reference_$src/reference__own:$rest"; fi
    else
      echo "$ROOT/reference_$src/reference__own"
    fi
  done
}

step() {
  case $1 in
    cotograsp) paper_run cotograsp paper_cotograsp ;;
    baselines) paper_run dexonomy-style,template,random paper_baselines ;;
    reference) rescore_run paper_cotograsp reference reference_cotograsp
               rescore_run paper_baselines reference reference_baselines ;;
    no-check) paper_run cotograsp-no-check paper_cotograsp-no-check ;;
    goag) paper_run goag paper_goag ;;
    dfc) paper_run dfc paper_dfc ;;
    gendexgrasp) paper_run gendexgrasp-style paper_gendexgrasp-style ;;
    dro) paper_run dro-style paper_dro-style ;;
    no-label-check|no-fc|no-verify) paper_run "cotograsp-$1" "paper_cotograsp-$1" ;;
    rl) local seed out resume policies seed_runs=()
        for seed in 0 1 2; do
          out=$ROOT/paper_cotograsp-rl; [[ $seed != 0 ]] && out=$ROOT/rl_seeds/seed$seed  # only seed 0's records are kept
          resume=(); [[ -d $out ]] && resume=(--resume)
          policies=(--policy "shadow=$RL_POLICIES/shadow/seed$seed/policy.pt" --policy "allegro=$RL_POLICIES/allegro/seed$seed/policy.pt")
          python benchmarks/rescoring/final_residual.py --records "$ROOT/paper_cotograsp" "${policies[@]}" --workers 2 \
            --out "$out" "${resume[@]}"
          seed_runs+=(--seed-run "$seed=$out")
        done
        python benchmarks/scripts/rl_seeds.py "${seed_runs[@]}" --out "$ROOT/rl_seeds/summary" ;;
    ablations) for a in no-label-check no-fc no-verify rl; do step "$a"; done ;;
    reference-rest) local f here; shopt -s nullglob  # every paper run that exists (a partial one re-scores what it has)
                    for f in "$ROOT"/paper_*; do f=${f##*/}; rescore_run "$f" reference "reference_${f#paper_}"
                      here=$(squeezing "$ROOT/$f")
                      if [[ -n $here ]]; then rescore_run "$f" reference "reference-protocol-only_${f#paper_}" "$here" protocol-only; fi
                    done; shopt -u nullglob ;;
    bench) local best f here; best=$(strongest); shopt -s nullglob
           for f in "$ROOT"/paper_*; do f=${f##*/}
             here=$(among "$best" "$ROOT/$f")
             if [[ -n $here ]]; then rescore_run "$f" bench "bench_${f#paper_}" "$here"; fi  # a folder without them has nothing to do
           done; shopt -u nullglob ;;
    report) local runs; shopt -s nullglob; runs=("$ROOT"/paper_* $(reference_runs) "$ROOT"/bench_*/bench__own); shopt -u nullglob
            python -m cotograsp_gym.benchmarks.reproduction "$ROOT/report" "${runs[@]}" --gallery --gallery-protocols paper ;;
    additions) python benchmarks/scripts/full_default_additions.py ;;
    lift) local run out resume
          for run in cotograsp baselines goag dfc; do out=$ROOT/lift_$run; resume=(); [[ -d $out ]] && resume=(--resume)
            python benchmarks/rescoring/rescore.py --records "$ROOT/paper_$run" --protocols lift --squeeze-rules own \
              --planners all --workers 2 --out "$out" "${resume[@]}"
          done
          for run in dexonomy-style cotograsp; do out=$ROOT/lift_${run}_table; resume=(); [[ -f $out/manifest.json ]] && resume=(--resume)
            python benchmarks/run.py --planners "$run" --hands shadow,allegro --objects default --attempts 1 \
              --protocol lift --workers 2 --out "$out" "${resume[@]}"
          done
          python benchmarks/scripts/lift_summary.py
          python -m cotograsp_gym.benchmarks.reproduction "$ROOT/report_lift" "$ROOT"/paper_{cotograsp,baselines,goag,dfc} \
            "$ROOT"/lift_{cotograsp,baselines,goag,dfc}/lift__own ;;
    *) echo "unknown step $1; steps: cotograsp baselines reference no-check goag dfc gendexgrasp dro no-label-check no-fc no-verify rl ablations reference-rest bench report additions lift" >&2; exit 2 ;;
  esac
}

steps=("$@")
[[ ${#steps[@]} -eq 0 ]] && steps=(cotograsp baselines reference no-check goag dfc gendexgrasp dro ablations reference-rest bench report additions)
for s in "${steps[@]}"; do step "$s"; done

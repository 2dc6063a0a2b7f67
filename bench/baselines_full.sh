#!/usr/bin/env bash
# Full test-split runs of the axiomatic baselines on every benchmark (resumable: rerun to continue),
# then the wall seconds of each method and dataset and the total (from a cold cache, that is the time
# the axiomatic leaderboard costs; set SNK_BENCH_CACHE to an empty folder for one).
# Usage: SNK_BENCH_DATA=DATA bash bench/baselines_full.sh [RESULTS] [JOBS]
set -uo pipefail  # a run whose pairs all fail must not stop the others
out=${1:-results}
jobs=${2:-2}
start=$(date +%s)
snk-bench prepare shrec19 >/dev/null  # the rebuilt SHREC'19 copy (seconds; rewritten each time)
declare -A per_method
times=()
for dataset in faust scape smal shrec19; do
  for method in nn-xyz wks hks zoomout; do
    t0=$(date +%s)
    snk-bench run --dataset "$dataset" --method "$method" --jobs "$jobs" --results "$out" --no-plot --retry-failed --json | tail -n 1
    dt=$(( $(date +%s) - t0 ))
    times+=("$dataset $method ${dt}s")
    per_method[$method]=$(( ${per_method[$method]:-0} + dt ))
  done
done
snk-bench report --results "$out" --output "$out/leaderboard.md"
snk-bench plot --results "$out"
echo "wall seconds per dataset and method (this command, --jobs $jobs): ${times[*]}"
for method in nn-xyz wks hks zoomout; do echo "  $method: ${per_method[$method]}s"; done
echo "total: $(( $(date +%s) - start ))s (a rerun only counts the pairs it computed)"

#!/usr/bin/env bash
# Full test-split runs of the axiomatic baselines on every benchmark (resumable: rerun to continue).
# Usage: SNK_BENCH_DATA=/path/to/data bash bench/baselines_full.sh [RESULTS_DIR] [JOBS]
set -uo pipefail  # a run whose pairs all fail must not stop the others
out=${1:-results}
jobs=${2:-2}
snk-bench prepare shrec19 >/dev/null  # the rebuilt SHREC'19 copy (seconds; rewritten each time)
for dataset in faust scape smal shrec19; do
  for method in nn-xyz wks hks zoomout; do
    snk-bench run --dataset "$dataset" --method "$method" --jobs "$jobs" --results "$out" --no-plot --retry-failed --json | tail -n 1
  done
done
snk-bench report --results "$out" --output "$out/leaderboard.md"
snk-bench plot --results "$out"

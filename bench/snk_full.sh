#!/bin/bash
# One method on every test pair of the four benchmarks, pairs side by side (one thread each),
# resumable: rerunning the same command continues where a stopped run left off.
#   bash bench/snk_full.sh RESULTS [JOBS [FIRST]] [-- RUN-OPTIONS ...]
# METHOD (default snk) picks the method; options after `--` go to every `snk-bench run`, for example
#   METHOD=snk bash bench/snk_full.sh RESULTS 2 40 -- --set align=oracle
# With FIRST, a spread sample of FIRST pairs of every dataset runs before the rest, so that a run stopped
# early still covers all four datasets (the sample's rows are the full run's rows: nothing is repeated).
# DATASETS (default "faust smal shrec19 scape") sets which datasets run, in that order.
set -u
source "$(dirname "$0")/common.sh"
OUT=${POS[0]:?results folder}
JOBS=${POS[1]:-2}
FIRST=${POS[2]:-}
METHOD=${METHOD:-snk}
DATASETS=${DATASETS:-"faust smal shrec19 scape"}
snk-bench prepare shrec19 >/dev/null || exit 1  # the rebuilt SHREC'19 copy (seconds)
if [ -n "$FIRST" ]; then
    for D in $DATASETS; do
        LD_PRELOAD=${TC} snk-bench run --dataset "$D" --method "$METHOD" --jobs "$JOBS" --results "$OUT" --pairs "$FIRST" \
            --retry-failed --no-plot ${OPTS[@]+"${OPTS[@]}"} || exit 1
    done
fi
for D in $DATASETS; do
    LD_PRELOAD=${TC} snk-bench run --dataset "$D" --method "$METHOD" --jobs "$JOBS" --results "$OUT" --retry-failed ${OPTS[@]+"${OPTS[@]}"} || exit 1
done

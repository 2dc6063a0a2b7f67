#!/bin/bash
# Every registered ablation of `snk` on a spread sample of test pairs, beside `snk` with the same options
# (the paper's supplementary ablation table; `snk-bench report` shows it under "Ablations").
#   bash bench/snk_ablations.sh RESULTS [JOBS [PAIRS]] [-- RUN-OPTIONS ...]
# for example: bash bench/snk_ablations.sh RESULTS 2 20 -- --set align=oracle
# The base `snk` runs first on the sample (finished pairs are skipped, as in every run), then one
# ablation after the other, each on the whole sample: a run stopped part-way leaves whole ablations.
# DATASETS (default "faust smal") sets the datasets, in that order. Resumable: rerun the same command.
set -u
source "$(dirname "$0")/common.sh"
OUT=${POS[0]:?results folder}
JOBS=${POS[1]:-2}
PAIRS=${POS[2]:-20}
DATASETS=${DATASETS:-"faust smal"}
ABLATIONS=$(python -c "from snk.matcher import ABLATIONS; print(' '.join(ABLATIONS))") || exit 1
for D in $DATASETS; do
    for M in snk $ABLATIONS; do
        echo "== $D $M"
        LD_PRELOAD=${TC} snk-bench run --dataset "$D" --method "$M" --jobs "$JOBS" --results "$OUT" --pairs "$PAIRS" \
            --retry-failed --no-plot ${OPTS[@]+"${OPTS[@]}"} || exit 1
    done
done

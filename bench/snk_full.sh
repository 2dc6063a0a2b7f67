#!/bin/bash
# Fast SNK (`snk`) on every test pair of the four benchmarks, two pairs side by side (one thread each),
# resumable: rerunning continues where a stopped run left off. Usage: bash bench/snk_full.sh OUT [JOBS [FIRST]]
# With FIRST, a spread sample of FIRST pairs of every dataset runs before the rest, so that a run stopped
# early still covers all four datasets (the sample's rows are the full run's rows: nothing is repeated).
set -u
OUT=${1:?results folder}
JOBS=${2:-2}
FIRST=${3:-}
TC=$(ls /usr/lib/*/libtcmalloc.so.4 2>/dev/null | head -1)
DATASETS="faust scape smal shrec19"
if [ -n "$FIRST" ]; then
    for D in $DATASETS; do
        LD_PRELOAD=${TC} snk-bench run --dataset "$D" --method snk --jobs "$JOBS" --out "$OUT" --pairs "$FIRST" \
            --retry-failed --no-plot || exit 1
    done
fi
for D in $DATASETS; do
    LD_PRELOAD=${TC} snk-bench run --dataset "$D" --method snk --jobs "$JOBS" --out "$OUT" --retry-failed || exit 1
done

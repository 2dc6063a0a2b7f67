#!/bin/bash
# Fast SNK (`snk`) on every test pair of the four benchmarks, two pairs side by side (one thread each),
# resumable: rerunning continues where a stopped run left off. Usage: bash bench/snk_full.sh OUT [JOBS]
set -u
OUT=${1:?results folder}
JOBS=${2:-2}
TC=$(ls /usr/lib/*/libtcmalloc.so.4 2>/dev/null | head -1)
for D in faust scape smal shrec19; do
    LD_PRELOAD=${TC} snk-bench run --dataset "$D" --method snk --jobs "$JOBS" --out "$OUT" --retry-failed || exit 1
done

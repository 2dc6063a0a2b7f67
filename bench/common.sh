# Sourced by the full-run scripts: splits "POSITIONAL ... [-- RUN-OPTIONS ...]" into POS (array) and
# OPTS (array, passed to every `snk-bench run`), and finds tcmalloc (TC, empty when absent).
POS=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do POS+=("$1"); shift; done
[ "${1:-}" = "--" ] && shift
OPTS=("$@")
TC=$(ls /usr/lib/*/libtcmalloc.so.4 2>/dev/null | head -1)

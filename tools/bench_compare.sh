#!/usr/bin/env bash
# The sampling benchmark of two code trees in turn, one process per line (wall clock, 2 threads, 10 s, median of 3):
#   git worktree add /tmp/before COMMIT && bash tools/bench_compare.sh /tmp/before [OUT]
# Run it on an otherwise idle machine; each line's JSON goes to OUT (default runs/bench_compare).
set -euo pipefail
cd "$(dirname "$0")/.."
BEFORE=$(cd "$1" && pwd); AFTER=$PWD; OUT=${2:-runs/bench_compare}; PY=$PWD/.venv/bin/python
mkdir -p "$OUT"
for spec in "tiny 24" "tiny 8" "base 24" "base 8 --bf16"; do
  set -- $spec; cfg=$1; st=$2; shift 2; extra="$*"; tag="${cfg}_s${st}${extra:+_bf16}"
  for side in before after; do
    tree=$BEFORE; [ $side = after ] && tree=$AFTER
    (cd "$tree" && PYTHONPATH="$tree" "$PY" -m dms.bench sampling --config "$cfg" --seconds 10 --steps "$st" --threads 2 \
       --clock wall --repeats 3 $extra) | tail -1 > "$OUT/${side}_${tag}.json"
    echo "$side $tag: $(cat "$OUT/${side}_${tag}.json")"
  done
done

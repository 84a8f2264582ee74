#!/usr/bin/env bash
# Issue 16's GPU measurement as one prepared run: the sampling benchmark on CUDA for the paper's generator (`base`,
# the 45M preset) and the bundled `small` size, batch 1 and 32, 10 s of motion, at the default decoding (12 steps,
# guidance and critic in the first half), the fast setting (4 steps), the plain 24-step loop and a bfloat16 copy.
# Each line appends one JSON object to $OUT/sampling.jsonl; its per_sample_ms is the figure to set beside the
# field's published per-sample times (MMM 0.081 s, MoMask 0.18 s, MotionLCM 0.03 s, each on its own GPU).
#
# On a device machine (its image has torch with CUDA; fastcore travels as a wheel):
#   here, once:  mkdir -p .whl && .venv/bin/pip download -q --no-deps -d .whl fastcore==2.3.24
#                grep -qx '/.whl/' .git/info/exclude || echo /.whl/ >> .git/info/exclude
#   then:        run(command="bash tools/gpu_bench.sh", carry=[".whl"], timeout_s=540)
# Elsewhere, to try it (what tests/test_gpu_bench.py does):
#   DEVICE=cpu CONFIGS=tiny BATCHES="1 2" SETTINGS="2 0.5 0.5" LEN=1 REPEATS=1 PY=.venv/bin/python bash tools/gpu_bench.sh
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/gpu_bench}; mkdir -p "$OUT"
DEVICE=${DEVICE:-cuda}; CONFIGS=${CONFIGS:-"base small"}; BATCHES=${BATCHES:-"1 32"}; LEN=${LEN:-10}; REPEATS=${REPEATS:-5}
SETTINGS=${SETTINGS:-"12 0.5 0.5|4 0.5 0.5|24 1.0 1.0|12 0.5 0.5 --bf16"}   # steps, guidance until, critic until [flags]
PY=${PY:-python3}
if ! "$PY" -c "import fastcore" 2>/dev/null && ls .whl/*.whl >/dev/null 2>&1; then
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl && export PYTHONPATH=/tmp/site
fi
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
"$PY" -c "import torch, dms.bench as b; print('torch', torch.__version__, '|', b.device_name('$DEVICE'))" | tee "$OUT/device.txt" || exit 1
IFS='|' read -ra SET <<< "$SETTINGS"
failed=0
for cfg in $CONFIGS; do for batch in $BATCHES; do for s in "${SET[@]}"; do
  set -- $s; steps=$1; gu=$2; cu=$3; shift 3
  line=$("$PY" -m dms.bench sampling --device "$DEVICE" --config "$cfg" --batch "$batch" --seconds "$LEN" --steps "$steps" \
         --guidance-until "$gu" --critic-until "$cu" --repeats "$REPEATS" "$@" 2>>"$OUT/errors.log" | tail -1)
  if [[ $line == \{* ]]; then echo "$line" | tee -a "$OUT/sampling.jsonl"
  else echo "FAILED: $cfg batch $batch steps $steps $* (see $OUT/errors.log)"; failed=1; fi
done; done; done
exit $failed

#!/usr/bin/env bash
# Re-train the bundled small default into OUT (default: dms/pretrained) with its one recipe, dms/configs/bundled.toml.
# Measured here (one thread per part): tokenizer ~26 min, global ~2, generator ~55 (6000 steps at ~1.9 it/s), evaluator ~14
# (about 95 minutes).
# Interrupted (Ctrl-C, SIGTERM)? Run it again: finished parts are skipped and the part in progress resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate
OUT=${1:-dms/pretrained}
export OMP_NUM_THREADS=1 HF_HUB_OFFLINE=1
dms train all --config bundled --out "$OUT"
python -c "from dms.recipes import model_card; open('$OUT/README.md', 'w').write(model_card('$OUT'))"

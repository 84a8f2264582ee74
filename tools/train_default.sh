#!/usr/bin/env bash
# Re-train the bundled tiny default into OUT (default: dms/pretrained) with its one recipe, dms/configs/bundled.toml.
# About 5 + 5 + 15 + 10 minutes of one CPU core on an idle machine (much longer on a shared one).
# Interrupted (Ctrl-C, SIGTERM)? Run it again: finished parts are skipped and the part in progress resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate
OUT=${1:-dms/pretrained}
export OMP_NUM_THREADS=1 HF_HUB_OFFLINE=1
dms train all --config bundled --out "$OUT"
python -c "from dms.recipes import model_card; open('$OUT/README.md', 'w').write(model_card('$OUT'))"

#!/usr/bin/env bash
# Re-train the bundled small default into OUT (default: dms/pretrained) from its recipes, in two stages:
#   1. `dms train all --config bundled` (dms/configs/bundled.toml): every part. Measured here (one thread per part):
#      tokenizer ~26 min, global ~2, generator ~55 (6000 steps at ~1.9 it/s), evaluator ~14.
#   2. `dms train generator --config bundled_music` (dms/configs/bundled_music.toml): that generator fine-tuned with
#      music lent to text clips that have none (~37 min here beside a second run): the data pairs music only with dances, and without this the
#      model dances whatever the text says when music plays (chapter 06a). The stage-1 generator stays in OUT/generator_base.
# About 135 minutes in all.
# Interrupted (Ctrl-C, SIGTERM)? Run it again: finished parts are skipped and the part in progress resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate
OUT=${1:-dms/pretrained}
export OMP_NUM_THREADS=1 HF_HUB_OFFLINE=1
if [ ! -f "$OUT/generator_base/config.json" ]; then
  dms train all --config bundled --out "$OUT"
  mv "$OUT/generator" "$OUT/generator_base"
fi
dms train generator --config bundled_music --set init_from="\"$OUT/generator_base\"" --tokenizer "$OUT/tokenizer" --out "$OUT/music"
rm -rf "$OUT/generator"; mv "$OUT/music/generator" "$OUT/generator"
python - "$OUT" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1]); meta = json.loads((out / "pipeline.json").read_text())
ft = json.loads((out / "music" / "pipeline.json").read_text())["parts"]["generator"]
meta["parts"]["generator"] = {**ft, "base": meta["parts"]["generator"]}   # the fine-tune's stamp, the stage-1 one inside
(out / "pipeline.json").write_text(json.dumps(meta, indent=1))
PY
rm -rf "$OUT/music"
python -c "from dms.recipes import model_card; open('$OUT/README.md', 'w').write(model_card('$OUT'))"

#!/usr/bin/env bash
# Re-train the bundled tiny default into OUT (default: dms/pretrained) with the exact settings that made it.
# About 5 + 5 + 15 + 10 minutes of one CPU core on an idle machine (much longer on a shared one).
set -euo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate
OUT=${1:-dms/pretrained}
export OMP_NUM_THREADS=1 HF_HUB_OFFLINE=1
py() { python -c "import torch; torch.set_num_threads(1); $1"; }
echo "== tokenizer";  py "from dms.data import bundled_clips; from dms.vqvae import train_tokenizer
train_tokenizer(bundled_clips(), 'tiny', out_dir='$OUT/tokenizer', steps=1000, seed=0, affine=True, eval_every=250, progress=True)"
echo "== global";     py "from dms.data import bundled_clips; from dms.global_motion import train_global
train_global(bundled_clips(), 'tiny', out_dir='$OUT/global', steps=600, seed=0, batch_size=16, progress=True)"
echo "== generator";  py "from dms.data import bundled_clips, MotionDataset; from dms.vqvae import load_tokenizer; from dms.text import default_text_encoder
from dms.generator_training import token_windows, train_generator
w = token_windows(MotionDataset(bundled_clips(n_procedural=120, seed=0)), load_tokenizer('$OUT/tokenizer'), default_text_encoder(), window=30, stride=10)
train, held = w.split(0.12, seed=0)
train_generator(train, 'tiny', out_dir='$OUT/generator', steps=1105, batch_size=16, eval_dataset=held, lr=1e-3, warmup=100, eval_every=138, seed=0, progress=True)"
echo "== evaluator";  py "from dms.data import bundled_clips; from dms.evaluator import train_evaluator, evaluator_config; from dms.text import default_text_encoder
model, hist = train_evaluator(bundled_clips(n_procedural=300, seed=0), evaluator_config('tiny', max_frames=160, min_frames=60), out_dir='$OUT/evaluator', steps=300, seed=0, text_encoder=default_text_encoder(), batch_size=32, lr=1e-3, log_every=25)
hist.to_json('$OUT/evaluator/history.json')"
echo "== pipeline.json and model card"; py "from dms.pipeline import assemble_pretrained, model_card
assemble_pretrained('$OUT'); open('$OUT/README.md', 'w').write(model_card('$OUT'))"

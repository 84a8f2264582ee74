#!/usr/bin/env bash
# The whole test suite, as CI runs it: sync checks, notebook tests, pytest, and a warning-free book build.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install.sh
. .venv/bin/activate
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
t0=$SECONDS
step() { echo; echo "== $1 ($((SECONDS - t0)) s)"; }
step "sync: dms/ == nbdev-export(nbs/), notebooks clean, README current"
python tools/check_sync.py
step "nbdev-test"
nbdev-test --n-workers 2 --timing
step "pytest"
python -m pytest -q -p no:cacheprovider tests/
step "book"
rm -rf _build
jupyter-book build . -W --keep-going -q
step "book page check"
python tools/check_book.py _build/html
echo; echo "all checks passed in $((SECONDS - t0)) s"

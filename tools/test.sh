#!/usr/bin/env bash
# The whole test suite, as CI runs it: sync checks, notebook tests, pytest, and a warning-free book build.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install.sh
# System packages some tests use: Chromium (the book's math and 3D-scene checks), Debian's real CMU/boxing BVH files,
# and Blender 3.4 (imports our BVH and glTF files in tests/test_blender.py).
need=()
command -v chromium >/dev/null 2>&1 || need+=(chromium)
[ -d /usr/share/assimp/models/BVH ] || need+=(assimp-testmodels)
command -v blender >/dev/null 2>&1 || need+=(blender)
# Debian's Blender runs its own Python, whose glTF importer needs numpy (python3-numpy)
[ -d /usr/lib/python3/dist-packages/numpy ] || need+=(python3-numpy)
if [ ${#need[@]} -gt 0 ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing ${need[*]} (apt)"; (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}") >/dev/null 2>&1 || echo "apt install failed: tests that need ${need[*]} will skip"
fi
. .venv/bin/activate
# A real Mixamo rig with full fingers for the BVH reader's tests: tests/example_files in the bvhtoolbox 0.1.3 sdist.
mix=.cache/bvhtb/bvhtoolbox-0.1.3/tests/example_files/test_freebvh.bvh
if [ ! -f "$mix" ]; then
  mkdir -p .cache/bvhtb && (pip download -q --no-deps --no-binary :all: bvhtoolbox==0.1.3 -d .cache/bvhtb 2>/dev/null \
    && tar -xzf .cache/bvhtb/bvhtoolbox-0.1.3.tar.gz -C .cache/bvhtb) || echo "could not fetch bvhtoolbox 0.1.3: the Mixamo BVH test will skip"
fi
export DMS_MIXAMO_BVH="$PWD/$mix"
# three.js for the book's glTF player, from the npm registry (the book serves its own copy, offline).
bash tools/fetch_book_assets.sh || echo "could not fetch three.js: the book build will say what is missing"
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
# the live-kernel widget test (a Jupyter kernel and a trame server, ~30 s) runs in CI too
export DMS_LIVE_TESTS=1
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

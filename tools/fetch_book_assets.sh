#!/usr/bin/env bash
# Page assets the book serves itself (it loads nothing from a CDN): three.js for the glTF player, from the npm
# registry's `three` package (0.147.0, the last release with the classic examples/js scripts). Unpacked into
# .cache/three/package; tools/dms_book.py copies the files it needs into the built book's _static/three/.
set -euo pipefail
cd "$(dirname "$0")/.."
dest=.cache/three
[ -f "$dest/package/build/three.min.js" ] && exit 0
command -v npm >/dev/null 2>&1 || { echo "fetch_book_assets: npm not found (apt-get install npm); the glTF player page needs three.js"; exit 1; }
mkdir -p "$dest"
(cd "$dest" && npm pack --silent three@0.147.0 >/dev/null && tar -xzf three-0.147.0.tgz && rm -f three-0.147.0.tgz)
echo "fetch_book_assets: three.js 0.147.0 in $dest/package"

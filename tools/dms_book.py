"""Sphinx extension for the dms book (loaded through `sphinx.local_extensions` in `_config.yml`).

- Math renders offline: MathJax 2.7 is copied from the `jupyter-server-mathjax` package (a PyPI package, installed
  with the `book` extra) into the built book's `_static/mathjax/` instead of being loaded from a CDN.
- three.js (for the glTF player, `dms.gltf.gltf_html`) is copied from the npm package that
  `tools/fetch_book_assets.sh` unpacks into `.cache/three/package` (or `$DMS_THREE_DIR`) into `_static/three/`.
- nbdev directive lines (`#| export`, `#| hide`, ...) are dropped from the rendered code cells; a cell left empty by
  that (e.g. `#| default_exp name`) loses its input box.
"""
from __future__ import annotations
import os, shutil
from pathlib import Path
from docutils import nodes

MATHJAX_CONFIG = {"tex2jax": {"inlineMath": [["\\(", "\\)"]], "displayMath": [["\\[", "\\]"]],
                              "processEscapes": True,
                              # myst-nb marks a notebook page tex2jax_ignore and its math nodes `math`: typeset those
                              "ignoreClass": "tex2jax_ignore|mathjax_ignore",
                              "processClass": "tex2jax_process|mathjax_process|math|output_area"},
                  "TeX": {"equationNumbers": {"autoNumber": "AMS"}},
                  "HTML-CSS": {"availableFonts": [], "preferredFont": None, "webFont": "STIX-Web",
                               "imageFont": None}}

def mathjax_source() -> Path:
    "The folder holding `MathJax.js` inside the installed `jupyter-server-mathjax` package."
    try: import jupyter_server_mathjax
    except ImportError as e:
        raise RuntimeError("the book's offline math needs the jupyter-server-mathjax package "
                           "(pip install 'dms[book]' or pip install jupyter-server-mathjax)") from e
    src = Path(jupyter_server_mathjax.__file__).parent / "static"
    if not (src / "MathJax.js").exists(): raise RuntimeError(f"no MathJax.js in {src}")
    return src

def _use_local_mathjax(app, config):
    mathjax_source()  # fail early, with the fix in the message
    config.mathjax_path = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full"  # the one combined config the package ships
    config.mathjax3_config = None
    config.mathjax2_config = MATHJAX_CONFIG

def _copy_mathjax(app, exc):
    if exc is not None or app.builder.format != "html": return
    dst = Path(app.outdir) / "_static" / "mathjax"
    if (dst / "MathJax.js").exists(): return
    src = mathjax_source()
    # fonts/ has PNG image fonts (most of its size) that imageFont=None never loads: skip them
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("png", "*.png"), dirs_exist_ok=True)

def three_source(confdir) -> Path:
    "The unpacked npm `three` package: `$DMS_THREE_DIR`, else `.cache/three/package` beside the book's `_config.yml`."
    from dms.gltf import THREE_FILES
    src = Path(os.environ.get("DMS_THREE_DIR") or Path(confdir) / ".cache" / "three" / "package")
    missing = [f for f in THREE_FILES if not (src / f).is_file()]
    if missing: raise RuntimeError(f"three.js files {missing} not found in {src}: run `bash tools/fetch_book_assets.sh` "
                                   "(npm pack three@0.147.0) or set DMS_THREE_DIR to an unpacked `three` package")
    return src

def _copy_three(app, exc):
    if exc is not None or app.builder.format != "html": return
    from dms.gltf import THREE_FILES
    src, dst = three_source(app.confdir), Path(app.outdir) / "_static" / "three"
    dst.mkdir(parents=True, exist_ok=True)
    for f in THREE_FILES: shutil.copy2(src / f, dst / Path(f).name)

def strip_directives(text: str) -> str:
    "`text` without its leading nbdev directive lines (`#| ...`)."
    lines = text.split("\n")
    i = 0
    while i < len(lines) and lines[i].lstrip().startswith("#|"): i += 1
    return "\n".join(lines[i:])

def _strip_cells(app, doctree):
    for block in list(doctree.findall(nodes.literal_block)):
        text = block.astext()
        if not text.lstrip().startswith("#|"): continue
        new = strip_directives(text)
        if new.strip():
            block.children = [nodes.Text(new)]; block.rawsource = new
            continue
        box = block.parent if "cell_input" in block.parent.get("classes", []) else block
        box.parent.remove(box)

def setup(app):
    app.connect("config-inited", _use_local_mathjax, priority=900)
    app.connect("doctree-read", _strip_cells)
    app.connect("build-finished", _copy_mathjax)
    app.connect("build-finished", _copy_three)
    app.add_css_file("dms.css")
    return {"parallel_read_safe": True, "parallel_write_safe": True}

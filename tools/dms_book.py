"""Sphinx extension for the dms book (loaded through `sphinx.local_extensions` in `_config.yml`).

- Math renders offline: MathJax 2.7 is copied from the `jupyter-server-mathjax` package (a PyPI package, installed
  with the `book` extra) into the built book's `_static/mathjax/` instead of being loaded from a CDN.
- nbdev directive lines (`#| export`, `#| hide`, ...) are dropped from the rendered code cells; a cell left empty by
  that (e.g. `#| default_exp name`) loses its input box.
"""
from __future__ import annotations
import shutil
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
    app.add_css_file("dms.css")
    return {"parallel_read_safe": True, "parallel_write_safe": True}

"""The book's offline math check and its directive stripping (tools/check_book.py, tools/dms_book.py)."""
import importlib.util, sys
from pathlib import Path
import pytest

TOOLS = Path(__file__).resolve().parents[1] / "tools"

def _load(name):
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec); spec.loader.exec_module(mod); return mod

check_book, dms_book = _load("check_book"), _load("dms_book")
TYPESET = ('<p>so <span class="MathJax" id="MathJax-Element-1-Frame"><span>g</span></span>'
           '<script type="math/tex" id="MathJax-Element-1">g</script> holds</p>')

def test_typeset_page_passes():
    st = check_book.check_math(f"<html><body>{TYPESET}<pre>x = '$$' + r'\\('</pre></body></html>")
    assert st["sources"] == st["rendered"] == 1 and st["raw"] == {}

@pytest.mark.parametrize("text", ["the CFG rule $\\(g = c\\)", "raw \\(x\\) left", "display \\[x\\] left", "lone $ sign"])
def test_raw_delimiters_fail(text):
    st = check_book.check_math(f"<html><body>{TYPESET}<p>{text}</p></body></html>")
    assert st["raw"], st

def test_untypeset_math_counts():
    st = check_book.check_math('<html><body><script type="math/tex">x</script><p>no frame</p></body></html>')
    assert (st["sources"], st["rendered"]) == (1, 0)

def test_strip_directives():
    assert dms_book.strip_directives("#| export\n#| hide\nx = 1\n#| not a directive here") == "x = 1\n#| not a directive here"
    assert dms_book.strip_directives("#| default_exp core").strip() == ""
    assert dms_book.strip_directives("x = 1") == "x = 1"

def test_mathjax_is_packaged():
    pytest.importorskip("jupyter_server_mathjax")
    assert (dms_book.mathjax_source() / "MathJax.js").exists()

"Project-level checks: one nbdev configuration, notebooks consistent between nbdev and the book, a quiet import."
import json, re, subprocess, sys, tomllib
from pathlib import Path
import pytest

ROOT = Path(__file__).resolve().parents[1]
NBS = sorted(p for p in (ROOT/"nbs").glob("*.ipynb") if not p.name.startswith("_"))

def directives(cell):
    return {l[3:].strip().replace(" ", "") for l in "".join(cell["source"]).splitlines() if l.startswith("#|")}

def test_single_nbdev_config():
    assert not (ROOT/"settings.ini").exists(), "nbdev 3 reads pyproject.toml only; remove settings.ini"
    cfg = tomllib.loads((ROOT/"pyproject.toml").read_text())["tool"]["nbdev"]
    assert cfg["allowed_cell_metadata_keys"] == ["tags"] and cfg["lib_path"] == "dms"

def test_every_notebook_is_a_titled_book_page():
    toc = (ROOT/"_toc.yml").read_text()
    listed = set(re.findall(r"file:\s*(\S+)", toc)) | set(re.findall(r"root:\s*(\S+)", toc))
    for nb in NBS:
        assert f"nbs/{nb.stem}" in listed, f"{nb.name} is not in _toc.yml"
        cells = json.loads(nb.read_text())["cells"]
        first_md = next(c for c in cells if c["cell_type"] == "markdown")
        assert "".join(first_md["source"]).startswith("# "), f"{nb.name}: the first markdown cell must be an H1 title"
        assert json.loads(nb.read_text())["metadata"].get("kernelspec"), f"{nb.name}: no kernelspec (the book needs one)"

@pytest.mark.parametrize("nb", NBS, ids=lambda p: p.name)
def test_nbdev_and_book_agree_on_what_runs(nb):
    for i, cell in enumerate(json.loads(nb.read_text())["cells"]):
        if cell["cell_type"] != "code": continue
        tags, d = set(cell.get("metadata", {}).get("tags", [])), directives(cell)
        if "eval:false" in d: assert "skip-execution" in tags, f"{nb.name} cell {i}: '#| eval: false' needs the skip-execution tag"
        if "skip-execution" in tags: assert "eval:false" in d, f"{nb.name} cell {i}: skip-execution tag needs '#| eval: false'"
        if "hide" in d: assert "remove-cell" in tags, f"{nb.name} cell {i}: '#| hide' needs the remove-cell tag"

def test_import_is_quiet_and_light():
    code = "import sys, dms; print(dms.__version__); print('torch' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    version, heavy = r.stdout.split()
    assert re.fullmatch(r"\d+\.\d+\.\d+", version) and heavy == "False" and r.stderr == ""

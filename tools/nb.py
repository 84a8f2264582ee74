#!/usr/bin/env python3
"""Read and edit notebook cells from the shell, one cell at a time (a notebook is re-read before every write).

  python tools/nb.py show NB [--grep TEXT]      every cell: index, id, type, source
  python tools/nb.py get NB ID                  one cell's source
  python tools/nb.py put NB ID FILE|-           replace a cell's source (code outputs are cleared)
  python tools/nb.py add NB AFTER_ID code|markdown FILE|-   insert a cell after AFTER_ID ('top' for first); prints new id
  python tools/nb.py rm NB ID                   delete a cell
  python tools/nb.py new NB TITLE               a new notebook with one markdown title cell (kernelspec python3)
IDs may be given as a cell id or as #INDEX."""
import json, sys, uuid
from pathlib import Path

def load(p): return json.loads(Path(p).read_text())
def save(p, nb): Path(p).write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n")
def src(c): return "".join(c["source"]) if isinstance(c["source"], list) else c["source"]
def lines(s): return s.splitlines(keepends=True)
def find(nb, key):
    if key.startswith("#"): return int(key[1:])
    for i, c in enumerate(nb["cells"]):
        if c.get("id") == key: return i
    sys.exit(f"no cell with id {key!r}")
def read(arg): return sys.stdin.read() if arg == "-" else Path(arg).read_text()
def cell(kind, text):
    c = dict(cell_type=kind, id=uuid.uuid4().hex[:8], metadata={}, source=lines(text.rstrip("\n")))
    if kind == "code": c.update(execution_count=None, outputs=[])
    return c

def main(a):
    if len(a) < 2: sys.exit(__doc__)
    cmd, p = a[0], a[1]
    if cmd == "new":
        nb = dict(cells=[cell("markdown", a[2])], metadata=dict(kernelspec=dict(display_name="python3", language="python", name="python3")), nbformat=4, nbformat_minor=5)
        save(p, nb); return
    nb = load(p)
    if cmd == "show":
        g = a[a.index("--grep") + 1] if "--grep" in a else None
        for i, c in enumerate(nb["cells"]):
            s = src(c)
            if g and g not in s: continue
            print(f"### [{i}] id={c.get('id')} {c['cell_type']}" + (" (has outputs)" if c.get("outputs") else ""))
            print(s)
    elif cmd == "get": print(src(nb["cells"][find(nb, a[2])]))
    elif cmd == "put":
        c = nb["cells"][find(nb, a[2])]; c["source"] = lines(read(a[3]).rstrip("\n"))
        if c["cell_type"] == "code": c["outputs"] = []; c["execution_count"] = None
        save(p, nb)
    elif cmd == "add":
        i = -1 if a[2] == "top" else find(nb, a[2])
        c = cell(a[3], read(a[4])); nb["cells"].insert(i + 1, c); save(p, nb); print(c["id"])
    elif cmd == "rm": del nb["cells"][find(nb, a[2])]; save(p, nb)
    else: sys.exit(__doc__)

if __name__ == "__main__": main(sys.argv[1:])

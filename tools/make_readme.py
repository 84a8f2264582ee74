"""Write README.md from nbs/index.ipynb (nbdev's own README step needs Quarto, which we do not use).

Markdown cells are copied; code cells become ```python blocks (with their text output, if any); cells tagged
`remove-cell` are left out. Image links into `nbs/` are rewritten relative to the repository root.
"""
import json, re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

def cell_text(cell):
    src = "".join(cell["source"]).rstrip()
    if cell["cell_type"] == "markdown": return re.sub(r"\]\((?!https?:|#|/)([^)]+)\)", r"](nbs/\1)", src)
    lines = [l for l in src.splitlines() if not l.startswith("#|")]
    out = "```python\n" + "\n".join(lines).strip() + "\n```"
    texts = ["".join(o.get("text", "")) for o in cell.get("outputs", []) if o.get("output_type") == "stream"]
    if any(t.strip() for t in texts): out += "\n\n```\n" + "".join(texts).rstrip() + "\n```"
    return out

def main():
    nb = json.loads((ROOT/"nbs"/"index.ipynb").read_text())
    cells = [c for c in nb["cells"] if "remove-cell" not in c.get("metadata", {}).get("tags", [])]
    body = "\n\n".join(cell_text(c) for c in cells if "".join(c["source"]).strip())
    note = "<!-- Generated from nbs/index.ipynb by tools/make_readme.py: edit the notebook, not this file. -->\n\n"
    (ROOT/"README.md").write_text(note + body + "\n")

if __name__ == "__main__": main()

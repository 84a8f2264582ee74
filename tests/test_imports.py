"""The house plan's import rules (issue 18, nbs/12_house): no import cycle among the modules of `dms/`, and no module
imports a private (underscore) name from another module. Read from the source with `ast` (dms.house), so nothing is imported."""
from pathlib import Path
from dms.house import import_graph, private_imports, find_cycle

PKG = Path(__file__).resolve().parents[1] / "dms"

def test_find_cycle_finds_cycles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None

def test_no_import_cycles():
    cycle = find_cycle(import_graph(PKG))
    assert cycle is None, f"import cycle: {' -> '.join(cycle)}"

def test_no_private_names_across_modules():
    bad = private_imports(PKG)
    assert not bad, "\n".join(bad)

def test_checks_see_the_whole_package():
    g = import_graph(PKG)
    assert {"pipeline", "data", "viewer", "webscene"} <= set(g) and "core" in g["pipeline"]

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


# --- one name per concept (issue 18, move 3): facts the registry owns are not retyped elsewhere
import ast

def _assignments(path):
    "(target name, value node) for every module-level and nested assignment in `path`."
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Assign):
            for t in node.targets:
                if isinstance(t, ast.Name): yield t.id, node.value

def _literal(node):
    try: return ast.literal_eval(node)
    except (ValueError, SyntaxError, TypeError): return None

def test_part_names_are_typed_once():
    "The three part names appear as a literal tuple only in the registry (dms.skeleton.PARTS)."
    where = [f"{p.name}: {n}" for p in sorted(PKG.glob("*.py")) for n, v in _assignments(p)
             if _literal(v) == ("body", "left_hand", "right_hand")]
    assert where == ["skeleton.py: PARTS"], where

def test_bundled_folder_has_one_address():
    "Only dms.core knows where the bundled models live; no module keeps its own constant or pretrained_dir."
    from dms.core import pretrained_path
    assert pretrained_path("tokenizer").parent.name == "pretrained"
    bad = [f"{p.name}: {n}" for p in sorted(PKG.glob("*.py")) for n, _ in _assignments(p) if n.startswith("PRETRAINED")]
    defs = [f"{p.name}: {node.name}" for p in sorted(PKG.glob("*.py")) for node in ast.walk(ast.parse(p.read_text()))
            if isinstance(node, ast.FunctionDef) and node.name in ("pretrained_dir", "pretrained_path")]
    assert not bad and defs == ["core.py: pretrained_path"], (bad, defs)

def _folder_facts(path):
    "Places in `path` that name nbs/ or build a Path from a relative literal (a folder relative to the current one)."
    tree, out = ast.parse(path.read_text()), []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and node.value == "nbs": out.append(f"{path.name}:{node.lineno} 'nbs'")
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "Path" and node.args:
            a = node.args[0]
            if isinstance(a, ast.Constant) and isinstance(a.value, str) and not a.value.startswith(("/", "~")):
                out.append(f"{path.name}:{node.lineno} Path({a.value!r})")
    return out

def test_nothing_points_into_nbs_or_the_current_folder(tmp_path):
    "The installed package does not read nbs/ or a folder relative to where Python was started (issue 18, move 7)."
    (tmp_path / "old.py").write_text('RUNS = Path("runs/ablations")\nS = Path(__file__).parent / "nbs" / "x.json"\n')
    assert len(_folder_facts(tmp_path / "old.py")) == 2                  # the check sees 0.1.0's two
    bad = [f for p in sorted(PKG.glob("*.py")) for f in _folder_facts(p)]
    assert not bad, bad

def test_no_class_assembled_by_assignment():
    "Methods are defined on their class or added with fastcore's @patch, never as `Cls.name = function` lines."
    bad = []
    for p in sorted(PKG.glob("*.py")):
        tree = ast.parse(p.read_text())
        classes = {n.name for n in ast.walk(tree) if isinstance(n, ast.ClassDef)}
        for node in tree.body:
            if isinstance(node, ast.Assign):
                for t in node.targets:
                    if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id in classes:
                        bad.append(f"{p.name}:{node.lineno} {t.value.id}.{t.attr} = ...")
    assert not bad, bad

def test_deprecated_aliases_last_until_0_3():
    "Old names kept for callers are the new objects, and they go in 0.3.0 (this test then asks for their removal)."
    import dms, dms.generator, dms.viewer, dms.pipeline
    from dms.skeleton import PARTS
    aliases = {"generator.STREAMS": (dms.generator, "STREAMS", PARTS), "viewer.PART_NAMES": (dms.viewer, "PART_NAMES", PARTS),
               "pipeline.pretrained_dir": (dms.pipeline, "pretrained_dir", dms.pipeline.pipeline_folder)}
    if tuple(int(x) for x in dms.__version__.split(".")[:2]) >= (0, 3):
        left = [k for k, (m, n, _) in aliases.items() if hasattr(m, n)]
        assert not left, f"remove the deprecated aliases {left} in 0.3.0"
    else:
        for k, (m, n, new) in aliases.items(): assert getattr(m, n) is new, k

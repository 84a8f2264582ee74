"""Check that the generated files match their sources: exit 1 with a list of what drifted.

1. `dms/` equals what `nbdev-export` makes of `nbs/` (run in a scratch copy, so nothing here is touched).
2. Every notebook is clean: `nbdev-clean` would not change it.
3. README.md equals what `tools/make_readme.py` makes of `nbs/index.ipynb`.
"""
import filecmp, shutil, subprocess, sys, tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

def _copy(dst):
    for name in ("nbs", "dms", "tools"): shutil.copytree(ROOT/name, dst/name, ignore=shutil.ignore_patterns("__pycache__", ".ipynb_checkpoints", "pretrained"))
    for name in ("pyproject.toml", "README.md"): shutil.copy(ROOT/name, dst/name)

def _diff(a, b, pattern):
    fa = {p.relative_to(a) for p in a.rglob(pattern)}; fb = {p.relative_to(b) for p in b.rglob(pattern)}
    return sorted(str(p) for p in fa ^ fb) + sorted(str(p) for p in fa & fb if not filecmp.cmp(a/p, b/p, shallow=False))

def main():
    problems = []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d); _copy(d)
        for cmd in (["nbdev-export"], ["nbdev-clean"], [sys.executable, "tools/make_readme.py"]):
            r = subprocess.run(cmd, cwd=d, capture_output=True, text=True)
            if r.returncode: problems.append(f"{' '.join(cmd)} failed: {r.stderr[-2000:]}")
        problems += [f"dms/{p} differs from what nbdev-export makes of nbs/ (run nbdev-export)" for p in _diff(ROOT/"dms", d/"dms", "*.py")]
        problems += [f"nbs/{p} is not clean (run nbdev-clean)" for p in _diff(ROOT/"nbs", d/"nbs", "*.ipynb")]
        if not filecmp.cmp(ROOT/"README.md", d/"README.md", shallow=False): problems.append("README.md is out of date (run python tools/make_readme.py)")
    for p in problems: print("SYNC:", p)
    print("sync check:", "ok" if not problems else f"{len(problems)} problem(s)")
    return 1 if problems else 0

if __name__ == "__main__": sys.exit(main())

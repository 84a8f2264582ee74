#!/usr/bin/env python
"""Check that the built book renders its math offline and shows its interactive 3D scene and glTF player.

    python tools/check_book.py _build/html [--all] [--shot shot.png] [--min-std 6] [--timeout 90] [--no-math]

Math: every page holding math (`class="math` from Sphinx's math nodes) is opened in headless Chromium (offline), and
its DOM after the page's scripts ran is read back. The page passes when every formula was typeset by MathJax (one
rendered MathJax element per TeX source) and no raw TeX delimiter (backslash-paren, backslash-bracket,
or a lone dollar sign, which a `$$` block glued to its paragraph leaves) is left in the page's visible text outside code listings.

Finds the pages of the built book (default `_build/html`) that embed a vtk.js scene made by `dms.webscene.html_iframe`
(`<iframe class="dms-scene" srcdoc=...>`), opens one (or every one, with `--all`) in headless Debian Chromium and takes a
screenshot with the scene's iframe pinned to the top-left corner of the window. The scene counts as shown when the
iframe region is not blank: its pixel standard deviation is at least `--min-std` and it has at least `--min-colors`
distinct colours (an empty or failed WebGL canvas is one flat colour). Exit status 0 if every checked scene is shown,
1 otherwise (also when no page has a scene, or Chromium is missing: install it with `apt-get install -y chromium`).
For an animated scene (`dms-player` in the iframe) the first screenshot pauses its player (`window.dmsPlayer`) at frame
0 and a second one at the middle frame; they must differ (the figures move), unless `--no-motion`.

glTF: the first page with a player made by `dms.gltf.gltf_html` (`<div class="dms-gltf">`, three.js served from the
book's `_static/three/`) is screenshot paused at the clip's start and middle (`window.dmsGltf`); the player must not be
blank and the two frames must differ (`--no-gltf` skips this).

The page under test is the built page itself, copied to a hidden file next to it with a small script appended (so its
relative links still resolve); the copy is removed afterwards. Chromium runs offline with a fresh profile.
"""
from __future__ import annotations
import argparse, json, shutil, subprocess, sys, tempfile
from pathlib import Path

MARKER = '<iframe class="dms-scene"'   # as html_iframe writes it (in code listings it is &lt;iframe)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader", "--hide-scrollbars",
         "--mute-audio", "--disable-extensions"]
W, H = 640, 480          # the pinned iframe's size in CSS pixels
PIN = """
<script>
// dms check_book: pin the first 3D scene to the top-left corner and hide the rest of the page, so the screenshot
// shows the scene whatever the page layout, and a scene that fails to draw leaves a blank region.
(function () {
  var f = document.querySelector('iframe.dms-scene');
  if (!f) return;
  f.loading = 'eager';
  document.body.style.visibility = 'hidden';
  document.body.style.overflow = 'hidden';
  f.style.cssText = 'position:fixed;left:0;top:0;width:__W__px;height:__H__px;border:0;margin:0;z-index:2147483647;' +
                    'background:#fff;visibility:visible';
  var want = __FRAME__;   // an animated scene: pause its player at this frame (-1: the middle one), null: leave it
  if (want === null) return;
  var iv = setInterval(function () {
    try { var p = f.contentWindow.dmsPlayer;
          if (p) { p.pause(); p.show(want < 0 ? Math.floor(p.n / 2) : want); clearInterval(iv); } } catch (e) {}
  }, 50);
})();
</script>
"""


def find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name): return shutil.which(name)
    return None


def scene_pages(build: Path) -> list[Path]:
    "Built HTML pages holding a dms vtk.js scene iframe, in sorted order."
    pages = []
    for p in sorted(build.rglob("*.html")):
        if p.name.startswith(".dms_check_"): continue
        with p.open(encoding="utf-8", errors="replace") as fh:
            if MARKER in fh.read(): pages.append(p)
    return pages


def _shoot(chromium: str, page: Path, out: Path, timeout: float, script: str, budget_ms: int = 6000) -> None:
    "Open `page` with `script` appended in headless Chromium and write a W x H screenshot to `out`."
    text = page.read_text(encoding="utf-8", errors="replace")
    probe = page.with_name(f".dms_check_{page.name}")
    # the LAST </body>: the scene's srcdoc attribute holds a whole page, with its own </body>, earlier in the file
    cut = text.lower().rfind("</body>")
    text = text[:cut] + script + text[cut:] if cut >= 0 else text + script
    probe.write_text(text, encoding="utf-8")
    try:
        with tempfile.TemporaryDirectory(prefix="dms_chromium_") as profile:
            cmd = [chromium, *FLAGS, f"--user-data-dir={profile}", f"--window-size={W},{H}",
                   f"--virtual-time-budget={budget_ms}", f"--screenshot={out}", probe.resolve().as_uri()]
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if r.returncode != 0 or not out.exists():
            raise RuntimeError(f"chromium failed on {page} (exit {r.returncode}): {r.stderr[-800:]}")
    finally:
        probe.unlink(missing_ok=True)


def screenshot(chromium: str, page: Path, out: Path, timeout: float, budget_ms: int = 6000, frame: int | None = 0) -> None:
    "Screenshot the first vtk.js scene of `page`, pinned to the top-left corner, its player at `frame`."
    pin = PIN.replace("__W__", str(W)).replace("__H__", str(H)).replace("__FRAME__", "null" if frame is None else str(int(frame)))
    _shoot(chromium, page, out, timeout, pin, budget_ms)


GLTF_MARKER = '<div class="dms-gltf"'   # as dms.gltf.gltf_html writes it
GLTF_PIN = """
<script>
// dms check_book: pin the first glTF player to the top-left corner, hide the rest, pause it at time __T__ s
// (-1: the middle of the clip) once the file is parsed.
(function () {
  var el = document.querySelector('div.dms-gltf');
  if (!el) return;
  document.body.style.visibility = 'hidden'; document.body.style.overflow = 'hidden';
  el.style.cssText += ';position:fixed;left:0;top:0;z-index:2147483647;visibility:visible;background:#fff';
  var iv = setInterval(function () {
    var p = (window.dmsGltf || [])[0];
    if (p && p.ready()) { p.pause(); p.show(__T__); clearInterval(iv); }
  }, 50);
})();
</script>
"""


def gltf_pages(build: Path) -> list[Path]:
    "Built HTML pages holding a dms glTF player, in sorted order."
    return [p for p in sorted(build.rglob("*.html")) if not p.name.startswith(".dms_check_")
            and GLTF_MARKER in p.read_text(encoding="utf-8", errors="replace")]


def gltf_screenshot(chromium: str, page: Path, out: Path, timeout: float, t: float) -> None:
    "Screenshot the first glTF player of `page` paused at `t` seconds (-1: the middle)."
    _shoot(chromium, page, out, timeout, GLTF_PIN.replace("__T__", str(float(t))))


def first_scene_animated(page: Path) -> bool:
    "Whether the first scene iframe of `page` carries the dms player (its srcdoc ends at the first unescaped quote)."
    text = page.read_text(encoding="utf-8", errors="replace")
    i = text.find(MARKER)
    j = text.find('srcdoc="', i) + len('srcdoc="')
    return "dms-player" in text[j:text.find('"', j)]


MATH_MARKER = 'class="math'
RAW_TEX = ("\\(", "\\)", "\\[", "\\]", "$")   # "$": a $$ block glued to its paragraph leaves a lone $


def math_pages(build: Path) -> list[Path]:
    "Built HTML pages holding Sphinx math nodes, in sorted order."
    return [p for p in sorted(build.rglob("*.html")) if not p.name.startswith(".dms_check_")
            and MATH_MARKER in p.read_text(encoding="utf-8", errors="replace")]


class _VisibleText(__import__("html.parser").parser.HTMLParser):
    "Visible text of a page outside scripts, styles and code listings; counts MathJax sources and rendered frames."
    SKIP = {"script", "style", "pre", "code", "textarea"}

    def __init__(self):
        super().__init__(); self.depth, self.chunks, self.sources, self.rendered = 0, [], 0, 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "script" and (a.get("type") or "").startswith("math/tex"): self.sources += 1
        if "MathJax" in (a.get("class") or "").split() and (a.get("id") or "").endswith("-Frame"): self.rendered += 1
        if tag in self.SKIP: self.depth += 1

    def handle_endtag(self, tag):
        if tag in self.SKIP and self.depth: self.depth -= 1

    def handle_data(self, data):
        if not self.depth: self.chunks.append(data)


def rendered_dom(chromium: str, page: Path, timeout: float, budget_ms: int = 20000) -> str:
    "The DOM of `page` after its scripts ran, from headless Chromium."
    with tempfile.TemporaryDirectory(prefix="dms_chromium_") as profile:
        cmd = [chromium, *FLAGS, f"--user-data-dir={profile}", f"--virtual-time-budget={budget_ms}", "--dump-dom",
               page.resolve().as_uri()]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0 or "<html" not in r.stdout.lower():
        raise RuntimeError(f"chromium failed on {page} (exit {r.returncode}): {r.stderr[-800:]}")
    return r.stdout


def check_math(dom: str) -> dict:
    "Typeset and raw-delimiter statistics of a rendered page's DOM."
    v = _VisibleText(); v.feed(dom)
    text = "".join(v.chunks)
    raw = {d: text.count(d) for d in RAW_TEX if d in text}
    where = [text[max(0, text.find(d) - 30): text.find(d) + 30].replace("\n", " ") for d in raw]
    return {"sources": v.sources, "rendered": v.rendered, "raw": raw, "context": where}


def region(shot: Path, border: int = 4):
    import numpy as np
    from PIL import Image
    img = np.asarray(Image.open(shot).convert("RGB"), dtype=np.float32)
    return img[border:H - border, border:W - border]


def blank_stats(shot: Path, border: int = 4) -> dict:
    "Pixel statistics of the pinned iframe region of a screenshot."
    import numpy as np
    reg = region(shot, border)
    q = (reg // 8).astype(np.int32)                       # quantise so antialiasing noise does not count as colours
    colors = len(np.unique(q[..., 0] * 1024 + q[..., 1] * 32 + q[..., 2]))
    return {"std": float(reg.std()), "colors": int(colors)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("build", nargs="?", default="_build/html", help="the built book's HTML folder")
    ap.add_argument("--all", action="store_true", help="check every page with a scene, not just the first")
    ap.add_argument("--shot", default=None, help="where to keep the (first) screenshot (default: a temp file)")
    ap.add_argument("--min-std", type=float, default=6.0, help="minimum pixel std of the scene region")
    ap.add_argument("--min-colors", type=int, default=12, help="minimum distinct (quantised) colours in the region")
    ap.add_argument("--timeout", type=float, default=90.0, help="seconds allowed per Chromium run")
    ap.add_argument("--no-motion", action="store_true",
                    help="skip the second screenshot that checks an animated scene actually plays")
    ap.add_argument("--min-motion", type=float, default=0.05, help="minimum mean |pixel change| between frame 0 and the middle frame")
    ap.add_argument("--no-math", action="store_true", help="skip the check that every page's math renders offline")
    ap.add_argument("--no-gltf", action="store_true", help="skip the check that the glTF player page draws and animates")
    a = ap.parse_args(argv)
    build = Path(a.build)
    if not build.is_dir():
        print(f"check_book: build folder {build} does not exist (run `jupyter-book build .` first)"); return 1
    chromium = find_chromium()
    if chromium is None:
        print("check_book: chromium not found; install Debian's chromium (apt-get install -y chromium)"); return 1
    failures = 0
    if not a.no_math:
        mpages = math_pages(build)
        if not mpages: print(f"FAIL no page under {build} holds math ({MATH_MARKER})"); failures += 1
        for page in mpages:
            try: st = check_math(rendered_dom(chromium, page, a.timeout))
            except (RuntimeError, subprocess.TimeoutExpired, OSError) as e:
                print(f"FAIL {page}: {e}"); failures += 1; continue
            ok = st["sources"] > 0 and st["rendered"] == st["sources"] and not st["raw"]
            failures += not ok
            print(f"{'ok  ' if ok else 'FAIL'} {page.relative_to(build)}: {st['rendered']}/{st['sources']} formulas "
                  f"typeset" + (f", raw TeX left: {st['raw']} near {st['context']}" if st["raw"] else ""))
    pages = scene_pages(build)
    if not pages:
        print(f"check_book: no page under {build} embeds a 3D scene ({MARKER} iframe from dms.webscene.html_iframe)"); return 1
    with tempfile.TemporaryDirectory(prefix="dms_check_") as tmp:
        for i, page in enumerate(pages if a.all else pages[:1]):
            shot = Path(a.shot) if (a.shot and i == 0) else Path(tmp) / f"shot{i}.png"
            try:
                screenshot(chromium, page, shot, a.timeout)
                st = blank_stats(shot)
            except (RuntimeError, subprocess.TimeoutExpired, OSError) as e:
                print(f"FAIL {page}: {e}"); failures += 1; continue
            ok = st["std"] >= a.min_std and st["colors"] >= a.min_colors
            why = "" if ok else f" (blank: std < {a.min_std} or colours < {a.min_colors})"
            moved = ""
            if ok and not a.no_motion and first_scene_animated(page):
                # an animated scene: paused at the middle frame it must look different from frame 0 (the player runs)
                later = Path(tmp) / f"later{i}.png"
                try: screenshot(chromium, page, later, a.timeout, frame=-1)
                except (RuntimeError, subprocess.TimeoutExpired, OSError) as e:
                    print(f"FAIL {page}: {e}"); failures += 1; continue
                diff = float(abs(region(later) - region(shot)).mean())
                ok = diff >= a.min_motion
                moved = f", animation change {diff:.2f}"
                if not ok: why = f" (animated scene did not move: change < {a.min_motion})"
            failures += not ok
            verdict = "ok  " if ok else "FAIL"
            print(f"{verdict} {page.relative_to(build)}: scene region std {st['std']:.1f}, {st['colors']} colours{moved}{why}; "
                  f"screenshot {shot}")
    gpages = [] if a.no_gltf else gltf_pages(build)
    if not a.no_gltf and not gpages: print(f"FAIL no page under {build} holds a glTF player ({GLTF_MARKER})"); failures += 1
    with tempfile.TemporaryDirectory(prefix="dms_check_") as tmp:
        for page in gpages[:1]:
            first, later = Path(tmp) / "gltf0.png", Path(tmp) / "gltf1.png"
            try:
                gltf_screenshot(chromium, page, first, a.timeout, 0.0)
                gltf_screenshot(chromium, page, later, a.timeout, -1.0)
            except (RuntimeError, subprocess.TimeoutExpired, OSError) as e:
                print(f"FAIL {page}: {e}"); failures += 1; continue
            st, diff = blank_stats(first), float(abs(region(later) - region(first)).mean())
            ok = st["std"] >= a.min_std and st["colors"] >= a.min_colors and diff >= a.min_motion
            failures += not ok
            print(f"{'ok  ' if ok else 'FAIL'} {page.relative_to(build)}: glTF player std {st['std']:.1f}, {st['colors']} colours, "
                  f"animation change {diff:.2f}" + ("" if ok else " (blank or not animated)"))
            if a.shot: shutil.copy(later, Path(a.shot).with_name(Path(a.shot).stem + "_gltf.png"))
    print(json.dumps({"pages_with_scenes": len(pages), "checked": len(pages) if a.all else 1, "gltf_pages": len(gpages),
                      "math_pages": 0 if a.no_math else len(mpages), "failed": failures}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

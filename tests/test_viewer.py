"Integration, bad-input and property tests for dms.viewer and dms.plotting (headless: VTK off-screen via EGL)."
import os, shutil, subprocess, sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dms import viewer, plotting, webscene
from dms.skeleton import get_skeleton

ROOT = Path(__file__).resolve().parents[1]


def walker(skeleton="smplx52", frames=12, speed=1.0):
    "Rest pose from the skeleton offsets, gliding along +z and swinging sideways, so every frame differs."
    sk = get_skeleton(skeleton)
    off = sk.offsets_array()
    rest = np.zeros((sk.num_joints, 3))
    for j, p in enumerate(sk.parents): rest[j] = off[j] + (rest[p] if p >= 0 else 0)
    rest[:, 1] -= rest[:, 1].min()
    t = np.arange(frames) / 30.0
    pos = np.repeat(rest[None], frames, 0)
    pos[..., 2] += speed * t[:, None]
    pos[..., 0] += 0.1 * np.sin(2 * np.pi * 2 * t)[:, None] * rest[None, :, 1]
    return pos.astype(np.float32)


@pytest.fixture(scope="module")
def clip(): return walker("smplx52", 12)


def test_png_is_written_and_not_blank(tmp_path, clip):
    p = viewer.render_png(clip, tmp_path / "a.png", size=(200, 160))
    import imageio.v3 as iio
    img = iio.imread(p)
    assert p.stat().st_size > 1000 and img.shape[:2] == (160, 200)
    assert img[..., :3].std() > 5              # a uniform (blank) image has std 0


def test_frames_change_with_the_motion(clip):
    imgs = viewer.render_frames(clip, frames=[0, 11], size=(160, 160))
    assert imgs.shape == (2, 160, 160, 3) and imgs.dtype == np.uint8
    assert np.abs(imgs[0].astype(int) - imgs[1]).mean() > 0.1


def test_mp4_has_one_frame_per_motion_frame(tmp_path, clip):
    import imageio.v2 as iio2
    p = viewer.render_video(clip, tmp_path / "a.mp4", size=(160, 160))
    with iio2.get_reader(p) as r:
        assert r.count_frames() == len(clip)
        assert r.get_meta_data()["fps"] == pytest.approx(30.0)
        assert r.get_data(0).shape[:2] == (160, 160)
    assert not list(tmp_path.glob(".*partial*"))    # the temporary file was moved into place


def test_mp4_at_other_fps_resamples_the_clock(tmp_path, clip):
    import imageio.v2 as iio2
    m = SimpleNamespace(positions=clip, fps=30.0, skeleton="smplx52")
    p = viewer.render_video(m, tmp_path / "b.mp4", fps=15, size=(96, 96))
    with iio2.get_reader(p) as r: assert r.count_frames() == 6     # 11 frames of 1/30 s = 0.367 s -> frames 0..5 at 15 fps
    with viewer.Scene(clip, fps=15, size=(32, 32)) as sc:            # a bare array is taken to run at `fps`
        assert sc.num_frames == len(clip) and sc.tracks[0].fps == 15.0


def _x264_options(path) -> dict:
    "The encoder settings x264 writes into every stream it makes ('options: cabac=1 ref=1 ... crf=17.0 ...')."
    import re
    m = re.search(rb"x264 - core.*? options: ([ -~]+)", Path(path).read_bytes(), re.S)
    assert m, f"no x264 settings found in {path}"
    return dict(kv.split("=", 1) for kv in m.group(1).decode().split() if "=" in kv)


def _psnr(a, b) -> float:
    mse = ((np.asarray(a, float) - np.asarray(b, float)) ** 2).mean()
    return float(10 * np.log10(255.0 ** 2 / max(mse, 1e-12)))


def test_mp4_encoder_settings_reach_x264(tmp_path, clip):
    opts = _x264_options(viewer.render_video(clip, tmp_path / "a.mp4", size=(96, 96)))
    assert (opts["crf"], opts["threads"], opts["subme"]) == ("17.0", "1", "2")        # veryfast is subme 2
    old = _x264_options(viewer.render_video(clip, tmp_path / "b.mp4", size=(96, 96), quality=6, preset="medium", threads=0))
    assert old["crf"] == "20.0" and old["subme"] == "7" and old["threads"] != "1"     # imageio's quality 6 = crf 20


def test_mp4_is_as_faithful_as_the_old_encoder_settings(tmp_path, clip):
    "Decoded frames against the rendered ones: the fast default loses no more than medium/crf 20 did (0.5 dB slack)."
    import imageio.v2 as iio2
    ref = viewer.render_frames(clip, size=(160, 160), style=viewer.ViewStyle(multi_samples=viewer.ViewStyle().video_multi_samples),
                               figure=viewer.GlyphFigure)   # the video's own sticks: only the encoder differs
    def decoded(path):
        with iio2.get_reader(path) as r: return np.stack([r.get_data(i) for i in range(len(clip))])
    new = decoded(viewer.render_video(clip, tmp_path / "new.mp4", size=(160, 160)))
    old = decoded(viewer.render_video(clip, tmp_path / "old.mp4", size=(160, 160), quality=6, preset="medium", threads=0))
    assert new.shape == ref.shape == (len(clip), 160, 160, 3)
    assert _psnr(new, ref) > 30 and _psnr(new, ref) >= _psnr(old, ref) - 0.5


def test_videos_draw_the_sticks_instanced_unless_told(tmp_path, clip, monkeypatch):
    "render_video's sticks are GlyphFigure's by default (instanced, fewer VTK steps a frame); figure='sticks' keeps the tubes."
    made = []
    for cls in (viewer.GlyphFigure, viewer.TubeFigure):
        monkeypatch.setattr(cls, "__init__", lambda self, *a, _init=cls.__init__, _name=cls.__name__, **k:
                            made.append(_name) or _init(self, *a, **k))
    viewer.render_video(clip, tmp_path / "a.mp4", size=(64, 64))
    viewer.render_video(clip, tmp_path / "b.mp4", size=(64, 64), figure="sticks")
    assert made == ["GlyphFigure", "TubeFigure"], made


def test_mp4_encoder_arguments_are_checked(tmp_path, clip):
    for kw, msg in ((dict(preset="warp"), "preset must be"), (dict(crf=60), "crf must be"), (dict(quality=11), "quality must be"),
                    (dict(threads=-1), "threads must be")):
        with pytest.raises(ValueError, match=msg): viewer.render_video(clip, tmp_path / "x.mp4", size=(32, 32), **kw)
    assert not list(tmp_path.iterdir())                     # refused before anything was rendered or written


@pytest.mark.parametrize("kw", [dict(size=(160, 120), ghosts=3, style=viewer.ViewStyle(multi_samples=4)),
                                dict(size=(160, 160), figure="both"),
                                dict(size=(128, 96), figure="mannequin", camera="follow"),
                                dict(size=(200, 120), two=True)])
def test_bare_vtk_canvas_draws_the_same_pixels_as_pyvista(clip, kw):
    kw = dict(kw); m = [clip, clip[::-1]] if kw.pop("two", False) else clip
    a = viewer.render_frames(m, frames=[0, 11], backend="pyvista", **kw)
    b = viewer.render_frames(m, frames=[0, 11], backend="vtk", **kw)
    assert a.std() > 5 and np.array_equal(a, b)


def test_scene_backend_is_checked(clip):
    with pytest.raises(ValueError, match="backend must be"): viewer.Scene(clip, backend="gl")
    with pytest.raises(ValueError, match="draws no text labels"): viewer.Scene(clip, names=["a"], backend="vtk")
    with viewer.Scene(clip, size=(32, 32), names=["a"], backend="auto") as sc: assert sc.backend == "pyvista"
    with viewer.Scene(clip, size=(32, 32), backend="auto") as sc: assert isinstance(sc.plotter, viewer.Canvas)
    with viewer.Scene(clip, size=(32, 32)) as sc: assert sc.backend == "pyvista"     # the default keeps pyvista's Plotter


def test_video_and_html_do_not_import_pyvista_plotting(tmp_path):
    "pyvista.plotting imports matplotlib (0.6-0.9 s of CPU): an .mp4 and an .html of an unnamed motion need neither."
    code = ("import sys, numpy as np; sys.path.insert(0, %r); from test_viewer import walker; from dms import viewer, webscene; "
            "m = walker('smplx52', 6); viewer.render_video(m, %r, size=(64, 64)); webscene.export_html(m, %r); "
            "print(sorted(k for k in ('pyvista.plotting', 'matplotlib') if k in sys.modules))") % (
                str(ROOT / "tests"), str(tmp_path / "a.mp4"), str(tmp_path / "a.html"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "[]" and (tmp_path / "a.mp4").exists() and (tmp_path / "a.html").exists()


def test_gif_frame_count(tmp_path, clip):
    import imageio.v3 as iio
    p = viewer.render_video(clip, tmp_path / "a.gif", size=(96, 96))
    frames = iio.imread(p, index=None)
    assert frames.shape[0] == len(clip)


def _payload(text):
    import json, re
    return json.loads(re.search(r"const D = (\{.*?\});\n", text).group(1))


def test_html_scene_is_self_contained_and_animated(tmp_path, clip):
    p = webscene.export_html(clip, tmp_path / "a.html")
    text = p.read_text()
    assert 0.3e6 < len(text) < 2.5e6
    assert "OfflineLocalView" in text and "base64Str" in text and "dms-player" in text
    D = _payload(text)
    assert D["n"] == len(clip) and D["fps"] == pytest.approx(30.0)
    assert [len(part["joints"]) for part in D["tracks"][0]["parts"]] == [22, 15, 15]
    frame = webscene.html_iframe(p)
    assert 'class="dms-scene"' in frame.data and "srcdoc=" in frame.data
    assert frame.data.count('"') == 10            # the page's own quotes are all escaped inside srcdoc


def test_html_animation_is_subsampled_to_max_frames(clip):
    D = _payload(webscene.scene_html(clip, max_frames=5))
    assert D["n"] == 4 and D["fps"] == pytest.approx(10.0)       # stride 3 over 12 frames
    static = webscene.scene_html(clip, animate=False, ghosts=2)
    assert "dms-player" not in static and "OfflineLocalView" in static


def test_motion_like_objects_and_mixed_skeletons(tmp_path):
    a = SimpleNamespace(positions=walker("smplx52", 10), fps=30.0, skeleton="smplx52")
    b = SimpleNamespace(positions=walker("t2m22", 5), fps=15.0, skeleton="t2m22")
    with viewer.Scene([a, b], names=["52 joints", "22 joints"], size=(160, 120)) as sc:
        assert sc.num_frames == 10
        assert sc.clock[-1].tolist() == [9, 4]
        assert [t.num_joints for t in sc.tracks] == [52, 22]
        assert sc.image().std() > 5


def test_real_motion_class_if_available(tmp_path, clip):
    motion = pytest.importorskip("dms.motion")
    import imageio.v2 as iio2
    m = motion.Motion(positions=clip)
    p = viewer.render_png(m, tmp_path / "m.png", size=(96, 96))
    assert p.stat().st_size > 500
    m.to_png(tmp_path / "n.png", frame=3, size=(64, 64)); m.to_html(tmp_path / "m.html")
    m.to_mp4(tmp_path / "m.mp4", size=(64, 64))
    with iio2.get_reader(tmp_path / "m.mp4") as r: assert r.count_frames() == len(clip)
    assert "dms-player" in (tmp_path / "m.html").read_text()


def test_follow_camera_moves(clip):
    far = walker("smplx52", 12, speed=20.0)   # leaves a fixed frame quickly
    with viewer.Scene(far, camera="follow", size=(96, 96)) as sc:
        c0 = np.array(sc.plotter.camera_position[1]); sc.set_frame(11); c1 = np.array(sc.plotter.camera_position[1])
    assert c1[2] - c0[2] > 3.0


def test_rendered_view_is_the_camera_we_placed(clip):
    with viewer.Scene(clip, size=(96, 96)) as sc:
        sc.image()                                   # pyvista may reset an unset camera on the first render
        cam = sc.plotter.renderer.GetActiveCamera()
        d = np.subtract(cam.GetPosition(), cam.GetFocalPoint()); d /= np.linalg.norm(d)
        want = np.array(sc.style.view_dir, float); want /= np.linalg.norm(want)
        assert np.allclose(d, want, atol=1e-6)
        assert cam.GetViewUp()[1] > 0.8              # y is up on screen
        assert np.allclose(cam.GetFocalPoint(), (sc.lo + sc.hi) / 2, atol=1e-5)


def test_mixed_skeletons_in_the_animated_page():
    D = _payload(webscene.scene_html([walker("smplx52", 6), walker("t2m22", 6), walker("deepmimic", 6)]))
    assert [len(t["parts"]) for t in D["tracks"]] == [3, 1, 1]      # hands only where the skeleton has them
    assert [t["J"] for t in D["tracks"]] == [52, 22, 15]


def test_show_falls_back_to_a_still_outside_a_kernel(clip):
    out = viewer.show(clip, size=(96, 80))
    assert out.format == "png" and len(out.data) > 500


@pytest.mark.parametrize("bad, match", [
    (np.zeros((4, 52)), r"\(T, J, 3\)"),
    (np.zeros((4, 7, 3)), "no registered skeleton has 7 joints"),
    (np.full((4, 52, 3), np.inf), "NaN or infinite"),
    ([], "motions is empty"),
])
def test_bad_motions_are_rejected(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match): viewer.render_png(bad, tmp_path / "x.png")


def test_bad_arguments(tmp_path, clip):
    with pytest.raises(ValueError, match=".mp4 or .gif"): viewer.render_video(clip, tmp_path / "x.webm")
    with pytest.raises(FileNotFoundError, match="does not exist"): viewer.render_video(clip, tmp_path / "no" / "x.mp4")
    with pytest.raises(ValueError, match="must end in .html"): webscene.export_html(clip, tmp_path / "x.png")
    with pytest.raises(ValueError, match="frame must be in"): viewer.render_png(clip, tmp_path / "x.png", frame=-1)
    with pytest.raises(ValueError, match="fps must be > 0"): viewer.render_video(clip, tmp_path / "x.mp4", fps=0)
    with pytest.raises(ValueError, match="layout must be"): viewer.render_png(clip, tmp_path / "x.png", layout="grid")
    with pytest.raises(ValueError, match="skeleton has 22 joints"): viewer.render_png(clip, tmp_path / "x.png", skeleton="t2m22")
    with pytest.raises(ValueError, match="names has 2 entries"): viewer.as_tracks(clip, names=["a", "b"])
    assert not list(tmp_path.iterdir())        # nothing half-written was left behind


@settings(max_examples=60, deadline=None)
@given(lens=st.lists(st.integers(1, 40), min_size=1, max_size=4), rates=st.lists(st.sampled_from([10.0, 15.0, 24.0, 30.0, 60.0]), min_size=4, max_size=4),
       out=st.one_of(st.none(), st.sampled_from([12.0, 30.0, 50.0])))
def test_shared_clock_properties(lens, rates, out):
    tracks = [viewer.Track(np.zeros((n, 2, 3), np.float32), (-1, 0), np.zeros(2, int), r) for n, r in zip(lens, rates)]
    fps, idx = viewer.shared_clock(tracks, out)
    assert idx.shape == (len(idx), len(tracks)) and (idx[0] == 0).all()
    assert (np.diff(idx, axis=0) >= 0).all()                                  # time never runs backwards
    assert (idx <= np.array(lens[:len(tracks)]) - 1).all() and (idx >= 0).all()
    dur = max((n - 1) / r for n, r in zip(lens, rates))
    assert abs((len(idx) - 1) / fps - dur) <= 1.0 / fps + 1e-9                  # lasts as long as the longest motion
    if out is None: assert fps == max(rates[:len(tracks)])


@settings(max_examples=30, deadline=None)
@given(shift=st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=4))
def test_side_by_side_lanes_do_not_overlap(shift):
    base = np.random.default_rng(0).uniform(-0.5, 0.5, (3, 2, 3)).astype(np.float32)
    tracks = [viewer.Track(base + np.array([x, 0, z], np.float32), (-1, 0), np.zeros(2, int), 30.0) for x, z in shift]
    off = viewer.lane_offsets(tracks, "side", gap=0.3)
    spans = sorted((float((t.positions[..., 0] + o[0]).min()), float((t.positions[..., 0] + o[0]).max())) for t, o in zip(tracks, off))
    assert all(b[0] - a[1] >= 0.3 - 1e-4 for a, b in zip(spans, spans[1:]))


# ---- plotting ------------------------------------------------------------------------------------------------------

def test_plotting_helpers_draw_what_they_are_given():
    hist = {"step": [0, 10, 20], "loss": [3.0, 2.0, 1.0], "note": ["a", "b", "c"]}
    fig = plotting.plot_history(hist)
    assert [l.get_label() for l in fig.axes[0].lines] == ["loss"]             # the string column is skipped
    assert fig.axes[0].get_yscale() == "log"
    fig = plotting.plot_codebook_usage(np.arange(8) % 4, 16)
    assert "4/16 codes used" in fig.axes[0].get_title()
    fig = plotting.plot_attention(np.random.default_rng(0).random((10, 6, 6)), max_heads=5)
    assert sum(len(a.images) for a in fig.axes) == 5
    fig = plotting.plot_frames_strip(walker("smplx52", 8), n=3, view="side")
    assert len(fig.axes[0].lines) == 3 * 51


def test_plotting_accepts_torch_and_rejects_bad_input():
    torch = pytest.importorskip("torch")
    fig = plotting.plot_similarity(torch.eye(3))
    assert fig.axes[0].images[0].get_array().shape == (3, 3)
    with pytest.raises(ValueError, match="sim must have 2 dimensions"): plotting.plot_similarity(np.zeros(3))
    with pytest.raises(ValueError, match="history is empty"): plotting.plot_history([])
    with pytest.raises(ValueError, match="smooth must be"): plotting.plot_history({"loss": [1.0]}, smooth=1.0)


# ---- the book check ------------------------------------------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _page(dirpath: Path, name: str, body: str) -> Path:
    p = dirpath / name
    p.write_text(f"<!doctype html><html><head><title>{name}</title></head><body><h1>Chapter</h1>{'<p>text</p>' * 40}{body}</body></html>")
    return p


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (apt-get install -y chromium)")
def test_check_book_passes_on_a_real_scene_and_fails_on_a_blank_one(tmp_path, clip):
    good, bad, none, still, broken = (tmp_path / n for n in ("good", "bad", "none", "still", "broken"))
    for d in (good, bad, none, still, broken): d.mkdir()
    page = webscene.scene_html(clip)
    _page(good, "scene.html", webscene.html_iframe(page).data)
    _page(still, "scene.html", webscene.html_iframe(webscene.scene_html(clip, animate=False, ghosts=2)).data)
    _page(broken, "scene.html", webscene.html_iframe(page.replace('"npts": ', '"npts": 1')).data)   # player cannot match
    _page(bad, "scene.html", webscene.html_iframe("<html><body style='background:#fff'></body></html>").data)
    _page(none, "index.html", '<p>no scene</p><pre>&lt;iframe class="dms-scene" srcdoc=...&gt;</pre>')   # code, not a scene
    run = lambda d: subprocess.run([sys.executable, str(ROOT / "tools" / "check_book.py"), str(d), "--shot", str(d / "shot.png"), "--no-math", "--no-gltf"],
                                   capture_output=True, text=True, timeout=180)
    r = run(good); assert r.returncode == 0, r.stdout + r.stderr
    assert "animation change" in r.stdout
    assert (good / "shot.png").stat().st_size > 1000
    r = run(still); assert r.returncode == 0, r.stdout + r.stderr
    r = run(broken); assert r.returncode == 1 and "did not move" in r.stdout, r.stdout + r.stderr
    r = run(bad); assert r.returncode == 1, r.stdout + r.stderr
    assert "blank" in r.stdout + r.stderr
    r = run(none); assert r.returncode == 1 and "no page" in r.stdout + r.stderr


def test_plotting_reads_the_real_history_and_layout_types():
    train = pytest.importorskip("dms.train")
    rep = pytest.importorskip("dms.representation")
    h = train.History([{"step": 0, "loss": 2.0}, {"step": 1, "loss": 1.0}, {"step": 1, "val_loss": 1.5}])
    fig = plotting.plot_history(h)
    assert sorted(l.get_label() for l in fig.axes[0].lines) == ["loss", "val_loss"]
    lay = rep.FeatureLayout("smplx52", "gpvc")
    sl = plotting.layout_slices(lay)
    assert max(s.stop for s in sl.values()) == lay.dim
    fig = plotting.plot_feature_layout(lay)
    assert len(fig.axes[0].patches) == len(sl)


@pytest.mark.skipif(not os.environ.get("DMS_LIVE_TESTS"), reason="starts a Jupyter kernel and a trame server (~30 s); set DMS_LIVE_TESTS=1")
def test_show_in_a_live_kernel_returns_the_trame_widget_with_controls():
    nbformat, nbclient = pytest.importorskip("nbformat"), pytest.importorskip("nbclient")
    src = (f"import sys; sys.path.insert(0, {str(ROOT / 'tests')!r})\n"
           "from test_viewer import walker\nfrom dms import viewer\n"
           "w = viewer.show(walker('smplx52', 12), size=(320, 240))\n"
           "w.children[1].children[1].value = 5\n"
           "import ipywidgets as W\n"
           "print(type(w).__name__, isinstance(w.children[0], W.DOMWidget), w.children[1].children[1].max)\nw")
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(src)])
    nbclient.NotebookClient(nb, timeout=180, kernel_name="python3").execute()
    outs = nb.cells[0].outputs
    assert any(o.get("text", "").startswith("VBox True 11") for o in outs), outs
    # the supported path: trame-pyvista draws through anywidget (the ipywidgets-only path warns that it is deprecated)
    assert not any("deprecated" in o.get("text", "") for o in outs), [o.get("text", "")[:300] for o in outs]
    assert any("application/vnd.jupyter.widget-view+json" in o.get("data", {}) for o in outs)


def test_scene_takes_its_figure_type_and_viewer_never_imports_webscene():
    "Issue 18 move 1: the figure type is a Scene parameter; viewer.py has no import of dms.webscene (the cycle is gone)."
    import ast
    for mod in ("viewer", "webscene", "motion"):                     # no private name crosses a module boundary
        tree = ast.parse((ROOT / "dms" / f"{mod}.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("dms")):
                assert not [a.name for a in node.names if a.name.startswith("_")], (mod, node.module)
            if mod == "viewer" and isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [getattr(node, "module", None) or ""] + [a.name for a in node.names]
                assert not any("webscene" in n for n in names), ast.unparse(node)
    with viewer.Scene(walker("smplx52", 4), size=(64, 64), figure=webscene.MeshFigure) as sc:
        assert all(isinstance(f, webscene.MeshFigure) for f in sc.figures)
    with viewer.Scene(walker("smplx52", 4), size=(64, 64)) as sc:
        assert all(isinstance(f, viewer.TubeFigure) for f in sc.figures)
    with pytest.raises(ValueError, match="figure must be one of"): viewer.Scene(walker("smplx52", 4), figure="mesh")
    with pytest.raises(ValueError, match="figure must be a class"): viewer.Scene(walker("smplx52", 4), figure=3)


def gltf_skin(path) -> np.ndarray:
    "Vertices (t, v, 3) of a .glb's first mesh by the glTF skinning rule: sum_i w_i G_(j_i) IBM_(j_i) v, read from the file."
    import pygltflib as G
    from dms.quaternion import quat_to_matrix
    g = G.GLTF2().load(str(path)); blob = g.binary_blob()
    def arr(i, n):
        a = g.accessors[i]; v = g.bufferViews[a.bufferView]
        dt = {G.FLOAT: np.float32, G.UNSIGNED_SHORT: np.uint16}[a.componentType]
        return np.frombuffer(blob, dt, a.count * n, v.byteOffset).reshape(a.count, n)
    prim, skin, anim = g.meshes[0].primitives[0], g.skins[0], g.animations[0]
    V, J, W = arr(prim.attributes.POSITION, 3), arr(prim.attributes.JOINTS_0, 4), arr(prim.attributes.WEIGHTS_0, 4)
    ibm = arr(skin.inverseBindMatrices, 16).reshape(-1, 4, 4).transpose(0, 2, 1)
    T = g.accessors[anim.samplers[0].input].count
    M = np.broadcast_to(np.eye(4, dtype=np.float32), (T, len(g.nodes), 4, 4)).copy()
    for k, nd in enumerate(g.nodes): M[:, k, :3, 3] = nd.translation or 0
    for ch in anim.channels:
        rot = ch.target.path == "rotation"; out = arr(anim.samplers[ch.sampler].output, 4 if rot else 3)
        if rot: M[:, ch.target.node, :3, :3] = quat_to_matrix(out[:, [3, 0, 1, 2]])
        else: M[:, ch.target.node, :3, 3] = out
    parent = {c: p for p, nd in enumerate(g.nodes) for c in (nd.children or [])}
    for k in skin.joints:
        if parent.get(k) in skin.joints: M[:, k] = M[:, parent[k]] @ M[:, k]
    S = M[:, skin.joints] @ ibm                                                     # (t, j, 4, 4)
    Vh = np.c_[V, np.ones(len(V), np.float32)]
    return sum(W[:, i, None] * np.einsum("tvab,vb->tva", S[:, J[:, i]], Vh)[..., :3] for i in range(4))


@pytest.fixture(scope="module")
def wave():
    from dms.procedural import procedural_clip
    return procedural_clip("wave", seed=0, seconds=1.0).positions[:15]         # (15, 52, 3), fingers moving


def test_mannequin_figure_draws_the_gltf_files_skin(tmp_path, wave):
    "The viewer's mesh is the .glb's mesh, posed as a glTF viewer poses it (read back from the file)."
    from dms.gltf import write_gltf
    skin = gltf_skin(write_gltf(tmp_path / "w.glb", wave))                       # (15, v, 3)
    with viewer.Scene(wave, size=(64, 64), figure="mannequin") as sc:
        fig = sc.figures[0]
        for f in (0, 7, 14):
            sc.set_frame(f)
            for used, pd in fig.polys:
                np.testing.assert_allclose(np.asarray(pd.points), skin[f, used], atol=1e-4)


def test_mannequin_in_png_video_and_show(tmp_path, wave):
    import imageio.v2 as iio2, imageio.v3 as iio
    from dms.motion import Motion
    sticks = iio.imread(viewer.render_png(wave, tmp_path / "s.png", size=(160, 160)))
    mesh = iio.imread(viewer.render_png(wave, tmp_path / "m.png", size=(160, 160), figure="mannequin"))
    assert np.abs(mesh.astype(int) - sticks).mean() > 1                         # a body, not the sticks again
    p = viewer.render_video(wave, tmp_path / "b.mp4", size=(160, 160), figure="both")
    with iio2.get_reader(p) as r: assert r.count_frames() == len(wave)
    img = Motion(wave).show(interactive=False, size=(160, 160), figure="mannequin")
    assert np.abs(iio.imread(img.data).astype(int) - mesh).mean() < 1           # the same still as render_png
    with pytest.raises(ValueError, match="needs a registered skeleton"):
        viewer.Scene(wave[:, :4], skeleton=[-1, 0, 1, 2], figure="mannequin")


def test_video_rendered_by_two_processes_is_the_same_file(tmp_path):
    "`workers=2` forks a second renderer for the later frames: the pixels, and so the H.264 file, are the same."
    m = walker("smplx52", 64)
    one = viewer.render_video(m, tmp_path / "one.mp4", size=(96, 96))
    two = viewer.render_video(m, tmp_path / "two.mp4", size=(96, 96), workers=2)
    assert one.read_bytes() == two.read_bytes()
    a, b = list(viewer.video_frames(m, 1, size=(64, 64))), list(viewer.video_frames(m, 2, size=(64, 64)))
    assert len(a) == len(b) == 64 and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not list(Path(os.environ.get("TMPDIR", "/tmp")).glob("dms-frames-*/part1.npy"))   # the worker's frames are removed
    with pytest.raises(ValueError, match="workers must be an int >= 1, got 0"): list(viewer.video_frames(m, 0))


def test_a_failed_render_worker_comes_back_as_its_error(monkeypatch):
    "A worker's exception reaches `video_frames`' caller (through `dms.core.forked`), and a stopped iteration ends the worker."
    m = walker("smplx52", 64)
    def broken(*a): raise OSError("disk full")
    monkeypatch.setattr(viewer, "_render_part", broken)                        # the forked child runs this one
    with pytest.raises(RuntimeError, match="a render worker failed: OSError: disk full"): list(viewer.video_frames(m, 2, size=(32, 32)))
    import time
    monkeypatch.setattr(viewer, "_render_part", lambda *a: time.sleep(60))
    frames = viewer.video_frames(m, 2, size=(32, 32))
    t = time.perf_counter(); next(frames); frames.close()                      # stop early: the sleeping worker is killed
    assert time.perf_counter() - t < 30

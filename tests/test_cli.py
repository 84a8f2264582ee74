"The `dms` command end to end at tiny size: every generate mode, render, demo, and one-line errors."
import json, subprocess, sys
from pathlib import Path
import numpy as np
import pytest
import torch

from dms.cli import main
from dms.pipeline import DMS

torch.set_num_threads(1)

# the `ckpt` fixture (a saved tiny random pipeline) is in conftest.py

def run(*argv):
    return main([str(a) for a in argv])

@pytest.fixture(scope="module")
def beat_wav(tmp_path_factory):
    import soundfile as sf
    from dms.audio import synth_beat_track
    p = tmp_path_factory.mktemp("audio") / "beat.wav"
    sf.write(p, synth_beat_track(bpm=100, seconds=2.0, sample_rate=16000), 16000)
    return p

@pytest.mark.parametrize("mode", ["text", "audio", "both", "part"])
def test_generate_modes(ckpt, beat_wav, tmp_path, mode):
    args = {"text": ["--text", "a person walks"], "audio": ["--audio", beat_wav],
            "both": ["--text", "a person dances", "--audio", beat_wav],
            "part": ["--text", "a person walks", "--part-text", "left_hand=waves the left hand"]}[mode]
    out = tmp_path / "m.npy"
    assert run("generate", *args, "--seconds", 1.5, "--steps", 2, "--checkpoint", ckpt, "--quiet", "--out", out) == 0
    pos = np.load(out)
    assert pos.shape == (45, 52, 3) and pos.dtype == np.float32 and np.isfinite(pos).all()

def test_generate_audio_share_composes_text_and_audio(ckpt, beat_wav, tmp_path):
    "--audio-share F guides by the text and the audio each alone (other motion than joint guidance); 'joint' is the default."
    outs = {}
    for share in (None, "joint", "0.15"):
        out = tmp_path / f"m_{share}.npy"
        extra = [] if share is None else ["--audio-share", share]
        assert run("generate", "--text", "a person waves", "--audio", beat_wav, "--seconds", 1.5, "--steps", 2,
                   "--checkpoint", ckpt, "--quiet", "--out", out, *extra) == 0
        outs[share] = np.load(out)
    assert np.array_equal(outs[None], outs["joint"]) and not np.array_equal(outs[None], outs["0.15"])

@pytest.mark.parametrize("value", ["-1", "inf", "loud"])
def test_audio_share_flag_refuses_bad_values(value, capsys):
    with pytest.raises(SystemExit) as e: main(["generate", "--text", "walks", "--audio-share", value, "--out", "x.npy"])
    assert e.value.code == 2 and "expected a number >= 0 or 'joint'" in capsys.readouterr().err

def test_generate_timeline_is_seeded(ckpt, tmp_path):
    tl = tmp_path / "tl.json"
    tl.write_text(json.dumps([{"start": 0, "end": 2, "text": "walks"}, {"start": 2, "end": 3, "text": "waves", "parts": ["right_hand"]}]))
    a, b = tmp_path / "a.npy", tmp_path / "b.npy"
    for out in (a, b):
        assert run("generate", "--timeline", tl, "--seconds", 3, "--steps", 2, "--seed", 7, "--checkpoint", ckpt, "--quiet", "--out", out) == 0
    assert np.load(a).shape == (90, 52, 3)
    assert np.array_equal(np.load(a), np.load(b))

def test_bvh_and_json_outputs_reread(ckpt, tmp_path):
    from dms.bvh import read_bvh
    from dms.skeleton import get_skeleton
    assert run("generate", "--text", "jumps", "--seconds", 1, "--steps", 2, "--checkpoint", ckpt, "--quiet", "--out", tmp_path / "m.npy") == 0
    assert run("render", tmp_path / "m.npy", "--out", tmp_path / "m.bvh") == 0
    assert run("render", tmp_path / "m.npy", "--out", tmp_path / "m.json") == 0
    pos = np.load(tmp_path / "m.npy")
    back = read_bvh(tmp_path / "m.bvh").positions_of(get_skeleton("smplx52").joint_names)
    # the BVH is rotation-only on the clip's own rest pose: it re-reads as the clip on fixed bone lengths (FK of IK)
    from dms.ik import fit_skeleton, rest_offsets, natural_rest
    fixed = fit_skeleton(pos, "smplx52", rest_offsets(pos, "smplx52", natural_rest("smplx52")))
    assert np.abs(back - fixed).max() < 1e-3                                   # within 1 mm
    assert run("render", tmp_path / "m.npy", "--out", tmp_path / "m_mixamo.bvh", "--rig", "mixamo") == 0
    assert "mixamorig:Hips" in (tmp_path / "m_mixamo.bvh").read_text()
    assert np.allclose(np.array(json.loads((tmp_path / "m.json").read_text())["positions"]), pos, atol=1e-4)

def test_demo_writes_four_files(ckpt, tmp_path):
    import imageio.v3 as iio
    out = tmp_path / "demo"
    assert run("demo", "--out", out, "--seconds", 1, "--steps", 2, "--checkpoint", ckpt, "--quiet") == 0
    pos = np.load(out / "demo.npy")
    assert pos.shape == (30, 52, 3) and np.isfinite(pos).all()
    for suffix in (".bvh", ".mp4", ".html"): assert (out / f"demo{suffix}").stat().st_size > 0
    frames = sum(1 for _ in iio.imiter(out / "demo.mp4"))
    assert frames == len(pos)

def test_demo_in_a_fresh_process_renders_in_a_forked_one(ckpt, tmp_path):
    "Run as users do (torch not yet imported), the demo hands .mp4 and .html to `VideoProcess`: the same files."
    import imageio.v3 as iio
    out = tmp_path / "demo"
    import shutil
    exe = shutil.which("dms") or str(Path(sys.executable).parent / "dms")      # the installed console script
    r = subprocess.run([exe, "-v", "demo", "--out", str(out), "--seconds", "1", "--steps", "2",
                        "--checkpoint", str(ckpt), "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "rendering" in r.stderr and "in a forked process" in r.stderr          # the -v log says which path ran
    pos = np.load(out / "demo.npy")
    assert sum(1 for _ in iio.imiter(out / "demo.mp4")) == len(pos) == 30
    assert (out / "demo.html").read_text().count("<html") == 1

def test_startup_collector_threshold_is_given_back_once_the_pipeline_is_in(ckpt):
    "`console` raises the collector's first threshold while a command starts; `_pipeline` freezes what is loaded and gives Python's thresholds back. Outside `console` nothing is touched."
    import argparse, gc
    import dms.cli as cli
    saved, args = gc.get_threshold(), argparse.Namespace(checkpoint=str(ckpt), device="cpu")
    cli._pipeline(args)
    assert gc.get_threshold() == saved and gc.get_freeze_count() == 0             # not started by `console`
    cli._STARTUP_GC["threshold"] = saved
    gc.set_threshold(cli.STARTUP_GC_THRESHOLD, *saved[1:])
    try:
        cli._pipeline(args)
        assert gc.get_threshold() == saved and gc.get_freeze_count() > 0 and "threshold" not in cli._STARTUP_GC
    finally:
        gc.unfreeze(); gc.set_threshold(*saved); cli._STARTUP_GC.clear()


def test_video_process_reports_the_childs_error(tmp_path):
    "A failed render comes back as the render process's own error; close() before render() leaves no file."
    code = f"""
import numpy as np
from types import SimpleNamespace as NS
from dms.cli import VideoProcess
assert VideoProcess.available()
v = VideoProcess({str(tmp_path / 'a.mp4')!r}); v.render(NS(positions=np.zeros((4, 7, 3)), fps=30.0))
try: v.wait(); print("no error")
except RuntimeError as e: print(e)
w = VideoProcess({str(tmp_path / 'b.mp4')!r}); w.close(); print(w.proc.exitcode)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    first, second = r.stdout.strip().splitlines()
    assert first.startswith(f"rendering {tmp_path / 'a.mp4'} failed: ") and "no error" not in first, first
    assert second == "0" and not (tmp_path / "a.mp4").exists() and not (tmp_path / "b.mp4").exists()

def test_forked_writers_report_success_errors_and_deaths():
    "The render process writes each page in a forked child (`dms.core.forked`): '' when it returned, its error, or how it died."
    import os
    from dms.core import forked, forked_result
    def boom(x): raise ValueError(f"bad {x}")
    jobs = [forked(lambda: None), forked(boom, 3), forked(os._exit, 3)]
    assert [forked_result(j) for j in jobs] == ["", "ValueError: bad 3", "a forked writer ended with wait status 768"]

def test_video_process_reports_a_failed_page(tmp_path):
    "A page that cannot be written (its folder is gone) comes back as the render process's error while the video is still made."
    code = f"""
import numpy as np
from types import SimpleNamespace as NS
from dms.cli import VideoProcess
from dms.procedural import procedural_clip
v = VideoProcess({str(tmp_path / 'a.mp4')!r}, {str(tmp_path / 'no' / 'a.html')!r})
v.render(NS(positions=procedural_clip("wave", seconds=1.0).positions, fps=30.0))
try: v.wait(); print("no error")
except RuntimeError as e: print(e)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "failed: " in r.stdout and "no error" not in r.stdout and (tmp_path / "a.mp4").exists(), r.stdout

@pytest.mark.parametrize("argv, message", [
    (["generate", "--text", "walks", "--out", "x.obj"], "unknown format '.obj'"),
    (["generate", "--audio", "no_such.wav", "--out", "x.npy"], "no such file"),
    (["generate", "--text", "walks", "--seconds", "-2", "--out", "x.npy"], "seconds must be a positive number"),
    (["generate", "--part-text", "tail=wags", "--out", "x.npy"], "unknown part 'tail'"),
    (["generate", "--text", "walks", "--checkpoint", "no_such_dir", "--out", "x.npy"], "no saved pipeline"),
    (["render", "missing.npy", "--out", "x.mp4"], "no such file"),
])
def test_bad_input_is_one_line(ckpt, tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    if "--checkpoint" not in argv and argv[0] == "generate": argv = argv + ["--checkpoint", str(ckpt)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not list(tmp_path.glob("*.npy")) and not list(tmp_path.glob(".*tmp*"))   # nothing half-written

def test_threads_option(ckpt, tmp_path, capsys):
    "--threads N sets torch's intra-op threads for the command; 0 is refused in one line before anything runs."
    before = torch.get_num_threads()
    torch.set_num_threads(2)                           # whatever the environment set, so the check below can fail
    try:
        assert main(["--threads", "0", "generate", "--text", "walks", "--checkpoint", str(ckpt), "--out", str(tmp_path / "x.npy")]) == 2
        err = capsys.readouterr().err
        assert "--threads must be at least 1, got 0" in err and not (tmp_path / "x.npy").exists()
        assert main(["--threads", "1", "generate", "--text", "walks", "--seconds", "1", "--steps", "2",
                     "--checkpoint", str(ckpt), "--out", str(tmp_path / "y.npy"), "--quiet"]) == 0
        assert torch.get_num_threads() == 1 and (tmp_path / "y.npy").is_file()
    finally: torch.set_num_threads(before)

def test_console_script_help():
    import shutil
    exe = shutil.which("dms") or str(Path(sys.executable).parent / "dms")      # the installed console script
    r = subprocess.run([exe, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "generate" in r.stdout and "demo" in r.stdout


def test_console_script_exits_with_the_commands_status(tmp_path):
    "The console script ends through `exit_now`: a bad input still gives status 2 and its one flushed line."
    import shutil
    exe = shutil.which("dms") or str(Path(sys.executable).parent / "dms")      # the installed console script
    assert "console()" in Path(exe).read_text()                                # installed from pyproject's dms.cli:console
    r = subprocess.run([exe, "generate", "--text", "walks", "--out", str(tmp_path / "x.obj")], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "unknown format '.obj'" in r.stderr, r.stderr


def test_help_does_not_import_torch():
    "`dms --help` stays fast: the CLI module imports nothing heavy until a command runs."
    code = "import sys, dms.cli; dms.cli.build_parser().format_help(); print('torch' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "False", r.stderr


def test_train_help_explains_recipes(capsys):
    with pytest.raises(SystemExit): main(["train", "--help"])
    out = capsys.readouterr().out
    for s in ("--config", "--set KEY=VALUE", "bundled", "paper", "tiny, small, large", "examples:", "dms train all", "SIGTERM"):
        assert s in out, s


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    "`dms train all` at toy size: every part, 30 steps, on the bundled data's train split."
    root = tmp_path_factory.mktemp("trained") / "m"
    sets = ["batch_size=8", "tokenizer.window=32", "global.window=32", "evaluator.max_frames=60", "evaluator.min_frames=20"]
    assert run("train", "all", "--config", "tiny", "--data", "bundled:4", "--steps", 30, *[a for s in sets for a in ("--set", s)],
               "--quiet", "--out", root) == 0
    return root


def test_train_all_makes_a_pipeline_folder(trained, tmp_path):
    assert sorted(p.name for p in trained.iterdir()) == ["evaluator", "generator", "global", "pipeline.json", "tokenizer"]
    meta = json.loads((trained / "pipeline.json").read_text())
    assert sorted(meta["parts"]) == ["evaluator", "generator", "global", "tokenizer"] and meta["recipe"] == "tiny"
    assert all(json.loads((trained / p / "recipe.json").read_text())["train"]["steps"] == 30 for p in meta["parts"])
    out = tmp_path / "m.npy"
    assert run("generate", "--checkpoint", trained, "--text", "a person walks", "--seconds", 1, "--steps", 2, "--quiet", "--out", out) == 0
    assert np.load(out).shape == (30, 52, 3)


def test_evaluate_a_trained_folder(trained, tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert run("evaluate", "--checkpoint", trained, "--data", "bundled:4", "--repeats", 1, "--max-texts", 8, "--steps", 2,
               "--quiet", "--out", out) == 0
    table = json.loads(out.read_text())
    assert table and "FID" in capsys.readouterr().out
    assert table["notes"]["clean_feet"] is True and table["notes"]["use_critic"] is True   # scored as generate writes it
    assert run("evaluate", "--checkpoint", trained, "--data", "bundled:4", "--repeats", 1, "--max-texts", 8, "--steps", 2,
               "--quiet", "--no-critic", "--no-clean-feet", "--out", out) == 0
    notes = json.loads(out.read_text())["notes"]
    assert notes["clean_feet"] is False and notes["use_critic"] is False


def test_evaluate_rerank_needs_a_retriever_trained_apart(trained, tmp_path, capsys):
    "--rerank N scores the best of N candidates; the retriever must exist and must not share the evaluator's data."
    args = ("evaluate", "--checkpoint", trained, "--data", "bundled:4", "--repeats", 1, "--max-texts", 8, "--steps", 2, "--quiet")
    assert run(*args, "--rerank", 2) == 2 and "needs a retriever" in capsys.readouterr().err
    assert run(*args, "--rerank", 0) == 2 and "rerank must be an int >= 1" in capsys.readouterr().err
    assert run(*args, "--rerank", 2, "--retriever", trained / "evaluator") == 2
    assert "trained on the evaluator's data" in capsys.readouterr().err
    ret = tmp_path / "ret"        # another subset of the data: another fingerprint, so it may rank
    assert run("train", "evaluator", "--config", "tiny", "--data", "bundled:3", "--steps", 5, "--set", "evaluator.max_frames=60",
               "--set", "evaluator.min_frames=20", "--set", "batch_size=8", "--quiet", "--out", ret) == 0
    out = tmp_path / "eval.json"
    assert run(*args, "--rerank", 2, "--retriever", ret / "evaluator", "--out", out) == 0
    assert json.loads(out.read_text())["notes"]["rerank"] == 2
    gen = ("generate", "--checkpoint", trained, "--seconds", 1, "--steps", 2, "--quiet", "--out", tmp_path / "m.npy")
    assert run(*gen, "--rerank", 2, "--retriever", ret / "evaluator") == 2 and "give --text" in capsys.readouterr().err
    assert run(*gen, "--text", "a person walks", "--rerank", 2, "--retriever", ret / "evaluator") == 0
    assert np.load(tmp_path / "m.npy").shape == (30, 52, 3)


def test_pipeline_caches_give_the_same_motion(beat_wav, tmp_path):
    # dms demo's second run reads the caption and the audio features from the caches: the motion must not change
    kw = dict(text="a person dances to the beat", audio=str(beat_wav), seconds=2.0, seed=0, steps=4)
    ref = DMS.from_pretrained(cache=False)(**kw).positions
    first = DMS.from_pretrained(cache=tmp_path / "c")(**kw).positions
    pipe = DMS.from_pretrained(cache=tmp_path / "c")
    again = pipe(**kw).positions
    assert pipe.text_encoder.encoder._encoder is None                   # the caption came from disk: MiniLM never loaded
    assert len(list((tmp_path / "c" / "audio").glob("*.npy"))) == 1
    assert len(list((tmp_path / "c" / "text").glob("*.safetensors"))) == 1
    assert np.array_equal(ref, first) and np.array_equal(first, again)
    other = DMS.from_pretrained(cache=tmp_path / "c")(**{**kw, "text": "a person waves"}).positions
    assert len(list((tmp_path / "c" / "text").glob("*.safetensors"))) == 2 and not np.array_equal(other, ref)

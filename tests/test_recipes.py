"Recipes, atomic and resumable training into a pipeline folder, shards: `dms train`, `dms prepare` from the shell."
import json, os, signal, subprocess, sys, time, tomllib
from pathlib import Path
import numpy as np
import pytest
import torch

from dms import recipes
from dms.recipes import load_recipe, train_part, load_dataset, TRAINABLE, CONFIGS_DIR
from dms.cli import main

torch.set_num_threads(1)
DMS_EXE = [sys.executable, "-c", "import sys; from dms.cli import main; sys.exit(main())"]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1"}


def test_shipped_recipes_load_and_paper_values():
    names = recipes.shipped_recipes()
    assert {"bundled", "paper"} <= set(names)
    for n in names: load_recipe(n)                                               # every key valid for its part
    paper = load_recipe("paper")                                                 # PAPER_NOTES: tokenizers, generator
    tok, gen = paper.part("tokenizer").train, paper.part("generator").train
    assert (tok["batch_size"], tok["window"], tok["lr"]) == (400, 120, 2e-4)
    assert (gen["batch_size"], gen["lr"], gen["warmup"], gen["steps"]) == (200, 3e-4, 8000, 110000)
    assert paper.part("generator").model["window"] * 4 == 120                    # 30 tokens = 120 frames
    assert all(paper.part(p).preset == "paper" for p in TRAINABLE) and paper.text_encoder == "t5-large"


def test_bundled_recipe_is_the_only_description():
    "train_default.sh runs the bundled recipe through `dms train all` and repeats none of its values."
    sh = (Path(__file__).parents[1] / "tools" / "train_default.sh").read_text()
    assert "dms train all --config bundled" in sh
    assert "steps=" not in sh and "batch_size" not in sh and "lr=" not in sh
    raw = tomllib.loads((CONFIGS_DIR / "bundled.toml").read_text())
    assert set(raw) >= set(TRAINABLE)                                               # every part, in the one file
    recipe = load_recipe("bundled")
    for p in TRAINABLE: assert recipe.part(p).train == raw[p]["train"] and recipe.part(p).preset == raw[p]["preset"]
    assert "dms train generator --config bundled_music" in sh                       # stage 2: the fine-tune with music lent


def test_bundled_generator_is_the_music_stage_of_its_recipe():
    "The shipped generator was trained by dms/configs/bundled_music.toml as written (only its starting weights given apart)."
    stamp = json.loads((Path(recipes.__file__).parent / "pretrained" / "generator" / "recipe.json").read_text())
    music = load_recipe("bundled_music").part("generator")
    assert {k: v for k, v in stamp["train"].items() if k != "init_from"} == music.train
    assert (stamp["preset"], stamp["model"], stamp["data"]) == (music.preset, music.model, music.data)
    assert music.train["lend_music"] > 0 and "init_from" in stamp["train"]


@pytest.mark.parametrize("sets, message", [
    (["tokenizer.train.stpes=3"], "unknown key 'train.stpes' for tokenizer; model keys: "),
    (["generator.colour=3"], "unknown key 'colour' for generator"),
    (["flux=3"], "no part among"),
    (["lr"], "expected KEY=VALUE"),
])
def test_bad_set_names_key_and_allowed(sets, message):
    with pytest.raises(ValueError, match=message.replace(".", r"\.").replace("(", r"\(")):
        load_recipe("tiny", sets, parts=TRAINABLE)


def test_bad_recipe_file_names_key(tmp_path):
    f = tmp_path / "r.toml"
    f.write_text('[global]\npreset = "tiny"\ntrain = { stepz = 3 }\n')
    with pytest.raises(ValueError, match=r"\[global.train\]: unknown key 'stepz'; allowed: .*steps"):
        load_recipe(str(f))
    f.write_text("[global\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_recipe(str(f))


def test_set_values_typed_and_targeted():
    r = load_recipe("tiny", ["warmup=7", "tokenizer.model.affine=false", "global.train.lr=5e-4", "text_encoder=\"t5-small\""])
    assert r.part("tokenizer").train["warmup"] == 7 and r.part("generator").train["warmup"] == 7
    assert r.part("tokenizer").model["affine"] is False
    assert r.part("global").train["lr"] == 5e-4 and "lr" not in r.part("tokenizer").train
    assert r.text_encoder == "t5-small"


def test_failed_training_leaves_no_half_written_folder(tmp_path, monkeypatch):
    "A trainer that dies after writing part of its folder changes nothing: no part folder, no temporary folder."
    def dies(clips, pr, tr, tmp, *a, **kw):
        tmp.mkdir(parents=True); (tmp / "config.json").write_text("{}")
        raise RuntimeError("disk full")
    monkeypatch.setitem(recipes._FIT, "global", dies)
    (tmp_path / "m" / "global").mkdir(parents=True); (tmp_path / "m" / "global" / "old.txt").write_text("kept")
    with pytest.raises(RuntimeError, match="disk full"):
        train_part("global", "bundled:1", "tiny", tmp_path / "m", steps=2, progress=False)
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["global"]       # no .global.tmp-*, no pipeline.json
    assert [p.name for p in (tmp_path / "m" / "global").iterdir()] == ["old.txt"]


def _popen(*argv):
    return subprocess.Popen([*DMS_EXE, *map(str, argv)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)


def test_sigterm_checkpoints_and_the_same_command_resumes(tmp_path):
    root = tmp_path / "m"
    argv = ["-v", "train", "tokenizer", "--config", "tiny", "--data", "bundled:1", "--steps", "60", "--set", "window=32",
            "--set", "batch_size=8", "--set", "eval_every=0", "--quiet", "--out", root]
    p = _popen(*argv)
    try:
        for line in p.stderr:                                                   # wait until training runs
            if line.startswith("dms: step "): break
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None: p.kill()
    assert p.returncode == 143, err
    assert "stopped by SIGTERM after step" in err and "run the same command to resume" in err
    ckpts = list((root / ".checkpoints" / "tokenizer").glob("step_*"))
    assert len(ckpts) == 1 and not (root / "tokenizer").exists()                # a checkpoint, no half-written model
    stopped_at = int(ckpts[0].name.split("_")[1])
    assert 0 < stopped_at < 60
    again = subprocess.run([*DMS_EXE, *map(str, argv)], capture_output=True, text=True, env=ENV, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"at step {stopped_at}" in again.stderr                              # resumed, not restarted
    assert (root / "tokenizer" / "model.safetensors").is_file() and not (root / ".checkpoints").exists()
    assert json.loads((root / "tokenizer" / "recipe.json").read_text())["train"]["steps"] == 60
    assert "tokenizer" in json.loads((root / "pipeline.json").read_text())["parts"]


def test_prepare_shards_then_train_from_them(tmp_path, capsys):
    assert main(["prepare", "--data", "bundled:2", "--out", str(tmp_path / "s"), "--quiet"]) == 0
    back, orig = load_dataset(f"shards:{tmp_path / 's'}", "train"), load_dataset("bundled:2", "train")
    assert [c.name for c in back] == [c.name for c in orig]
    assert all(np.array_equal(a.positions, b.positions) and a.captions == b.captions for a, b in zip(back, orig))
    assert main(["prepare", "--data", "bundled:2", "--out", str(tmp_path / "s"), "--quiet"]) == 2   # no silent overwrite
    assert "already exists" in capsys.readouterr().err
    assert main(["train", "global", "--config", "tiny", "--data", f"shards:{tmp_path / 's'}", "--steps", "3",
                 "--set", "window=32", "--quiet", "--out", str(tmp_path / "m")]) == 0
    assert (tmp_path / "m" / "global" / "model.safetensors").is_file()


def test_bad_data_spec_is_one_line(tmp_path, capsys):
    assert main(["train", "global", "--data", "mocapx:" + str(tmp_path), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert "unknown format 'mocapx'" in err and err.count("\n") == 1
    assert not (tmp_path / "m" / "global").exists()


TOY = ["batch_size=8", "tokenizer.window=32", "global.window=32", "evaluator.max_frames=60", "evaluator.min_frames=20"]


@pytest.mark.parametrize("fmt, n, evaluate", [("motionx", 30, True), ("smplx", 30, True), ("aistpp", 6, False),
                                              ("beat", 6, False), ("beat2", 6, False)])
def test_train_all_on_each_format_is_a_pipeline(tmp_path, capsys, fmt, n, evaluate):
    "The acceptance run per format at toy size: dms train all, then dms generate and dms evaluate on the folder."
    from dms.fixtures import write_fixture_dataset
    data, model = write_fixture_dataset(fmt, tmp_path / fmt, n=n)
    body = ["--body-model", str(model)] if model else []
    root = tmp_path / "m"
    assert main(["train", "all", "--config", "tiny", "--data", f"{fmt}:{data}", *body, "--steps", "30", "--quiet",
                 "--out", str(root), *[a for s in TOY for a in ("--set", s)]]) == 0, capsys.readouterr().err
    assert json.loads((root / "pipeline.json").read_text())["parts"]["tokenizer"]["data"] == f"{fmt}:{data}"
    assert main(["generate", "--checkpoint", str(root), "--text", "a person waves", "--seconds", "1", "--steps", "2",
                 "--quiet", "--out", str(tmp_path / "x.npy")]) == 0
    assert np.load(tmp_path / "x.npy").shape == (30, 52, 3)
    if evaluate:
        assert main(["evaluate", "--checkpoint", str(root), "--data", f"{fmt}:{data}", *body, "--repeats", "1",
                     "--max-texts", "8", "--steps", "2", "--quiet"]) == 0
        assert "FID" in capsys.readouterr().out

"""The one data layer (issue 14): one record type, one cached featurize step, one result shape for every trainer,
one save/load entry point for every part, and bad data through the CLI."""
import json, warnings
import numpy as np
import pytest
import torch
from dms import data as D
from dms.record import Record, Clip
from dms.train import TrainResult, History
from dms.parts import TRAINABLE, load_part, save_part
from dms.core import pretrained_path
from dms.fixtures import write_fixture_dataset, fixture_clips
from dms.procedural import procedural_clip

torch.set_num_threads(1)


def test_one_record_type_for_every_source(tmp_path):
    "Bundled clips, every loader and shard folders give the same `Record` type."
    from dms.loaders import load_records
    from dms.recipes import load_dataset
    assert issubclass(Clip, Record) and D.Record is Record
    assert all(isinstance(c, Record) for c in fixture_clips(2))
    for fmt in ("humanml3d", "motionx", "smplx", "beat"):
        root, model = write_fixture_dataset(fmt, tmp_path / fmt, n=3)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            recs = load_records(fmt, root, split=None, body_model=model, **({"audio": False} if fmt == "beat" else {}))
        assert all(type(r) is Record and r.captions and r.fps > 0 and r.path for r in recs), fmt
    from dms.recipes import prepare_shards
    prepare_shards("bundled:1", tmp_path / "s", progress=False)
    assert all(isinstance(c, Record) for c in load_dataset(f"shards:{tmp_path / 's'}", "train"))


def test_featurize_once_second_run_hits_the_cache(tmp_path, monkeypatch):
    clips = [procedural_clip(k, seed=1, seconds=1.0) for k in ("walk", "wave")]
    first = D.featurize(clips, cache=tmp_path)
    assert len(list(tmp_path.rglob("*.npy"))) == 2
    import dms.representation as R
    def no(*a, **k): raise AssertionError("features were computed again instead of read from the cache")
    monkeypatch.setattr(R, "motion_features", no)
    second = D.featurize([Clip(c.name + "_again", c.positions, c.captions) for c in clips], cache=tmp_path)
    for i in range(2): np.testing.assert_array_equal(first.features(i), second.features(i))
    with pytest.raises(AssertionError, match="computed again"):          # other settings: a new key, computed anew
        D.MotionDataset(clips, codes="gpv", audio_features=None, cache=tmp_path).features(0)


def test_feature_cache_survives_a_corrupt_file(tmp_path):
    c = procedural_clip("walk", seed=2, seconds=1.0)
    want = D.featurize([c], cache=tmp_path).features(0)
    f = next(tmp_path.rglob("*.npy")); f.write_bytes(f.read_bytes()[:40])             # a half-written cache file
    np.testing.assert_array_equal(D.featurize([c], cache=tmp_path).features(0), want)


def _te():
    from dms.text import tiny_text_encoder
    return tiny_text_encoder(dim=32)


def test_every_trainer_returns_one_shape(tmp_path):
    from dms.tokenizer_training import train_tokenizer
    from dms.global_motion import train_global
    from dms.generator_training import token_windows, train_generator
    from dms.evaluator import train_evaluator, evaluator_config
    clips = [procedural_clip(k, seed=s, seconds=3.0) for k in ("walk", "wave") for s in range(2)]
    tok = train_tokenizer(clips, "tiny", steps=2, batch_size=4, window=32, progress=False, kmeans_iters=2)
    glo = train_global(clips, "tiny", steps=2, batch_size=4, window=32, progress=False)
    tw = token_windows(clips, tok.model, _te(), window=8, min_len=4)
    from dms.windows import WindowDataset
    assert type(tw) is WindowDataset and tw.unit == "tokens"                     # the generator reads the one window dataset
    gen = train_generator(tw, "tiny", steps=2, batch_size=4, progress=False)
    ev = train_evaluator(clips, evaluator_config("tiny", min_frames=20, max_frames=60), steps=2, batch_size=4,
                         text_encoder=_te(), progress=False)
    for r in (tok, glo, gen, ev):
        assert isinstance(r, TrainResult) and isinstance(r.history, History) and isinstance(r.metrics, dict)
        assert not r.model.training and r.history.last("loss") is not None
        assert r["model"] is r.model                                              # the old dict shape, until 0.3
    m, h = ev; assert m is ev.model and h is ev.history                           # the old evaluator tuple, until 0.3


@pytest.mark.parametrize("kind", TRAINABLE)
def test_load_part_reads_the_bundled_folder_unchanged(kind):
    folder = pretrained_path(kind)
    if not (folder / "config.json").is_file(): pytest.skip(f"no bundled {kind}")
    a, b = load_part(kind), load_part(kind, folder.parent)                       # part folder or pipeline folder
    assert type(a) is type(b)
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_save_part_then_load_part(tmp_path):
    g = load_part("global")
    save_part(g, tmp_path / "global")
    back = load_part("global", tmp_path)
    assert all(torch.equal(v, back.state_dict()[k]) for k, v in g.state_dict().items())
    with pytest.raises(FileNotFoundError, match="no tokenizer in"): load_part("tokenizer", tmp_path)
    with pytest.raises(ValueError, match="unknown part kind 'vocoder'"): load_part("vocoder")


def test_old_vqvae_names_still_resolve():
    with pytest.warns(DeprecationWarning, match="moved to dms.tokenizer_training"):
        from dms.vqvae import train_tokenizer
    from dms.tokenizer_training import train_tokenizer as new
    assert train_tokenizer is new


def test_bad_data_through_the_cli(tmp_path, capsys):
    "A NaN frame stops `dms train` with one line naming the file; --skip-bad trains on the rest and counts it."
    from dms.cli import main
    root, _ = write_fixture_dataset("motionx", tmp_path / "mx", n=8)
    f = sorted((root / "motion_data/new_joint_vecs").rglob("*.npy"))[0]
    x = np.load(f); x[5, 0] = np.nan; np.save(f, x)
    argv = ["train", "tokenizer", "--config", "tiny", "--data", f"motionx:{root}", "--steps", "2", "--quiet",
            "--set", "window=32", "--set", "batch_size=4", "--out", str(tmp_path / "m")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f.name in err and "NaN" in err and err.count("\n") == 1, err
    assert not (tmp_path / "m" / "tokenizer").exists()                          # no half-written model
    with pytest.warns(UserWarning, match="skipped 1 bad file"):
        assert main([*argv, "--skip-bad"]) == 0
    assert (tmp_path / "m" / "tokenizer" / "model.safetensors").is_file()


TOY = ["batch_size=8", "tokenizer.window=32", "global.window=32", "evaluator.max_frames=60", "evaluator.min_frames=20"]


@pytest.mark.parametrize("fmt", ["aistpp", "beat", "beat2"])
def test_evaluate_a_folder_trained_on_an_audio_format(tmp_path, capsys, fmt):
    "The rest of the acceptance run for the audio formats (test_recipes trains and generates on them): dms evaluate."
    from dms.cli import main
    data, model = write_fixture_dataset(fmt, tmp_path / fmt, n=30 if fmt == "beat" else 12)
    if fmt == "aistpp":   # the fixture's split files hold one test sequence; the metrics need at least 3
        sp = data / "splits"; ids = (sp / "crossmodal_train.txt").read_text().split()
        (sp / "crossmodal_train.txt").write_text("\n".join(ids[:-4]) + "\n"); (sp / "crossmodal_test.txt").write_text("\n".join(ids[-4:]) + "\n")
    if fmt == "beat2":
        rows = (data / "train_test_split.csv").read_text().split()
        (data / "train_test_split.csv").write_text("\n".join(rows[:1] + [r.replace(",train", ",test") if k >= len(rows) - 5 else r
                                                                          for k, r in enumerate(rows[1:], 1)]) + "\n")
    body = ["--body-model", str(model)] if model else []
    root = tmp_path / "m"
    assert main(["train", "all", "--config", "tiny", "--data", f"{fmt}:{data}", *body, "--steps", "30", "--quiet",
                 "--out", str(root), *[a for s in TOY for a in ("--set", s)]]) == 0, capsys.readouterr().err
    assert main(["generate", "--checkpoint", str(root), "--text", "a person dances", "--seconds", "1", "--steps", "2",
                 "--quiet", "--out", str(tmp_path / "x.npy")]) == 0
    assert np.load(tmp_path / "x.npy").shape == (30, 52, 3)
    assert main(["evaluate", "--checkpoint", str(root), "--data", f"{fmt}:{data}", *body, "--repeats", "1",
                 "--max-texts", "8", "--steps", "2", "--quiet"]) == 0, capsys.readouterr().err
    assert "FID" in capsys.readouterr().out


def _feature_shards(root, n_clips, frames=300, seed=0):
    "A `write_motion_shards`-layout folder of random gpvc features (no featurizing: the test is about reading)."
    from dms.shards import ShardWriter
    rng = np.random.default_rng(seed)
    meta = dict(content=D.SHARD_CONTENT, codes="gpvc", skeleton="smplx52", fps=30.0, audio_dim=0, audio=None)
    with ShardWriter(root, shard_mb=16, meta=meta) as w:
        for i in range(n_clips):
            w.add({"features": rng.standard_normal((frames, 317)).astype(np.float32)}, captions=[f"motion {i % 7}"], name=f"c{i}")
    return D.ShardMotionDataset(root)


def test_shards_train_with_flat_memory(tmp_path, monkeypatch):
    "Reading a shard folder the way every trainer does allocates a bounded amount, not the dataset (issue 14)."
    import tracemalloc
    from dms.vqvae import PartNormalizer
    from dms.evaluator import clip_items, body_features
    ds = _feature_shards(tmp_path / "s", n_clips=110)                       # 110 x 300 x 317 float32 = 41.8 MB
    size = sum(ds.features(i).nbytes for i in range(len(ds)))
    bound = 2e6
    assert size > 20 * bound
    monkeypatch.setattr(D, "STATS_FRAMES", 200)                                # statistics from a bounded sample
    PartNormalizer.fit(D.stats_sample([ds.features(0)]), "gpvc", "smplx52")     # warm up imports and caches
    tracemalloc.start()
    try:
        feats, names = D.clip_features(ds)                                     # the tokenizer's and global predictor's start
        norm = PartNormalizer.fit(D.stats_sample(feats), "gpvc", "smplx52")
        for b in ds.subset(range(0, 100)).windows(64).random_batches(4, 30, seed=0)(0): assert b.shape == (4, 64, 317)
        wd = ds.windows(64, 32)
        for k in range(0, len(wd), 7): wd[k]
        items = clip_items(ds)                                                 # the evaluator's start
        body = np.concatenate([body_features(f) for f in D.stats_sample([f for _, f, _ in items])])
        cur, peak = tracemalloc.get_traced_memory()
    finally: tracemalloc.stop()
    assert len(names) == 110 and body.shape[1] == 137 and norm.parts["body"].mean.shape == (137,)
    assert peak < bound, f"reading a {size / 1e6:.1f} MB shard folder allocated {peak / 1e6:.2f} MB (bound {bound / 1e6:.1f} MB)"


def test_prepared_shards_train_exactly_as_the_records(tmp_path):
    "`dms prepare` featurizes once; training from the memory-mapped folder gives the same batches and losses as from records."
    from dms.recipes import training_data, load_dataset
    from dms.tokenizer_training import train_tokenizer
    clips = [procedural_clip(k, seed=s, seconds=3.0) for k in ("walk", "wave") for s in range(2)]
    (tmp_path / "s").mkdir()
    sm = D.write_motion_shards(clips, tmp_path / "s" / "train", audio_features=None, cache=False)
    assert isinstance(training_data(f"shards:{tmp_path / 's'}"), D.ShardMotionDataset)
    recs = load_dataset(f"shards:{tmp_path / 's'}")
    assert all(isinstance(r, Record) and np.array_equal(r.positions, c.positions) for r, c in zip(recs, clips))
    mem = D.MotionDataset(clips, audio_features=None, cache=False)
    for i in range(len(clips)): np.testing.assert_array_equal(sm.features(i), mem.features(i))
    kw = dict(steps=3, batch_size=4, window=32, progress=False, kmeans_iters=2, val_fraction=0.0)
    a, b = train_tokenizer(clips, "tiny", **kw), train_tokenizer(sm, "tiny", **kw)
    assert [r.get("loss") for r in a.history] == [r.get("loss") for r in b.history]
    wa, wb = mem.windows(32, 16, seed=2), sm.windows(32, 16, seed=2)
    assert len(wa) == len(wb) and all(torch.equal(wa[k]["features"], wb[k]["features"]) and wa[k]["text"] == wb[k]["text"]
                                      for k in range(len(wa)))


def test_shard_dataset_bad_input(tmp_path):
    from dms.shards import write_clips
    write_clips(tmp_path / "old", [Clip("a", procedural_clip("walk", seconds=1.0).positions, "walk")], {"positions": lambda c: c.positions})
    assert not D.is_motion_shards(tmp_path / "old")
    with pytest.raises(ValueError, match="holds no featurized motion"): D.ShardMotionDataset(tmp_path / "old")
    ds = _feature_shards(tmp_path / "s", 2, frames=10)
    with pytest.raises(ValueError, match="no positions"): ds.with_codes("gpv")
    with pytest.raises(ValueError, match="expected 't2m22'"): D.ShardMotionDataset(tmp_path / "s", skeleton="t2m22")
    with pytest.raises(IndexError, match="out of range"): ds.features(2)


def test_record_windows_is_the_window_dataset():
    "The loaders' `RecordWindows` is a deprecated `WindowDataset`: the same window starts and text."
    from dms.loaders import RecordWindows
    r = Record("r", ["hello there"], 30.0, procedural_clip("walk", seconds=3.0).positions, words=[(0.0, 0.5, "hi"), (2.0, 2.5, "bye")])
    with pytest.warns(DeprecationWarning, match="0.3"): w = RecordWindows([r], 30, 30)
    assert isinstance(w, D.WindowDataset) and [k[:2] for k in w.index] == [(0, 0), (0, 30), (0, 60), (0, 61)]
    assert [w[k]["text"] for k in range(3)] == ["hi", "hello there", "bye"]

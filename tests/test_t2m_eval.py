"Guo et al.'s HumanML3D evaluator (dms.t2m_eval): loading the user's files safely, embedding, and `dms evaluate --evaluator t2m:DIR`."
import pickle

import numpy as np
import pytest
import torch

from dms.fixtures import write_fixture_dataset
from dms.harness import evaluate
from dms.loaders import load_humanml3d
from dms.representation import humanml3d_features, synthetic_walk
from dms.t2m_eval import T2M_FILES, T2MConfig, find_t2m_files, load_t2m_evaluator, random_crop, write_t2m_fixture

torch.set_num_threads(1)
TINY = T2MConfig(movement_hidden=16, movement_dim=8, motion_hidden=12, word_dim=10, text_hidden=12, embed_dim=6)


@pytest.fixture(scope="module")
def real_shapes(tmp_path_factory):
    "A stand-in with the released evaluator's file names, key names and shapes (about 80 MB), made-up numbers."
    return write_t2m_fixture(tmp_path_factory.mktemp("t2m") / "momask")


@pytest.fixture(scope="module")
def h3d(tmp_path_factory):
    data, _ = write_fixture_dataset("humanml3d", tmp_path_factory.mktemp("h3d") / "HumanML3D", n=4)
    return data


def _feats(n=3):
    return [humanml3d_features(synthetic_walk(50 + 17 * k, seed=k)) for k in range(n)]   # (T-1, 263) at 20 fps


def test_fixture_has_the_real_key_names_and_shapes(real_shapes):
    ckpt = torch.load(real_shapes / "checkpoints/t2m/text_mot_match/model/finest.tar", weights_only=True)
    assert {"movement_encoder", "text_encoder", "motion_encoder", "epoch"} <= set(ckpt)
    assert ckpt["movement_encoder"]["main.0.weight"].shape == (512, 259, 4)       # 263 - 4 foot contacts
    assert ckpt["movement_encoder"]["main.3.weight"].shape == (512, 512, 4)
    assert ckpt["motion_encoder"]["gru.weight_ih_l0"].shape == (3 * 1024, 1024)
    assert ckpt["motion_encoder"]["hidden"].shape == (2, 1, 1024)
    assert ckpt["text_encoder"]["pos_emb.weight"].shape == (300, 15)
    assert ckpt["text_encoder"]["output_net.3.weight"].shape == (512, 512)
    assert np.load(real_shapes / "checkpoints/t2m/Comp_v6_KLD005/meta/mean.npy").shape == (263,)
    assert np.load(real_shapes / "glove/our_vab_data.npy").shape[1] == 300


def test_load_and_embed_with_the_real_shapes(real_shapes):
    ev = load_t2m_evaluator(real_shapes)
    assert ev.cfg == T2MConfig()
    z = ev.embed_motion(_feats())
    assert z.shape == (3, 512) and z.dtype == np.float32 and np.isfinite(z).all()
    t = ev.embed_text(["a/DET person/NOUN walk/VERB forward/ADV", "a/DET man/NOUN jump/VERB"])
    assert t.shape == (2, 512) and np.isfinite(t).all()
    np.testing.assert_allclose(ev.embed_motion(_feats()[::-1]), z[::-1], atol=1e-5)     # input order kept


@pytest.mark.parametrize("layout", ["root", "checkpoints"])
def test_dir_may_be_the_checkout_or_its_checkpoints_folder(tmp_path, layout):
    root = write_t2m_fixture(tmp_path / "T2M-GPT", TINY)
    ev = load_t2m_evaluator(root if layout == "root" else root / "checkpoints")
    assert ev.cfg == TINY


def test_a_legacy_torch_file_loads(tmp_path):
    root = write_t2m_fixture(tmp_path / "x", TINY)
    f = root / "checkpoints/t2m/text_mot_match/model/finest.tar"
    torch.save(torch.load(f, weights_only=True), f, _use_new_zipfile_serialization=False)   # pre-1.6 torch format
    assert load_t2m_evaluator(root).cfg == TINY


class _Evil:
    "Unpickling this would create a file: the marker tells whether any code ran."
    def __init__(self, marker): self.marker = str(marker)
    def __reduce__(self): return (open, (self.marker, "w"))


@pytest.mark.parametrize("name", ["glove/our_vab_words.pkl", "glove/our_vab_idx.pkl"])
def test_a_malicious_vocabulary_pickle_is_refused_and_runs_nothing(tmp_path, name):
    root = write_t2m_fixture(tmp_path / "x", TINY)
    marker = tmp_path / "pwned"
    (root / name).write_bytes(pickle.dumps(_Evil(marker)))
    with pytest.raises(ValueError, match=r"our_vab_.*refusing to load .*open"):
        load_t2m_evaluator(root)
    assert not marker.exists()


def test_a_malicious_checkpoint_is_refused_and_runs_nothing(tmp_path):
    root = write_t2m_fixture(tmp_path / "x", TINY)
    marker = tmp_path / "pwned"
    f = root / "checkpoints/t2m/text_mot_match/model/finest.tar"
    torch.save({"movement_encoder": _Evil(marker)}, f)
    with pytest.raises(ValueError, match=r"t2m evaluator checkpoint: refused to load .*finest\.tar.*weights_only=True"):
        load_t2m_evaluator(root)
    assert not marker.exists()


@pytest.mark.parametrize("name", list(T2M_FILES))
def test_a_missing_file_is_named_with_where_it_comes_from(tmp_path, name):
    root = write_t2m_fixture(tmp_path / "x", TINY)
    path = find_t2m_files(root)[name]
    path.unlink()
    origin = "download_glove.sh" if path.parent.name == "glove" else "download_evaluator.sh"
    with pytest.raises(FileNotFoundError, match=rf"{name} \(.*{path.name}, from .*{origin}"):
        load_t2m_evaluator(root)


def test_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="t2m evaluator folder .*nowhere does not exist"):
        load_t2m_evaluator(tmp_path / "nowhere")


def test_bad_contents_are_named(tmp_path):
    root = write_t2m_fixture(tmp_path / "x", TINY)
    np.save(root / "checkpoints/t2m/Comp_v6_KLD005/meta/std.npy", np.ones(251, np.float32))   # KIT-ML's width
    with pytest.raises(ValueError, match=r"t2m evaluator std .*std\.npy must have shape \(263\), got \(251,\)"):
        load_t2m_evaluator(root)
    root = write_t2m_fixture(tmp_path / "y", TINY)
    torch.save({"text_encoder": {}, "epoch": 1}, root / "checkpoints/t2m/text_mot_match/model/finest.tar")
    with pytest.raises(ValueError, match=r"expected a text_mot_match checkpoint .*movement_encoder\['main.0.weight'\]"):
        load_t2m_evaluator(root)
    root = write_t2m_fixture(tmp_path / "z", TINY)
    (root / "glove/our_vab_words.pkl").write_bytes(pickle.dumps(["walk"]))
    (root / "glove/our_vab_idx.pkl").write_bytes(pickle.dumps({"walk": 0}))
    with pytest.raises(ValueError, match="no 'unk' word"):
        load_t2m_evaluator(root)


def test_inputs_are_checked(tmp_path):
    ev = load_t2m_evaluator(write_t2m_fixture(tmp_path / "x", TINY))
    with pytest.raises(ValueError, match="no part-of-speech tags.*read_pos_tags"):
        ev.embed_text(["a person walks"])
    with pytest.raises(ValueError, match=r"features\[0\] must have shape \(any, 263\), got \(40, 137\)"):
        ev.embed_motion([np.zeros((40, 137), np.float32)])
    with pytest.raises(ValueError, match=r"lengths\[0\] = 2; expected 4 <= length <= 49"):
        ev.embed_motion(_feats(1), lengths=[2])
    with pytest.raises(ValueError, match=r"t2m22 positions at 20 fps .*got shape \(30, 52, 3\)"):
        ev.as_motion(np.zeros((30, 52, 3), np.float32))


def test_captions_from_a_humanml3d_folder(tmp_path, h3d):
    ev = load_t2m_evaluator(write_t2m_fixture(tmp_path / "x", TINY))
    test = load_humanml3d(h3d, "test")
    assert ev.read_pos_tags(test) > 0
    cap = test[0].captions[0]
    np.testing.assert_allclose(ev.embed_text([cap]), ev.embed_text([ev.pos_tags[cap]]), atol=1e-6)
    ev2 = load_t2m_evaluator(tmp_path / "x")
    assert ev2.read_pos_tags(h3d) >= len(ev.pos_tags)                # the root (or its texts/) works too
    f, p = ev.as_motion(test[0].positions)                           # what the harness reads for real motion
    np.testing.assert_allclose(f[:, :-4], test[0].features[:-1, :-4], atol=1e-3)
    assert p.shape[1:] == (22, 3)


def test_motion_is_normalised_with_the_evaluators_own_statistics(tmp_path, h3d):
    "meta/mean.npy, std.npy of the checkpoint folder, not the dataset's Mean.npy/Std.npy; zero padding to 196 frames."
    root = write_t2m_fixture(tmp_path / "x", TINY)
    ev = load_t2m_evaluator(root)
    meta = root / "checkpoints/t2m/Comp_v6_KLD005/meta"
    mean, std = np.load(meta / "mean.npy"), np.load(meta / "std.npy")
    assert not np.allclose(mean, np.load(h3d / "Mean.npy"))              # the two sets of statistics differ here
    f = _feats(2)[1]                                                     # 66 frames -> 64 read, 16 movement steps
    x = np.zeros((1, 196, 263), np.float32); x[0, :64] = (f[:64] - mean) / std
    with torch.no_grad():
        want = ev.motion_encoder(ev.movement_encoder(torch.from_numpy(x[..., :-4])), [16]).numpy()
    np.testing.assert_allclose(ev.embed_motion([f]), want, atol=1e-5)
    np.save(meta / "mean.npy", mean + 1.0)                               # the evaluator's files are what it reads
    assert not np.allclose(load_t2m_evaluator(root).embed_motion([f]), want, atol=1e-3)


def test_random_crop_follows_guo_et_al():
    "Length rounded down to a multiple of 4, one unit less with probability 1/3, uniform start (T2M-GPT dataset_TM_eval.py)."
    rng = np.random.default_rng(0)
    spans = [random_crop(L, rng) for L in (41, 90, 199) for _ in range(400)]
    for (a, n), L in zip(spans, [L for L in (41, 90, 199) for _ in range(400)]):
        assert n % 4 == 0 and n in (L // 4 * 4, L // 4 * 4 - 4) and 0 <= a <= L - n
    short = np.mean([n < L // 4 * 4 for (_, n), L in zip(spans, [L for L in (41, 90, 199) for _ in range(400)])])
    assert abs(short - 1 / 3) < 0.05
    starts = {a for a, n in spans[400:800] if n == 88}
    assert starts == {0, 1, 2}                                           # every start of a 90-frame motion's 88-crop
    assert random_crop(7, np.random.default_rng(1))[1] == 4              # never an empty crop


def test_embed_motion_with_a_crop_reads_that_crop(tmp_path):
    ev = load_t2m_evaluator(write_t2m_fixture(tmp_path / "x", TINY))
    feats = _feats(3)
    got = ev.embed_motion(feats, crop=np.random.default_rng(7))
    rng = np.random.default_rng(7)
    cut = [f[a:a + n] for f in feats for a, n in [random_crop(len(f), rng)]]
    np.testing.assert_allclose(got, ev.embed_motion(cut), atol=1e-5)
    np.testing.assert_allclose(ev.embed_motion(feats, crop=np.random.default_rng(7)), got, atol=1e-6)   # seeded


def test_harness_scores_in_the_t2m_space(tmp_path, h3d):
    "`dms.harness.evaluate` with the t2m evaluator: real motion played back as the generator scores like the real row."
    ev = load_t2m_evaluator(write_t2m_fixture(tmp_path / "x", TINY))
    recs = load_humanml3d(h3d, split=None)                           # every motion of the fixture (>= 3 clips)
    ev.read_pos_tags(recs)
    gen = lambda texts, audios, seconds, seed: [r.positions for r in recs]   # the harness asks in the clips' order
    ev.crops_real_motion = False                                     # real motion from frame 0, like the generated
    table = evaluate(gen, recs, ev, repeats=2, progress=False)
    real, model = table.rows["real"], table.rows["model"]
    assert model["fid"][0] == pytest.approx(0.0, abs=1e-3)
    for k in ("r@1", "r@3", "mm_dist", "diversity"):
        assert model[k][0] == pytest.approx(real[k][0], abs=1e-4)


def test_harness_recrops_the_real_motion_every_repetition(tmp_path, h3d):
    "Guo et al.'s protocol: each repetition reads every real motion as a fresh random crop; generated motion is not cropped."
    ev = load_t2m_evaluator(write_t2m_fixture(tmp_path / "x", TINY))
    assert ev.crops_real_motion
    recs = load_humanml3d(h3d, split=None)
    ev.read_pos_tags(recs)
    calls, embed = [], ev.embed_motion
    def spy(feats, **kw):
        calls.append(kw.get("crop")); return embed(feats, **kw)
    ev.embed_motion = spy
    gen = lambda texts, audios, seconds, seed: [r.positions for r in recs]
    table = evaluate(gen, recs, ev, repeats=3, progress=False)
    crops = [c for c in calls if c is not None]
    assert len(crops) == 3 and len(calls) == 1 + 3 + 3                 # once uncropped, then per repetition: real crop + generated
    assert table.notes["r_precision_batch"] == min(32, len(recs)) and table.notes["r_precision_shuffled"]
    fid = table.rows["model"]["fid"][0]
    assert 0.0 < fid < 1.0                                             # the same motions, read from other frames


def test_dms_evaluate_with_the_t2m_evaluator(tmp_path_factory, h3d):
    "End to end: a body-only pipeline trained on a HumanML3D fixture, scored by `dms evaluate --evaluator t2m:DIR`."
    from dms.cli import main
    tmp = tmp_path_factory.mktemp("e2e")
    data, _ = write_fixture_dataset("humanml3d", tmp / "HumanML3D", n=12)
    root = tmp / "run"
    assert main(["train", "all", "--data", f"humanml3d:{data}", "--steps", "10", "--out", str(root), "--quiet"]) == 0
    t2m = write_t2m_fixture(tmp / "T2M-GPT", TINY)
    out = tmp / "eval.json"
    assert main(["evaluate", "--checkpoint", str(root), "--data", f"humanml3d:{data}", "--evaluator", f"t2m:{t2m}",
                 "--repeats", "1", "--max-texts", "8", "--steps", "2", "--out", str(out), "--quiet"]) == 0
    import json
    res = json.loads(out.read_text())
    assert set(res["rows"]) == {"real", "dms"} and np.isfinite(res["rows"]["dms"]["fid"]["mean"])
    assert res["notes"]["evaluator"] == f"t2m:{t2m}"
    # the bundled (whole-body) data cannot be scored by the body-only evaluator: one clear error
    with pytest.raises(ValueError, match="needs HumanML3D captions"):
        from dms.recipes import evaluate_pipeline
        evaluate_pipeline(root, data="bundled:40", evaluator_dir=f"t2m:{t2m}", repeats=1, progress=False)

"Integration and bad-input tests for dms.evaluator (tiny configs, random tiny text backbone)."
import json
import numpy as np
import pytest
import torch
from dms import evaluator as E
from dms.core import pretrained_path
from dms.text import tiny_text_encoder

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def te():
    return tiny_text_encoder(dim=32)


def toy(n=3, per=2, t=50, seed=0):
    rng = np.random.default_rng(seed)
    caps = ["a person walks forward", "someone jumps", "a person waves the left hand"]
    return [(rng.normal(size=(t + 5 * j, 137)).astype(np.float32) + k, [caps[k]]) for k in range(n) for j in range(per)]


def test_train_save_load_roundtrip(tmp_path, te):
    cfg = E.evaluator_config("tiny", min_frames=20, max_frames=40, layers=1)
    model, hist = E.train_evaluator(toy(), cfg, out_dir=tmp_path / "ev", steps=3, batch_size=4, text_encoder=te, progress=False,
                                   notes=dict(role="check"))
    assert len(hist) >= 1 and np.isfinite(hist.last("loss"))
    assert model.cfg.text_dim == 32 and len(model.cfg.data_version) == 16
    saved = json.loads((tmp_path / "ev" / "config.json").read_text())
    assert saved["data_version"] == model.cfg.data_version
    run = json.loads((tmp_path / "ev" / "metrics.json").read_text())   # the run describes itself (no hand-written file)
    assert (run["steps"], run["seed"], run["batch_size"], run["num_clips"]) == (3, 0, 4, len(toy()))
    assert run["loss"] == hist.last("loss") and run["train_minutes"] >= 0 and run["role"] == "check"
    back = E.load_evaluator(tmp_path / "ev", text_encoder=te)
    feats = [f for f, _ in toy()]
    np.testing.assert_allclose(back.embed_motion(feats), model.embed_motion(feats), atol=1e-6)
    np.testing.assert_allclose(back.embed_text(["someone jumps"]), model.embed_text(["someone jumps"]), atol=1e-6)
    torch.testing.assert_close(back.std, model.std)   # the normaliser travels with the weights


def test_data_version_changes_with_the_data():
    a, b = E.clip_items(toy()), E.clip_items(toy(per=3))
    assert E.data_version(a) != E.data_version(b) and E.data_version(a) == E.data_version(E.clip_items(toy()))


def test_embeddings_do_not_depend_on_batch_companions(te):
    torch.manual_seed(0)
    ev = E.Evaluator(E.evaluator_config("tiny", text_dim=32, layers=1), text_encoder=te)
    rng = np.random.default_rng(1)
    m = [rng.normal(size=(30 + 7 * i, 137)) for i in range(5)]
    alone = np.concatenate([ev.embed_motion([x]) for x in m])
    np.testing.assert_allclose(ev.embed_motion(m, batch_size=2), alone, atol=1e-5)


def test_longer_than_max_frames_is_centre_cropped():
    x = np.arange(20, dtype=np.float32)[:, None].repeat(137, 1)
    padded, mask = E.pad_motions([x], max_frames=10)
    assert padded.shape == (1, 10, 137) and padded[0, 0, 0] == 5 and mask.all()


def test_duplicate_filter_removes_false_negatives():
    torch.manual_seed(0)
    t, m = torch.randn(6, 8), torch.randn(6, 8)
    sent = torch.randn(6, 4); sent[1] = sent[0]                       # captions 0 and 1 are the same sentence
    filtered, plain = E.info_nce(t, m, sent), E.info_nce(t, m, None)
    assert filtered < plain
    far = torch.eye(6, 4 * 2)[:, :6] * 1.0                            # orthogonal sentences: (cos+1)/2 = 0.5 < 0.8
    assert torch.isclose(E.info_nce(t, m, far), plain)


def test_text_backbone_width_mismatch_is_reported(te):
    ev = E.Evaluator(E.evaluator_config("tiny", text_dim=384, layers=1), text_encoder=te)
    with pytest.raises(ValueError, match="gives 32-d tokens"):
        ev.embed_text(["hello"])


@pytest.mark.parametrize("bad", [np.zeros((10, 100)), np.full((10, 137), np.nan), np.zeros((0, 137))])
def test_bad_motion_inputs(bad, te):
    ev = E.Evaluator(E.evaluator_config("tiny", text_dim=32, layers=1), text_encoder=te)
    with pytest.raises(ValueError):
        ev.embed_motion([bad])


def test_load_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="config.json missing"):
        E.load_evaluator(tmp_path / "nothing")


def test_bundled_evaluator_tells_kinds_apart():
    if not (pretrained_path("evaluator") / "config.json").exists():
        pytest.skip("no bundled evaluator weights in dms/pretrained/evaluator")
    from dms.procedural import procedural_clip
    from dms.representation import motion_features
    ev = E.default_evaluator()
    assert ev.cfg.data_version and ev.cfg.text_dim == 384
    kinds = ("wave", "walk", "squat", "jump")
    texts = ev.embed_text([procedural_clip(k, seed=100).captions[0] for k in kinds])
    motions = ev.embed_motion([motion_features(procedural_clip(k, seed=101).positions) for k in kinds])
    d = np.linalg.norm(texts[:, None] - motions[None], axis=-1)          # (caption kind, motion kind)
    assert (d.argmin(1) == np.arange(len(kinds))).mean() >= 0.75


def test_reranked_returns_the_candidate_the_retriever_prefers(te):
    "Best of n by text-motion cosine: the chosen candidate has the highest score among the n the pipeline made."
    from types import SimpleNamespace as NS
    torch.manual_seed(0)
    ret = E.Evaluator(E.evaluator_config("tiny", text_dim=32, layers=1), text_encoder=te)
    rng = np.random.default_rng(0)
    made = {}
    def pipe(text, seed, **kw):
        made[seed] = NS(positions=rng.normal(size=(40, E.BODY_DIM)).astype(np.float32), conditions={"seed": seed})
        return made[seed]
    got = E.Reranked(pipe, ret, n=5)(text="a person waves", seed=2)
    assert sorted(made) == [10, 11, 12, 13, 14]
    scores = E.text_motion_scores(ret, "a person waves", [made[s] for s in sorted(made)])
    assert got is made[10 + int(np.argmax(scores))] and got.conditions["rerank"] == 5
    np.testing.assert_allclose(got.conditions["rerank_scores"], scores, atol=1e-6)
    with pytest.raises(ValueError, match="motions is empty"): E.text_motion_scores(ret, "x", [])
    pipe.decoding = "the wrapped pipe's own"
    assert E.Reranked(pipe, ret, n=5).decoding == "the wrapped pipe's own"       # delegated, for dms generate


def test_retriever_is_trained_on_another_subset(te):
    from types import SimpleNamespace as NS
    clips = [NS(name=f"procedural/walk_{i:04d}") for i in range(50)]
    a, b = E.retriever_clips(clips), E.retriever_clips(clips, salt="other")
    assert 0 < len(a) < len(clips) and {c.name for c in a} != {c.name for c in b}
    with pytest.raises(ValueError, match="kept none"): E.retriever_clips(clips[:1], keep=1e-9)

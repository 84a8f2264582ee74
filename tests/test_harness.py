"Integration tests of dms.harness.evaluate with fake generators on procedural clips (tiny untrained evaluator)."
import json
import numpy as np
import pytest
import torch
from dms import harness as H
from dms.data import mirror_clip
from dms.evaluator import Evaluator, evaluator_config
from dms.procedural import procedural_clip
from dms.text import tiny_text_encoder

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def split():
    return [procedural_clip(k, seed=s) for k in ("wave", "walk", "clap") for s in range(2)]


@pytest.fixture(scope="module")
def ev():
    torch.manual_seed(0)
    return Evaluator(evaluator_config("tiny", text_dim=32, layers=1), text_encoder=tiny_text_encoder(dim=32))


def test_copy_scores_like_real_and_writes_files(split, ev, tmp_path):
    calls = []
    def copy_fn(texts, audio, seconds, seed):
        calls.append((len(texts), seed, len(audio), len(seconds)))
        return [c.positions for c in split]
    tab = H.evaluate(copy_fn, split, ev, repeats=3, name="copy", seed=5, out_dir=tmp_path, progress=False)
    assert calls == [(6, 5, 6, 6), (6, 6, 6, 6), (6, 7, 6, 6)]          # one call per repeat, seeds seed+r
    for k in ("fid", "r@1", "mm_dist", "diversity", "skating", "wave_acc"):
        assert tab.rows["copy"][k][0] == pytest.approx(tab.rows["real"][k][0], abs=1e-6), k
    assert tab.rows["copy"]["mmodality"][0] == pytest.approx(0.0, abs=1e-6)   # identical repeats
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["notes"]["repeats"] == 3 and saved["notes"]["wave_cases"] == 2
    assert (tmp_path / "results.md").read_text().startswith("| | FID")


def test_wrong_hand_is_caught(split, ev):
    "A generator that waves the mirrored hand fails the wave check but keeps a similar FID."
    def mirrored_fn(texts, audio, seconds, seed): return [mirror_clip(c).positions for c in split]
    tab = H.evaluate(mirrored_fn, split, ev, repeats=1, progress=False)
    assert tab.rows["real"]["wave_acc"][0] == 1.0 and tab.rows["model"]["wave_acc"][0] == 0.0


def test_noise_scores_worse(split, ev):
    def noise_fn(texts, audio, seconds, seed):
        rng = np.random.default_rng(seed)
        return [rng.normal(size=(int(s * 30) + 1, 317)).astype(np.float32) for s in seconds]
    tab = H.evaluate(noise_fn, split, ev, repeats=2, progress=False)
    assert tab.rows["model"]["fid"][0] > 0.05 > abs(tab.rows["real"]["fid"][0])
    assert tab.rows["model"]["penetration"][0] > 0.1


def test_bad_generators_and_inputs(split, ev):
    with pytest.raises(ValueError, match="returned 1 motions for 6 captions"):
        H.evaluate(lambda t, a, s, seed: [split[0].positions], split, ev, repeats=1, progress=False)
    with pytest.raises(ValueError, match=r"\(t, 317\) gpvc features or \(t, 52, 3\) positions"):
        H.evaluate(lambda t, a, s, seed: [np.zeros((10, 22, 3))] * 6, split, ev, repeats=1, progress=False)
    with pytest.raises(ValueError, match="repeats must be"):
        H.evaluate(lambda *a: [], split, ev, repeats=0)
    with pytest.raises(ValueError, match="at least 3"):
        H.evaluate(lambda *a: [], split[:2], ev, repeats=1)


def test_wave_side_parsing_of_every_procedural_wave_caption():
    for s in range(6):
        c = procedural_clip("wave", seed=s)
        for cap in c.captions: assert H.wave_side(cap) == c.params["hand"], cap
        for cap in mirror_clip(c).captions: assert H.wave_side(cap) == {"left": "right", "right": "left"}[c.params["hand"]], cap


class _KeyedEvaluator:
    "Embeddings chosen per clip: text 'cap i' and motion of length 60 + i map to the same one-hot for i < 32, noise after."
    def __init__(self, n, good=32, d=64, seed=0):
        rng = np.random.default_rng(seed)
        self.vec = np.eye(d)[:n].astype(np.float32)
        self.vec[good:] = rng.normal(size=(n - good, d)).astype(np.float32)
        self.noise = rng.normal(size=(n, d)).astype(np.float32)
    def embed_text(self, texts): return np.stack([self.vec[int(t.split()[-1])] for t in texts])
    def embed_motion(self, feats):
        return np.stack([self.vec[len(f) - 59] if len(f) - 59 < 32 else self.noise[len(f) - 59] for f in feats])


@pytest.fixture(scope="module")
def forty():
    base = procedural_clip("walk", seed=0, seconds=4.0).positions
    return [type("C", (), dict(name=f"c{i}", positions=base[:60 + i], captions=[f"cap {i}"], fps=30.0))() for i in range(40)]


def test_r_precision_batches_are_shuffled_per_repeat(forty):
    "With 40 clips and batches of 32, dataset order always scores the 32 perfect pairs; a seeded shuffle mixes in the rest."
    copy_fn = lambda t, a, s, seed: [c.positions for c in forty]
    tab = H.evaluate(copy_fn, forty, _KeyedEvaluator(40), repeats=4, progress=False, diversity_times=5)
    assert tab.rows["real"]["r@1"][0] < 1.0 and tab.rows["real"]["r@1"][1] > 0     # old code: exactly 1.0 +/- 0
    again = H.evaluate(copy_fn, forty, _KeyedEvaluator(40), repeats=4, progress=False, diversity_times=5)
    assert again.rows["real"]["r@1"] == tab.rows["real"]["r@1"]                    # seeded
    assert tab.notes["r_precision_shuffled"] and tab.notes["r_precision_batch"] == 32


def test_one_caption_drawn_per_clip_per_repeat(ev):
    "Every repetition draws each clip's caption afresh (old code: one caption for all repetitions)."
    split = [procedural_clip(k, seed=s) for k in ("wave", "walk", "squat") for s in range(2)]
    seen = []
    def copy_fn(texts, audio, seconds, seed):
        seen.append(list(texts)); return [c.positions for c in split]
    H.evaluate(copy_fn, split, ev, repeats=4, progress=False)
    assert len({tuple(t) for t in seen}) > 1
    for texts in seen:
        for t, c in zip(texts, split): assert t in c.captions
    assert any(len({t[i] for t in seen}) > 1 for i in range(len(split)))


def test_each_clip_generated_at_its_own_length(split, ev):
    got = []
    def copy_fn(texts, audio, seconds, seed):
        got.append(list(seconds)); return [c.positions for c in split]
    H.evaluate(copy_fn, split, ev, repeats=1, progress=False)
    assert got[0] == [pytest.approx((len(c.positions) - 1) / c.fps) for c in split]


def test_bundled_test_split_is_disjoint_and_checked():
    "The bundled held-out split shares no family with the training split; the whole set does and is refused."
    from dms.data import bundled_clips
    test, train = bundled_clips(split="test"), bundled_clips(split="train")
    assert len(test) >= 3
    H.check_disjoint(test, train)
    with pytest.raises(ValueError, match="test families are also in the training clips"):
        H.check_disjoint(test, train + test[:1])


def test_evaluate_pipe_generates_each_clip_at_its_length(split, ev):
    calls = []
    def pipe(text, audio, seconds, steps, seed, **kw):
        calls.append((seconds, steps, seed, kw)); return procedural_clip("walk", seed=0, seconds=seconds)
    tab = H.evaluate_pipe(pipe, split, ev, repeats=1, steps=7, train_clips=[procedural_clip("squat", seed=9)],
                          progress=False, guidance=2.0)
    assert [c[0] for c in calls] == [pytest.approx((len(c.positions) - 1) / 30) for c in split]
    assert {c[1] for c in calls} == {7} and calls[0][3] == {"guidance": 2.0} and tab.notes["guidance"] == 2.0
    with pytest.raises(ValueError, match="also in the training"):
        H.evaluate_pipe(pipe, split, ev, repeats=1, train_clips=split[:1], progress=False)


def test_reranker_must_not_rank_with_the_evaluators_data(split, ev):
    "A reranking retriever with the evaluator's data fingerprint (or the evaluator itself) is refused; another one is fine."
    from dataclasses import replace
    from dms.evaluator import Reranked
    pipe = lambda text, audio, seconds, steps, seed, **kw: procedural_clip("walk", seed=0, seconds=seconds)
    ev_v = Evaluator(replace(ev.cfg, data_version="abc"), text_encoder=ev.text_encoder)
    twin = Evaluator(replace(ev.cfg, data_version="abc"), text_encoder=ev.text_encoder)
    other = Evaluator(replace(ev.cfg, data_version="xyz"), text_encoder=ev.text_encoder)
    for bad in (ev_v, twin):
        with pytest.raises(ValueError, match="trained on the evaluator's data"):
            H.evaluate_pipe(Reranked(pipe, bad, n=2), split, ev_v, repeats=1, progress=False)
    tab = H.evaluate_pipe(Reranked(pipe, other, n=2), split, ev_v, repeats=1, progress=False)
    assert tab.notes["rerank"] == 2

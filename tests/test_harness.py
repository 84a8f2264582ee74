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

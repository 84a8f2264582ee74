"Property and bad-input tests for dms.metrics, against slow loop implementations of the same protocol."
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays
from dms import metrics as M


def loop_distances(a, b):
    return np.array([[np.sqrt(((x - y) ** 2).sum()) for y in b] for x in a])


def loop_r_precision(t, m, bs, k):
    "Rank by explicit sorting of (distance, index) pairs, one text at a time, full batches only."
    hits, n = np.zeros(k), (len(t) // bs) * bs
    for s in range(0, n, bs):
        d = loop_distances(t[s:s + bs], m[s:s + bs])
        for i in range(bs):
            rank = sorted(range(bs), key=lambda j: (d[i, j], j)).index(i)
            hits += np.arange(k) >= rank
    return hits / n


finite = st.floats(-10, 10, allow_nan=False, width=64)


@settings(max_examples=25, deadline=None)
@given(arrays(np.float64, (5, 3), elements=finite), arrays(np.float64, (4, 3), elements=finite))
def test_distance_matrix_matches_loop(a, b):
    np.testing.assert_allclose(M.euclidean_distance_matrix(a, b), loop_distances(a, b), atol=1e-5)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 3))
def test_r_precision_matches_loop_and_is_monotone(seed, k):
    rng = np.random.default_rng(seed)
    t = rng.normal(size=(70, 6)); m = t + rng.normal(size=(70, 6)) * rng.uniform(0.1, 3)
    r = M.r_precision(t, m, batch_size=8, top_k=k)
    np.testing.assert_allclose(r, loop_r_precision(t, m, 8, k))
    assert np.all(np.diff(r) >= 0) and r.shape == (k,)


def test_r_precision_chance_level():
    rng = np.random.default_rng(0)
    t, m = rng.normal(size=(32 * 40, 8)), rng.normal(size=(32 * 40, 8))   # unrelated pairs
    np.testing.assert_allclose(M.r_precision(t, m), [1 / 32, 2 / 32, 3 / 32], atol=0.012)


def test_fid_properties():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(400, 5)), rng.normal(size=(300, 5)) * 2 + 1
    assert M.fid(x, y) == pytest.approx(M.fid(y, x), rel=1e-6)       # symmetric
    assert M.fid(x, y) > 0
    # closed form for the sample statistics, independent of sqrtm: diagonal-ish covariances are not assumed
    mu1, s1 = x.mean(0), np.cov(x.T); mu2, s2 = y.mean(0), np.cov(y.T)
    w = np.linalg.eigvals(s1 @ s2)
    expect = ((mu1 - mu2) ** 2).sum() + np.trace(s1) + np.trace(s2) - 2 * np.sqrt(w.real.clip(0)).sum()
    assert M.fid(x, y) == pytest.approx(expect, rel=1e-6)


def test_fid_rank_deficient_is_finite():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(3, 10)); y = rng.normal(size=(3, 10))   # 3 samples in 10-d: singular covariances
    assert np.isfinite(M.fid(x, y))


def test_diversity_legacy_randomstate_and_global_state_agree():
    x = np.random.default_rng(3).normal(size=(50, 4))
    np.random.seed(7); a = M.diversity(x, 20)
    b = M.diversity(x, 20, rng=np.random.RandomState(7))
    assert a == b
    with pytest.raises(ValueError, match="rng must be"):
        M.diversity(x, 20, rng="seed")


def test_multimodality_of_identical_repeats_is_zero_and_scales():
    x = np.random.default_rng(4).normal(size=(6, 12, 3))
    assert M.multimodality(np.repeat(x[:, :1], 12, axis=1), 10, rng=0) == 0
    assert M.multimodality(3 * x, 10, rng=0) == pytest.approx(3 * M.multimodality(x, 10, rng=0))


@pytest.mark.parametrize("fn,args", [
    (M.fid, (np.zeros((4, 3)), np.zeros((4, 2)))),
    (M.r_precision, (np.zeros((40, 3)), np.zeros((39, 3)))),
    (M.diversity, (np.full((5, 2), np.nan),)),
    (M.mpjpe, (np.zeros((2, 4)), np.zeros((2, 4)))),
    (M.foot_skating_ratio, (np.zeros((1, 12, 3)),)),
])
def test_bad_inputs_raise_valueerror(fn, args):
    with pytest.raises(ValueError):
        fn(*args)


def test_mpjpe_is_rotation_sensitive_but_translation_invariant():
    rng = np.random.default_rng(5)
    gt = rng.normal(size=(7, 22, 3))
    assert np.allclose(M.mpjpe(gt, gt + [1.0, -2.0, 3.0]), 0)
    rot = gt.copy(); rot[..., [0, 2]] = rot[..., [2, 0]] * [1, -1]    # 90 degrees about y
    assert M.mpjpe(gt, rot, reduce="mean") > 0.1


def test_beat_alignment_sigma_is_configurable():
    t = np.arange(240)
    y = 0.1 * np.cos(2 * np.pi * (t + 2.5) / 60)
    pos = np.repeat(np.stack([0 * t, y, 0 * t], -1)[:, None], 3, axis=1)
    beats = np.arange(30, 210, 30)
    narrow, wide = M.beat_alignment_score(pos, beats, sigma=1.0), M.beat_alignment_score(pos, beats, sigma=10.0)
    assert narrow < wide <= 1.0


def test_tempo_of_a_click_like_motion():
    fps, bpm = 30.0, 120.0
    t = np.arange(int(fps * 8))
    y = 0.1 * np.abs(np.sin(np.pi * t * bpm / 60 / fps))   # one bounce per beat
    pos = np.repeat(np.stack([0 * t, y, 0 * t], -1)[:, None], 3, axis=1)
    assert M.tempo_error(M.motion_tempo(pos, fps), bpm) < 0.05

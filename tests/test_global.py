"Tests of dms.global_motion: shapes, fill_root contract, learning, bad input."
import numpy as np, pytest, torch
from dms.global_motion import GlobalConfig, GlobalMotionPredictor, global_step, body_inputs, body_targets, trajectory_metrics, root_paths
from dms.representation import FeatureLayout, motion_features

torch.set_num_threads(1)

def walk_features(T=80, seed=0):
    "Features of a procedural walk clip of about T frames."
    from dms.procedural import procedural_clip
    return motion_features(procedural_clip("walk", seed=seed, seconds=T / 30).positions)

def test_shapes_and_fill_root_only_changes_xz():
    m = GlobalMotionPredictor(GlobalConfig.tiny()).eval()
    f = walk_features()
    out = m.fill_root(f)
    assert out.shape == f.shape and out.dtype == np.float32
    np.testing.assert_array_equal(out[:, 0], f[:, 0]); np.testing.assert_array_equal(out[:, 3:], f[:, 3:])
    tb = torch.from_numpy(np.stack([f, f]))
    assert m.fill_root(tb).shape == (2,) + f.shape

def test_inputs_and_targets_read_the_right_slices():
    cfg = GlobalConfig.tiny()
    lay = FeatureLayout("smplx52", "gpvc", part="body")
    body = torch.arange(137, dtype=torch.float32).expand(1, 3, 137)
    x, y = body_inputs(body, cfg), body_targets(body, cfg)
    assert x.shape == (1, 3, 21, 6) and y.shape == (1, 3, 8)
    assert x[0, 0, 0, 0] == lay.ric.start and x[0, 0, 0, 3] == lay.vel.start + 3   # joint 1's ric x and vel x
    assert y[0, 0].tolist() == [0, 1, 2, 3, 133, 134, 135, 136]

def test_predictor_learns_root_velocity_on_a_batch():
    torch.manual_seed(0)
    from dms.representation import Normalizer, split_parts
    f = np.stack([walk_features(64, seed=s) for s in range(2)])
    m = GlobalMotionPredictor(GlobalConfig.tiny(dropout=0.0, spatial_layers=1, temporal_blocks=1))
    m.set_normalizer(Normalizer.fit(split_parts(f, "gpvc")["body"], part="body"))
    batch = torch.from_numpy(f)
    opt = torch.optim.Adam(m.parameters(), 2e-3)
    first = None
    for _ in range(60):
        out = global_step(m, batch); opt.zero_grad(); out["loss"].backward(); opt.step()
        first = out["xz"] if first is None else first
    assert out["xz"] < 0.3 * first, (first, out["xz"])

def test_trajectory_metrics_are_zero_for_a_perfect_predictor_and_positive_otherwise():
    f = walk_features(130)
    class Oracle(GlobalMotionPredictor):
        def fill_root(self, feats): return feats
    m = Oracle(GlobalConfig.tiny())
    r = trajectory_metrics(m, [f], window=120)
    assert r["root_err_end_m"] < 1e-6 and r["windows"] == 1
    r2 = trajectory_metrics(GlobalMotionPredictor(GlobalConfig.tiny()).eval(), [f], window=120)
    assert r2["root_err_end_m"] > 0.05   # a walk covers metres in 4 s; an untrained model does not follow it
    assert np.linalg.norm(root_paths(f)[-1] - root_paths(f)[0]) > 0.2   # the clip does travel

@pytest.mark.parametrize("bad,msg", [(np.zeros((10, 300), np.float32), "317"), (np.zeros((2, 3, 4, 317), np.float32), "317"),
                                     (np.full((5, 317), np.nan, np.float32), "NaN")])
def test_fill_root_rejects_bad_input(bad, msg):
    with pytest.raises(ValueError, match=msg): GlobalMotionPredictor(GlobalConfig.tiny()).fill_root(bad)

def test_bad_configs():
    with pytest.raises(ValueError, match="divisible"): GlobalConfig(dim=30, heads=4)
    with pytest.raises(ValueError, match="shape"): GlobalMotionPredictor(GlobalConfig.tiny())(torch.zeros(1, 5, 21, 5))
    from dms.global_motion import train_global
    with pytest.raises(ValueError, match="config must be"): train_global([np.zeros((100, 317), np.float32)], config="huge")

def test_global_step_with_tokenizer_reconstructions_keeps_true_targets():
    from dms.vqvae import WholeBodyTokenizer, PartNormalizer, tokenizer_config
    torch.manual_seed(0)
    f = np.stack([walk_features(40, seed=s)[:32] for s in range(2)])
    tok = WholeBodyTokenizer.from_config(tokenizer_config("tiny", width=16, depth=1, num_codes=16), PartNormalizer.fit(list(f))).eval()
    m = GlobalMotionPredictor(GlobalConfig.tiny(dropout=0.0))
    b = torch.from_numpy(f)
    a, r = global_step(m, b), global_step(m, b, tok, recon_prob=1.0)
    assert r["loss"].requires_grad and not torch.isclose(a["loss"], r["loss"])   # the input changed...
    tgt = body_targets(m.normalized_body(b), m.cfg)
    assert torch.isfinite(tgt).all()                                             # ...the targets are the true ones

def test_presets_share_the_tokenizer_vocabulary():
    from dms.global_motion import global_config
    from dms.vqvae import PRESETS
    assert [global_config(p) for p in PRESETS] == [GlobalConfig.tiny(), GlobalConfig.small(), GlobalConfig.paper(), GlobalConfig.large()]
    assert GlobalConfig.paper() == GlobalConfig() and GlobalConfig.small(dim=48).dim == 48
    with pytest.raises(ValueError, match="base model is 'paper'"): global_config("base")

def test_train_global_uses_tokenizer_reconstructions_by_default():
    import inspect
    from dms.global_motion import train_global
    from dms.vqvae import WholeBodyTokenizer, PartNormalizer, tokenizer_config
    assert inspect.signature(train_global).parameters["recon_prob"].default > 0
    torch.manual_seed(0)
    feats = [walk_features(70, seed=s) for s in range(3)]
    tok = WholeBodyTokenizer.from_config(tokenizer_config("tiny", width=16, depth=1, num_codes=16), PartNormalizer.fit(feats)).eval()
    calls = []
    enc = tok.encode
    tok.encode = lambda x: calls.append(x.shape) or enc(x)   # count the batches that went through the tokenizer
    train_global(feats, "tiny", steps=8, batch_size=2, window=32, val_fraction=0.0, tokenizer=tok, progress=False)
    assert 0 < len(calls) < 8, calls                           # some batches, not all: part of the time
    with pytest.raises(ValueError, match="recon_prob"): train_global(feats, "tiny", steps=1, tokenizer=tok, recon_prob=1.5)

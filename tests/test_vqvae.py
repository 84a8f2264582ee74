"Integration, bad-input and property tests of dms.vqvae (tiny sizes, CPU)."
from dataclasses import replace
import pytest, torch
from dms.vqvae import VQConfig, VQVAE, Quantizer, kmeans, sq_dists, vq_config, codebook_stats

torch.set_num_threads(1)
SMALL = dict(width=32, depth=1, code_dim=8, num_codes=16, kmeans_iters=10, dead_threshold=0.5)

def small(**kw): return VQConfig(input_dim=12, **{**SMALL, **kw})

def smooth_batch(b=4, t=16, d=12, seed=0):
    g = torch.Generator().manual_seed(seed)
    f, ph = torch.rand(b, 1, d, generator=g) * 2, torch.rand(b, 1, d, generator=g) * 6
    return torch.sin(torch.linspace(0, 3, t)[None, :, None] * f + ph)  # (b, t, d)

@pytest.mark.parametrize("codebook", ["ema", "grad"])
def test_tiny_model_overfits_one_batch(codebook):
    torch.manual_seed(0)
    m = VQVAE(small(codebook=codebook, num_codes=32)).train()
    x = smooth_batch()
    opt = torch.optim.Adam(m.parameters(), 3e-3)
    first = None
    for _ in range(150):
        out = m(x); opt.zero_grad(); out.loss.backward(); opt.step()
        first = out.stats["recon"] if first is None else first
    m.eval()
    with torch.no_grad(): err = torch.nn.functional.smooth_l1_loss(m(x).recon, x).item()
    assert err < 0.25 * first, (first, err)

@pytest.mark.parametrize("affine", [True, False])
def test_eval_encoding_is_deterministic_whatever_came_before(affine):
    torch.manual_seed(0)
    m = VQVAE(small(affine=affine)).train()
    m(smooth_batch(seed=1))  # first batch: k-means init
    m.eval()
    clip = smooth_batch(b=1, seed=2)
    a = m.encode(clip)
    for s in range(3): m(smooth_batch(seed=10 + s) * 4 + 2); m.encode(smooth_batch(seed=20 + s) * 9)
    assert torch.equal(m.encode(clip), a)
    # and the same model in training mode does move: encoding depends on training, not on eval traffic
    m.train(); m(smooth_batch(seed=30) * 4 + 2)
    assert not torch.equal(m.quantizer.cluster_size, torch.zeros(16))

def test_kmeans_is_a_lloyd_fixed_point_with_plain_means():
    torch.manual_seed(0)
    x = torch.randn(200, 3)
    c, counts = kmeans(x, 5, iters=50)
    a = sq_dists(x, c).argmin(-1)
    assert counts.sum() == 200 and torch.equal(counts, torch.bincount(a, minlength=5))
    for k in range(5):  # each centroid is the plain mean of its members (no cluster-size scaling)
        torch.testing.assert_close(c[k], x[a == k].mean(0), atol=1e-5, rtol=1e-5)

def test_first_training_batch_runs_kmeans_init():
    torch.manual_seed(0)
    q = Quantizer(VQConfig(code_dim=4, num_codes=3, kmeans_iters=20, affine=False, dead_threshold=0))
    centers = torch.tensor([[5., 0, 0, 0], [0, 5., 0, 0], [0, 0, 5., 0]])
    z = (centers[torch.arange(90) % 3] + 0.01 * torch.randn(90, 4)).reshape(3, 30, 4)
    assert not q.initted
    q.train()(z)
    assert bool(q.initted)
    d = sq_dists(centers, q.embed).min(-1).values
    assert d.max() < 1e-2, q.embed
    _, _, _, st = q(z)
    assert st["usage"] == 1.0 and abs(st["perplexity"] - 3) < 1e-3

def test_kmeans_off_and_eval_mode_do_not_init():
    q = Quantizer(VQConfig(code_dim=4, num_codes=8, kmeans_init=False)).eval()
    e = q.embed.clone(); q(torch.randn(2, 5, 4))
    assert not q.initted and torch.equal(q.embed, e)

@pytest.mark.parametrize("affine,codebook", [(False, "ema"), (True, "ema"), (True, "grad")])
def test_dead_codes_are_replaced_by_recent_encoder_outputs(affine, codebook):
    torch.manual_seed(0)
    q = Quantizer(VQConfig(code_dim=4, num_codes=16, kmeans_iters=5, affine=affine, codebook=codebook, dead_threshold=0.5)).train()
    q(torch.randn(4, 16, 4))
    with torch.no_grad(): q.embed[:6] = 1e3; q.cluster_size[:6] = 0.0
    z = torch.randn(4, 16, 4)
    _, _, _, st = q(z)
    assert st["dead"] >= 6 and st["replaced"] >= 6
    cb = q.codebook()[:6]  # the lookup entries of the replaced codes sit exactly on batch vectors
    assert sq_dists(cb.detach(), z.reshape(-1, 4)).min(-1).values.max() < 1e-4
    assert (q.cluster_size[:6] >= 0.5).all()

def test_no_replacement_when_threshold_is_zero():
    torch.manual_seed(0)
    q = Quantizer(VQConfig(code_dim=4, num_codes=16, kmeans_iters=5, dead_threshold=0, codebook="grad", affine=False)).train()
    q(torch.randn(4, 16, 4))
    with torch.no_grad(): q.embed[:6] = 1e3
    _, _, _, st = q(torch.randn(4, 16, 4))
    assert st["replaced"] == 0 and (q.embed[:6] == 1e3).all()

def test_alternate_updates_encoder_and_codebook_on_alternate_steps():
    torch.manual_seed(0)
    m = VQVAE(small(codebook="grad", alternate=True)).train()
    x = smooth_batch()
    grads = []
    for _ in range(2):
        m.zero_grad(); m(x).loss.backward()
        enc = sum(p.grad.abs().sum() for p in m.encoder.parameters() if p.grad is not None)
        cb = m.quantizer.embed.grad
        grads.append((float(enc), 0.0 if cb is None else float(cb.abs().sum())))
    (e0, c0), (e1, c1) = grads
    assert e0 > 0 and c0 == 0     # step 0: encoder step, codebook held
    assert e1 == 0 and c1 > 0     # step 1: codebook step, encoder held

def test_grad_codebook_gets_sync_gradient_from_reconstruction():
    torch.manual_seed(0)
    m = VQVAE(small(codebook="grad", sync_nu=0.5, affine=False)).train()
    out = m(smooth_batch())
    g = torch.autograd.grad(out.stats and torch.nn.functional.smooth_l1_loss(out.recon, smooth_batch()), m.quantizer.embed)[0]
    assert g.abs().sum() > 0
    m2 = VQVAE(small(codebook="grad", sync_nu=0.0, affine=False)).train()
    out2 = m2(smooth_batch())
    g2 = torch.autograd.grad(torch.nn.functional.smooth_l1_loss(out2.recon, smooth_batch()), m2.quantizer.embed, allow_unused=True)[0]
    assert g2 is None or g2.abs().sum() == 0

def test_shapes_and_roundtrip_of_codes():
    m = VQVAE(vq_config("tiny", "body")).eval()
    x = torch.randn(2, 40, 135)
    c = m.encode(x)
    assert c.shape == (2, 10) and c.dtype == torch.long and (c >= 0).all() and (c < 128).all()
    assert m.decode(c).shape == (2, 40, 135)

def test_codebook_stats():
    st = codebook_stats(torch.tensor([0, 1, 2, 3]), 8)
    assert st["usage"] == 0.5 and abs(st["perplexity"] - 4) < 1e-5
    st = codebook_stats(torch.zeros(10, dtype=torch.long), 8)
    assert st["usage"] == 1 / 8 and abs(st["perplexity"] - 1) < 1e-6

@pytest.mark.parametrize("x,msg", [(torch.randn(2, 15, 12), "multiple of 4"), (torch.randn(2, 16, 11), "12 features"),
                                    (torch.randn(16, 12), "3 dimensions"), (torch.full((1, 8, 12), float("nan")), "NaN")])
def test_bad_input_is_rejected_with_a_clear_message(x, msg):
    m = VQVAE(small())
    with pytest.raises(ValueError, match=msg): m(x)
    with pytest.raises(ValueError, match=msg): m.encode(x)

def test_bad_codes_and_configs():
    m = VQVAE(small())
    with pytest.raises(ValueError, match="codes must be integers"): m.decode(torch.tensor([[0, 16]]))
    with pytest.raises(ValueError, match="codes must be integers"): m.decode(torch.zeros(1, 2))
    with pytest.raises(ValueError, match="codebook must be"): small(codebook="sgd")
    with pytest.raises(ValueError, match="width"): small(width=0)
    with pytest.raises(ValueError, match="part must be"): vq_config("tiny", "torso")

# ---- whole-body tokenizer ----
import numpy as np
from dms.vqvae import WholeBodyTokenizer, PartNormalizer, tokenizer_config
from dms.data import split_names, window_batches, clip_features
from dms.tokenizer_training import reconstruction_metrics

def _features(t=40, seed=0):
    rng = np.random.default_rng(seed)
    f = rng.normal(size=(t, 317)).astype(np.float32); f[:, -4:] = rng.integers(0, 2, (t, 4))
    return f

def _tokenizer(**kw):
    torch.manual_seed(0)
    pn = PartNormalizer.fit([_features(60, 1), _features(60, 2)])
    cfg = tokenizer_config("tiny", width=16, depth=1, num_codes=32, kmeans_iters=3, **kw)
    return WholeBodyTokenizer.from_config(cfg, pn)

def test_tokenizer_encode_decode_shapes_padding_and_zero_root_xz():
    tok = _tokenizer()
    tok.training_step(torch.from_numpy(np.stack([_features(16, 3), _features(16, 4)])))
    tok.eval()
    x = torch.from_numpy(_features(13, 5))[None]
    c = tok.encode(x)
    assert c.shape == (1, 4, 3) and c.dtype == torch.long and int(c.max()) < 32
    y = tok.decode(c)
    assert y.shape == (1, 16, 317) and torch.all(y[..., 1:3] == 0)
    assert torch.equal(tok.encode(torch.cat([x, x[:, -1:].expand(-1, 3, -1)], 1)), c)  # padding = repeat the last frame

def test_tokenizer_eval_is_deterministic_after_other_traffic():
    tok = _tokenizer()
    tok.training_step(torch.from_numpy(np.stack([_features(32, 3)])))
    tok.eval()
    x = torch.from_numpy(_features(24, 6))[None]
    a = tok.encode(x)
    for s in range(3):
        tok.encode(torch.from_numpy(_features(24, 10 + s))[None] * 3)
        with torch.no_grad(): tok.training_step(torch.from_numpy(_features(24, 20 + s))[None] * 5)  # eval-mode forward
    assert torch.equal(tok.encode(x), a)

def test_tokenizer_save_load_roundtrip_and_corruption(tmp_path):
    tok = _tokenizer(affine=False)
    tok.training_step(torch.from_numpy(np.stack([_features(32, 3)])))
    tok.eval(); x = torch.from_numpy(_features(20, 7))[None]
    tok.save(tmp_path / "tok")
    tok2 = WholeBodyTokenizer.load(tmp_path / "tok")
    assert torch.equal(tok2.encode(x), tok.encode(x)) and tok2.config == tok.config
    assert (tmp_path / "tok" / "normalizer_left_hand.npz").is_file()
    p = tmp_path / "tok" / "model.safetensors"; b = bytearray(p.read_bytes()); b[-1] ^= 1; p.write_bytes(bytes(b))
    with pytest.raises(ValueError, match="sha256|corrupt"): WholeBodyTokenizer.load(tmp_path / "tok")
    with pytest.raises(FileNotFoundError): WholeBodyTokenizer.load(tmp_path / "nothing")

def test_tokenizer_bad_input():
    tok = _tokenizer().eval()
    with pytest.raises(ValueError, match="317"): tok.encode(torch.zeros(1, 8, 316))
    with pytest.raises(ValueError, match="at least one frame"): tok.encode(torch.zeros(1, 0, 317))
    with pytest.raises(ValueError, match=r"\(b, n, 3\)"): tok.decode(torch.zeros(1, 2, 2, dtype=torch.long))
    with pytest.raises(ValueError, match="PartNormalizer"): WholeBodyTokenizer(tok.body, tok.left_hand, tok.right_hand, None)

def test_part_normalizer_round_trip_and_hands_use_their_own_scale():
    f = [_features(50, 1)]
    f[0][:, 4:157] *= 10  # body-scale ric positions
    pn = PartNormalizer.fit(f)
    parts = pn.normalize(f[0])
    np.testing.assert_allclose(pn.denormalize(parts), f[0], atol=1e-3)
    for p in parts: assert 0.3 < float(np.abs(parts[p][:, :-4] if p == "body" else parts[p]).std()) < 3

def test_split_names_keeps_mirrors_together_and_is_seeded():
    names = [f"c{i}" for i in range(20)] + [f"c{i}~mirror" for i in range(20)]
    tr, va = split_names(names, 0.2, seed=3)
    base = lambda idx: {names[i].split("~")[0] for i in idx}
    assert base(tr).isdisjoint(base(va)) and len(base(va)) == 4 and len(va) == 8
    assert split_names(names, 0.2, seed=3) == (tr, va) and split_names(names, 0.2, seed=4) != (tr, va)

def test_window_batches_errors_and_bounds():
    with pytest.raises(ValueError, match="window=50"): window_batches([np.zeros((10, 317), np.float32)], 50, 2)
    f = [np.arange(60 * 317, dtype=np.float32).reshape(60, 317)]
    for b in window_batches(f, 20, 3, batches_per_epoch=5)(0):
        assert b.shape == (3, 20, 317)
        assert torch.all(b[:, 1:, 0] - b[:, :-1, 0] == 317)  # contiguous windows of one clip
    with pytest.raises(ValueError, match="dataset item 0"): clip_features([np.zeros((5, 10))])

def test_reconstruction_metrics_perfect_tokenizer_has_zero_error():
    tok = _tokenizer().eval()
    class Identity(torch.nn.Module): pass
    f = _features(48, 9)
    f[:, 4:] *= 0.05  # keep recovered positions tame
    tok.encode = lambda x: torch.zeros(x.shape[0], x.shape[1] // 4, 3, dtype=torch.long)
    store = {}
    tok.decode = lambda c: store["x"]
    def enc(x): store["x"] = x.clone(); store["x"][..., 1:3] = 0; return torch.zeros(x.shape[0], x.shape[1] // 4, 3, dtype=torch.long)
    tok.encode = enc
    m = reconstruction_metrics(tok, [f], window=24)
    assert m["mpjpe_body_mm"] < 1e-3 and m["mpjpe_hands_mm"] < 1e-3 and m["body_usage"] == 1 / 32

# ---- codebook: EMA + affine agree, dead codes relative to the batch (issue 15) ----
def _clustered(g, centers, n, noise=0.3):
    return centers[torch.randint(len(centers), (n,), generator=g)] + noise * torch.randn(n, centers.shape[1], generator=g)

@pytest.mark.parametrize("kind,d,k", [("gauss", 16, 32), ("clustered", 16, 64)])
@pytest.mark.parametrize("dead_threshold", [0.0, 0.1])
def test_ema_with_affine_quantizes_fixed_latents_near_the_kmeans_optimum(kind, d, k, dead_threshold):
    g = torch.Generator().manual_seed(0)
    z = torch.randn(512, d, generator=g) * 2 + 1 if kind == "gauss" else _clustered(g, torch.randn(2 * k, d, generator=g) * 3, 512, 0.5)
    torch.manual_seed(1); c, _ = kmeans(z, k, 300)
    best = float(sq_dists(z, c).min(-1).values.mean())  # k-means optimum (a long Lloyd run)
    torch.manual_seed(0)
    q = Quantizer(VQConfig(code_dim=d, num_codes=k, kmeans_iters=50, affine=True, dead_threshold=dead_threshold)).train()
    for _ in range(60): q(z[None])  # the same latents every step: EMA + affine must settle on cluster means
    q.eval()
    mse = float(((q.codebook()[q.lookup(z)] - z) ** 2).sum(-1).mean())
    assert mse <= 1.02 * best, (mse, best)   # before the fix: 44.9 vs 40.2 (gauss), 39.3 vs 37.5 (clustered)

def test_ema_step_puts_lookup_entries_on_cluster_means_with_affine():
    torch.manual_seed(0)
    q = Quantizer(VQConfig(code_dim=6, num_codes=8, kmeans_iters=5, ema_decay=0.0, dead_threshold=0, affine=True)).train()
    z = torch.randn(2, 40, 6) * 3 - 2
    q(z)
    _, codes, _, _ = q(z * 0.5 + 1)  # the encoder statistics move between the steps
    flat, codes, cb = (z * 0.5 + 1).reshape(-1, 6), codes.reshape(-1), q.codebook()
    for k in codes.unique(): torch.testing.assert_close(cb[k], flat[codes == k].mean(0), atol=1e-4, rtol=1e-4)

@pytest.mark.parametrize("preset", ["tiny", "paper"])
def test_dead_code_churn_is_small_after_warmup_but_dead_codes_are_reset(preset):
    torch.manual_seed(0)
    cfg = vq_config(preset, "body")
    q = Quantizer(cfg).train()
    g = torch.Generator().manual_seed(0)
    centers = torch.randn(cfg.num_codes, cfg.code_dim, generator=g)
    frac = []
    for _ in range(60):  # 512 latents per batch: the default 32 windows x 64 frames / 4
        _, _, _, st = q(_clustered(g, centers, 512)[None]); frac.append(st["replaced"] / cfg.num_codes)
    assert st.get("reset_frac") == frac[-1]   # logged
    late = frac[30:]
    assert sum(late) / len(late) < 0.05 and max(late) < 0.05, late   # before: 503-512 of 512 codes per step (paper)
    with torch.no_grad(): q.embed[:10] = 1e3; q.cluster_size[:10] = 0.0   # 10 truly dead codes
    _, _, _, st = q(_clustered(g, centers, 512)[None])
    assert st["replaced"] >= 10 and q.codebook()[:10].abs().max() < 100

def test_presets_share_one_vocabulary_and_base_is_explained():
    from dms.vqvae import PRESETS, PART_DIMS
    from dms.representation import FeatureLayout
    assert PRESETS == ("tiny", "small", "paper", "large")
    for p in PRESETS: assert tokenizer_config(p).body.width == vq_config(p, "body").width
    assert PART_DIMS["left_hand"] == FeatureLayout("smplx52", "gpvc", part="left_hand").dim
    with pytest.raises(ValueError, match=r"one of \('tiny', 'small', 'paper', 'large'\).*base model is 'paper'"): tokenizer_config("base")
    with pytest.raises(ValueError, match="preset must be one of"): vq_config("huge")

def test_clip_features_reads_loader_records():
    from types import SimpleNamespace
    from dms.loaders import Record
    from dms.representation import motion_features
    from dms.procedural import procedural_clip
    pos = procedural_clip("walk", seed=0, seconds=1.0).positions
    f = _features(len(pos), 2)
    feats, names = clip_features([Record("feat", ["a"], 30.0, positions=pos, features=f),
                                  Record("h3d", ["c"], 30.0, positions=pos, features=np.zeros((len(pos), 263), np.float32))])
    assert names == ["feat", "h3d"]
    np.testing.assert_array_equal(feats[0], f)                   # features in the tokenizer's layout are used as they are
    np.testing.assert_allclose(feats[1], motion_features(pos))   # features of another layout: positions instead
    old_style = SimpleNamespace(name="old", features=None, positions=pos)   # a record whose features is None
    np.testing.assert_allclose(clip_features([old_style])[0][0], motion_features(pos))
    with pytest.raises(ValueError, match=r"'h3d'\) has features of shape \(9, 263\) and no positions"):
        clip_features([SimpleNamespace(name="h3d", features=np.zeros((9, 263), np.float32), positions=None)])
    with pytest.raises(ValueError, match="has no features and no positions"): clip_features([SimpleNamespace(name="e", features=None, positions=None)])
    with pytest.raises(ValueError, match="on skeleton 't2m22'"):
        clip_features([SimpleNamespace(name="b", features=None, positions=np.zeros((5, 22, 3)), skeleton="t2m22")])

"Integration, bad-input and property tests for dms.generator and dms.generator_training (issue 6)."
import math
import numpy as np
from dataclasses import replace
import pytest
import torch
from hypothesis import given, settings, strategies as st
from dms.generator import (GeneratorConfig, MotionGenerator, generator_config, mlm_loss, cosine_mask, binary_auc,
                           save_generator, load_generator, CrossAttention)
from dms.generator_training import TokenClips, TokenWindows, collate_tokens, evaluate_generator, train_generator
from dms.windows import WindowDataset

torch.set_num_threads(1)
CFG = GeneratorConfig.tiny(codebook_sizes=(16, 16, 16), text_dim=8, audio_dim=4, dropout=0.0)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return MotionGenerator(CFG).eval()


def _inputs(b=2, n=8, m=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randint(0, 16, (b, n, 3), generator=g), torch.randn(b, m, 8, generator=g),
            torch.ones(b, m, dtype=torch.bool), torch.randn(b, 4 * n, 4, generator=g))


@pytest.mark.parametrize("combo", ["none", "text", "audio", "both", "per_stream_text", "per_stream_audio", "per_stream_both"])
def test_shapes_for_every_conditioning(model, combo):
    toks, txt, tm, aud = _inputs()
    kw = dict(none={}, text=dict(text=txt, text_mask=tm), audio=dict(audio=aud),
              both=dict(text=txt, text_mask=tm, audio=aud),
              per_stream_text=dict(text=torch.randn(2, 3, 5, 8), text_mask=torch.ones(2, 3, 5, dtype=torch.bool)),
              per_stream_audio=dict(audio=torch.randn(2, 3, 32, 4)),
              per_stream_both=dict(text=torch.randn(2, 3, 5, 8), audio=torch.randn(2, 3, 32, 4)))[combo]
    with torch.no_grad(): logits, critic = model(toks, **kw)
    assert logits.shape == (2, 8, 3, 16) and critic.shape == (2, 8, 3)
    assert torch.isfinite(logits).all() and torch.isfinite(critic).all()


def test_per_stream_text_reaches_only_its_stream(model):
    "Changing the hands' text changes hand logits; with identical per-stream text it equals the shared-text call."
    toks, txt, tm, _ = _inputs()
    per = txt[:, None].repeat(1, 3, 1, 1)
    with torch.no_grad():
        shared = model(toks, text=txt, text_mask=tm)[0]
        same = model(toks, text=per, text_mask=tm)[0]
        per2 = per.clone(); per2[:, 1] = torch.randn_like(per2[:, 1])
        diff = model(toks, text=per2, text_mask=tm)[0]
    torch.testing.assert_close(shared, same, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(diff, shared, atol=1e-4)


def test_textbatch_like_object_is_accepted(model):
    toks, txt, tm, _ = _inputs()
    class TB: tokens, mask = txt, tm
    with torch.no_grad(): torch.testing.assert_close(model(toks, text=TB())[0], model(toks, text=txt, text_mask=tm)[0])


def test_text_padding_is_ignored(model):
    toks, txt, tm, _ = _inputs()
    padded = torch.cat([txt, torch.randn(2, 3, 8)], 1); pm = torch.cat([tm, torch.zeros(2, 3, dtype=torch.bool)], 1)
    with torch.no_grad(): torch.testing.assert_close(model(toks, text=padded, text_mask=pm)[0], model(toks, text=txt, text_mask=tm)[0], atol=1e-5, rtol=1e-5)


def test_masked_positions_only_contribute_to_loss():
    "Targets at unmasked positions can change without changing the MLM loss (inputs fixed via the same seed)."
    torch.manual_seed(1)
    m = MotionGenerator(replace(CFG, critic_weight=0.0)).eval()
    toks, txt, tm, aud = _inputs(seed=3)
    g = lambda: torch.Generator().manual_seed(7)
    masked = cosine_mask(torch.ones(2, 8, dtype=torch.bool), 3, CFG.tau_per_stream, g())
    # same masking draw inside mlm_loss: the generator's first draws produce `masked`
    base = mlm_loss(m, toks, text=txt, text_mask=tm, audio=aud, generator=g())["mlm"]
    # the model's input at masked positions is [MASK], so we can only change targets where masked is True:
    changed = torch.where(masked, (toks + 5) % 16, toks)
    assert mlm_loss(m, changed, text=txt, text_mask=tm, audio=aud, generator=g())["mlm"] != pytest.approx(base)
    # a direct check that unmasked targets are ignored
    inp = torch.where(masked, CFG.mask_id, toks)
    with torch.no_grad():
        logits, _ = m(inp, text=txt, text_mask=tm)
    ce = lambda tgt: torch.nn.functional.cross_entropy(logits[masked], tgt[masked])
    assert ce(torch.where(masked, toks, (toks + 3) % 16)) == pytest.approx(float(ce(toks)))


def test_cfg_dropout_active_in_train_inactive_in_eval():
    "With text_drop = audio_drop = 1, train() ignores the conditions; eval() never drops them."
    torch.manual_seed(2)
    m = MotionGenerator(replace(CFG, text_drop=1.0, audio_drop=1.0, both_drop=0.0))
    toks, txt, tm, aud = _inputs()
    with torch.no_grad():
        m.train(); a = m(toks, text=txt, text_mask=tm, audio=aud)[0]; b = m(toks)[0]
        torch.testing.assert_close(a, b)
        m.eval(); c = m(toks, text=txt, text_mask=tm, audio=aud)[0]; d = m(toks)[0]
    assert not torch.allclose(c, d, atol=1e-5)
    # mlm_loss too: in train() the loss does not depend on the text, in eval() it does
    g = lambda: torch.Generator().manual_seed(0)
    m.train(); l1 = mlm_loss(m, toks, text=txt, text_mask=tm, generator=g())["mlm"]; l2 = mlm_loss(m, toks, text=txt * 3, text_mask=tm, generator=g())["mlm"]
    assert l1 == pytest.approx(l2)
    m.eval(); l3 = mlm_loss(m, toks, text=txt, text_mask=tm, generator=g())["mlm"]; l4 = mlm_loss(m, toks, text=txt * 3, text_mask=tm, generator=g())["mlm"]
    assert l3 != pytest.approx(l4)


def test_drop_rates_match_config():
    from dms.generator import _draw_drops
    c = replace(CFG, text_drop=0.3, audio_drop=0.2, both_drop=0.1)
    dt, da = _draw_drops(c, 40000, "cpu", torch.Generator().manual_seed(0))
    assert float(dt.float().mean()) == pytest.approx(0.3 + 0.1 - 0.03, abs=0.01)
    assert float((dt & da).float().mean()) == pytest.approx(0.1 + 0.9 * 0.3 * 0.2, abs=0.01)


def test_gradient_reaches_every_block_and_parameter():
    torch.manual_seed(3)
    m = MotionGenerator(replace(CFG, text_drop=0.0, audio_drop=0.0, both_drop=0.0)).train()
    toks, txt, tm, aud = _inputs(b=4, n=10)
    for _ in range(2):   # a second step so zero-initialised heads (critic, FiLM) have passed gradient on
        m.zero_grad(); mlm_loss(m, toks, text=txt[:2].repeat(2, 1, 1), text_mask=tm[:2].repeat(2, 1), audio=aud, generator=torch.Generator().manual_seed(0))["loss"].backward()
        with torch.no_grad():
            for p in m.parameters():
                if p.grad is not None: p -= 1e-2 * p.grad
    no_grad = [n for n, p in m.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert no_grad == ["null_audio"], no_grad      # used only when audio is dropped, which this batch never is
    m.zero_grad(); mlm_loss(m, toks, drop_audio=True, generator=torch.Generator().manual_seed(0))["loss"].backward()
    assert m.null_audio.grad.abs().sum() > 0


def test_critic_label_is_token_correctness():
    "The critic's target is 'equals ground truth': a model that copies its input perfectly gets sample_real near 1."
    torch.manual_seed(4)
    m = MotionGenerator(CFG).eval()
    toks, *_ = _inputs()
    out = mlm_loss(m, toks, generator=torch.Generator().manual_seed(0))
    assert 0.0 <= out["sample_real"] <= 0.5        # random model: sampled tokens are mostly wrong
    assert 0.0 <= out["critic_acc"] <= 1.0


@pytest.mark.parametrize("name,target", [("paper", 45e6), ("large", 125e6)])
def test_param_counts(name, target):
    with torch.device("meta"): n = MotionGenerator(generator_config(name)).num_params()
    print(f"{name}: {n / 1e6:.1f}M parameters")
    assert abs(n - target) / target < 0.10


def test_preset_vocabulary():
    "One vocabulary: tiny < small < paper < large; 'base' is an alias of 'paper'; the constructors match."
    from dms.generator import GENERATOR_PRESETS
    assert list(GENERATOR_PRESETS) == ["tiny", "small", "paper", "large"]
    assert generator_config("base") == generator_config("paper") == GeneratorConfig.paper() == GeneratorConfig.base()
    with torch.device("meta"):
        sizes = [MotionGenerator(generator_config(p)).num_params() for p in GENERATOR_PRESETS]
    assert sizes == sorted(sizes) and len(set(sizes)) == 4
    assert GeneratorConfig.small(text_dim=8) == generator_config("small", text_dim=8)


def test_padding_does_not_leak(model):
    toks, txt, tm, aud = _inputs(b=1, n=6)
    padded = torch.cat([toks, torch.full((1, 3, 3), CFG.pad_id)], 1)
    with torch.no_grad():
        a = model(toks, text=txt[:1], text_mask=tm[:1])[0]
        b = model(padded, text=txt[:1], text_mask=tm[:1], pad_mask=torch.tensor([[True] * 6 + [False] * 3]))[0]
    torch.testing.assert_close(b[:, :6], a, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("bad,msg", [
    (dict(tokens=torch.zeros(2, 8, dtype=torch.long)), "tokens must have 3 dimensions"),
    (dict(text=torch.randn(3, 5, 8)), "text must be"),
    (dict(text=torch.randn(2, 5, 7)), "text must be"),
    (dict(audio=torch.randn(2, 32, 3)), "audio must be"),
    (dict(drop_text=torch.ones(3, dtype=torch.bool)), "drop_text must be"),
])
def test_bad_inputs(model, bad, msg):
    toks, *_ = _inputs()
    kw = dict(bad); t = kw.pop("tokens", toks)
    with pytest.raises(ValueError, match=msg): model(t, **kw)


def test_bad_config():
    with pytest.raises(ValueError, match="divisible"): GeneratorConfig(dim=30, heads=4)
    with pytest.raises(ValueError, match="codebook_sizes"): GeneratorConfig(codebook_sizes=(1, 16, 16))
    with pytest.raises(ValueError, match="config must be one of"): generator_config("xl")


@settings(max_examples=30, deadline=None)
@given(b=st.integers(1, 4), n=st.integers(1, 40), k=st.integers(1, 3), tau=st.floats(0, 1), seed=st.integers(0, 1000))
def test_cosine_mask_counts(b, n, k, tau, seed):
    lengths = torch.randint(1, n + 1, (b,), generator=torch.Generator().manual_seed(seed))
    valid = torch.arange(n)[None] < lengths[:, None]
    mk = cosine_mask(valid, k, tau, torch.Generator().manual_seed(seed))
    counts = mk.sum(1)                                          # (b, k)
    assert (counts >= 1).all() and (counts <= lengths[:, None]).all()
    assert not (mk & ~valid[..., None]).any()


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 60), seed=st.integers(0, 10**6))
def test_auc_matches_pairwise_definition(n, seed):
    g = torch.Generator().manual_seed(seed)
    s = torch.randint(0, 5, (n,), generator=g).float(); y = torch.randint(0, 2, (n,), generator=g).bool()
    pos, neg = s[y], s[~y]
    if len(pos) == 0 or len(neg) == 0: assert math.isnan(binary_auc(s, y)); return
    ref = ((pos[:, None] > neg[None]).float() + 0.5 * (pos[:, None] == neg[None]).float()).mean()
    assert binary_auc(s, y) == pytest.approx(float(ref))


def test_save_load_roundtrip(tmp_path, model):
    save_generator(model, tmp_path / "g")
    m2 = load_generator(tmp_path / "g")
    toks, txt, tm, aud = _inputs()
    with torch.no_grad(): torch.testing.assert_close(m2(toks, text=txt, text_mask=tm, audio=aud)[0], model(toks, text=txt, text_mask=tm, audio=aud)[0])
    with pytest.raises(FileNotFoundError, match="config.json"): load_generator(tmp_path / "missing")


def _windows(num, seed=0):
    g = torch.Generator().manual_seed(seed)
    items = []
    for i in range(num):
        n = int(torch.randint(6, 12, (1,), generator=g))
        # learnable structure: the left hand copies the body, the right hand is body + 1
        body = torch.randint(0, 16, (n,), generator=g)
        items.append(dict(tokens=torch.stack([body, body, (body + 1) % 16], -1), text=torch.randn(3, 8, generator=g),
                          text_mask=torch.ones(3, dtype=torch.bool), audio=None if i % 2 else torch.randn(4 * n, 4, generator=g), group=i))
    return _token_dataset(items)


def _token_dataset(items, text_dim=8, audio_dim=4):
    "One token window per item dict: a `WindowDataset` over `TokenClips`, the one window dataset."
    src = TokenClips([it["tokens"] for it in items], (16, 16, 16), groups=[it["group"] for it in items],
                     captions=[[] if it.get("text") is None else [(it["text"], it["text_mask"])] for it in items],
                     audio=[it.get("audio") for it in items], audio_valid=[it.get("audio_mask") for it in items],
                     text_dim=text_dim, audio_dim=audio_dim)
    return WindowDataset(src, length=max(len(it["tokens"]) for it in items), min_len=1, draw_text=False)


def test_train_generator_learns_structure(tmp_path):
    "A short run on data with cross-stream structure beats chance clearly on held-out windows."
    train, held = _windows(64), _windows(16, seed=1)
    res = train_generator(train, "tiny", out_dir=tmp_path, steps=60, batch_size=8, eval_dataset=held, progress=False,
                          lr=3e-3, warmup=10, dropout=0.0)
    assert res["heldout"]["acc"] > 2.0 / 16, res["heldout"]      # chance is 1/16
    assert (tmp_path / "metrics.json").exists() and (tmp_path / "model.safetensors").exists()


def test_collate_rejects_bad_items():
    with pytest.raises(ValueError, match="tokens must be"): TokenClips([torch.zeros(5, 2, dtype=torch.long)], (16, 16, 16))
    with pytest.raises(ValueError, match="at least one"): TokenClips([], (16, 16, 16))
    with pytest.raises(ValueError, match="WindowDataset of token windows"):        # a window dataset of features is not one
        train_generator(WindowDataset(_Frames(), length=4), "tiny", steps=1, progress=False)


class _Frames:   # a featurized source: frame windows, not token windows
    fps, dim, audio_dim = 30.0, 3, 1
    def __len__(self): return 1
    def frames(self, i): return 8
    def features(self, i): return np.zeros((8, 3), np.float32)
    def audio(self, i): return np.zeros((8, 1), np.float32), False
    def name(self, i): return "c"
    def captions(self, i): return ["x"]
    def words(self, i): return []


def test_token_windows_alias_is_the_window_dataset(tmp_path):
    "The deprecated `TokenWindows(items)` warns, is a `WindowDataset`, and trains exactly as the one dataset does."
    items = [dict(tokens=torch.randint(0, 16, (int(n), 3), generator=torch.Generator().manual_seed(n)), text=torch.randn(2, 8),
                  text_mask=torch.ones(2, dtype=torch.bool), audio=torch.randn(4 * int(n), 4), group=n % 3) for n in range(6, 14)]
    with pytest.warns(DeprecationWarning, match="goes in 0.3"): old = TokenWindows(items, (16, 16, 16), text_dim=8, audio_dim=4)
    new = _token_dataset(items)
    assert isinstance(old, WindowDataset) and len(old) == len(new) == len(items)
    for k in range(len(items)):
        for key in ("tokens", "text", "audio"): assert torch.equal(old.draw(k, 2, 1)[key], new.draw(k, 2, 1)[key])
    a, b = (train_generator(d, "tiny", steps=3, batch_size=4, progress=False).history for d in (old, new))
    assert [r.get("loss") for r in a] == [r.get("loss") for r in b]


# --- the audio path (issue 15 item 3) ---

def test_padding_does_not_leak_with_audio(model):
    "Batch padding (tokens and the audio frames under them, whatever they hold) does not change the valid logits."
    toks, txt, tm, _ = _inputs(b=1, n=6)
    aud = torch.randn(1, 4 * 9, 4, generator=torch.Generator().manual_seed(5)) * 3
    padded = torch.cat([toks, torch.full((1, 3, 3), CFG.pad_id)], 1)
    with torch.no_grad():
        a = model(toks, text=txt[:1], text_mask=tm[:1], audio=aud[:, :24])[0]
        b = model(padded, text=txt[:1], text_mask=tm[:1], audio=aud, pad_mask=torch.tensor([[True] * 6 + [False] * 3]))[0]
    torch.testing.assert_close(b[:, :6], a, atol=1e-4, rtol=1e-4)


def test_audio_is_cut_not_stretched(model):
    "Audio longer than 4n frames is cut to its first 4n frames; shorter audio is padded as missing, not resampled."
    toks, *_ = _inputs(b=1, n=6)
    aud = torch.randn(1, 40, 4, generator=torch.Generator().manual_seed(6))
    with torch.no_grad():
        exact = model(toks, audio=aud[:, :24])[0]
        torch.testing.assert_close(model(toks, audio=aud)[0], exact)                 # 40 frames for 6 tokens: cut
        short = model(toks, audio=aud[:, :16])[0]                                    # 16 frames: tokens 4-5 have none
        missing = torch.cat([aud[:, :16], torch.full((1, 8, 4), float("nan"))], 1)
        torch.testing.assert_close(short, model(toks, audio=missing)[0])
        assert not torch.allclose(short, exact, atol=1e-4)


def test_missing_audio_is_the_null_embedding(model):
    "Frames marked missing (audio_mask False or NaN) give tokens the learned null audio, like dropped audio."
    toks, *_ = _inputs(b=2, n=6)
    aud = torch.randn(2, 24, 4, generator=torch.Generator().manual_seed(7))
    with torch.no_grad():
        none = model.condition(6, 2, audio=aud, drop_audio=True).audio
        masked = model.condition(6, 2, audio=aud, audio_mask=torch.zeros(2, 24, dtype=torch.bool)).audio
        nan = model.condition(6, 2, audio=torch.full_like(aud, float("nan"))).audio
        torch.testing.assert_close(masked, none); torch.testing.assert_close(nan, none)
        mk = torch.arange(24)[None].expand(2, 24) < 16                              # the track ends after 16 frames
        part = model.condition(6, 2, audio=aud, audio_mask=mk).audio                 # (b, k, n, d)
        torch.testing.assert_close(part[:, :, 4:], none[:, :, 4:])                   # tokens 4, 5: no audio -> null
        full = model.condition(6, 2, audio=aud).audio
        torch.testing.assert_close(part[:, :, :3], model.condition(4, 2, audio=aud[:, :16]).audio[:, :, :3])
        assert not torch.allclose(full[:, :, 4:], none[:, :, 4:])
        with pytest.raises(ValueError, match="audio_mask must be"): model.condition(6, 2, audio=aud, audio_mask=mk[:, :20])


def test_one_track_is_encoded_once_per_sample(model):
    "Audio per sample feeds the audio TCN b rows, not b * K copies of the same frames; a track per stream still takes b * K."
    aud = torch.randn(2, 24, 4, generator=torch.Generator().manual_seed(9))
    rows = []
    hook = model.audio_tcn.register_forward_hook(lambda m, args, out: rows.append(args[0].shape[0]))
    try:
        with torch.no_grad():
            shared = model.condition(6, 2, audio=aud).audio                                           # (b, k, n, d)
            streams = model.condition(6, 2, audio=aud[:, None].expand(2, 3, 24, 4).clone()).audio   # the same track per stream
            masked = model.condition(6, 2, audio=aud, audio_mask=torch.arange(24)[None].expand(2, 24) < 16).audio
    finally: hook.remove()
    assert rows == [2, 6, 2]
    torch.testing.assert_close(shared, streams, atol=1e-5, rtol=1e-5)
    assert torch.equal(shared[:, 0], shared[:, 2]) and not torch.equal(shared[0], shared[1])
    assert not torch.allclose(masked[:, :, 4:], shared[:, :, 4:])


def test_audio_stats_normalize_and_travel_with_the_model(tmp_path):
    torch.manual_seed(8)
    m = MotionGenerator(CFG).eval()
    toks, *_ = _inputs(b=1, n=6)
    aud = torch.randn(1, 24, 4) * 50 + 100
    mean, std = torch.tensor([100.0, 100, 100, 100]), torch.tensor([50.0, 50, 50, 50])
    with torch.no_grad():
        raw = m(toks, audio=(aud - mean) / std)[0]
        m.set_audio_stats(mean, std)
        torch.testing.assert_close(m(toks, audio=aud)[0], raw, atol=1e-5, rtol=1e-5)
    save_generator(m, tmp_path / "g")
    m2 = load_generator(tmp_path / "g")
    torch.testing.assert_close(m2.audio_std, std)
    with pytest.raises(ValueError, match="audio std must be positive"): m.set_audio_stats(mean, -std)


def test_old_generator_folder_loads_with_identity_stats(tmp_path):
    "A generator saved before the audio statistics existed loads, with mean 0 and std 1."
    from dms.checkpoint import save_tensors, write_manifest, config_to_dict
    import json
    torch.manual_seed(9)
    m = MotionGenerator(CFG).eval()
    state = {k: v for k, v in m.state_dict().items() if k not in ("audio_mean", "audio_std")}
    d = tmp_path / "old"; d.mkdir()
    save_tensors(d / "model.safetensors", state)
    (d / "config.json").write_text(json.dumps(config_to_dict(CFG)))
    write_manifest(d, ["model.safetensors", "config.json"], kind="model")
    m2 = load_generator(d)
    torch.testing.assert_close(m2.audio_mean, torch.zeros(4)); torch.testing.assert_close(m2.audio_std, torch.ones(4))


def test_bundled_generator_loads_and_runs():
    from dms.core import pretrained_path
    m = load_generator(pretrained_path("generator"))
    # the bundled default was trained with audio statistics fitted on its training audio (not the identity)
    assert float(m.audio_std.min()) > 0 and not bool((m.audio_std == 1).all() and (m.audio_mean == 0).all())
    toks = torch.randint(0, m.cfg.codebook_sizes[0], (1, 8, 3))
    with torch.no_grad(): logits, _ = m(toks, audio=torch.randn(1, 32, m.cfg.audio_dim))
    assert torch.isfinite(logits).all()


# --- captions and audio statistics in training (issue 15 items 3-4) ---

class _Tok(torch.nn.Module):
    downsample, codebook_sizes = 4, (16, 16, 16)
    def encode(self, f): return f[:, ::4, :3].round().long() % 16


class _Enc:
    dim = 8
    def encode(self, texts):
        return type("TB", (), dict(tokens=torch.full((1, 2, 8), float(len(texts[0]))), mask=torch.ones(1, 2, dtype=torch.bool)))


def test_captions_drawn_afresh_each_epoch():
    "One clip, one window, four captions: over epochs the training batches pair it with all of them, reproducibly."
    import numpy as np
    from dms.generator_training import token_windows, token_batches
    caps = ["a", "bb", "ccc", "dddd"]
    data = type("D", (), dict(audio_dim=4, features=lambda s, i: None, __len__=lambda s: 1,
                              __getitem__=lambda s, i: dict(features=np.zeros((40, 9), np.float32), audio=None,
                                                            has_audio=False, captions=caps, name="clip")))()
    tw = token_windows(data, _Tok(), _Enc(), window=30)
    assert len(tw) == 1 and isinstance(tw, WindowDataset) and tw.unit == "tokens"      # the one window dataset
    seen = lambda seed: [int(bt["text"][0, 0, 0]) for e in range(12) for bt in token_batches(tw, 1, CFG.pad_id, seed=seed, epoch=e)]
    assert set(seen(0)) == {1, 2, 3, 4}
    assert seen(0) == seen(0) and seen(0) != seen(3)


def test_train_generator_fits_and_saves_audio_stats(tmp_path):
    g = torch.Generator().manual_seed(0)
    items = [dict(tokens=torch.randint(0, 16, (8, 3), generator=g), text=None, text_mask=None,
                  audio=torch.randn(32, 4, generator=g) * 90 + 40, audio_mask=torch.arange(32) < 28, group=i) for i in range(8)]
    items[0]["audio"][28:] = 1e6                      # past the track's end: must not count
    tw = _token_dataset(items)
    res = train_generator(tw, "tiny", out_dir=tmp_path, steps=2, batch_size=4, progress=False)
    m = load_generator(tmp_path)
    frames = torch.cat([it["audio"][:28] for it in items])
    torch.testing.assert_close(m.audio_mean, frames.mean(0), atol=1e-3, rtol=1e-4)
    torch.testing.assert_close(m.audio_std, frames.std(0, unbiased=False), atol=1e-3, rtol=1e-4)
    assert res["model"].audio_std.min() > 10


def test_sampling_reads_nan_frames_as_missing_audio(model):
    "The pipeline can mark the end of a track with NaN rows: sampling then equals sampling with the audio cut there."
    from dms.sampling import sample
    aud = torch.randn(1, 24, 4, generator=torch.Generator().manual_seed(10))
    tail = torch.cat([aud[:, :16], torch.full((1, 8, 4), float("nan"))], 1)
    a = sample(model, 6, audio=tail, steps=3, seed=1)
    torch.testing.assert_close(a, sample(model, 6, audio=aud[:, :16], steps=3, seed=1))
    assert ((a >= 0) & (a < 16)).all()


# ---- issue 16: `infer` (the decoding pass) gives `run`'s numbers bit for bit ----
from dms.generator import Context as _Context


@pytest.mark.parametrize("over", [dict(), dict(spatial=False), dict(codebook_sizes=(24,)), dict(text_pooled=True),
                                  dict(depth=4, film_every=2)])
def test_infer_equals_run_bit_for_bit(over):
    torch.manual_seed(3)
    cfg = GeneratorConfig.tiny(**{**dict(codebook_sizes=(32, 16, 16), text_dim=8, audio_dim=4), **over})
    m = MotionGenerator(cfg).eval()
    K, g = cfg.num_streams, torch.Generator().manual_seed(1)
    toks = torch.randint(0, 16, (2, 9, K), generator=g)
    padded = toks.clone(); padded[0, 6:] = cfg.pad_id
    masked = toks.clone(); masked[:, ::2] = cfg.mask_id
    text, audio = torch.randn(2, 5, 8, generator=g), torch.randn(2, 36, 4, generator=g)
    with torch.inference_mode():
        for net in (m, m.to(torch.bfloat16) if over == {} else m):
            ctx_c = net.condition(9, 2, text, torch.ones(2, 5, dtype=torch.bool), audio)
            ctx = _Context.cat([ctx_c, net.condition(9, 2)])
            for t, c in ((toks, ctx_c), (padded, ctx_c), (torch.cat([masked, masked]), ctx)):
                lg, cr = net.run(t, c)
                assert torch.equal(net.infer(t, c, "logits"), lg) and torch.equal(net.infer(t, c, "critic"), cr)
                both = net.infer(t, c)
                assert torch.equal(both[0], lg) and torch.equal(both[1], cr)
    with pytest.raises(ValueError, match="head must be"): m.float().infer(toks, ctx_c, "crit")
    with pytest.raises(ValueError, match="eval mode"): m.train().infer(toks, ctx_c)

"Integration, bad-input and property tests for dms.sampling (issue 7)."
import math
import pytest
import torch
from hypothesis import given, settings, strategies as st
import dms.sampling as S
from dms.generator import GeneratorConfig, MotionGenerator, CrossAttention, save_generator, load_generator
from dms.sampling import (sample, sample_long, iter_long, sample_timeline, Span, TimelineText, window_starts, slice_audio,
                          cfg_logits, filter_logits, inpaint, edit_parts, frames_to_token_mask)

torch.set_num_threads(1)
CFG = GeneratorConfig.tiny(codebook_sizes=(32, 16, 16), text_dim=8, audio_dim=4)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return MotionGenerator(CFG).eval()


@pytest.fixture
def cond():
    g = torch.Generator().manual_seed(0)
    return dict(text=torch.randn(2, 5, 8, generator=g), text_mask=torch.ones(2, 5, dtype=torch.bool), audio=torch.randn(2, 40, 4, generator=g))


def test_determinism_bit_identical(model, cond, tmp_path):
    a = sample(model, 10, steps=5, seed=3, **cond)
    b = sample(model, 10, steps=5, seed=3, **cond)
    save_generator(model, tmp_path); c = sample(load_generator(tmp_path), 10, steps=5, seed=3, **cond)   # a fresh copy too
    torch.manual_seed(123); torch.rand(10)                         # global RNG state must not matter
    d = sample(model, 10, steps=5, seed=3, **cond)
    assert torch.equal(a, b) and torch.equal(a, c) and torch.equal(a, d)
    assert not torch.equal(a, sample(model, 10, steps=5, seed=4, **cond))


def test_sample_does_not_change_training_mode(model, cond):
    model.train(); sample(model, 6, steps=2, **cond); assert model.training; model.eval()
    model.train(); model.audio_tcn.eval()                                         # a frozen part of a model in training
    seen = []
    hook = model.tok_emb.register_forward_pre_hook(lambda m, a: seen.append(m.training))
    try: sample(model, 6, steps=2, kernels="aten", **cond)                      # torch's path runs the model itself
    finally: hook.remove()
    assert seen and not any(seen)                                                 # eval mode inside
    assert model.training and not model.audio_tcn.training and model.tok_emb.training   # each module's own mode after
    model.eval()


@pytest.mark.parametrize("use_critic", [True, False])
def test_critic_and_confidence_remasking_both_run(model, cond, use_critic):
    st = {}
    out = sample(model, 12, steps=6, use_critic=use_critic, stats=st, **cond)
    assert out.shape == (2, 12, 3) and out.dtype == torch.long
    assert (out >= 0).all() and (out[..., 0] < 32).all() and (out[..., 1:] < 16).all()
    assert st["evals"] == (11 if use_critic else 6)


def test_critic_decides_remasking(model, cond, monkeypatch):
    "Each step: one guided pass for the logits, then one critic pass that computes only the critic head."
    calls = []
    orig = MotionGenerator.infer
    def infer(self, tokens, ctx, head="both", trunk=None):
        calls.append((tokens.shape[0], head))
        return orig(self, tokens, ctx, head, trunk)
    monkeypatch.setattr(MotionGenerator, "infer", infer)
    sample(model, 8, steps=4, **cond)
    # guided passes carry cond + uncond (2b = 4) in ONE forward; critic passes only the conditional batch (b = 2). Where
    # dms's kernels take the step's codes (dms::pick_codes) the guided pass stops at the features the logits head reads.
    one_call = S.resolve_kernels(S.SampleConfig(), model) == "fused" and S.pick_agrees()
    head = "features" if one_call else "logits"
    assert calls == [(4, head), (2, "critic")] * 3 + [(4, head)]


def test_text_kv_computed_once_per_sample(model, cond, monkeypatch):
    n = {"calls": 0}
    orig = CrossAttention.project_kv
    def counting(self, ctx, mask): n["calls"] += 1; return orig(self, ctx, mask)
    monkeypatch.setattr(CrossAttention, "project_kv", counting)
    sample(model, 8, steps=7, **cond)
    assert n["calls"] == 2 * CFG.depth                # cond + uncond contexts, once each, not once per step


def test_cfg_formula():
    c, u = torch.randn(4, 7), torch.randn(4, 7)
    for s in (0.0, 1.0, 6.0):
        torch.testing.assert_close(cfg_logits(c, u, s), (1 + s) * c - s * u)
    torch.testing.assert_close(cfg_logits(c, u, 0.0), c)


def test_cfg_is_applied_in_sampling(model, cond, monkeypatch):
    "The sampler combines exactly the cond/uncond halves of the batched forward with scale s."
    seen = {}
    orig = S.cfg_logits
    def spy(c, u, s): seen.setdefault("args", (c.clone(), u.clone(), s)); return orig(c, u, s)
    monkeypatch.setattr(S, "cfg_logits", spy)
    sample(model, 6, steps=1, guidance=2.5, kernels="aten", **cond)   # torch's calls (kernels='fused' sums in dms::pick_codes: test_kernels)
    c, u, s = seen["args"]
    x = torch.full((2, 6, 3), CFG.mask_id)
    with torch.no_grad():
        ref_c = model(x, **cond)[0]; ref_u = model(x)[0]
    assert s == 2.5
    torch.testing.assert_close(c, ref_c, atol=1e-4, rtol=1e-4); torch.testing.assert_close(u, ref_u, atol=1e-4, rtol=1e-4)


def test_guidance_zero_or_no_condition_uses_single_pass(model):
    st = {}; sample(model, 6, steps=3, batch_size=2, stats=st, use_critic=False)
    assert st["evals"] == 3


def test_inpainting_keeps_given_tokens_exactly(model, cond):
    ref = sample(model, 16, steps=4, seed=0, **cond)
    for keep in [torch.arange(16) < 5, torch.arange(16) >= 11, (torch.arange(16) < 3) | (torch.arange(16) >= 13)]:
        km = keep[None].expand(2, 16)
        out = inpaint(model, ref, km, steps=4, seed=9, **cond)
        assert torch.equal(out[km], ref[km])
    # token-level masks per stream too
    km3 = torch.rand(2, 16, 3, generator=torch.Generator().manual_seed(0)) < 0.5
    out = sample(model, 16, steps=4, seed=9, known=ref, known_mask=km3, **cond)
    assert torch.equal(out[km3], ref[km3])


@pytest.mark.parametrize("parts", [("left_hand", "right_hand"), ("body",), ("right_hand",)])
def test_part_editing_leaves_other_parts_unchanged(model, cond, parts):
    ref = sample(model, 12, steps=4, seed=0, **cond)
    out = edit_parts(model, ref, parts, steps=4, seed=5, **cond)
    others = [i for i, p in enumerate(S.PARTS) if p not in parts]
    assert torch.equal(out[..., others], ref[..., others])
    edited = [S.PARTS.index(p) for p in parts]
    assert not torch.equal(out[..., edited], ref[..., edited])


def test_frames_to_token_mask():
    fm = torch.zeros(1, 40, dtype=torch.bool); fm[0, :12] = True; fm[0, 30:] = True
    tm = frames_to_token_mask(fm)
    assert tm.tolist() == [[True] * 3 + [False] * 4 + [False] + [True] * 2]


def test_negative_text_replaces_uncond_branch(model, cond):
    a = sample(model, 8, steps=3, seed=1, **cond)
    b = sample(model, 8, steps=3, seed=1, negative_text=torch.randn(2, 4, 8), **cond)
    assert a.shape == b.shape and not torch.equal(a, b)


def test_topk_topp_and_bf16(model, cond):
    for kw in (dict(top_k=3), dict(top_p=0.8), dict(autocast=True), dict(temperature=0.0)):
        assert sample(model, 6, steps=3, **cond, **kw).shape == (2, 6, 3)
    lg = torch.randn(5, 50)
    assert ((filter_logits(lg, top_k=7) > -1e8).sum(-1) == 7).all()


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 200), window=st.integers(2, 40), frac=st.floats(0, 0.9))
def test_window_starts_cover_with_overlap(n, window, frac):
    overlap = min(int(window * frac), window - 1)
    spans = window_starts(n, window, overlap)
    assert spans[0][0] == 0 and spans[-1][1] == n
    for (s0, e0), (s1, e1) in zip(spans, spans[1:]):
        assert s1 == e0 - overlap and e0 - s0 == window
    assert all(0 < e - s <= window for s, e in spans)


def test_long_form_audio_sliced_by_time(model, monkeypatch):
    "Window w gets the audio frames covering its seconds (token i <-> frames 4i..4i+3), not token indices."
    seen = []
    orig = S.sample
    def spy(model, num_tokens, **kw): seen.append(kw["audio"][0, :, 0].clone()); return orig(model, num_tokens, **kw)
    monkeypatch.setattr(S, "sample", spy)
    audio = torch.arange(400.)[None, :, None].expand(1, 400, 4).contiguous()   # value = frame index
    out = sample_long(model, 75, audio=audio, window=30, overlap=10, steps=2)
    assert out.shape == (1, 75, 3)
    starts = [s for s, _ in window_starts(75, 30, 10)]
    for a, s in zip(seen, starts): assert a[0].item() == 4 * s and len(a) in (120, 4 * (75 - s))
    # audio at another frame rate (e.g. 15 fps) is cut by seconds too
    seen.clear(); sample_long(model, 45, audio=torch.arange(200.)[None, :, None].expand(1, 200, 4), audio_fps=15, window=30, overlap=10, steps=2)
    assert seen[1][0].item() == 20 * 4 / 30 * 15


def test_long_form_windows_are_primed_by_previous(model, monkeypatch):
    seen = []
    orig = S.sample
    def spy(model, num_tokens, **kw): seen.append((kw["known"].clone(), kw["known_mask"].clone())); return orig(model, num_tokens, **kw)
    monkeypatch.setattr(S, "sample", spy)
    out = sample_long(model, 60, window=30, overlap=10, steps=2, batch_size=1)
    kn, km = seen[1]
    assert km[0, :10].all() and not km[0, 10:].any()
    assert torch.equal(kn[0, :10], out[0, 20:30])          # window 2 starts at token 20, primed with tokens 20..29


def test_long_form_respects_global_known(model):
    ref = sample_long(model, 70, window=30, overlap=10, steps=2, batch_size=1, seed=0)
    keep = torch.zeros(1, 70, dtype=torch.bool); keep[0, 35:50] = True
    out = sample_long(model, 70, window=30, overlap=10, steps=2, batch_size=1, seed=1, known=ref, known_mask=keep)
    assert torch.equal(out[keep], ref[keep])


class Enc:
    def __init__(self): self.seen = []
    def __call__(self, texts):
        self.seen += texts
        g = torch.Generator().manual_seed(len(texts[0]))
        return torch.randn(1, 3, 8, generator=g), torch.ones(1, 3, dtype=torch.bool)


def test_timeline_per_part_prompts_over_time(model):
    enc = Enc()
    spans = [Span(0, 8, "walk"), Span(8, 16, "jump"), Span(4, 6, "wave both hands", parts=("left_hand", "right_hand"))]
    tl = TimelineText(spans, enc)
    assert tl.texts(4, 8) == ["walk", "wave both hands", "wave both hands"]
    assert tl.texts(12, 16) == ["jump"] * 3 and tl.texts(20, 24) == [None] * 3
    assert tl(20, 24) == (None, None)
    out = sample_timeline(model, spans, enc, audio=torch.randn(16 * 30, 4), steps=2)
    assert out.shape == (1, 120, 3)
    assert sorted(set(enc.seen)) == ["jump", "walk", "wave both hands"] and len(enc.seen) == 3   # each encoded once


def test_iter_long_memory_does_not_hold_windows(model):
    "The generator keeps only the previous window: pieces come out one by one and cover the sequence once."
    pieces = list(iter_long(model, 200, window=30, overlap=10, steps=1, batch_size=1, use_critic=False))
    assert sum(p.shape[1] for _, p in pieces) == 200
    assert [s for s, _ in pieces] == [0] + [30 + 20 * i for i in range(len(pieces) - 1)]


@pytest.mark.parametrize("bad,msg", [
    (dict(num_tokens=0), "num_tokens must be >= 1"),
    (dict(steps=0), "steps must be >= 1"),
    (dict(known=torch.zeros(1, 5, 3, dtype=torch.long)), "known must be"),
    (dict(known=torch.zeros(1, 8, 3, dtype=torch.long), known_mask=torch.ones(1, 7, dtype=torch.bool)), "known_mask must be"),
    (dict(known=torch.full((1, 8, 3), 20), known_mask=torch.ones(1, 8, dtype=torch.bool)), "is not a code of stream 1"),
    (dict(known=torch.full((1, 8, 3), -1), known_mask=torch.ones(1, 8, dtype=torch.bool)), "is not a code of stream 0"),
])
def test_bad_inputs(model, bad, msg):
    kw = dict(num_tokens=8, steps=2) | bad
    with pytest.raises(ValueError, match=msg): sample(model, **kw)


def test_bad_spans_and_windows(model):
    with pytest.raises(ValueError, match="start_s < end_s"): Span(5, 5, "x")
    with pytest.raises(ValueError, match="parts must be among"): Span(0, 1, "x", parts="feet")
    with pytest.raises(ValueError, match="overlap < window"): window_starts(10, 5, 5)
    with pytest.raises(ValueError, match="spans or seconds"): sample_timeline(model, [], Enc())
    with pytest.raises(ValueError, match="parts must be among"): edit_parts(model, torch.zeros(1, 4, 3, dtype=torch.long), "tail")


def test_sample_window_keeps_the_overlap_and_reads_shifted_audio(model, cond):
    "H8: one window primed with the previous one's tail; `audio_start` gives the slice a full track would."
    from dms.sampling import sample_window
    t, tm, a = cond["text"][:1], cond["text_mask"][:1], torch.randn(1, 120, 4)
    w1 = sample_window(model, 0, 12, text=t, text_mask=tm, steps=3)
    w2 = sample_window(model, 7, 20, prev=(0, w1), text=t, text_mask=tm, steps=3, seed=1)
    assert torch.equal(w2[:, :5], w1[:, 7:])
    with pytest.raises(ValueError, match="must start inside"): sample_window(model, 13, 20, prev=(0, w1), steps=1)
    full = sample_window(model, 10, 20, audio=a, steps=2)
    assert torch.equal(full, sample_window(model, 10, 20, audio=a[:, 40:], audio_start=40, steps=2))
    assert not torch.equal(full, sample_window(model, 10, 20, audio=a[:, 40:], steps=2))   # unshifted slice differs


def test_iter_long_over_given_spans(model):
    "`spans` replaces `window_starts`; with window_starts' own spans the result is unchanged."
    kw = dict(window=12, overlap=4, steps=2, batch_size=1)
    assert torch.equal(sample_long(model, 30, spans=window_starts(30, 12, 4), **kw), sample_long(model, 30, **kw))
    pieces = list(iter_long(model, 30, spans=[(0, 8), (0, 15), (5, 17), (10, 22), (18, 30)], steps=2, batch_size=1))
    assert [(s, p.shape[1]) for s, p in pieces] == [(0, 8), (8, 7), (15, 2), (17, 5), (22, 8)]


# ---- issue 16: the decoding settings in one SampleConfig, and the fast path gives the plain path's tokens ----
from dms.generator import Context, gumbel_sample
from dms.sampling import SampleConfig, sample_config, bf16_copy


def _plain_sample(model, n, text, text_mask, audio, steps, guidance=6.0, temperature=0.4, seed=0, use_critic=True):
    "The decoding loop written plainly (out-of-place noise, `gumbel_sample`, no shortcuts) for one prompt batch."
    gen = torch.Generator().manual_seed(seed)
    b, K, mask_id = text.shape[0], model.cfg.num_streams, model.cfg.mask_id
    ctx_c = model.condition(n, b, text, text_mask, audio)
    ctx = Context.cat([ctx_c, model.condition(n, b, None, None, None)])
    x = torch.full((b, n, K), mask_id, dtype=torch.long)
    n_free = torch.full((b, K), n)
    for s in range(steps):
        r = (s + 1) / steps
        n_next = torch.floor(n_free * math.cos(math.pi / 2 * r)).long() if s < steps - 1 else torch.zeros_like(n_free)
        c, u = model.run(torch.cat([x, x]), ctx)[0].float().chunk(2)
        lg = (1 + guidance) * c - guidance * u
        x_hat = torch.where(x == mask_id, gumbel_sample(lg, temperature * (1 - s / steps), gen), x)
        if s == steps - 1 or int(n_next.sum()) == 0: return x_hat
        if use_critic: score = model.run(x_hat, ctx_c)[1].float()
        else:
            logp = lg.log_softmax(-1).gather(-1, x_hat[..., None])[..., 0]
            score = torch.where(x == mask_id, logp, torch.full_like(logp, float("inf")))
        noise = -torch.log((-torch.log(torch.rand(score.shape, generator=gen).clamp(1e-10, 1.0))).clamp(min=1e-10))
        score = score + (1 - r) * noise
        x = torch.where(score.argsort(1).argsort(1) < n_next[:, None, :], mask_id, x_hat)
    return x


@pytest.mark.parametrize("use_critic", [True, False])
@pytest.mark.parametrize("steps", [1, 5, 12])
def test_fast_path_gives_the_plain_loops_tokens(model, cond, steps, use_critic):
    with torch.inference_mode():
        ref = _plain_sample(model, 10, cond["text"], cond["text_mask"], cond["audio"], steps, seed=7, use_critic=use_critic)
    out = sample(model, 10, steps=steps, seed=7, use_critic=use_critic, **cond)
    assert torch.equal(out, ref)


def test_sample_config_equals_keywords_and_rejects_unknown_names(model, cond):
    a = sample(model, 8, cfg=SampleConfig(steps=4, guidance=2.0, temperature=0.7), seed=1, **cond)
    b = sample(model, 8, steps=4, guidance=2.0, temperature=0.7, seed=1, **cond)
    c = sample(model, 8, cfg=SampleConfig(steps=9), steps=4, guidance=2.0, temperature=0.7, seed=1, **cond)  # keywords win
    assert torch.equal(a, b) and torch.equal(a, c)
    with pytest.raises(ValueError, match=r"unknown decoding setting\(s\) \['stepz'\]"): sample(model, 8, stepz=4, **cond)
    for bad, msg in ((dict(steps=0), "steps must be"), (dict(steps=2.5), "steps must be"), (dict(temperature=-1.0), "temperature"),
                     (dict(guidance=float("nan")), "guidance must be a finite"), (dict(top_k=0), "top_k"), (dict(top_p=0.0), "top_p")):
        with pytest.raises(ValueError, match=msg): SampleConfig(**bad)
    assert sample_config(SampleConfig(steps=12), steps=None, top_k=None).steps == 12
    with pytest.raises(Exception): SampleConfig().steps = 3                          # frozen


def test_sample_config_network_passes_match_the_loop(model, cond):
    for sc in (SampleConfig(steps=12), SampleConfig(steps=12, use_critic=False), SampleConfig(steps=1)):
        st = {}; sample(model, 10, cfg=sc, stats=st, **cond)
        assert st["evals"] == sc.network_passes


def test_bf16_copy_is_cached_and_follows_weight_changes(cond):
    torch.manual_seed(1)
    m = MotionGenerator(CFG).eval()
    a = bf16_copy(m)
    assert a is bf16_copy(m) and a.head_w.dtype == torch.bfloat16 and m.head_w.dtype == torch.float32
    with torch.no_grad(): m.head_w.mul_(2.0)                                          # the weights change
    b = bf16_copy(m)
    assert b is not a and torch.equal(b.head_w, m.head_w.to(torch.bfloat16))
    out = sample(m, 10, steps=4, bf16=True, **cond)
    assert out.shape == (2, 10, 3) and (out[..., 0] < 32).all() and (out[..., 1:] < 16).all()


def test_pipeline_takes_a_sample_config():
    from dms.pipeline import tiny_random_pipeline
    pipe = tiny_random_pipeline()
    a = pipe(text="a person walks", seconds=2.0, cfg=SampleConfig(steps=3, guidance=2.0))
    b = pipe(text="a person walks", seconds=2.0, steps=3, guidance=2.0)
    c = pipe(text="a person walks", seconds=2.0, cfg=SampleConfig(steps=7, guidance=2.0), steps=3)   # keywords win
    assert a.conditions["tokens"] == b.conditions["tokens"] == c.conditions["tokens"]
    assert (a.conditions["steps"], a.conditions["guidance"]) == (3, 2.0)
    with pytest.raises(ValueError, match="steps must be >= 1"): pipe(text="a person walks", seconds=2.0, steps=0)


def test_fast_path_gives_the_plain_loops_tokens_in_bf16(model, cond):
    "The bfloat16 copy too: `infer` on it gives `run`'s numbers on it, so the plain loop's tokens."
    with torch.inference_mode():
        ref = _plain_sample(bf16_copy(model), 10, cond["text"], cond["text_mask"], cond["audio"], 5, seed=2)
    assert torch.equal(sample(model, 10, steps=5, seed=2, bf16=True, **cond), ref)


def test_compile_setting_routes_the_passes_through_the_compiled_trunk(model, cond, monkeypatch):
    "`compile=True` hands `infer` the compiled trunk (here a stand-in, so the test does not spend a minute compiling)."
    from dms.generator import infer_trunk
    used = []
    def trunk(*a): used.append(a[7]); return infer_trunk(*a)
    monkeypatch.setattr(S, "compiled_trunk", lambda: trunk)
    out = sample(model, 10, steps=4, seed=3, compile=True, **cond)
    assert used == ["logits", "critic"] * 3 + ["logits"]
    assert torch.equal(out, sample(model, 10, steps=4, seed=3, **cond))
    assert SampleConfig(compile=True).network_passes == SampleConfig().network_passes


def test_pipeline_decoding_travels_with_the_pipeline(tmp_path):
    "A pipeline's own decoding (pipeline.json 'decoding') is what a call uses unless told otherwise, and it round-trips."
    from dms.pipeline import tiny_random_pipeline, DMS, pipeline_decoding, decoding_settings
    from dms.sampling import SampleConfig
    pipe = tiny_random_pipeline(window=8)
    assert pipe.decoding == SampleConfig()
    pipe.decoding = SampleConfig(steps=3, guidance_until=0.5, critic_until=0.5)
    m = pipe(text="a person walks", seconds=1.0, seed=0)
    assert (m.conditions["steps"], m.conditions["guidance_until"], m.conditions["critic_until"]) == (3, 0.5, 0.5)
    assert pipe(text="a person walks", seconds=1.0, seed=0, steps=2).conditions["steps"] == 2      # a keyword wins
    plain = pipe(text="a person walks", seconds=1.0, seed=0, cfg=SampleConfig(steps=3)).conditions
    assert plain["guidance_until"] == 1.0                                                           # and so does cfg
    folder = pipe.save_pretrained(tmp_path / "p")
    assert decoding_settings(pipeline_decoding(folder)) == {"steps": 3, "guidance_until": 0.5, "critic_until": 0.5}
    back = DMS.from_pretrained(folder, text_encoder=pipe.text_encoder, cache=False)
    assert back.decoding == pipe.decoding
    with pytest.raises(ValueError, match="decoding must be a SampleConfig"):
        DMS(pipe.text_encoder, pipe.audio_features, pipe.tokenizer, pipe.global_predictor, pipe.generator, decoding={"steps": 3})


WIDE = GeneratorConfig.small(codebook_sizes=(32, 16, 16), text_dim=8, audio_dim=4)   # 128 wide: 'auto' packs it on x86
needs_onednn = pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="this torch has no oneDNN")


@needs_onednn
def test_onednn_kernels_run_the_passes_on_a_packed_copy(cond, monkeypatch):
    "kernels='onednn': every pass on `packed_copy(model)` (the same parameters, weights prepacked); 'aten': on the model."
    torch.manual_seed(0); wide = MotionGenerator(WIDE).eval()
    on_model, orig = [], MotionGenerator.infer
    def infer(self, tokens, ctx, head="both", trunk=None):
        on_model.append(self is wide); return orig(self, tokens, ctx, head, trunk)
    monkeypatch.setattr(MotionGenerator, "infer", infer)
    sample(wide, 8, steps=3, kernels="onednn", **cond); sample(wide, 8, steps=3, kernels="aten", **cond)
    assert on_model == [False] * 5 + [True] * 5                     # 2 * 3 - 1 passes each
    packed = S.packed_copy(wide)
    assert "packed" in packed.blocks[0].ff[0].__dict__ and "packed" not in wide.blocks[0].ff[0].__dict__
    assert packed.blocks[0].ff[0].weight is wide.blocks[0].ff[0].weight
    assert len(packed.__dict__["head_packed"]) == WIDE.num_streams and "head_packed" not in wide.__dict__


@needs_onednn
def test_packed_pass_applies_gelu_inside_the_product(cond, monkeypatch):
    "The packed copy's feed-forward GELU is oneDNN's post-op (no separate F.gelu); the plain pass calls F.gelu once per block."
    import dms.generator as G
    torch.manual_seed(0); wide = MotionGenerator(WIDE).eval()
    calls, orig = [], G.F.gelu
    monkeypatch.setattr(G.F, "gelu", lambda x, *a, **k: calls.append(1) or orig(x, *a, **k))
    x = torch.randint(0, 16, (1, 8, 3))
    with torch.inference_mode():
        ctx = wide.condition(8, 1, cond["text"][:1], cond["text_mask"][:1], cond["audio"][:1])
        packed = S.packed_copy(wide)
        n0 = len(calls); wide.infer(x, ctx, "logits"); n1 = len(calls); packed.infer(x, ctx, "logits")
    assert (n1 - n0, len(calls) - n1) == (WIDE.depth, 0)


@needs_onednn
def test_onednn_kernels_agree_with_torchs_products(cond):
    "oneDNN sums in another order: the passes agree to float32 rounding, and the tokens (equal in every run so far) nearly all."
    torch.manual_seed(1); wide = MotionGenerator(WIDE).eval()
    x = torch.randint(0, 16, (2, 10, 3))
    with torch.inference_mode():
        ctx = wide.condition(10, 2, cond["text"], cond["text_mask"], cond["audio"])
        (lg, cr), (lg2, cr2) = wide.infer(x, ctx), S.packed_copy(wide).infer(x, ctx)
    assert torch.allclose(lg2, lg, atol=1e-4, rtol=1e-4) and torch.allclose(cr2, cr, atol=1e-4, rtol=1e-4)
    same = [(sample(wide, 10, steps=6, seed=s, kernels="onednn", **cond) == sample(wide, 10, steps=6, seed=s, kernels="aten", **cond))
            .float().mean().item() for s in range(4)]
    assert min(same) >= 0.9, same


def test_kernels_setting_is_checked():
    with pytest.raises(ValueError, match=r"kernels must be one of \('auto', 'aten', 'onednn', 'fused'\), got 'blas'"): S.SampleConfig(kernels="blas")
    torch.manual_seed(0); wide = MotionGenerator(WIDE).eval()
    with pytest.raises(ValueError, match="kernels='onednn' needs float32 weights"):
        sample(wide, 6, steps=2, kernels="onednn", bf16=True)
    assert S.resolve_kernels(S.SampleConfig(kernels="auto", compile=True), wide) == "aten"

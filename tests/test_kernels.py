"dms's compiled kernels (dms.kernels): the attention, a whole generator block, a sampler step's codes, the sampler's kernels='fused' path that uses them, and torch.rand's numbers and Gumbel noise made fast."
import logging, math, shutil
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings, strategies as st, HealthCheck

import dms.kernels as K
import dms.generator as G
import dms.sampling as S
from dms.generator import GeneratorConfig, MotionGenerator, SelfAttention, CrossAttention, fuse_attention
from dms.sampling import sample

HAS_CXX = shutil.which("c++") is not None
needs_kernels = pytest.mark.skipif(not (HAS_CXX and K.load_kernels()), reason="no C++ compiler: dms's kernels cannot be built here")
WIDE = GeneratorConfig.small(codebook_sizes=(32, 16, 16), text_dim=8, audio_dim=4)   # 128 wide: products packed too


@pytest.fixture
def cond():
    g = torch.Generator().manual_seed(0)
    return dict(text=torch.randn(2, 5, 8, generator=g), text_mask=torch.ones(2, 5, dtype=torch.bool), audio=torch.randn(2, 40, 4, generator=g))


def test_kernels_build_where_a_compiler_is():
    "On a machine with a C++ compiler (CI's) the kernels must build: a broken source fails here, not silently."
    if not HAS_CXX: pytest.skip("no C++ compiler")
    assert K.load_kernels(), K.kernels_error()
    assert K.kernels_error() is None and hasattr(torch.ops.dms, "attention")


@needs_kernels
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(B=st.integers(1, 5), H=st.integers(1, 4), Lq=st.integers(1, 40), Lk=st.integers(1, 90),
       E=st.sampled_from(K.HEAD_WIDTHS), masked=st.booleans(), seed=st.integers(0, 2**16), scale=st.floats(0.1, 4.0))
def test_fused_attention_equals_torchs(B, H, Lq, Lk, E, masked, seed, scale):
    "Any shape the kernel takes, both of its loop shapes (few keys and long runs), with and without a key mask."
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(B, Lq, H, E, generator=g).transpose(1, 2) * scale              # a strided view, like the projections'
    k, v = torch.randn(2, B, H, Lk, E, generator=g)
    mask = None
    if masked:
        mask = torch.rand(B, 1, 1, Lk, generator=g) > 0.4
        mask[..., int(torch.randint(Lk, (1,), generator=g))] = True                # every query sees one key at least
    ref = F.scaled_dot_product_attention(q, k, v, attn_mask=mask).transpose(1, 2)
    out = K.fused_attention(q, k, v, mask)
    assert out.shape == (B, Lq, H, E) and out.is_contiguous()
    assert torch.allclose(out, ref, atol=2e-5, rtol=1e-4), (out - ref).abs().max()


@needs_kernels
def test_fused_attention_broadcast_mask_and_no_visible_key():
    q, k, v = torch.randn(3, 4, 2, 30, 32)
    one = torch.rand(1, 1, 1, 30) > 0.5; one[..., 3] = True                        # one mask for the whole batch
    ref = F.scaled_dot_product_attention(q, k, v, attn_mask=one).transpose(1, 2)
    assert torch.allclose(K.fused_attention(q, k, v, one), ref, atol=2e-5)
    none = torch.zeros(4, 1, 1, 30, dtype=torch.bool)                                # torch gives zeros there too
    assert torch.equal(K.fused_attention(q, k, v, none), torch.zeros(4, 30, 2, 32))


def test_fused_attention_refuses_what_it_cannot_take():
    q = torch.randn(2, 4, 5, 16)
    with pytest.raises(ValueError, match=r"head width must be one of \(16, 32, 64, 128\), got 24"):
        K.fused_attention(*torch.randn(3, 2, 4, 5, 24))
    with pytest.raises(ValueError, match="q must be a .* float32 CPU tensor, got .*torch.float16"):
        K.fused_attention(q.half(), q, q)
    with pytest.raises(ValueError, match=r"mask must be bool \(B or 1, 1, 1, 5\), got \(2, 1, 1, 5\) torch.float32"):
        K.fused_attention(q, q, q, torch.ones(2, 1, 1, 5))


def test_a_failed_build_falls_back_to_torchs_kernels(tmp_path, monkeypatch, caplog):
    "No compiler: load_kernels says False once, with why; 'auto' then takes the kernels it took before; 'fused' says why not."
    monkeypatch.setattr(K, "_STATE", {})
    monkeypatch.setenv("DMS_CACHE", str(tmp_path))                                  # nothing built there
    monkeypatch.setenv("CXX", "/bin/false")                                          # a compiler that always fails
    assert K.load_kernels(build=False) is False and K.kernels_error() is None      # not built, not tried
    with caplog.at_level(logging.WARNING, logger="dms"):
        assert K.load_kernels() is False
    assert K.kernels_error() and "could not be built" in caplog.text
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    assert torch.equal(K.rand((700,), g1), torch.rand(700, generator=g2))            # torch's own draws then
    torch.manual_seed(0); tiny, wide = MotionGenerator(GeneratorConfig.tiny(text_dim=8, audio_dim=4)), MotionGenerator(WIDE)
    x86 = S.product_kernels("fused", wide) == "onednn"
    assert S.resolve_kernels(S.SampleConfig(), tiny) == "aten"
    assert S.resolve_kernels(S.SampleConfig(), wide) == ("onednn" if x86 else "aten")
    with pytest.raises(ValueError, match="kernels='fused' needs dms's compiled kernels, which could not be built here"):
        S.resolve_kernels(S.SampleConfig(kernels="fused"), tiny)


@needs_kernels
@pytest.mark.parametrize("cfg", [GeneratorConfig.tiny(text_dim=8, audio_dim=4), WIDE], ids=["tiny", "small"])
def test_fused_kernels_run_every_attention_and_keep_the_tokens(cfg, cond, monkeypatch):
    "'auto' takes 'fused' once the kernels are built: every attention of every pass runs dms's kernel, the tokens as torch's."
    torch.manual_seed(0); model = MotionGenerator(cfg).eval()
    assert S.resolve_kernels(S.SampleConfig(), model) == "fused"
    calls, blocks, trunks = [], [], []
    orig, orig_block, orig_trunk = torch.ops.dms.attention, torch.ops.dms.block_, torch.ops.dms.trunk_
    monkeypatch.setattr(torch.ops.dms, "attention", lambda *a: calls.append(a[0].shape) or orig(*a))
    monkeypatch.setattr(torch.ops.dms, "block_", lambda *a: blocks.append(a[0].shape) or orig_block(*a))
    monkeypatch.setattr(torch.ops.dms, "trunk_", lambda *a: trunks.append(len(a[7])) or orig_trunk(*a))
    kw = dict(steps=4, guidance_until=0.5, critic_until=0.5, **cond)
    ref = [sample(model, 10, seed=s, kernels="aten", **kw) for s in range(3)]
    assert not calls and not blocks and not trunks                                    # torch's path calls none of them
    out = [sample(model, 10, seed=s, **kw) for s in range(3)]
    # samples x passes x blocks, each one op: the passes whose logits are read block by block, the others whole in dms::trunk_
    assert trunks and set(trunks) == {cfg.depth} and len(blocks) + len(trunks) * cfg.depth == 3 * 6 * cfg.depth and not calls
    same = [torch.equal(a, b) for a, b in zip(out, ref)]
    agree = min((a == b).float().mean().item() for a, b in zip(out, ref))
    assert agree >= 0.9, same                                                         # equal in every run so far; sums in another order
    fused = S.fused_copy(model)
    assert fused.blocks[0].cross.__dict__.get("fused") and "fused" not in model.blocks[0].cross.__dict__
    assert fused.blocks[0].ff[0].weight is model.blocks[0].ff[0].weight
    assert ("packed" in fused.blocks[0].ff[0].__dict__) == (S.product_kernels("fused", model) == "onednn")


@needs_kernels
def test_fused_modules_train_through_torchs_kernel():
    "Marked modules run dms's kernel in eval mode only: in training (dropout, gradients) they take torch's, which differentiates."
    torch.manual_seed(0)
    net = torch.nn.ModuleDict(dict(s=SelfAttention(32, 2), c=CrossAttention(32, 8, 2)))
    fused = fuse_attention(net)
    x, ctx, m = torch.randn(2, 7, 32), torch.randn(2, 5, 8), torch.ones(2, 5, dtype=torch.bool)
    with torch.no_grad():
        assert torch.allclose(fused["s"](x), net["s"](x), atol=1e-5)
        kv = net["c"].project_kv(ctx, m)
        assert torch.allclose(fused["c"](x, *kv), net["c"](x, *kv), atol=1e-5)
    fused.train()
    fused["s"](x).sum().backward()
    assert net["s"].qkv.weight.grad is not None and net["s"].qkv.weight.grad.abs().sum() > 0   # the parameters are shared


@needs_kernels
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**63 - 1), draws=st.lists(st.tuples(st.integers(0, 2600), st.booleans()), min_size=1, max_size=6))
def test_uniform_gives_torch_rands_numbers_and_state(seed, draws):
    "dms::uniform_ is torch.rand from the same generator: the same numbers across MT19937's 624-word blocks, the same state after, between other draws."
    ours, theirs = torch.Generator().manual_seed(seed), torch.Generator().manual_seed(seed)
    for n, other in draws:
        assert torch.equal(K.rand((n,), ours), torch.rand(n, generator=theirs))
        if other: assert torch.equal(torch.randn(17, generator=ours), torch.randn(17, generator=theirs))
    assert torch.equal(ours.get_state(), theirs.get_state())
    assert torch.equal(K.rand((1, 75, 3, 512), ours), torch.rand(1, 75, 3, 512, generator=theirs))   # a 10 s tiny model's logits


@needs_kernels
def test_uniform_refuses_what_it_cannot_fill():
    with pytest.raises(RuntimeError, match="contiguous float32 CPU tensor, got Double"):
        torch.ops.dms.uniform_(torch.empty(4, dtype=torch.float64), None)
    with pytest.raises(RuntimeError, match=r"\(not contiguous\)"):
        torch.ops.dms.uniform_(torch.empty(4, 4).t(), None)


@needs_kernels
def test_sampler_noise_is_drawn_by_dms_uniform_with_torchs_tokens(cond, monkeypatch):
    "The sampler's Gumbel noise comes from dms::uniform_ once built, and the tokens are those of torch.rand's noise, bit for bit."
    torch.manual_seed(0); model = MotionGenerator(GeneratorConfig.tiny(text_dim=8, audio_dim=4)).eval()
    kw = dict(steps=4, guidance_until=0.5, critic_until=0.5, **cond)
    calls, orig = [], torch.ops.dms.uniform_
    monkeypatch.setattr(torch.ops.dms, "uniform_", lambda out, g: calls.append(out.shape) or orig(out, g))
    ours = [sample(model, 10, seed=s, **kw) for s in range(3)]
    assert len(calls) == 3 * (4 + 3)                                                  # per sample: 4 code draws, 3 re-mask draws
    monkeypatch.setattr(S, "rand", lambda shape, g: torch.rand(shape, generator=g))   # torch's own draws
    for s, x in enumerate(ours): assert torch.equal(sample(model, 10, seed=s, **kw), x)


@needs_kernels
def test_rand_keeps_torchs_draws_where_the_op_disagrees(monkeypatch, caplog):
    "A torch whose torch.rand maps its words otherwise than the op: rand notices once, warns, and draws with torch."
    monkeypatch.delitem(K._STATE, "uniform_agrees", raising=False)
    monkeypatch.setattr(torch.ops.dms, "uniform_", lambda out, g: out.fill_(0.5))     # an op that draws something else
    g1, g2 = torch.Generator().manual_seed(1), torch.Generator().manual_seed(1)
    with caplog.at_level(logging.WARNING, logger="dms"):
        assert torch.equal(K.rand((300,), g1), torch.rand(300, generator=g2))
    assert K._STATE["uniform_agrees"] is False and "does not match" in caplog.text


def _block_inputs(cfg, b, seed, masked):
    "A random eval-mode generator of `cfg`, its marked copy, and one block's inputs for a batch of `b` (text, audio, maybe padding)."
    torch.manual_seed(seed)
    model = MotionGenerator(cfg).eval()
    with torch.no_grad():
        for blk in model.blocks:                                                    # FiLM starts at zero: give it a say
            if blk.film is not None: blk.film.weight.normal_(0, 0.1); blk.film.bias.normal_(0, 0.1)
    g = torch.Generator().manual_seed(seed)
    n, K = 9, cfg.num_streams
    text, tmask = torch.randn(b, 5, cfg.text_dim, generator=g), torch.rand(b, 5, generator=g) > 0.3
    audio = torch.randn(b, 4 * n, cfg.audio_dim, generator=g)
    x = torch.randn(b, K, n, cfg.dim, generator=g)
    key_mask = (torch.rand(b * K, 1, 1, n, generator=g) > 0.2) if masked else None
    return model, fuse_attention(model), x, key_mask, (text, tmask, audio)


@needs_kernels
@pytest.mark.parametrize("spatial", [True, False])
@pytest.mark.parametrize("b,masked,seed,packed", [(1, False, 0, False), (2, True, 1, False), (4, False, 2, True), (3, True, 3, True)])
def test_block_op_equals_the_python_block(spatial, b, masked, seed, packed):
    "dms::block_ gives the sub-layer path's numbers (to float rounding) for each block, batch, key mask, FiLM or not, products packed or not, 1 or 2 threads."
    if packed and not torch.backends.mkldnn.is_available(): pytest.skip("this torch has no oneDNN")
    cfg = GeneratorConfig.tiny(codebook_sizes=(16, 16, 16), text_dim=8, audio_dim=4, film_every=2, spatial=spatial)
    model, fused, x, key_mask, (text, tmask, audio) = _block_inputs(cfg, b, seed, masked)
    if packed: model, fused = S.pack_linears(model), S.pack_linears(fused)     # oneDNN's products on both sides
    threads = torch.get_num_threads()
    with torch.inference_mode():
        ctx = model.condition(x.shape[2], b, text, tmask, audio)
        films = model.film_terms(ctx)
        for i, (blk, fblk) in enumerate(zip(model.blocks, fused.blocks)):
            assert len(fblk.fused_weights) == (21 if spatial else 16) and "fused_weights" not in blk.__dict__
            assert len(fblk.__dict__.get("fused_packed", [])) == ((8 if spatial else 6) if packed else 0)
            valid = torch.ones(b, x.shape[2], dtype=torch.bool) if key_mask is None else key_mask.view(b, -1, x.shape[2])[:, 0]
            ref = G._block_infer(blk, x.clone(), ctx.kv[i], key_mask, films[i])
            if key_mask is None and not packed: assert torch.allclose(blk(x.clone(), ctx.kv[i], valid, ctx.audio), ref, atol=1e-5)
            outs = []
            for t in (1, 2):
                torch.set_num_threads(t)
                try: outs.append(G._block_infer(fblk, x.clone(), ctx.kv[i], key_mask, films[i]))
                finally: torch.set_num_threads(threads)
            for out in outs: assert torch.allclose(out, ref, atol=1e-5, rtol=1e-5), float((out - ref).abs().max())
            assert torch.allclose(outs[0], outs[1], atol=1e-6)                      # samples side by side or not
            assert films[i] is None or not torch.allclose(G._block_infer(fblk, x.clone(), ctx.kv[i], key_mask, None), ref, atol=1e-3)


@needs_kernels
def test_block_op_runs_only_where_it_can(monkeypatch):
    "A block whose packed products the op was not given keeps the sub-layer path; bad inputs are refused with what was expected."
    cfg = GeneratorConfig.tiny(codebook_sizes=(16, 16, 16), text_dim=8, audio_dim=4)
    model, fused, x, _, (text, tmask, audio) = _block_inputs(cfg, 2, 0, False)
    packed = S.pack_linears(fused) if torch.backends.mkldnn.is_available() else None
    if packed is not None: del packed.blocks[0].__dict__["fused_packed"]          # products packed, the op not told: sub-layers
    blk = fused.blocks[0]
    with torch.inference_mode():
        ctx = model.condition(x.shape[2], 2, text, tmask, audio)
        if packed is not None:
            calls, orig = [], torch.ops.dms.block_
            monkeypatch.setattr(torch.ops.dms, "block_", lambda *a: calls.append(1) or orig(*a))
            G._block_infer(packed.blocks[0], x.clone(), ctx.kv[0], None, None)
            assert not calls
            monkeypatch.setattr(torch.ops.dms, "block_", orig)
        w = blk.fused_weights
        with pytest.raises(RuntimeError, match="contiguous"):
            torch.ops.dms.block_(x.transpose(1, 2), w, [], *ctx.kv[0], None, None, None, 4, 1e-5)
        with pytest.raises(RuntimeError, match="21 tensors"):
            torch.ops.dms.block_(x.clone(), w[:-1], [], *ctx.kv[0], None, None, None, 4, 1e-5)
        with pytest.raises(RuntimeError, match="must divide"):
            torch.ops.dms.block_(x.clone(), w, [], *ctx.kv[0], None, None, None, 5, 1e-5)
    off = MotionGenerator(GeneratorConfig.tiny(text_dim=8, audio_dim=4, codebook_sizes=(16, 16, 16))).eval()
    off.blocks[0].n3.eps = 1e-6                                                     # norms that differ: not one op
    marked = fuse_attention(off)
    assert "fused_weights" not in marked.blocks[0].__dict__ and "fused_weights" in marked.blocks[1].__dict__


@needs_kernels
@pytest.mark.parametrize("spatial,packed,b,padded", [(True, False, 1, False), (False, False, 2, True), (True, True, 2, False), (True, True, 1, True)])
def test_trunk_op_is_the_python_pass_bit_for_bit(spatial, packed, b, padded, monkeypatch):
    """dms::trunk_ (embedding, every block, final norm, critic head in one call) gives infer's block-by-block numbers exactly,
    for every head (the logits' after it, codes past a codebook masked); bad counts are refused."""
    if packed and not torch.backends.mkldnn.is_available(): pytest.skip("this torch has no oneDNN")
    cfg = GeneratorConfig.tiny(codebook_sizes=(16, 16, 12), text_dim=8, audio_dim=4, film_every=2, spatial=spatial)
    model, fused, x, _, (text, tmask, audio) = _block_inputs(cfg, b, 0, False)
    if packed: fused = S.pack_linears(fused)
    assert G._fused_trunk(fused) is not None and G._fused_trunk(model) is None     # marked blocks only
    g = torch.Generator().manual_seed(1)
    tokens = torch.randint(0, 16, (b, x.shape[2], 3), generator=g)
    tokens[torch.rand(tokens.shape, generator=g) < 0.4] = cfg.mask_id
    if padded: tokens[:, -3:] = cfg.pad_id                                           # padding: the key mask
    calls, orig = [], torch.ops.dms.trunk_
    monkeypatch.setattr(torch.ops.dms, "trunk_", lambda *a: calls.append(1) or orig(*a))
    with torch.inference_mode():
        ctx = fused.condition(x.shape[2], b, text, tmask, audio)
        ours = [fused.infer(tokens, ctx, head) for head in G.INFER_HEADS]
        assert len(calls) == len(G.INFER_HEADS)
        monkeypatch.setattr(G, "_fused_trunk", lambda m: None)                       # block by block in Python
        ref = [fused.infer(tokens, ctx, head) for head in G.INFER_HEADS]
        assert len(calls) == len(G.INFER_HEADS)
        flat = lambda outs: [t for o in outs for t in (o if isinstance(o, tuple) else (o,))]
        for a, r in zip(flat(ours), flat(ref)): assert torch.equal(a, r), float((a - r).abs().max())
        logits = ours[G.INFER_HEADS.index("logits")]
        assert bool((logits[..., 2, 12:] == -1e9).all()) and bool((logits[..., 2, :12] > -1e9).all())   # stream 2 has 12 codes
    args = G._TRUNKS[fused]
    with pytest.raises(RuntimeError, match="must add up to w"):
        orig(tokens, fused.tok_emb.weight, fused.offsets, G._pe(x.shape[2], cfg.dim, "cpu", torch.float32), fused.stream_emb, ctx.audio,
             args[0][:-1], args[1], args[2], args[3], [t for kvi in ctx.kv for t in kvi], [None] * (2 * cfg.depth), None, args[4], args[5],
             fused.norm.weight, fused.norm.bias, 1e-5, None, None)


@needs_kernels
@pytest.mark.parametrize("spatial,n,padded", [(True, 40, False), (True, 75, True), (False, 48, False), (True, 31, False)])
def test_one_sample_split_across_threads_is_the_whole_pass_bit_for_bit(spatial, n, padded):
    """One sample on torch's products (a model under 128 wide) runs each block with its time steps split across the threads
    (ranges of 16 steps or more: 2 for 32-47 steps, 3 for 48 or more on 3 threads); every head's numbers equal those of the
    block in one range on one thread, with FiLM and padding; 31 steps (no split) agrees too."""
    cfg = GeneratorConfig.tiny(codebook_sizes=(16, 16, 12), text_dim=8, audio_dim=4, film_every=2, spatial=spatial)
    torch.manual_seed(0)
    model = MotionGenerator(cfg).eval()
    with torch.no_grad():
        for blk in model.blocks:
            if blk.film is not None: blk.film.weight.normal_(0, 0.1); blk.film.bias.normal_(0, 0.1)
    fused = fuse_attention(model)
    assert S.product_kernels("fused", fused) == "aten"                              # torch's products: the split applies
    g = torch.Generator().manual_seed(n)
    text, tmask, audio = torch.randn(1, 5, 8, generator=g), torch.rand(1, 5, generator=g) > 0.3, torch.randn(1, 4 * n, 4, generator=g)
    tokens = torch.randint(0, 16, (1, n, 3), generator=g)
    tokens[torch.rand(tokens.shape, generator=g) < 0.4] = cfg.mask_id
    if padded: tokens[:, -7:] = cfg.pad_id
    threads, outs = torch.get_num_threads(), {}
    with torch.inference_mode():
        ctx = fused.condition(n, 1, text, tmask, audio)
        for t in (1, 2, 3):
            torch.set_num_threads(t)
            try: outs[t] = [fused.infer(tokens, ctx, head) for head in G.INFER_HEADS]
            finally: torch.set_num_threads(threads)
    flat = lambda o: [t for x in o for t in (x if isinstance(x, tuple) else (x,))]
    for t in (2, 3):
        for a, r in zip(flat(outs[t]), flat(outs[1])): assert torch.equal(a, r), (t, float((a - r).abs().max()))


@needs_kernels
def test_layer_norm_op_takes_16_rows_at_once_with_rowwise_moments_numbers():
    "dms::layer_norm_ grouped (16 rows' moments at once, as block_ takes them) gives row-by-row RowwiseMoments' numbers exactly, near F.layer_norm."
    g = torch.Generator().manual_seed(0)
    for d in (16, 48, 64, 256, 40, 272):                                           # 40 and 272: row by row only
        for rows in (1, 15, 16, 17, 225):
            for scale, shift in ((1e-3, 0.0), (1.0, 5.0), (1e3, -1e3)):
                x = torch.randn(rows, d, generator=g) * scale + shift
                w, b = torch.randn(d, generator=g), torch.randn(d, generator=g)
                ours, rowwise = torch.ops.dms.layer_norm_(x, w, b, 1e-5, True), torch.ops.dms.layer_norm_(x, w, b, 1e-5, False)
                assert torch.equal(ours, rowwise), (d, rows, scale, float((ours - rowwise).abs().max()))
                assert torch.allclose(ours, F.layer_norm(x, (d,), w, b, 1e-5), atol=1e-4, rtol=1e-4)
    with pytest.raises(RuntimeError, match=r"\(rows, d\)"): torch.ops.dms.layer_norm_(torch.randn(2, 3, 4), torch.ones(4), torch.ones(4), 1e-5, True)
    with pytest.raises(RuntimeError, match="weight and bias"): torch.ops.dms.layer_norm_(torch.randn(2, 4), torch.ones(5), torch.ones(4), 1e-5, True)


@needs_kernels
@pytest.mark.parametrize("threads", [1, 2])
def test_linear_op_gives_torchs_products_exactly(threads):
    "dms::linear_ (block_'s products: torch's BLAS call without its dispatch) equals torch.mm and torch.addmm bit for bit, with and without bias."
    g, old = torch.Generator().manual_seed(0), torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for rows in (1, 5, 16, 113, 225, 450):
            for k, n in ((64, 192), (64, 64), (128, 64), (64, 512)):
                x, w, b = torch.randn(rows, k, generator=g), torch.randn(n, k, generator=g), torch.randn(n, generator=g)
                assert torch.equal(torch.ops.dms.linear_(x, w, None), torch.mm(x, w.t()))
                assert torch.equal(torch.ops.dms.linear_(x, w, b), torch.addmm(b, x, w.t()))
    finally: torch.set_num_threads(old)
    with pytest.raises(RuntimeError, match="contiguous float32"): torch.ops.dms.linear_(torch.randn(4, 3), torch.randn(5, 4), None)
    with pytest.raises(RuntimeError, match="bias must be"): torch.ops.dms.linear_(torch.randn(4, 3), torch.randn(5, 3), torch.randn(4))


def _torch_step(net, h, x, scale, temperature, gen, valid):
    "The sampler's steps 1-2 after the trunk by torch's calls alone: head, code mask, guidance, Gumbel-max codes where x is masked."
    lg = G.head_logits(net, h)
    if valid is not None: lg = lg.masked_fill(~valid, -1e9)
    if scale is not None: lg = S.cfg_logits(*lg.float().chunk(2), scale)
    if temperature <= 0: codes = lg.argmax(-1)
    else: codes = (lg.float() / temperature).add_(K._torch_gumbel_(torch.rand(lg.shape, generator=gen))).argmax(-1)
    return torch.where(x == net.cfg.mask_id, codes, x)


@needs_kernels
@pytest.mark.parametrize("packed", [False, True], ids=["einsum", "onednn"])
@pytest.mark.parametrize("b,n,scale,temperature,some_codes", [(1, 30, 6.0, 1.0, False), (2, 30, 6.0, 0.37, True), (1, 30, None, 1.0, True),
                                                                (2, 30, None, 0.0, False), (1, 30, 3.0, 0.0, True), (3, 30, 6.0, 2.0, False),
                                                                (1, 1, None, 0.0, False), (1, 1, 6.0, 0.0, True), (1, 3, None, 1.0, False)])
def test_pick_codes_gives_torchs_codes(packed, b, n, scale, temperature, some_codes):
    "dms::pick_codes gives the codes of torch's head, guidance, temperature and Gumbel argmax bit for bit, masked positions only."
    if packed and not torch.backends.mkldnn.is_available(): pytest.skip("this torch has no oneDNN")
    sizes = (50, 40, 50) if some_codes else (50, 50, 50)                            # stream 1 with 40 of the 50 codes, or all
    torch.manual_seed(b); model = MotionGenerator(GeneratorConfig.tiny(codebook_sizes=sizes, text_dim=8, audio_dim=4)).eval()
    net = S.pack_linears(model) if packed else model
    g = torch.Generator().manual_seed(b)
    K, c = model.cfg.num_streams, model.head_w.shape[1]
    h = torch.randn(2 * b if scale is not None else b, K, n, model.cfg.dim, generator=g) * 3
    x = torch.randint(0, 40, (b, n, K), generator=g)
    x[torch.rand(b, n, K, generator=g) < 0.6] = model.cfg.mask_id
    valid = model.code_valid if some_codes else None
    assert some_codes == (valid is not None and not bool(model.code_valid.all()))
    with torch.inference_mode():
        ref = _torch_step(net, h, x, scale, temperature, torch.Generator().manual_seed(5), valid)
        ours = S._pick_codes(net, h, x, scale, temperature, torch.Generator().manual_seed(5))
        noise = S.rand((*x.shape, c), torch.Generator().manual_seed(5)) if temperature > 0 else None
        every_row = torch.ops.dms.pick_codes(h, net.head_w, net.head_b, net.__dict__.get("head_packed", []), valid, x,
                                             model.cfg.mask_id, scale, temperature, noise, 0)   # the head over all rows
    assert torch.equal(ours, ref), int((ours != ref).sum())
    assert torch.equal(every_row, ref), int((every_row != ref).sum())
    kept = x != model.cfg.mask_id
    assert torch.equal(ours[kept], x[kept])                                         # kept tokens stay
    assert not some_codes or bool((ours[:, :, 1] < 40).all())                      # no code outside its stream's codebook


@needs_kernels
def test_pick_codes_refuses_what_it_cannot_take():
    "Bad shapes and missing noise are refused with what was expected."
    torch.manual_seed(0); model = MotionGenerator(GeneratorConfig.tiny(codebook_sizes=(16, 16, 16), text_dim=8, audio_dim=4)).eval()
    h, x = torch.randn(2, 3, 5, model.cfg.dim), torch.full((1, 5, 3), model.cfg.mask_id)
    op, w, bias = torch.ops.dms.pick_codes, model.head_w.detach(), model.head_b.detach()
    with pytest.raises(RuntimeError, match="even batch"): op(h[:1], w, bias, [], None, x, model.cfg.mask_id, 6.0, 1.0, torch.rand(1, 5, 3, 16))
    with pytest.raises(RuntimeError, match=r"tokens must be \(b, n, k\) int64"): op(h, w, bias, [], None, x[:, :4], model.cfg.mask_id, 6.0, 0.0, None)
    with pytest.raises(RuntimeError, match="noise must be"): op(h, w, bias, [], None, x, model.cfg.mask_id, 6.0, 1.0, None)
    with pytest.raises(RuntimeError, match=r"w must be \(k, c, d\)"): op(h, w[:2], bias, [], None, x, model.cfg.mask_id, 6.0, 0.0, None)


@needs_kernels
def test_gumbel_keeps_torchs_calls_where_the_op_disagrees(monkeypatch, caplog):
    "gumbel_ is torch's six calls' noise; an op that computes otherwise is noticed once, with a warning, and torch's calls are used."
    u = torch.rand(4, 75, 3, 512, generator=torch.Generator().manual_seed(3)); u[0, 0, 0, :3] = torch.tensor([0.0, 1e-30, 1.0])
    assert torch.equal(K.gumbel_(u.clone()), K._torch_gumbel_(u.clone()))
    monkeypatch.delitem(K._STATE, "gumbel_agrees", raising=False)
    monkeypatch.setattr(torch.ops.dms, "gumbel_", lambda t: t.fill_(0.0))          # an op that computes something else
    with caplog.at_level(logging.WARNING, logger="dms"):
        assert torch.equal(K.gumbel_(u.clone()), K._torch_gumbel_(u.clone()))
    assert K._STATE["gumbel_agrees"] is False and not K.pick_agrees() and "does not match" in caplog.text


@needs_kernels
@pytest.mark.parametrize("cfg", [GeneratorConfig.tiny(text_dim=8, audio_dim=4), WIDE], ids=["tiny", "small"])
def test_sampler_picks_codes_in_one_call_with_torchs_tokens(cfg, cond, monkeypatch):
    "kernels='fused' takes dms::pick_codes on each step whose logits are not read after, and decodes the tokens of torch's step calls."
    torch.manual_seed(0); model = MotionGenerator(cfg).eval()
    calls, orig = [], torch.ops.dms.pick_codes
    monkeypatch.setattr(torch.ops.dms, "pick_codes", lambda *a: calls.append(a[0].shape[0]) or orig(*a))
    settings = [dict(steps=6, guidance_until=0.5, critic_until=0.5), dict(steps=4, guidance=0.0), dict(steps=5, temperature=0.0),
                dict(steps=4, use_critic=False)]
    ours = [[sample(model, 12, seed=s, kernels="fused", **kw, **cond) for s in range(2)] for kw in settings]
    # 6 steps, critic for 3: steps 0-2 and the last in one call (guided batch 4 for the first 3); no critic: the last only
    assert calls == [4, 4, 4, 2] * 2 + [2] * 8 + [4] * 10 + [4] * 2, calls
    calls.clear()
    sample(model, 12, seed=0, kernels="fused", steps=3, top_k=5, **cond)            # a top-k filter reads the logits: torch's calls
    assert not calls
    monkeypatch.setattr(S, "pick_agrees", lambda: False)                            # torch's step calls throughout
    for kw, runs in zip(settings, ours):
        for s, x in enumerate(runs): assert torch.equal(sample(model, 12, seed=s, kernels="fused", **kw, **cond), x), kw


@needs_kernels
@pytest.mark.parametrize("temperature", [0.0, 1.0])
def test_pick_codes_rounds_the_guidance_as_torch_does(temperature):
    "Guided logits a few ulps apart: a multiply and a subtraction fused into one rounding would pick other codes than torch's calls."
    torch.manual_seed(0); model = MotionGenerator(GeneratorConfig.tiny(codebook_sizes=(256, 256, 256), text_dim=8, audio_dim=4)).eval()
    g = torch.Generator().manual_seed(11)
    K, c, d, n, s = 3, 256, model.cfg.dim, 16, 6.0
    cond = torch.rand(K, c, n, generator=g) * 8 - 4                                  # (1 + s) c - s u = 1 for every code, to rounding
    uncond = ((1 + s) * cond.double() - 1) / s
    w = torch.zeros(K, c, d); w[..., :n], w[..., 32:32 + n] = cond, uncond.float()
    h = torch.zeros(2, K, n, d)                                                      # position t of the cond sample reads column t,
    h[0, :, range(n), range(n)] = 1; h[1, :, range(n), [32 + t for t in range(n)]] = 1   # of the uncond one 32 + t
    with torch.no_grad(): model.head_w.copy_(w); model.head_b.zero_()
    x = torch.full((1, n, K), model.cfg.mask_id)
    with torch.inference_mode():
        ref = _torch_step(model, h, x, s, temperature, torch.Generator().manual_seed(2), None)
        ours = S._pick_codes(model, h, x, s, temperature, torch.Generator().manual_seed(2))
        guided = S.cfg_logits(*G.head_logits(model, h).chunk(2), s)
    assert float(guided.max() - guided.min()) < 1e-5                                 # the near-ties the test is built on
    assert torch.equal(ours, ref), int((ours != ref).sum())


@needs_kernels
@pytest.mark.parametrize("exact", [True, False])
def test_pick_codes_gathers_the_masked_rows_only_where_that_is_exact(exact, cond, monkeypatch):
    "The head multiplies the masked rows alone (padded to 16) where head_rows_exact says so, all rows otherwise; the same tokens."
    torch.manual_seed(0); model = MotionGenerator(GeneratorConfig.tiny(text_dim=8, audio_dim=4)).eval()
    if exact and not G.head_rows_exact(model): pytest.skip("gathered rows of the head do not give all rows' numbers on this machine")
    kw = dict(steps=5, kernels="fused", **cond)
    with monkeypatch.context() as m:
        m.setattr(S, "pick_agrees", lambda: False)                                  # torch's step calls
        ref = [sample(model, 12, seed=s, **kw) for s in range(2)]
    rows, orig = [], torch.ops.dms.pick_codes
    monkeypatch.setattr(torch.ops.dms, "pick_codes", lambda *a: rows.append(a[-1]) or orig(*a))
    monkeypatch.setattr(S, "head_rows_exact", lambda net, m=16: exact)
    ours = [sample(model, 12, seed=s, **kw) for s in range(2)]
    assert rows == [16 if exact else 0] * 10
    assert [torch.equal(a, b) for a, b in zip(ours, ref)] == [True, True]


@needs_kernels
@pytest.mark.parametrize("n, guidance, known, skipped", [
    (20, 6.0, 0, 36),    # step 2 of 2: floor(20 cos(pi/4)) = 14 masked a stream, 28 of 40 guided rows made: 3 x 12 left out
    (10, 6.0, 0, 12),    # 7 masked, 14 rows padded to 16 of 20: 3 x 4
    (20, 0.0, 0, 12),    # unguided: 14 masked padded to 16 of 20 rows: 3 x 4
    (10, 0.0, 0, 0),     # a stream of 10 rows is under 16: all rows made
    (20, 6.0, 5, 54),    # 5 tokens of the body kept: 15 then 10 masked there, 40 - 30 + 40 - 20, and 12 + 12 in the hands
])
def test_sample_counts_the_head_rows_its_step_kernel_leaves_out(n, guidance, known, skipped, monkeypatch):
    "`stats['head_rows_skipped']`: the rows of the logits head `dms::pick_codes` does not multiply, counted by hand for two steps."
    torch.manual_seed(0); model = MotionGenerator(GeneratorConfig.tiny(text_dim=8, audio_dim=4)).eval()
    text = torch.randn(1, 5, 8)
    km = torch.zeros(1, n, 3, dtype=torch.bool); km[0, :known, 0] = True
    kn = torch.zeros(1, n, 3, dtype=torch.long)
    for exact in (True, False):
        monkeypatch.setattr(S, "head_rows_exact", lambda net, m=16: exact)
        st = {}
        sample(model, n, text=text, steps=2, guidance=guidance, kernels="fused", known=kn, known_mask=km, stats=st)
        assert (st["evals"], st.get("head_rows_skipped", 0)) == (3, skipped if exact else 0)
    st = {}
    sample(model, n, text=text, steps=2, guidance=guidance, kernels="aten", stats=st)   # torch's steps make every row
    assert "head_rows_skipped" not in st


@needs_kernels
def test_sampling_benchmark_takes_the_skipped_head_rows_off_its_flops(monkeypatch):
    "The benchmark's FLOPs of a fused sample are the eager count less 2 d c a skipped row; torch's steps skip none."
    from dms import bench
    monkeypatch.setattr(S, "head_rows_exact", lambda net, m=16: True)
    fused = bench.bench_sampling("tiny", seconds=2, steps=4, repeats=1, ar=False, kernels="fused")
    aten = bench.bench_sampling("tiny", seconds=2, steps=4, repeats=1, ar=False, kernels="aten")
    assert aten["head_gflop_skipped"] == 0 and fused["head_gflop_skipped"] > 0
    assert abs(fused["mlm_gflop"] + fused["head_gflop_skipped"] - aten["mlm_gflop"]) < 2e-4   # the same eager count
    assert fused["mlm_gflop"] < aten["mlm_gflop"]


@needs_kernels
@pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="no oneDNN in this torch")
def test_fuse_attention_after_pack_linears_is_the_same_network(cond):
    "`fuse_attention(pack_linears(m))` (once a deepcopy of oneDNN's opaque weights) equals `pack_linears(fuse_attention(m))`: the blocks run in one op with the packed weights, shared, not copied."
    torch.manual_seed(0)
    model = MotionGenerator(WIDE).eval()
    packed = G.pack_linears(model)
    a, b = fuse_attention(packed), G.pack_linears(fuse_attention(model))
    for blk, src in zip(a.blocks, packed.blocks):
        assert "fused_packed" in blk.__dict__ and blk.ff[0].packed is src.ff[0].packed
    toks = torch.randint(0, 16, (2, 6, 3))
    with torch.inference_mode():
        ca, cb = a.condition(6, 2, **cond), b.condition(6, 2, **cond)
        for head in ("logits", "critic"): assert torch.equal(a.infer(toks, ca, head=head), b.infer(toks, cb, head=head)), head

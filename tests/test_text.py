"Integration, bad-input and property tests for dms.text (tiny random encoders + the bundled MiniLM)."
import warnings
import pytest
import torch
from hypothesis import given, settings, strategies as st, HealthCheck

from dms.text import (TextBatch, HFTextEncoder, CachedTextEncoder, check_texts, default_text_encoder,
                      load_text_encoder, masked_mean_pool, tiny_text_encoder, minilm_dir)

torch.set_num_threads(1)
CAPS = ["a person walks forward", "someone jumps", "a dancer spins around twice quickly"]


@pytest.fixture(scope="module")
def tiny():
    torch.manual_seed(0)
    return {k: tiny_text_encoder(k, dim=16) for k in ("t5", "clip", "bert")}


@pytest.fixture(scope="module")
def mini():
    return default_text_encoder()


@pytest.mark.parametrize("bad, msg", [
    (None, "must be a string or a list of strings, got NoneType"),
    (5, "got int"),
    (["ok", None], "texts[1] must be a string, got NoneType"),
    (["ok", b"bytes"], "texts[1] must be a string, got bytes"),
    ([], "empty list"),
    ([""], "texts[0] is empty or whitespace-only"),
    (["fine", " \t\n"], "texts[1] is empty or whitespace-only"),
])
def test_bad_captions_rejected(tiny, bad, msg):
    with pytest.raises(ValueError, match=None) as e:
        tiny["bert"].encode(bad)
    assert msg in str(e.value)


@pytest.mark.parametrize("kind", ["t5", "clip", "bert"])
def test_shapes_and_mask(tiny, kind):
    enc = tiny[kind]
    tb = enc.encode(CAPS)
    lens = [len(enc.tokenizer(c)["input_ids"]) for c in CAPS]
    assert tb.tokens.shape == (3, max(lens), 16) and tb.tokens.dtype == torch.float32
    assert tb.mask.dtype == torch.bool and tb.mask.sum(1).tolist() == lens
    assert torch.allclose(tb.pooled.norm(dim=-1), torch.ones(3), atol=1e-5)
    assert torch.allclose(tb.pooled, masked_mean_pool(tb.tokens, tb.mask), atol=1e-6)
    assert enc.dim == 16 and len(tb) == 3 and tb.dim == 16


def test_single_string_and_empty_allowed(tiny):
    assert len(tiny["t5"].encode("a person waves")) == 1
    tb = tiny["bert"].encode(["", "walk"], allow_empty=True)
    assert tb.mask[0].sum() == 2  # [CLS] [SEP]
    assert torch.isfinite(tb.pooled).all()


def test_padding_invariance(tiny):
    for enc in tiny.values():
        alone = enc.encode(CAPS[1])
        both = enc.encode(CAPS)
        n = int(alone.mask.sum())
        assert torch.allclose(both.tokens[1, :n], alone.tokens[0, :n], atol=1e-5), enc.name


def test_truncation_warns(tiny):
    with pytest.warns(UserWarning, match="limit of 77 tokens were truncated"):
        tb = tiny["clip"].encode(["jump " * 300, "run"])
    assert tb.tokens.shape[1] == 77 and tb.mask[0].all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tiny["clip"].encode(["short"])  # no warning below the limit


def test_max_length_argument(tiny):
    enc = HFTextEncoder(tiny["bert"].model, tiny["bert"].tokenizer, max_length=8)
    assert enc.max_length == 8
    with pytest.warns(UserWarning, match="limit of 8 tokens"):
        assert enc.encode(["one two three four five six seven eight nine"]).tokens.shape[1] == 8


def test_textbatch_select(tiny):
    tb = tiny["bert"].encode(CAPS)
    sub = tb[1]
    assert len(sub) == 1 and sub.tokens.shape[1] == int(tb.mask[1].sum())
    assert torch.equal(sub.pooled[0], tb.pooled[1])


@pytest.mark.parametrize("kind", ["t5", "clip", "bert"])
def test_roundtrip_through_local_folder(tiny, kind, tmp_path):
    enc = tiny[kind]
    enc.model.save_pretrained(tmp_path); enc.tokenizer.save_pretrained(tmp_path)
    loaded = load_text_encoder(tmp_path)
    assert type(loaded.model) is type(enc.model)
    assert load_text_encoder(loaded.name).name == loaded.name      # the name reloads the same folder
    assert torch.allclose(loaded.encode(CAPS).tokens, enc.encode(CAPS).tokens, atol=1e-5)


def test_missing_model_errors(tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="no config.json"):
        load_text_encoder(tmp_path)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(FileNotFoundError) as e:
        load_text_encoder("no-such-org/no-such-model", allow_download=True, cache_dir=tmp_path)
    msg = str(e.value)
    assert "local_files_only=True" in msg and str(tmp_path) in msg and "huggingface-cli download" in msg


def test_cache_memory_disk_and_eviction(tiny, tmp_path):
    enc = tiny["bert"]
    ref = enc.encode(CAPS)
    c = CachedTextEncoder(enc, cache_dir=tmp_path)
    out = c.encode(CAPS + CAPS[:1])
    assert (c.misses, c.hits) == (3, 1)
    assert torch.allclose(out.tokens[:3], ref.tokens, atol=1e-5) and torch.equal(out.mask[:3], ref.mask)
    assert len(list(tmp_path.glob("*.safetensors"))) == 3
    assert not list(tmp_path.glob("*.tmp"))  # atomic writes leave no temp files
    c2 = CachedTextEncoder(enc, cache_dir=tmp_path)
    assert torch.allclose(c2.encode(CAPS).pooled, ref.pooled, atol=1e-5) and c2.misses == 0
    small = CachedTextEncoder(enc, max_items=2)
    small.encode(CAPS)
    assert len(small.memory) == 2
    # a different model must not hit another model's entries
    other = CachedTextEncoder(tiny["t5"], cache_dir=tmp_path)
    other.encode(CAPS)
    assert other.misses == 3


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.text(min_size=1, max_size=40).filter(lambda s: s.strip()), min_size=1, max_size=4))
def test_arbitrary_unicode_captions(tiny, texts):
    tb = tiny["bert"].encode(texts)
    assert tb.tokens.shape[0] == len(texts) and torch.isfinite(tb.tokens).all()
    assert (tb.mask.sum(1) >= 2).all()                     # at least [CLS] and [SEP]
    assert not tb.tokens[~tb.mask].abs().sum()             # padding stays zero


def test_minilm_default(mini):
    assert mini.dim == 384 and mini.max_length == 256 and default_text_encoder() is mini
    assert (minilm_dir() / "model.safetensors").exists()


def test_minilm_ranks_paraphrases_above_unrelated(mini):
    caps = ["a person walks forward slowly", "someone is strolling ahead at a slow pace",
            "a man jumps up and down", "someone leaps into the air several times",
            "a woman waves with her right hand", "someone raises the right arm and waves hello",
            "a person sits down on a chair", "somebody takes a seat"]
    p = mini.encode(caps).pooled
    sim = p @ p.T
    for i in range(len(caps)):
        mate = i ^ 1
        others = [j for j in range(len(caps)) if j not in (i, mate)]
        assert sim[i, mate] > sim[i, others].max(), (caps[i], caps[mate])


def test_minilm_matches_sentence_transformers_pipeline(mini):
    # all-MiniLM-L6-v2 = mean pooling + L2 normalize: pooled must equal that computed by hand from the raw model
    enc = mini.tokenizer(CAPS, padding=True, return_tensors="pt")
    with torch.no_grad():
        h = mini.model(**enc).last_hidden_state
    m = enc["attention_mask"].unsqueeze(-1).float()
    ref = torch.nn.functional.normalize((h * m).sum(1) / m.sum(1), dim=-1)
    assert torch.allclose(mini.encode(CAPS).pooled, ref, atol=1e-5)


def test_full_clip_checkpoint_loads_text_tower(tmp_path, capfd):
    from transformers import CLIPConfig, CLIPModel
    tok = tiny_text_encoder("bert", dim=16).tokenizer
    tc = dict(vocab_size=tok.vocab_size, hidden_size=16, intermediate_size=32, num_hidden_layers=1,
              num_attention_heads=2, max_position_embeddings=77, bos_token_id=tok.cls_token_id, eos_token_id=tok.sep_token_id)
    vc = dict(hidden_size=16, intermediate_size=32, num_hidden_layers=1, num_attention_heads=2, image_size=32, patch_size=16)
    full = CLIPModel(CLIPConfig(text_config=tc, vision_config=vc, projection_dim=8)).eval()
    full.save_pretrained(tmp_path); tok.save_pretrained(tmp_path)
    capfd.readouterr()
    enc = load_text_encoder(tmp_path)
    out = capfd.readouterr()
    assert "UNEXPECTED" not in out.out + out.err       # the vision weights are skipped quietly
    ids = tok(CAPS, padding=True, return_tensors="pt")
    with torch.no_grad():
        ref = full.text_model(input_ids=ids["input_ids"], attention_mask=ids["attention_mask"]).last_hidden_state
    m = ids["attention_mask"].bool()
    assert type(enc.model).__name__ == "CLIPTextModel" and enc.max_length == 77
    assert torch.allclose(enc.encode(CAPS).tokens[m], ref[m], atol=1e-5)


def test_clap_checkpoint_native_pooling(tmp_path):
    from transformers import ClapConfig, ClapModel, ClapTextConfig, ClapAudioConfig
    tok = tiny_text_encoder("bert", dim=16).tokenizer
    tc = ClapTextConfig(vocab_size=tok.vocab_size, hidden_size=16, num_hidden_layers=1, num_attention_heads=2,
                        intermediate_size=32, projection_hidden_size=16, pad_token_id=tok.pad_token_id)
    ac = ClapAudioConfig(hidden_size=32, depths=[1, 1], num_attention_heads=[2, 2], window_size=8, spec_size=256,
                         num_mel_bins=64, patch_embeds_hidden_size=16, projection_hidden_size=16, enable_fusion=False)
    full = ClapModel(ClapConfig(text_config=tc.to_dict(), audio_config=ac.to_dict(), projection_dim=8)).eval()
    full.save_pretrained(tmp_path); tok.save_pretrained(tmp_path)
    enc = load_text_encoder(tmp_path, pooling="native")
    assert enc.pooled_dim == 8 and enc.dim == 16
    ids = tok(CAPS, padding=True, return_tensors="pt")
    with torch.no_grad():
        ref = full.get_text_features(input_ids=ids["input_ids"], attention_mask=ids["attention_mask"])
    ref = getattr(ref, "pooler_output", ref)
    assert torch.allclose(enc.encode(CAPS).pooled, torch.nn.functional.normalize(ref, dim=-1), atol=1e-5)
    with pytest.raises(ValueError, match="pooling='native' is defined for CLIP and CLAP"):
        load_text_encoder(minilm_dir(), pooling="native")


def test_cache_keeps_native_pooled(tmp_path):
    from transformers import CLIPTextConfig, CLIPTextModelWithProjection
    tok = tiny_text_encoder("bert", dim=16).tokenizer
    proj = CLIPTextModelWithProjection(CLIPTextConfig(vocab_size=tok.vocab_size, hidden_size=16, intermediate_size=32,
        num_hidden_layers=1, num_attention_heads=2, projection_dim=8, bos_token_id=tok.cls_token_id,
        eos_token_id=tok.sep_token_id))
    enc = HFTextEncoder(proj, tok, pooling="native")
    ref = enc.encode(CAPS)
    c = CachedTextEncoder(enc, cache_dir=tmp_path)
    c.encode(CAPS)
    again = CachedTextEncoder(enc, cache_dir=tmp_path).encode(CAPS)
    assert again.pooled.shape == (3, 8) and torch.allclose(again.pooled, ref.pooled, atol=1e-5)


def test_cache_separates_models_with_the_same_name(tmp_path):
    torch.manual_seed(1); a = tiny_text_encoder("bert", dim=16)
    torch.manual_seed(2); b = tiny_text_encoder("bert", dim=16)
    assert a.name == b.name
    CachedTextEncoder(a, cache_dir=tmp_path).encode(CAPS)
    cb = CachedTextEncoder(b, cache_dir=tmp_path)
    out = cb.encode(CAPS)
    assert cb.misses == 3 and torch.allclose(out.pooled, b.encode(CAPS).pooled, atol=1e-5)


def test_tokenizer_without_pad_token(tiny):
    tok = tiny["bert"].tokenizer
    import copy
    t2 = copy.deepcopy(tok); t2.pad_token = None
    enc = HFTextEncoder(tiny["bert"].model, t2)
    tb = enc.encode(CAPS)
    assert tb.mask.sum(1).tolist() == [len(tok(c)["input_ids"]) for c in CAPS]


# ---------------------------------------------------------------- lazy loading + caption cache on disk (dms demo)
def test_cached_minilm_equals_eager_and_skips_loading(tmp_path):
    from dms.text import cached_text_encoder, folder_fingerprint
    mini = load_text_encoder("all-MiniLM-L6-v2")            # what DMS.from_pretrained loaded before the cache
    lazy = cached_text_encoder("all-MiniLM-L6-v2", cache=tmp_path)
    assert lazy.encoder._encoder is None and (lazy.name, lazy.dim, lazy.max_length) == (mini.name, mini.dim, mini.max_length)
    for i, cap in enumerate(CAPS):                       # one caption at a time, as the pipeline encodes a prompt
        got, ref = lazy.encode([cap]), mini.encode([cap])
        assert torch.equal(got.mask, ref.mask) and torch.allclose(got.tokens, ref.tokens, atol=1e-6)
        assert torch.allclose(got.pooled, ref.pooled, atol=1e-6)
    again = cached_text_encoder("minilm", cache=tmp_path)   # a second process: from disk, the model never loads
    out = again.encode(CAPS[:1])
    assert again.encoder._encoder is None and again.misses == 0
    assert torch.allclose(out.tokens, mini.encode(CAPS[:1]).tokens, atol=1e-6)
    assert folder_fingerprint(minilm_dir()) == again.fingerprint


def test_cached_encoder_key_follows_the_model_folder(tiny, tmp_path):
    from dms.text import cached_text_encoder
    src = tmp_path / "bert"; tiny["bert"].model.save_pretrained(src); tiny["bert"].tokenizer.save_pretrained(src)
    a = cached_text_encoder(src, cache=tmp_path / "c"); a.encode(CAPS)
    torch.manual_seed(1)
    other = tiny_text_encoder("bert", dim=16); other.model.save_pretrained(src)      # new weights, same folder
    b = cached_text_encoder(src, cache=tmp_path / "c")
    assert b.fingerprint != a.fingerprint
    got = b.encode(CAPS)
    assert b.misses == len(CAPS) and torch.allclose(got.pooled, other.encode(CAPS).pooled, atol=1e-5)
    with pytest.raises(ValueError, match="no d_model or hidden_size"):
        bad = tmp_path / "bad"; bad.mkdir(); (bad / "config.json").write_text("{}")
        cached_text_encoder(bad, cache=tmp_path / "c")
    assert isinstance(cached_text_encoder(src, cache=False), HFTextEncoder)

"Integration, bad-input and property tests for dms.audio (loader on generated audio bytes, alignment, backends)."
import io
import numpy as np
import pytest
import soundfile as sf
import torch
from hypothesis import given, settings, strategies as st, HealthCheck

from dms.audio import (AudioFeatures, LibrosaFeatures, EncodecFeatures, ClapFeatures, load_audio, prepare_wave,
                       synth_beat_track, click_track, beat_times, natural_frames, fit_frames, resample_frames,
                       load_encodec, load_clap, tiny_clap, tiny_encodec, get_audio_features, fit_audio_stats)

torch.set_num_threads(1)


def wav_bytes(data, sr, fmt="WAV", subtype="PCM_16"):
    buf = io.BytesIO()
    sf.write(buf, data, sr, format=fmt, subtype=subtype)
    return buf.getvalue()


@pytest.fixture(scope="module")
def lib():
    return LibrosaFeatures()


@pytest.fixture(scope="module")
def codec():
    return tiny_encodec(dim=16)


# ---------------------------------------------------------------- loader
@pytest.mark.parametrize("fmt, subtype", [("WAV", "PCM_U8"), ("WAV", "PCM_16"), ("WAV", "PCM_24"), ("WAV", "PCM_32"),
                                          ("WAV", "FLOAT"), ("WAV", "DOUBLE"), ("FLAC", "PCM_16"), ("FLAC", "PCM_24"),
                                          ("OGG", "VORBIS")])
def test_formats_roundtrip(fmt, subtype):
    sr = 16000
    x = 0.5 * np.sin(2 * np.pi * 440 * np.arange(sr // 2) / sr)
    w, r = load_audio(wav_bytes(x, sr, fmt, subtype))
    assert r == sr and w.dtype == np.float32 and w.ndim == 1
    if fmt == "OGG":
        assert abs(len(w) - len(x)) < 2048 and np.corrcoef(w[:len(x) // 2], x[:len(x) // 2])[0, 1] > 0.9
    else:
        tol = {"PCM_U8": 1 / 64}.get(subtype, 1e-3)
        assert len(w) == len(x) and np.abs(w - x).max() < tol


@pytest.mark.parametrize("sr", [8000, 22050, 44100, 96000])
def test_resample_any_rate(sr):
    x = np.sin(2 * np.pi * 100 * np.arange(sr) / sr)          # 1 s of 100 Hz
    w, r = load_audio(wav_bytes(x, sr), sample_rate=15360)
    assert r == 15360 and abs(len(w) - 15360) <= 1
    spec = np.abs(np.fft.rfft(w))
    assert abs(np.argmax(spec) - 100) <= 1                     # the tone keeps its pitch (1 Hz bins)


def test_stereo_downmix_and_layouts():
    left, right = np.full(1000, 0.25), np.full(1000, 0.75)
    w, _ = load_audio(wav_bytes(np.stack([left, right], 1), 8000))
    assert np.allclose(w, 0.5, atol=1e-3)
    a, _ = prepare_wave(np.stack([left, right]), 8000)         # (c, n)
    b, _ = prepare_wave(np.stack([left, right], 1), 8000)      # (n, c)
    assert np.allclose(a, 0.5) and np.allclose(b, 0.5) and len(a) == len(b) == 1000


def test_path_and_file_object(tmp_path):
    p = tmp_path / "a.wav"
    sf.write(p, np.zeros(800), 8000)
    assert load_audio(p)[1] == 8000 and len(load_audio(str(p))[0]) == 800
    with open(p, "rb") as f:
        assert len(load_audio(f)[0]) == 800


@pytest.mark.parametrize("make, exc, msg", [
    (lambda t: b"", ValueError, "could not be decoded as audio"),
    (lambda t: b"RIFF\x00\x00\x00\x00WAVEjunkjunk", ValueError, "could not be decoded as audio"),
    (lambda t: b"%PDF-1.4 not audio at all" * 20, ValueError, "could not be decoded as audio"),
    (lambda t: wav_bytes(np.zeros((0, 1)), 8000), ValueError, "contains no audio samples"),
    (lambda t: wav_bytes(np.array([0.0, np.nan, 0.1]), 8000, subtype="FLOAT"), ValueError, "NaN or infinite"),
    (lambda t: wav_bytes(np.array([0.0, np.inf, 0.1]), 8000, subtype="DOUBLE"), ValueError, "NaN or infinite"),
    (lambda t: t / "missing.wav", FileNotFoundError, "does not exist"),
    (lambda t: 12345, ValueError, "must be a path, bytes or a file object"),
])
def test_bad_sources(tmp_path, make, exc, msg):
    with pytest.raises(exc, match=msg):
        load_audio(make(tmp_path))


def test_text_file_with_wav_name(tmp_path):
    p = tmp_path / "fake.wav"
    p.write_text("hello, I am not a sound")
    with pytest.raises(ValueError, match=f"file {p} could not be decoded"):
        load_audio(p)


@pytest.mark.parametrize("rate", [0, -16000, 16000.5, "16000", True, None])
def test_bad_sample_rates(rate):
    with pytest.raises(ValueError, match="sample_rate of wave must be a positive integer"):
        prepare_wave(np.zeros(100), rate)


def test_bad_wave_arrays():
    with pytest.raises(ValueError, match="1-d"):
        prepare_wave(np.zeros((2, 3, 4)), 8000)
    with pytest.raises(ValueError, match="no audio samples"):
        prepare_wave(np.zeros(0), 8000)
    with pytest.raises(ValueError, match="wave must be array-like"):
        prepare_wave(["a", "b"], 8000)


SUBTYPES = st.sampled_from(["PCM_U8", "PCM_16", "PCM_24", "PCM_32", "FLOAT", "DOUBLE"])


@settings(max_examples=40, deadline=None)
@given(sr=st.integers(4000, 96000), channels=st.integers(1, 3), n=st.integers(1, 3000), subtype=SUBTYPES,
       seed=st.integers(0, 2**16), target=st.sampled_from([None, 15360, 24000]))
def test_property_valid_wav_bytes(sr, channels, n, subtype, seed, target):
    x = np.random.default_rng(seed).uniform(-0.9, 0.9, (n, channels))
    w, r = load_audio(wav_bytes(x, sr, subtype=subtype), sample_rate=target)
    assert w.dtype == np.float32 and w.ndim == 1 and np.isfinite(w).all()
    if target is None:
        tol = 1 / 64 if subtype == "PCM_U8" else 1e-3
        assert r == sr and len(w) == n and np.abs(w - x.mean(1)).max() < tol
    else:
        assert r == target and abs(len(w) - n * target / sr) <= 1


@settings(max_examples=60, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2**16))
def test_property_malformed_wav_bytes(data, seed):
    good = wav_bytes(np.random.default_rng(seed).uniform(-0.5, 0.5, 400), 8000)
    mode = data.draw(st.sampled_from(["truncate", "flip", "garbage"]))
    if mode == "truncate":
        bad = good[:data.draw(st.integers(0, len(good) - 1))]
    elif mode == "flip":
        b = bytearray(good)
        for i in data.draw(st.lists(st.integers(0, 63), min_size=1, max_size=8)):
            b[i] ^= data.draw(st.integers(1, 255))
        bad = bytes(b)
    else:
        bad = data.draw(st.binary(max_size=200))
    try:
        w, r = load_audio(bad)
    except ValueError as e:                                     # the only allowed failure, with a clear message
        assert "audio" in str(e)
    else:                                                      # or a valid decode (e.g. a flip in the data chunk)
        assert w.ndim == 1 and len(w) > 0 and np.isfinite(w).all() and r > 0


# ---------------------------------------------------------------- helpers
def test_synth_and_clicks():
    x = synth_beat_track(bpm=90, seconds=3.0, sample_rate=16000, seed=3)
    assert x.shape == (48000,) and x.dtype == np.float32 and np.abs(x).max() <= 0.9 + 1e-6
    assert not np.array_equal(x, synth_beat_track(bpm=90, seconds=3.0, sample_rate=16000, seed=4))
    c = click_track([0.5], 1.0, 1000)
    assert np.flatnonzero(c)[0] == 500
    assert np.allclose(beat_times(60, 3.0, offset=0.25), [0.25, 1.25, 2.25])
    with pytest.raises(ValueError, match="bpm and seconds must be positive"):
        beat_times(0, 3.0)


def test_fit_frames_and_natural_frames():
    assert natural_frames(44100, 44100) == 31 and natural_frames(1469, 44100) == 1
    f, v = fit_frames(np.ones((3, 2), np.float32), 5)
    assert f.shape == (5, 2) and v.tolist() == [True] * 3 + [False] * 2
    with pytest.raises(ValueError, match="num_frames must be >= 1"):
        fit_frames(np.ones((3, 2), np.float32), 0)


@given(src_fps=st.sampled_from([50.0, 75.0, 86.13, 30.0, 12.5]), f=st.integers(2, 300), seed=st.integers(0, 999))
@settings(max_examples=30, deadline=None)
def test_property_resample_frames_is_a_convex_average(src_fps, f, seed):
    x = np.random.default_rng(seed).standard_normal((f, 3)).astype(np.float32)
    t = natural_frames(int(f / src_fps * 1000), 1000)
    y = resample_frames(x, src_fps, t)
    assert y.shape == (t, 3) and np.isfinite(y).all()
    assert (y <= x.max(0) + 1e-5).all() and (y >= x.min(0) - 1e-5).all()
    assert np.allclose(resample_frames(np.full((f, 3), 2.0), src_fps, t), 2.0, atol=1e-5)


# ---------------------------------------------------------------- librosa backend
@pytest.mark.parametrize("sr", [15360, 22050, 48000])
def test_click_lands_in_its_frame(lib, sr):
    rng = np.random.default_rng(sr)
    clicks = np.sort(rng.uniform(0.3, 3.7, 4))
    clicks = clicks[np.diff(clicks, prepend=0) > 0.25]         # keep clicks apart
    feats = lib(click_track(clicks, 4.0, sample_rate=sr), sr)
    env = feats[:, lib.slices["envelope"]][:, 0]
    for c in clicks:
        f = int(round(30 * c))
        assert abs(int(np.argmax(env[f - 6:f + 7])) - 6) <= 1, (c, sr)


def test_librosa_shapes_and_lengths(lib):
    x = synth_beat_track(seconds=2.0, sample_rate=22050)
    full = lib(x, 22050)
    assert full.shape == (61, 35) and full.dtype == np.float32 and np.isfinite(full).all()
    f, valid = lib.features_with_mask(x, 22050, num_frames=90)
    assert f.shape == (90, 35) and valid.sum() == 61 and not f[61:].any()
    assert np.allclose(lib(x, 22050, num_frames=40), full[:40])
    onehots = full[:, 33:]
    assert set(np.unique(onehots)) <= {0.0, 1.0}


def test_librosa_silence_stereo_and_short(lib):
    silent = lib(np.zeros(22050), 22050)
    assert np.isfinite(silent).all() and silent[:, 33:].sum() == 0   # no onsets, no beats in silence
    st_ = lib(np.stack([np.zeros(22050), synth_beat_track(seconds=1.0)]), 22050)
    assert st_.shape == (31, 35)
    with pytest.raises(ValueError, match="shorter than one motion frame"):
        lib(np.zeros(500), 16000)
    with pytest.raises(ValueError, match="NaN"):
        lib(np.array([0.0] * 999 + [np.nan]), 16000)


def test_librosa_config():
    with pytest.raises(ValueError, match="must be 30 fps"):
        LibrosaFeatures(sample_rate=22050, hop_length=512)
    assert LibrosaFeatures(n_mfcc=13).dim == 28


def test_beats_of_beat_track(lib):
    x = synth_beat_track(bpm=120, seconds=6.0)
    beats = np.flatnonzero(lib(x, 22050)[:, lib.slices["beat"]][:, 0])
    true = np.round(30 * beat_times(120, 6.0)).astype(int)
    dist = np.abs(true[:, None] - beats[None]).min(1)
    assert (dist[1:-1] <= 1).all(), (true, beats)


def test_from_file_cache(lib, tmp_path, monkeypatch):
    p = tmp_path / "beat.wav"
    sf.write(p, synth_beat_track(seconds=1.0), 22050)
    cache = tmp_path / "cache"; cache.mkdir()
    a = lib.from_file(p, cache_dir=cache)
    assert len(list(cache.glob("*.npy"))) == 1
    monkeypatch.setattr(LibrosaFeatures, "compute", lambda *a, **k: (_ for _ in ()).throw(AssertionError("recomputed")))
    b = lib.from_file(p, cache_dir=cache, num_frames=20)
    assert np.array_equal(a[:20], b)
    with pytest.raises(AssertionError, match="recomputed"):   # other settings -> other key
        LibrosaFeatures(start_bpm=90.0).from_file(p, cache_dir=cache)
    with pytest.raises(AssertionError, match="recomputed"):   # changed file -> other key
        sf.write(p, synth_beat_track(seconds=1.0, seed=5), 22050)
        lib.from_file(p, cache_dir=cache)
    with pytest.raises(FileNotFoundError, match="cache_dir"):
        lib.from_file(p, cache_dir=tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        lib.from_file(tmp_path / "nope.wav")


# ---------------------------------------------------------------- encodec / clap
@pytest.mark.parametrize("kind", ["quantized", "latent"])
def test_encodec_shapes(codec, kind):
    enc = EncodecFeatures(codec, kind=kind)
    x = synth_beat_track(seconds=1.5, sample_rate=44100)
    f = enc(x, 44100)
    assert f.shape == (natural_frames(len(x), 44100), 16) and f.dtype == np.float32 and np.isfinite(f).all()
    assert enc(np.stack([x, x]), 44100, num_frames=10).shape == (10, 16)
    assert isinstance(enc, AudioFeatures) and enc.fps == 30


def test_encodec_quantized_is_codebook_sum(codec):
    # the feature is the sum of the chosen codebook vectors of the first q codebooks, resampled to 30 fps
    enc = EncodecFeatures(codec, bandwidth=1.5)
    x = synth_beat_track(seconds=1.0, sample_rate=24000)
    f = enc(x, 24000)
    assert np.abs(f).max() > 0 and np.array_equal(f, enc(x, 24000))
    with torch.no_grad():
        codes = codec.encode(torch.from_numpy(x)[None, None], bandwidth=1.5).audio_codes[0, 0]  # (q, frames)
        by_hand = sum(layer.codebook.embed[c] for layer, c in zip(codec.quantizer.layers, codes))  # (frames, d)
    assert np.allclose(f, resample_frames(by_hand.numpy(), 75.0, len(f)), atol=1e-5)
    assert not np.allclose(f, EncodecFeatures(codec, bandwidth=6.0)(x, 24000))


def test_encodec_chunking_with_context_is_exact(codec):
    x = synth_beat_track(seconds=3.0, sample_rate=24000)
    for kind in ("latent", "quantized"):
        full = EncodecFeatures(codec, kind=kind)(x, 24000)
        chunked = EncodecFeatures(codec, kind=kind, chunk_s=0.5, context_s=0.5)(x, 24000)
        assert chunked.shape == full.shape and np.abs(chunked - full).max() < 1e-4
        no_ctx = EncodecFeatures(codec, kind=kind, chunk_s=0.5, context_s=0.0)(x, 24000)
        assert np.abs(no_ctx - full).max() > 1e-3          # context is what makes it exact


def test_get_audio_features():
    assert isinstance(get_audio_features(), LibrosaFeatures)
    with pytest.raises(ValueError, match="got 'mfcc'"):
        get_audio_features("mfcc")
    for name in ("encodec", "clap"):
        with pytest.raises(FileNotFoundError, match="not found locally"):
            get_audio_features(name, path="/no/such/model")


def test_settings_rebuild_the_backend(codec, tmp_path):
    lib = LibrosaFeatures(start_bpm=100.0, n_mfcc=13)
    assert get_audio_features(**lib.settings()) == lib
    codec.save_pretrained(tmp_path)
    from transformers import EncodecModel
    enc = EncodecFeatures(EncodecModel.from_pretrained(tmp_path), bandwidth=3.0, kind="latent")
    st_ = enc.settings()
    assert st_["name"] == "encodec" and st_["path"] == str(tmp_path)
    again = get_audio_features(**st_)
    assert (again.bandwidth, again.kind) == (3.0, "latent") and again.settings() == st_
    x = synth_beat_track(seconds=0.5, sample_rate=24000)
    assert np.allclose(again(x, 24000), enc(x, 24000), atol=1e-6)


def test_encodec_fps_follows_model_hop(codec):
    enc = EncodecFeatures(codec)
    assert enc.sample_rate == 24000 and enc.hop == 320 and enc.dim == 16


def test_encodec_errors(codec):
    with pytest.raises(ValueError, match="kind must be"):
        EncodecFeatures(codec, kind="codes")
    with pytest.raises(FileNotFoundError, match="not found locally"):
        load_encodec("/no/such/dir")


def test_clap_tiny():
    clap = ClapFeatures(*tiny_clap(), window_s=1.0, stride=10)
    f = clap(synth_beat_track(seconds=1.0), 22050, num_frames=25)
    assert f.shape == (25, 16) and np.isfinite(f).all()
    assert np.array_equal(f[0], f[9]) and not np.array_equal(f[0], f[10])
    with pytest.raises(FileNotFoundError, match="not found locally"):
        load_clap("/no/such/clap")
    with pytest.raises(ValueError, match="window_s must be in"):
        ClapFeatures(*tiny_clap(), window_s=12.0)


# ---------------------------------------------------------------- statistics for the generator (issue 15 item 3)
def test_audio_stats_of_librosa_features(lib):
    "Fitted on beat tracks, MFCC channels become unit scale; onset-peak and beat flags stay 0/1 (mean 0, std 1)."
    feats = [lib(synth_beat_track(bpm=bpm, seconds=4.0, seed=s), 22050) for s, bpm in enumerate((90, 120, 150))]
    mean, std = fit_audio_stats(feats)
    mfcc, flags = lib.slices["mfcc"], np.r_[lib.slices["peak"], lib.slices["beat"]]
    assert std[mfcc].max() > 10                                        # raw MFCCs are far from unit scale
    z = (np.concatenate(feats) - mean) / std
    np.testing.assert_allclose(z[:, mfcc].std(0), 1.0, atol=1e-3)
    np.testing.assert_allclose(z[:, mfcc].mean(0), 0.0, atol=1e-3)
    assert (mean[flags] == 0).all() and (std[flags] == 1).all()
    assert set(np.unique(z[:, flags])) <= {0.0, 1.0}


@settings(max_examples=25, deadline=None)
@given(n=st.integers(2, 50), d=st.integers(1, 6), seed=st.integers(0, 10**6), scale=st.floats(0.1, 1e3))
def test_property_audio_stats_standardize(n, d, seed, scale):
    rng = np.random.default_rng(seed)   # float32 statistics: channels spread >= 0.1 around 5 keep 1e-3 precision
    x = rng.normal(5.0, scale, (n, d))
    valid = rng.random(n) < 0.7; valid[:2] = True
    mean, std = fit_audio_stats([x], [valid])
    assert mean.shape == std.shape == (d,) and (std > 0).all()
    z = (x[valid] - mean) / std
    spread = x[valid].std(0) >= 1e-6                                   # constant channels are left as they are
    np.testing.assert_allclose(z.mean(0)[spread], 0.0, atol=1e-3)
    np.testing.assert_allclose(z.std(0)[spread], 1.0, atol=1e-2)


def test_audio_stats_bad_input():
    with pytest.raises(ValueError, match="non-empty list"): fit_audio_stats([np.zeros((3, 2)), np.zeros((3, 4))])
    with pytest.raises(ValueError, match="finite valid frames"): fit_audio_stats([np.zeros((3, 2))], [np.zeros(3, bool)])
    with pytest.raises(ValueError, match="finite valid frames"): fit_audio_stats([np.full((3, 2), np.nan)])


def _librosa_reference(y, sr=15360, start_bpm=120.0, tightness=100.0, n_mfcc=20, n_chroma=12):
    "The 35 AIST++ channels from librosa's own calls, one by one (what the bundled model was trained on)."
    import warnings, librosa, librosa.beat
    with warnings.catch_warnings():                            # short clips: librosa warns that n_fft > signal
        warnings.simplefilter("ignore", UserWarning)
        env = librosa.onset.onset_strength(y=y, sr=sr, hop_length=512)
        peaks = librosa.onset.onset_detect(onset_envelope=env, sr=sr, hop_length=512)
        beats = (librosa.beat.beat_track(onset_envelope=env, sr=sr, hop_length=512, start_bpm=start_bpm, tightness=tightness)[1]
                 if env.any() else np.array([], int))
        mfcc = librosa.feature.mfcc(y=y, sr=sr, n_mfcc=n_mfcc, hop_length=512).T
        chroma = librosa.feature.chroma_cens(y=y, sr=sr, hop_length=512, n_chroma=n_chroma).T
    onehot = np.zeros((1 + len(y) // 512, 2), np.float32); onehot[peaks, 0] = 1; onehot[beats, 1] = 1
    return np.concatenate([env[:, None], mfcc, chroma, onehot], 1).astype(np.float32)


_RNG = np.random.default_rng(7)
_SIGNALS = {
    "beat120": (synth_beat_track(120, 8), 22050), "beat97_44k": (synth_beat_track(97, 6, 44100, seed=3), 44100),
    "beat175_noisy": (synth_beat_track(175, 5, 22050, seed=4) + _RNG.normal(0, 0.05, 5 * 22050).astype(np.float32), 22050),
    "noise": (_RNG.normal(0, 0.1, 15360 * 3).astype(np.float32), 15360), "silence": (np.zeros(15360 * 2, np.float32), 15360),
    "tone443": (np.sin(2 * np.pi * 443 * np.arange(2 * 15360) / 15360).astype(np.float32), 15360),
    "clicks_48k": (click_track([0.52, 1.333, 2.01, 2.79], 3.5, sample_rate=48000), 48000),
    "short_0.4s": (synth_beat_track(140, 0.4, 16000), 16000), "one_frame": (_RNG.normal(0, 0.3, 600).astype(np.float32), 16000),
    "odd_11025": (synth_beat_track(133, 5, 11025, seed=2), 11025), "odd_7919": (synth_beat_track(88, 4, 7919, seed=5), 7919),
    "quiet": (1e-4 * synth_beat_track(110, 3, 22050, seed=6), 22050),
}


@pytest.mark.parametrize("name", list(_SIGNALS))
def test_librosa_features_equal_librosa_calls(lib, name):
    "Our numpy/scipy port gives librosa 0.11's numbers bit for bit, on every channel, peaks and beats included."
    w, sr = _SIGNALS[name]
    y, _ = prepare_wave(w, sr, 15360)
    ours, ref = lib(w, sr), _librosa_reference(y)
    for k, s in lib.slices.items(): assert np.array_equal(ours[:, s], ref[:, s]), (name, k, np.abs(ours[:, s] - ref[:, s]).max())
    assert np.array_equal(lib(w, sr), ours)                   # the second call reuses the cached CQT filters


@pytest.mark.parametrize("start_bpm, tightness", [(90.0, 100.0), (150.0, 400.0)])
def test_librosa_features_equal_librosa_other_tempo_priors(start_bpm, tightness):
    w, sr = _SIGNALS["beat175_noisy"]
    y, _ = prepare_wave(w, sr, 15360)
    ours = LibrosaFeatures(start_bpm=start_bpm, tightness=tightness)(w, sr)
    assert np.array_equal(ours, _librosa_reference(y, start_bpm=start_bpm, tightness=tightness))


def test_librosa_features_other_sizes_equal_librosa():
    w, sr = _SIGNALS["beat97_44k"]
    y, _ = prepare_wave(w, sr, 15360)
    assert np.array_equal(LibrosaFeatures(n_mfcc=13, n_chroma=6)(w, sr), _librosa_reference(y, n_mfcc=13, n_chroma=6))
    with pytest.raises(ValueError, match="n_chroma must divide 36"): LibrosaFeatures(n_chroma=5)


def test_librosa_features_import_no_librosa_and_compile_nothing(tmp_path):
    "A fresh install's first feature call must not import librosa (whose import compiles numba kernels: ~23 s of CPU)."
    import os, subprocess, sys
    code = ("import sys, dms.audio as a; f = a.LibrosaFeatures()(a.synth_beat_track(seconds=2), 22050); "
            "print(f.shape, 'librosa' in sys.modules, 'numba' in sys.modules)")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout.split()
    assert out == ["(61,", "35)", "False", "False"], out
    assert not list(tmp_path.rglob("*.nb[ic]")), "numba compiled (and cached) kernels during the feature call"


# ---------------------------------------------------------------- speed: content-keyed cache
def test_pipeline_audio_cache_equals_uncached(lib, tmp_path, monkeypatch):
    from dms.audio import cached_features_with_mask, audio_cache_key
    x = synth_beat_track(bpm=120, seconds=3.0, sample_rate=22050)
    ref = lib.features_with_mask(x, 22050, 96)
    a = cached_features_with_mask(lib, x, 22050, 96, tmp_path)
    monkeypatch.setattr(LibrosaFeatures, "compute", lambda *a, **k: (_ for _ in ()).throw(AssertionError("recomputed")))
    b = cached_features_with_mask(lib, x, 22050, 96, tmp_path)        # from disk: compute is not called
    for got in (a, b): assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])
    y = x.copy(); y[1000] += 1e-4
    assert audio_cache_key(lib, y, 22050, 96) != audio_cache_key(lib, x, 22050, 96)
    with pytest.raises(AssertionError, match="recomputed"):            # changed audio: computed afresh
        cached_features_with_mask(lib, y, 22050, 96, tmp_path)
    (bad := next(tmp_path.glob("librosa-*.npy"))).write_bytes(b"not an array")
    monkeypatch.undo()
    c = cached_features_with_mask(lib, x, 22050, 96, tmp_path)        # an unreadable file is recomputed
    assert np.array_equal(c[0], ref[0])


def test_audio_cache_key_follows_the_spectral_code(lib, tmp_path, monkeypatch):
    "A change to dms.spectral (the signal processing behind LibrosaFeatures) gives new cache keys, as one to dms.audio does."
    import sys
    from pathlib import Path
    from dms.audio import audio_cache_key
    x = synth_beat_track(bpm=120, seconds=1.0, sample_rate=22050)
    key = audio_cache_key(lib, x, 22050, 30)
    changed = tmp_path / "spectral.py"
    changed.write_text(Path(sys.modules["dms.spectral"].__file__).read_text() + "\n# changed\n")
    monkeypatch.setattr(sys.modules["dms.spectral"], "__file__", str(changed))
    assert audio_cache_key(lib, x, 22050, 30) != key

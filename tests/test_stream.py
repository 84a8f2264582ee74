"Streaming (issue 16): the stream's tokens equal offline long-form sampling over the same windows, pieces join up."
import math
import numpy as np
import pytest
import torch
from dms.generator import MotionGenerator, generator_config
from dms.representation import features_to_positions, motion_features, synthetic_walk
from dms.sampling import iter_long, sample_long
from dms.stream import FeatureStream, RootStitch, TokenStream, stream_spans

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def gen():
    torch.manual_seed(0)
    return MotionGenerator(generator_config("tiny", codebook_sizes=(16, 8, 8), text_dim=6, audio_dim=5, window=12)).eval()


def _run_stream(gen, aud, chunk_sizes, **kw):
    ts, out, f = TokenStream(gen, **kw), [], 0
    for m in chunk_sizes:
        out += ts.push(aud[0, f:f + m]); f += m
    return ts, out + ts.finish(math.ceil(aud.shape[1] / 4))


@pytest.mark.parametrize("chunks", ["one", "frames", "random"])
def test_stream_equals_offline_long_form(gen, chunks):
    g = torch.Generator().manual_seed(1)
    aud, txt = torch.randn(1, 230, 5, generator=g), torch.randn(1, 4, 6, generator=g)
    sizes = {"one": [230], "frames": [1] * 230, "random": list(np.random.default_rng(0).integers(1, 50, 20))}[chunks]
    ts, pieces = _run_stream(gen, aud, sizes, text=txt, lookahead_s=0.4, steps=3, seed=5)
    n = math.ceil(230 / 4)
    ref = sample_long(gen, n, text=txt, audio=aud, spans=stream_spans(n, 12), steps=3, seed=5)
    assert torch.equal(torch.cat([p for _, p in pieces], 1), ref)
    assert [s for s, _ in pieces] == [0] + list(np.cumsum([p.shape[1] for _, p in pieces[:-1]]))


def test_stream_windows_are_stream_spans_and_one_step_per_second(gen):
    aud = torch.randn(1, 300, 5)
    _, pieces = _run_stream(gen, aud, [30] * 10, lookahead_s=0.0, steps=2)     # 1 s chunks, no look-ahead
    assert [p.shape[1] for _, p in pieces] == [7, 8] * 5                           # 7.5 tokens = 1 s per chunk
    assert len(pieces) == 10 and len(_run_stream(gen, aud, [30], lookahead_s=0.0, steps=2)[1]) == 10


def test_lookahead_delays_windows(gen):
    ts = TokenStream(gen, lookahead_s=1.0, steps=2)
    assert ts.push(torch.randn(57, 5)) == []                 # window 1 ends at token 7 = frame 28, + 30 frames ahead
    assert len(ts.push(torch.randn(1, 5))) == 1


def test_stream_memory_is_bounded(gen):
    ts = TokenStream(gen, lookahead_s=0.5, steps=1, guidance=0.0, use_critic=False)
    sizes = []
    for _ in range(120): ts.push(torch.randn(30, 5)); sizes.append(ts.feats.shape[1])
    assert max(sizes[10:]) == max(sizes[-20:]) <= 12 * 4 + 60   # features kept stop growing


def test_bad_stream_settings(gen):
    with pytest.raises(ValueError, match="between 1 and window"): TokenStream(gen, step_s=2.0)   # 15 tokens > 12
    with pytest.raises(ValueError, match="lookahead_s"): TokenStream(gen, lookahead_s=-1)
    with pytest.raises(ValueError, match=r"\(t, d\)"): TokenStream(gen).push(torch.randn(2, 3, 5))
    with pytest.raises(ValueError, match="sample_rate"): FeatureStream(None, 0)


def test_root_stitch_equals_whole_sequence():
    F = motion_features(synthetic_walk(151, "smplx52", fps=30.0, turn=1.5), "gpvc")
    rs = RootStitch()
    cuts = [0, 1, 9, 40, 41, 100, 150]
    got = np.concatenate([rs(F[a:b]) for a, b in zip(cuts, cuts[1:])])
    np.testing.assert_allclose(got, features_to_positions(F, "gpvc"), atol=1e-4)


def test_pipeline_stream_pieces_join(tmp_path):
    "Random tiny pipeline, beat track in 0.25 s chunks: consecutive pieces, full length, joins within in-piece speeds."
    from dms.pipeline import tiny_random_pipeline
    from dms.audio import synth_beat_track
    pipe = tiny_random_pipeline(window=30)
    sr = 16000
    wave = synth_beat_track(seconds=6.0, sample_rate=sr)
    pieces = list(pipe.stream((wave[i:i + sr // 4] for i in range(0, len(wave), sr // 4)), sr, text="a person dances",
                              steps=2, lookahead=0.5, decode_lag=2))
    assert sum(len(p) for p in pieces) == 180
    starts = [p.conditions["start_frame"] for p in pieces]
    assert starts == [0] + list(np.cumsum([len(p) for p in pieces[:-1]]))
    pos = np.concatenate([p.positions for p in pieces])                          # (180, 52, 3)
    v = np.linalg.norm(np.diff(pos, axis=0), axis=-1).mean(-1)                    # mean joint speed per frame step
    joins = np.array(starts[1:]) - 1
    inside = np.delete(v, joins)
    assert v[joins].max() <= inside.max()


def test_stream_with_changing_text_equals_offline(gen):
    "A prompt that changes at 2 s (conditions(start_s, end_s), as a timeline gives) reaches the same windows."
    g = torch.Generator().manual_seed(2)
    ta, tb, aud = torch.randn(1, 4, 6, generator=g), torch.randn(1, 3, 6, generator=g), torch.randn(1, 150, 5, generator=g)
    cond = lambda s, e: (ta, torch.ones(1, 4, dtype=torch.bool)) if s < 2.0 else (tb, torch.ones(1, 3, dtype=torch.bool))
    _, pieces = _run_stream(gen, aud, [25] * 6, conditions=cond, lookahead_s=0.3, steps=2)
    n = math.ceil(150 / 4)
    ref = sample_long(gen, n, conditions=cond, audio=aud, spans=stream_spans(n, 12), steps=2)
    assert torch.equal(torch.cat([p for _, p in pieces], 1), ref)
    fixed = sample_long(gen, n, text=ta, audio=aud, spans=stream_spans(n, 12), steps=2)
    assert not torch.equal(ref, fixed)                                            # the change of prompt is seen


class _FrameSpectrum:
    "A local audio feature for tests: |FFT| of the 512 samples around each frame (15360 Hz), so streamed = offline."
    name, fps, dim = "frame-spectrum", 30.0, 35
    def __call__(self, wave, sr):
        hop = sr // 30
        n = 1 + len(wave) * 30 // sr
        w = np.pad(np.asarray(wave, np.float32), (hop // 2, hop))
        return np.stack([np.abs(np.fft.rfft(w[i * hop:i * hop + hop]))[:35] for i in range(n)]).astype(np.float32)


@pytest.fixture(scope="module")
def local_pipe():
    from dms.pipeline import tiny_random_pipeline
    pipe = tiny_random_pipeline(window=30)
    pipe.audio_features = _FrameSpectrum()
    return pipe


@pytest.mark.parametrize("schedule", [dict(steps=2, guidance_until=1.0, critic_until=1.0), dict(steps=4, guidance_until=0.5, critic_until=0.5)])
def test_pipeline_stream_tokens_equal_offline(local_pipe, schedule):
    "With features that look only +-1/60 s around a frame, DMS.stream's tokens equal offline long-form sampling (any schedule)."
    sr, pipe = 15360, local_pipe
    wave = np.random.default_rng(3).normal(0, 0.3, int(7.3 * sr)).astype(np.float32)
    rng = np.random.default_rng(4)
    cuts = np.unique(np.r_[0, rng.integers(1, len(wave), 12), len(wave)])
    kw = dict(seed=7, guidance=2.0, temperature=0.5, **schedule)
    pieces = list(pipe.stream((wave[a:b] for a, b in zip(cuts, cuts[1:])), sr, text="a person dances", lookahead=0.5, **kw))
    got = torch.tensor([t for p in pieces for t in p.conditions["tokens"]])[None]
    feats = torch.as_tensor(_FrameSpectrum()(wave, sr))[None]                      # the whole track at once
    n = math.ceil(round(len(wave) / sr * 30) / 4)                                  # as DMS.stream counts tokens
    txt, mask = pipe._text_context("a person dances")
    ref = sample_long(pipe.generator, n, text=txt, text_mask=mask, audio=feats, spans=stream_spans(n, 30), batch_size=1, **kw)
    assert got.shape == ref.shape and torch.equal(got, ref)


def test_pipeline_stream_memory_is_flat(local_pipe):
    "Five minutes of audio in 1 s chunks: memory held by the stream (NumPy, Python) stops growing after the first minute."
    import tracemalloc
    sr = 15360
    chunk = np.random.default_rng(0).normal(0, 0.3, sr).astype(np.float32)
    tracemalloc.start()
    try:
        used, n = [], 0
        for n, _ in enumerate(local_pipe.stream((chunk for _ in range(300)), sr, steps=1, guidance=0.0, use_critic=False), 1):
            if n % 30 == 0: used.append(tracemalloc.get_traced_memory()[0])   # pieces are dropped, as a player would
    finally: tracemalloc.stop()
    assert n >= 299 and len(used) >= 9
    # under 2 kB a chunk from minute 1 to 5 (torch's transformer fast path keeps ~200 B a call); keeping the features
    # (4 kB a second), the wave (60 kB a second) or the tokens of every window would exceed it
    assert max(used[2:]) - used[1] < 240 * 2000, used


def test_stream_defaults_agree():
    "`dms stream`, `DMS.stream` and the stream benchmark decode with the same defaults (chosen in 10c_stream by the checks)."
    import inspect
    import dms.stream  # noqa: F401  (adds DMS.stream)
    from dms.pipeline import DMS
    from dms.cli import build_parser
    api = inspect.signature(DMS.stream).parameters
    args = build_parser().parse_args(["stream", "--audio", "x.wav", "--out", "o"])
    bench = inspect.signature(dms.stream.bench_stream).parameters
    for name in ("steps", "guidance_until", "critic_until"):
        assert getattr(args, name) == api[name].default == bench[name].default, name
    assert (api["steps"].default, api["guidance_until"].default) == (4, 0.5)


def test_bench_stream_command_is_the_stream_chapters_benchmark(tmp_path, capsys):
    "`python -m dms.bench stream` runs `dms.stream.bench_stream` (one benchmark, not two): its headline JSON on stdout, every chunk's row in --out, torch's threads left as they were."
    import json
    from dms.bench import main
    from dms.stream import STREAM_LISTS
    before = torch.get_num_threads()
    res = main(["stream", "--random-tiny", "--seconds", "3", "--steps", "1", "--out", str(tmp_path / "s.json")])
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed == res and not set(STREAM_LISTS) & set(res), sorted(res)
    assert (res["model"], res["motion_s"], torch.get_num_threads()) == ("random", 3.0, before)
    full = json.loads((tmp_path / "s.json").read_text())
    assert [r["pieces"] for r in full["rows"][:-1]] == [0, 1, 1] and full["rows"][-1]["final"]
    assert res["latency_ms_p50"] == round(full["summary"]["wall_ms"]["p50"], 1)


def test_stream_warms_the_features_up_before_the_first_chunk(local_pipe):
    "DMS.stream computes features once before it asks for the first chunk (the filter banks are built then), and the warm-up changes nothing a stream computes."
    sr, order, feats = 15360, [], local_pipe.audio_features
    class Recording:
        fps, dim = feats.fps, feats.dim
        def __call__(self, wave, sample_rate): order.append("features"); return feats(wave, sample_rate)
    def chunks():
        for _ in range(3): order.append("chunk"); yield np.zeros(sr, np.float32)
    local_pipe.audio_features = Recording()
    try: list(local_pipe.stream(chunks(), sr, steps=1, guidance=0.0, use_critic=False))
    finally: local_pipe.audio_features = feats
    assert order[:2] == ["features", "chunk"], order[:4]
    wave = np.random.default_rng(5).normal(0, 0.3, 3 * sr).astype(np.float32)
    cold, warm = FeatureStream(feats, sr, lookahead_s=0.5), FeatureStream(feats, sr, lookahead_s=0.5)
    warm.warm_up()
    for i in range(0, len(wave), sr // 2): np.testing.assert_array_equal(cold.push(wave[i:i + sr // 2]), warm.push(wave[i:i + sr // 2]))
    np.testing.assert_array_equal(cold.finish(), warm.finish())

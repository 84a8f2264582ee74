"Tests for dms.spectral: each numpy/scipy port against its librosa 0.11 counterpart (librosa is imported here only)."
import numpy as np
import pytest

from dms.spectral import (hann, stft, mel_filters, log_mel, onset_strength, mfcc, localmax, onset_peaks, estimate_tempo,
                          estimate_tuning, cqt_magnitude, chroma_cens, track_beats)
from dms.audio import prepare_wave, synth_beat_track   # test signals


def test_dsp_pieces_equal_librosa():
    "Each ported function against its librosa counterpart on random input (so a failure names the piece)."
    import librosa, scipy.signal
    for n, p in [(1, True), (43, False), (240, True), (2048, True), (4097, False)]:
        assert np.array_equal(hann(n, p), scipy.signal.get_window("hann", n, fftbins=p)), (n, p)
    rng = np.random.default_rng(3)
    y = (synth_beat_track(104, 4, 15360, seed=8) + rng.normal(0, 0.02, 4 * 15360)).astype(np.float32)
    assert np.array_equal(stft(y, 1024, 256), librosa.stft(y, n_fft=1024, hop_length=256))
    assert np.array_equal(mel_filters(22050, 2048, 64), librosa.filters.mel(sr=22050, n_fft=2048, n_mels=64))
    S = log_mel(y, 15360, 512)
    assert np.array_equal(S, librosa.power_to_db(librosa.feature.melspectrogram(y=y, sr=15360, hop_length=512)))
    env = onset_strength(S, 512)
    assert np.array_equal(env, librosa.onset.onset_strength(S=S, sr=15360, hop_length=512))
    assert np.array_equal(mfcc(S, 13), librosa.feature.mfcc(S=S, n_mfcc=13))
    x = rng.normal(size=(5, 200))
    assert all(np.array_equal(localmax(r), librosa.util.localmax(r)) for r in x)
    assert np.array_equal(onset_peaks(env, 15360, 512), librosa.onset.onset_detect(onset_envelope=env, sr=15360, hop_length=512))
    for bpm in (60.0, 104.0, 200.0):
        assert estimate_tempo(env, 15360, 512, bpm) == librosa.feature.tempo(onset_envelope=env, sr=15360, hop_length=512, start_bpm=bpm)[0]
    tu = estimate_tuning(y, 15360, 36)
    assert tu == librosa.estimate_tuning(y=y, sr=15360, bins_per_octave=36)
    assert np.array_equal(cqt_magnitude(y, 15360, 512, 252, 36, tu),
                          np.abs(librosa.cqt(y, sr=15360, hop_length=512, n_bins=252, bins_per_octave=36, tuning=tu)))
    assert np.array_equal(chroma_cens(y, 15360, 512), librosa.feature.chroma_cens(y=y, sr=15360, hop_length=512))


@pytest.mark.parametrize("bpm, seconds, seed, noise", [(120, 8, 0, 0.0), (95, 6, 3, 0.05), (160, 10, 5, 0.0), (70, 4, 9, 0.2)])
def test_track_beats_equals_librosa(bpm, seconds, seed, noise):
    import librosa, librosa.beat
    x = synth_beat_track(bpm=bpm, seconds=seconds, sample_rate=22050, seed=seed)
    x = x + np.random.default_rng(seed).normal(0, noise, len(x)).astype(np.float32)
    y, sr = prepare_wave(x, 22050, 15360)
    env = librosa.onset.onset_strength(S=librosa.power_to_db(librosa.feature.melspectrogram(y=y, sr=sr, hop_length=512)),
                                       sr=sr, hop_length=512)
    for start_bpm, tightness in [(120.0, 100.0), (float(bpm), 100.0), (120.0, 20.0)]:
        ref = librosa.beat.beat_track(onset_envelope=env, sr=sr, hop_length=512, start_bpm=start_bpm, tightness=tightness)[1]
        assert np.array_equal(track_beats(env, sr, 512, start_bpm, tightness), ref), (start_bpm, tightness)

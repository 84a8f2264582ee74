"Fixture-file tests for dms.loaders: each test writes a tiny dataset in the real layout and format."
import pickle
import numpy as np
import pytest
import soundfile as sf
from hypothesis import given, settings, strategies as st

from dms.loaders import (Record, load_humanml3d, load_motionx, load_aistpp, load_beat, read_caption_file, read_textgrid,
                         select_codes, windows, resample_positions)


def humanml3d(root, lengths=(50, 60), dim=263):
    (root / "new_joint_vecs").mkdir(parents=True); (root / "texts").mkdir()
    ids = []
    for k, n in enumerate(lengths):
        i = f"{k:06d}"; ids.append(i)
        np.save(root / "new_joint_vecs" / f"{i}.npy", np.random.default_rng(k).normal(size=(n, dim)).astype(np.float32))
        (root / "texts" / f"{i}.txt").write_text(f"a person walks {k}.#a/DET person/NOUN walk/VERB#0.0#0.0\n"
                                                  f"and then sits.#and/CCONJ then/ADV sit/VERB#1.0#2.0\n"
                                                  f"nan segment.#x/X#nan#nan\n")
    (root / "train.txt").write_text("\n".join(ids) + "\n")
    return root


def test_humanml3d_segments_and_nan_tags(tmp_path):
    recs = load_humanml3d(humanml3d(tmp_path), "train")
    assert [r.name for r in recs] == ["000000", "000000#1-2", "000001", "000001#1-2"]
    assert recs[0].captions == ["a person walks 0.", "nan segment."]       # NaN from/to = whole motion
    np.testing.assert_array_equal(recs[1].features, recs[0].features[20:40])
    assert all(r.fps == 20.0 and r.source == "humanml3d" for r in recs)
    assert len(load_humanml3d(tmp_path, "train", min_frames=30)) == 2      # the 20-frame segments are dropped


def test_humanml3d_bad_input(tmp_path):
    root = humanml3d(tmp_path)
    (root / "texts" / "000001.txt").write_text("broken#line\n")
    with pytest.raises(ValueError, match=r"000001.txt:1"): load_humanml3d(root, "train")
    (root / "texts" / "000001.txt").unlink()
    with pytest.raises(FileNotFoundError, match="000001.txt"): load_humanml3d(root, "train")
    (root / "train.txt").write_text("000000\n000009\n")
    with pytest.raises(FileNotFoundError, match="000009"): load_humanml3d(root, "train")
    np.save(root / "new_joint_vecs" / "000000.npy", np.zeros((10, 262), np.float32))
    (root / "train.txt").write_text("000000\n")
    with pytest.raises(ValueError, match="262.*expected 263"): load_humanml3d(root, "train")
    with pytest.raises(FileNotFoundError, match="HumanML3D root folder .*nothing"): load_humanml3d(tmp_path / "nothing", "train")
    (tmp_path / "bare").mkdir()
    with pytest.raises(FileNotFoundError, match="new_joint_vecs"): load_humanml3d(tmp_path / "bare", "train")


def test_caption_file_errors(tmp_path):
    (tmp_path / "e.txt").write_text("   \n\n")
    with pytest.raises(ValueError, match="empty"): read_caption_file(tmp_path / "e.txt")
    (tmp_path / "c.txt").write_text("#tokens#0.0#0.0\n")
    with pytest.raises(ValueError, match="empty caption"): read_caption_file(tmp_path / "c.txt")
    (tmp_path / "b.txt").write_text("just a caption\n")
    assert read_caption_file(tmp_path / "b.txt") == [("just a caption", 0.0, 0.0)]


def test_motionx_split_and_codes(tmp_path):
    for sub, name, n in (("humanml", "000001", 40), ("idea400", "Dance_1", 35)):
        (tmp_path / "motion_data/new_joint_vecs" / sub).mkdir(parents=True, exist_ok=True)
        (tmp_path / "texts/semantic_labels" / sub).mkdir(parents=True, exist_ok=True)
        np.save(tmp_path / "motion_data/new_joint_vecs" / sub / f"{name}.npy", np.ones((n, 623), np.float32))
        (tmp_path / "texts/semantic_labels" / sub / f"{name}.txt").write_text(f"{name} caption\n")
    assert [r.name for r in load_motionx(tmp_path)] == ["humanml/000001", "idea400/Dance_1"]
    (tmp_path / "split").mkdir(); (tmp_path / "split" / "val.txt").write_text("idea400/Dance_1\n")
    val = load_motionx(tmp_path, "val")
    assert [r.name for r in val] == ["idea400/Dance_1"] and val[0].fps == 30.0
    assert select_codes(val[0].features, "gprvc", "gpv").shape == (35, 313)
    with pytest.raises(ValueError, match="lacks"): select_codes(np.zeros((2, 317)), "gpvc", "gprvc")
    with pytest.raises(ValueError, match="623"): select_codes(np.zeros((2, 300)))
    with pytest.raises(FileNotFoundError, match="test"): load_motionx(tmp_path, "test")


def test_aistpp_npy_missing_music_and_nan(tmp_path):
    (tmp_path / "keypoints3d").mkdir()
    kp = np.random.default_rng(0).normal(size=(60, 17, 3)).astype(np.float32)
    np.save(tmp_path / "keypoints3d" / "gHO_sFM_cAll_d20_mHO5_ch01.npy", kp)
    with pytest.raises(FileNotFoundError, match="mHO5.wav"): load_aistpp(tmp_path)
    r = load_aistpp(tmp_path, audio=False)[0]
    assert r.audio is None and r.params == {"genre": "house", "music": "mHO5"} and r.positions.shape == (30, 17, 3)
    kp[3, 2, 1] = np.nan
    np.save(tmp_path / "keypoints3d" / "gHO_sFM_cAll_d20_mHO5_ch01.npy", kp)
    with pytest.raises(ValueError, match="NaN"): load_aistpp(tmp_path, audio=False)


def test_beat_txt_transcript_and_broken_bvh(tmp_path):
    bvh = ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
           " End Site\n {\n  OFFSET 0 10 0\n }\n}\nMOTION\nFrames: 5\nFrame Time: 0.0083333\n" + "0 90 0 0 0 0\n" * 5)
    (tmp_path / "2").mkdir()
    (tmp_path / "2" / "2_scott_0_1_1.bvh").write_text(bvh)
    (tmp_path / "2" / "2_scott_0_1_1.txt").write_text("so I was\n thinking   about it\n")
    sf.write(tmp_path / "2" / "2_scott_0_1_1.wav", np.zeros(800, np.float32), 16000)
    r = load_beat(tmp_path)[0]
    assert r.captions == ["so I was thinking about it"] and r.words == [] and r.positions.shape == (2, 1, 3)
    np.testing.assert_allclose(r.positions[0, 0], [0, 0.9, 0], atol=1e-6)    # centimetres -> metres
    (tmp_path / "2" / "2_scott_0_1_1.txt").unlink()
    assert load_beat(tmp_path)[0].captions == ["a person talks while gesturing"]
    (tmp_path / "2" / "2_scott_0_1_1.bvh").write_text(bvh[:-20])
    with pytest.raises(ValueError, match="2_scott_0_1_1.bvh"): load_beat(tmp_path)
    (tmp_path / "x.TextGrid").write_text("File type = \"ooTextFile\"\nnot a grid\n")
    with pytest.raises(ValueError, match="intervals"): read_textgrid(tmp_path / "x.TextGrid")


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 200), length=st.integers(1, 80), stride=st.integers(1, 80), sr=st.sampled_from([100, 16000]))
def test_windows_property(n, length, stride, sr):
    stride = min(stride, length)   # a stride longer than the window skips frames by design
    rec = Record("r", ["c"], 30.0, features=np.arange(n * 2, dtype=np.float32).reshape(n, 2),
                 audio=np.ones(int(n / 30 * sr), np.float32), sample_rate=sr)
    w = windows([rec], length=length, stride=stride)
    covered = np.zeros(n, bool)
    for k in range(len(w)):
        it = w[k]; s = round(it["start_s"] * 30)
        assert it["motion"].shape == (length, 2) and it["length"] == min(length, n)
        np.testing.assert_array_equal(it["motion"][:it["length"]].numpy(), rec.features[s:s + it["length"]])
        assert len(it["audio"]) == round((s + length) / 30 * sr) - round(s / 30 * sr)   # audio of the same span
        covered[s:s + it["length"]] = True
    assert covered.all()


def test_resample_positions_exact_on_lines():
    x = np.linspace(0, 1, 121)[:, None, None] * np.array([1.0, 2.0, 3.0])   # uniform motion at 120 fps
    y = resample_positions(x, 120.0, 30.0)
    assert y.shape == (31, 1, 3)
    np.testing.assert_allclose(y[:, 0, 0], np.linspace(0, 1, 31), atol=1e-6)
    with pytest.raises(ValueError, match="fps"): resample_positions(x, 0, 30)

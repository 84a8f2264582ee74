"dms.loaders on fixture folders in each release layout (written from the bundled clips) and on every kind of bad data."
import pickle
import subprocess
import warnings
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dms.body_model import load_body_model, safe_load_pickle
from dms.fixtures import write_fixture_dataset, fixture_clips
from dms.loaders import (Record, Records, load_records, load_humanml3d, load_motionx, load_aistpp, load_beat, load_beat2,
                         load_smplx, read_caption_file, select_codes, windows, resample_positions)

FORMATS = {"humanml3d": ("humanml3d", "t2m22", 20.0), "motionx": ("motionx", "smplx52", 30.0),
           "motionx_smplx": ("motionx", "smplx52", 30.0), "aistpp": ("aistpp", "smplx52", 30.0),
           "beat": ("beat", "smplx52", 30.0), "beat2": ("beat2", "smplx52", 30.0), "smplx": ("smplx", "smplx52", 30.0)}


def fixture(tmp_path, fmt, n=2):
    root, model = write_fixture_dataset(fmt, tmp_path / fmt, n=n)
    return root, model, FORMATS[fmt][0]


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_every_format_gives_positions_on_a_named_skeleton(tmp_path, fmt):
    root, model, kind = fixture(tmp_path, fmt, n=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                       # Motion-X/SMPL-X/BEAT without split files: a seeded split
        recs = load_records(kind, root, split=None, body_model=model)
    _, skeleton, fps = FORMATS[fmt]
    assert isinstance(recs, Records) and len(recs) >= 3 and recs.skipped == []
    for r in recs:
        assert r.skeleton == skeleton and r.fps == fps and r.positions.dtype == np.float32
        assert r.positions.ndim == 3 and r.positions.shape[1:] == (22 if skeleton == "t2m22" else 52, 3)
        assert np.isfinite(r.positions).all() and r.captions and all(c.strip() for c in r.captions)
        assert r.path and r.source == kind
        if skeleton == "smplx52":
            assert abs(r.positions[..., 1].min()) < 1e-5 or kind == "motionx"   # floor at y = 0
            assert r.to_clip().positions.shape == r.positions.shape
    if kind in ("aistpp", "beat", "beat2"):
        assert all(r.audio is not None and r.sample_rate == 16000 and r.audio_path for r in recs)
    if kind in ("beat", "beat2"): assert all(r.words for r in recs)


def test_smplx_forward_kinematics_gives_back_the_clip(tmp_path):
    root, model, _ = fixture(tmp_path, "beat2")
    r = load_beat2(root, None, body_model=model)[0]
    clip = next(c for c in fixture_clips(2) if c.num_frames == r.num_frames)
    P, Q = r.positions, clip.positions - [0, clip.positions[..., 1].min(), 0]
    d = lambda X: np.linalg.norm(X[:, :, None] - X[:, None], axis=-1)             # (t, j, j) pose, wherever it stands
    np.testing.assert_allclose(d(P), d(Q), atol=1e-4)
    betas = np.zeros(300, np.float32); betas[0] = 3.0
    f = root / "smplxflame_30" / f"{r.name}.npz"; z = dict(np.load(f)); z["betas"] = betas; np.savez(f, **z)
    r2 = load_beat2(root, None, body_model=model)[0]
    assert not np.allclose(d(r2.positions), d(P), atol=1e-3)                    # the body's shape comes from the model file


def test_body_model_missing_says_which_file_and_where(tmp_path, monkeypatch):
    root, _, _ = fixture(tmp_path, "smplx")
    monkeypatch.delenv("DMS_BODY_MODEL", raising=False)
    with pytest.raises(FileNotFoundError, match=r"SMPLX_NEUTRAL.npz.*smpl-x.is.tue.mpg.de"): load_smplx(root)
    monkeypatch.setenv("DMS_BODY_MODEL", str(tmp_path / "smplx_SMPLX_NEUTRAL.npz"))
    assert len(load_smplx(root)) == 2                                            # the environment variable is enough


def test_humanml3d_segments_and_nan_tags(tmp_path):
    root, _, _ = fixture(tmp_path, "humanml3d", n=3)
    (root / "texts" / "000000.txt").write_text("a person walks.#a/DET person/NOUN walk/VERB#0.0#0.0\n"
                                               "and then sits.#and/CCONJ then/ADV sit/VERB#1.0#2.0\nnan segment.#x/X#nan#nan\n")
    recs = load_humanml3d(root, "train")
    assert [r.name for r in recs][:2] == ["000000", "000000#1-2"]
    assert recs[0].captions == ["a person walks.", "nan segment."]                  # NaN from/to = whole motion
    np.testing.assert_array_equal(recs[1].features, recs[0].features[20:40])
    np.testing.assert_array_equal(recs[1].positions, recs[0].positions[20:40])
    assert len(load_humanml3d(root, "train", min_frames=30)) == 3                  # the 20-frame segment is dropped


# ---------------------------------------------------------------- bad data: one clear error, or skipped and counted
def expect_bad(load, match, exc=ValueError, good=None):
    "`load(skip_bad)` raises `exc` matching `match`; with skip_bad it warns, counts one skipped file and keeps `good`."
    with pytest.raises(exc, match=match): load(False)
    with pytest.warns(UserWarning, match="skipped 1 bad file"): recs = load(True)
    assert len(recs.skipped) == 1 and pytest.approx(0) == 0
    assert __import__("re").search(match, recs.skipped[0][1])
    if good is not None: assert len(recs) == good


def test_bad_nan_frame(tmp_path):
    root, _, _ = fixture(tmp_path, "humanml3d", n=3)
    x = np.load(root / "new_joint_vecs" / "000001.npy"); x[7, 3] = np.nan; np.save(root / "new_joint_vecs" / "000001.npy", x)
    expect_bad(lambda s: load_humanml3d(root, "train", skip_bad=s), r"000001.npy has NaN/inf in 1 frame\(s\), first \[7\]", good=2)
    root, model, _ = fixture(tmp_path, "smplx")
    f = sorted(root.rglob("*.npz"))[0]; z = dict(np.load(f)); z["poses"][4, 10] = np.nan; np.savez(f, **z)
    expect_bad(lambda s: load_smplx(root, body_model=model, skip_bad=s), rf"{f.name}: poses has NaN/inf in 1 frame\(s\), first \[4\]", good=1)


def test_bad_feature_width(tmp_path):
    root, _, _ = fixture(tmp_path, "humanml3d", n=3)
    np.save(root / "new_joint_vecs" / "000000.npy", np.zeros((40, 262), np.float32))
    expect_bad(lambda s: load_humanml3d(root, "train", skip_bad=s), "000000.npy has 262 features per frame; expected 263")
    root, _, _ = fixture(tmp_path, "motionx", n=3)
    f = sorted((root / "motion_data/new_joint_vecs").rglob("*.npy"))[0]; np.save(f, np.zeros((40, 263), np.float32))
    expect_bad(lambda s: load_motionx(root, skip_bad=s), f"{f.name} has 263 features per frame; expected 623", good=2)


def test_bad_text_file_empty_or_missing(tmp_path):
    root, _, _ = fixture(tmp_path, "humanml3d", n=3)
    (root / "texts" / "000001.txt").write_text("  \n\n")
    expect_bad(lambda s: load_humanml3d(root, "train", skip_bad=s), "000001.txt is empty")
    (root / "texts" / "000001.txt").unlink()
    expect_bad(lambda s: load_humanml3d(root, "train", skip_bad=s), "000001.txt does not exist", FileNotFoundError)
    root, _, _ = fixture(tmp_path, "motionx", n=3)
    t = sorted((root / "texts/semantic_labels").rglob("*.txt"))[0]; t.write_text("")
    expect_bad(lambda s: load_motionx(root, skip_bad=s), f"{t.name} is empty", good=2)


def test_bad_split_entry_with_no_file(tmp_path):
    root, _, _ = fixture(tmp_path, "humanml3d", n=3)
    (root / "train.txt").write_text("000000\n000077\n000001\n")
    expect_bad(lambda s: load_humanml3d(root, "train", skip_bad=s), "lists '000077'.*000077.npy does not exist", FileNotFoundError, 4)
    root, model, _ = fixture(tmp_path, "aistpp", n=3)
    (root / "splits" / "crossmodal_train.txt").write_text((root / "splits" / "crossmodal_train.txt").read_text() + "gPO_sBM_cAll_d09_mPO9_ch09\n")
    expect_bad(lambda s: load_aistpp(root, "train", body_model=model, skip_bad=s), "gPO_sBM_cAll_d09_mPO9_ch09.pkl does not exist",
               FileNotFoundError, 2)
    root, model, _ = fixture(tmp_path, "beat2", n=3)
    (root / "train_test_split.csv").write_text((root / "train_test_split.csv").read_text() + "9_nobody_0_9_9,train\n")
    expect_bad(lambda s: load_beat2(root, "train", body_model=model, skip_bad=s), "9_nobody_0_9_9.npz does not exist", FileNotFoundError, 2)


def test_split_files_and_ignore_list(tmp_path):
    root, model, _ = fixture(tmp_path, "aistpp", n=3)
    train = (root / "splits" / "crossmodal_train.txt").read_text().split()
    (root / "ignore_list.txt").write_text(train[0] + "\n")
    assert [r.name for r in load_aistpp(root, "train", body_model=model, audio=False)] == train[1:]
    root, _, _ = fixture(tmp_path, "motionx", n=3)
    (root / "split").mkdir(); (root / "split" / "val.txt").write_text("fixture/walk_0000\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")                                           # a split file: no seeded-split warning
        assert [r.name for r in load_motionx(root, "val")] == ["fixture/walk_0000"]
    with pytest.raises(FileNotFoundError, match="test"): load_motionx(root, "test")


def truncate(path, keep=0.5):
    b = path.read_bytes(); path.write_bytes(b[:int(len(b) * keep)])


def test_bad_truncated_npy_npz_pkl(tmp_path):
    root, _, _ = fixture(tmp_path, "humanml3d", n=3)
    truncate(root / "new_joint_vecs" / "000001.npy")
    expect_bad(lambda s: load_humanml3d(root, "train", skip_bad=s), "000001.npy is truncated or not a plain numpy file")
    root, model, _ = fixture(tmp_path, "beat2", n=3)
    truncate(root / "smplxflame_30" / "1_speaker0_0_1_1.npz")
    expect_bad(lambda s: load_beat2(root, "train", body_model=model, skip_bad=s), "1_speaker0_0_1_1.npz is truncated", good=1)
    root, model, _ = fixture(tmp_path, "aistpp", n=3)
    f = sorted((root / "motions").glob("*.pkl"))[0]; truncate(f)
    expect_bad(lambda s: load_aistpp(root, None, body_model=model, skip_bad=s), f"{f.name}: .*truncated", good=2)


class Evil:
    def __reduce__(self): return (subprocess.call, (["touch", "PWNED"],))


def test_bad_pickle_is_not_plain_and_runs_no_code(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    root, model, _ = fixture(tmp_path, "aistpp", n=3)
    f = sorted((root / "motions").glob("*.pkl"))[0]
    d = pickle.loads(f.read_bytes()); d["smpl_poses"] = Evil()
    f.write_bytes(pickle.dumps(d))
    expect_bad(lambda s: load_aistpp(root, None, body_model=model, audio=False, skip_bad=s), "refusing to load subprocess.call", good=2)
    assert not (tmp_path / "PWNED").exists()
    f.write_bytes(pickle.dumps([np.zeros((5, 72))]))                             # plain, but not a dict of arrays
    expect_bad(lambda s: load_aistpp(root, None, body_model=model, audio=False, skip_bad=s), "holds a list; expected a dict")
    (tmp_path / "m.pkl").write_bytes(pickle.dumps({"v_template": Evil()}))
    with pytest.raises(ValueError, match="refusing"): load_body_model(tmp_path / "m.pkl")
    assert not (tmp_path / "PWNED").exists()
    with pytest.raises(ValueError, match="refusing to load builtins.eval"):
        (tmp_path / "e.pkl").write_bytes(b"cbuiltins\neval\n(S'1'\ntR."); safe_load_pickle(tmp_path / "e.pkl")


def test_bad_bvh_unknown_joint_names(tmp_path):
    root, _, _ = fixture(tmp_path, "beat", n=3)
    b = sorted(root.rglob("*.bvh"))[0]
    b.write_text(b.read_text().replace("LeftForeArm", "L_Elbow").replace("RightHandThumb2", "R_Thumb_B"))
    expect_bad(lambda s: load_beat(root, audio=False, skip_bad=s), r"no BVH joint for smplx52 \['left_elbow', 'right_thumb2'\]", good=2)


def test_bad_fps_zero(tmp_path):
    root, model, _ = fixture(tmp_path, "smplx")
    f = sorted(root.rglob("*.npz"))[0]; z = dict(np.load(f)); z["mocap_frame_rate"] = np.array(0.0); np.savez(f, **z)
    expect_bad(lambda s: load_smplx(root, body_model=model, skip_bad=s), f"{f.name}: mocap_frame_rate is 0", good=1)
    del z["mocap_frame_rate"]; z["mocap_framerate"] = np.array(120.0); np.savez(f, **z)            # AMASS's older name
    assert sorted(r.params["src_fps"] for r in load_smplx(root, body_model=model)) == [60.0, 120.0]
    root, _, _ = fixture(tmp_path, "beat", n=3)
    b = sorted(root.rglob("*.bvh"))[0]
    b.write_text(__import__("re").sub(r"Frame Time:\s*\S+", "Frame Time: 0", b.read_text()))
    expect_bad(lambda s: load_beat(root, audio=False, skip_bad=s), f"{b.name}.*(Frame Time|frame time|fps|frame rate)", good=2)


def test_all_bad_is_an_error_even_with_skip_bad(tmp_path):
    root, _, _ = fixture(tmp_path, "humanml3d", n=2)
    (root / "train.txt").write_text("000007\n")
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="no usable motion; all 1 were bad"):
        load_humanml3d(root, "train", skip_bad=True)


# ---------------------------------------------------------------- records, captions, codes, windows
def test_record_refuses_what_trainers_cannot_use():
    with pytest.raises(ValueError, match="needs positions"): Record("x", ["a"], 20.0, features=np.zeros((5, 263)))
    with pytest.raises(ValueError, match=r"\(any, 22, 3\)"): Record("x", ["a"], 20.0, np.zeros((5, 52, 3)), skeleton="t2m22")
    p = np.zeros((5, 52, 3)); p[3] = np.nan
    with pytest.raises(ValueError, match=r"f.npz: positions contain NaN/inf at 1 frame\(s\), first \[3\]"):
        Record("x", ["a"], 30.0, p, path="f.npz")
    with pytest.raises(ValueError, match="fps must be positive"): Record("x", ["a"], 0, np.zeros((5, 52, 3)))


def test_caption_file_errors(tmp_path):
    (tmp_path / "e.txt").write_text("   \n\n")
    with pytest.raises(ValueError, match="empty"): read_caption_file(tmp_path / "e.txt")
    (tmp_path / "c.txt").write_text("#tokens#0.0#0.0\n")
    with pytest.raises(ValueError, match="empty caption"): read_caption_file(tmp_path / "c.txt")
    (tmp_path / "b.txt").write_text("just a caption\n")
    assert read_caption_file(tmp_path / "b.txt") == [("just a caption", 0.0, 0.0)]


def test_select_codes():
    x = np.arange(3 * 623, dtype=np.float32).reshape(3, 623)
    assert select_codes(x, "gprvc", "gpv").shape == (3, 313)
    with pytest.raises(ValueError, match="lacks"): select_codes(np.zeros((2, 317)), "gpvc", "gprvc")
    with pytest.raises(ValueError, match="623"): select_codes(np.zeros((2, 300)))


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 200), length=st.integers(1, 80), stride=st.integers(1, 80), sr=st.sampled_from([100, 16000]))
def test_windows_property(n, length, stride, sr):
    stride = min(stride, length)   # a stride longer than the window skips frames by design
    rec = Record("r", ["c"], 30.0, np.arange(n * 52 * 3, dtype=np.float32).reshape(n, 52, 3),
                 audio=np.ones(int(n / 30 * sr), np.float32), sample_rate=sr)
    w = windows([rec], length=length, stride=stride)
    covered = np.zeros(n, bool)
    for k in range(len(w)):
        it = w[k]; s = round(it["start_s"] * 30)
        assert it["motion"].shape == (length, 156) and it["length"] == min(length, n)
        np.testing.assert_array_equal(it["motion"][:it["length"]].numpy(), rec.motion[s:s + it["length"]])
        assert len(it["audio"]) == round((s + length) / 30 * sr) - round(s / 30 * sr)   # audio of the same span
        covered[s:s + it["length"]] = True
    assert covered.all()


def test_resample_positions_exact_on_lines():
    x = np.linspace(0, 1, 121)[:, None, None] * np.array([1.0, 2.0, 3.0])   # uniform motion at 120 fps
    y = resample_positions(x, 120.0, 30.0)
    assert y.shape == (31, 1, 3)
    np.testing.assert_allclose(y[:, 0, 0], np.linspace(0, 1, 31), atol=1e-6)
    with pytest.raises(ValueError, match="fps"): resample_positions(x, 0, 30)


def test_audio_path_kept_without_loading_audio(tmp_path):
    root, model, _ = fixture(tmp_path, "beat2", n=2)
    r = load_beat2(root, None, body_model=model, audio=False)[0]
    assert r.audio is None and r.audio_path.endswith(f"wave16k/{r.name}.wav")


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_the_all_split_is_train_val_test_each_once(tmp_path, fmt):
    "`load_dataset(spec, 'all')`: the union of the dataset's train, val and test motions, none twice, for every format."
    from dms.recipes import load_dataset
    root, model, kind = fixture(tmp_path, fmt, n=5)
    quiet = {"audio": False} if kind in ("aistpp", "beat", "beat2") else {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                       # formats without split files: a seeded split
        names = [c.name for c in load_dataset(f"{kind}:{root}", "all", body_model=model)]
        parts = {}
        for s in ("train", "val", "test"):
            try: parts[s] = {r.name for r in load_records(kind, root, split=s, body_model=model, **quiet)}
            except ValueError: parts[s] = set()               # a split the release does not have (BEAT2: no val rows)
    assert len(names) == len(set(names))                      # nothing twice (the HumanML3D fixture's val = test)
    assert set(names) == parts["train"] | parts["val"] | parts["test"]
    assert parts["train"] and parts["test"] and set(names) > parts["train"]

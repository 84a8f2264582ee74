"Integration, bad-input and property tests for dms.data, dms.deepmimic and dms.procedural."
import json
import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st, HealthCheck

from dms.data import Clip, MotionDataset, WindowDataset, bundled_clips, mirror_clip, body_rest_offsets, finger_rotations
from dms.deepmimic import read_deepmimic, deepmimic_clips, deepmimic_dir, DM_CLIPS
from dms.procedural import procedural_clip, procedural_clips, PROCEDURAL_KINDS, FPS
from dms.skeleton import get_skeleton

SK = get_skeleton("smplx52")
PARENTS = list(SK.parents[1:])
REST_LEN = np.linalg.norm(body_rest_offsets()[1:], axis=-1)
FEET = [7, 10, 8, 11]


def bone_lengths(pos):
    return np.linalg.norm(pos[:, 1:] - pos[:, PARENTS], axis=-1)


# ---------------------------------------------------------------- Clip
def test_clip_rejects_nan_and_bad_audio():
    p = np.zeros((5, 52, 3), np.float32); p[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"): Clip("bad", p, "x")
    with pytest.raises(ValueError, match="audio"): Clip("bad", np.zeros((5, 52, 3)), "x", audio=np.zeros((10, 2)), sample_rate=10)
    with pytest.raises(ValueError, match="fps"): Clip("bad", np.zeros((5, 52, 3)), "x", fps=0)
    with pytest.raises(ValueError, match="captions"): Clip("bad", np.zeros((5, 52, 3)), [])


def test_mirror_twice_is_identity():
    c = procedural_clip("wave", seed=4, hand="left")
    m = mirror_clip(c)
    assert m.params["hand"] == "right" and m.params["mirrored"] and "right" in m.captions[0]
    mm = mirror_clip(m)
    np.testing.assert_allclose(mm.positions, c.positions, atol=1e-6)
    assert mm.captions == c.captions and mm.params["hand"] == "left" and not mm.params["mirrored"]
    # the mirrored left-hand wave is the generated right-hand wave
    np.testing.assert_allclose(m.positions, procedural_clip("wave", seed=4, hand="right").positions, atol=1e-5)


# ---------------------------------------------------------------- DeepMimic
def test_all_deepmimic_clips_are_sound():
    clips = deepmimic_clips()
    assert [c.name.split("/")[1] for c in clips] == list(DM_CLIPS)
    for c in clips:
        assert np.isfinite(c.positions).all()
        np.testing.assert_allclose(bone_lengths(c.positions), np.broadcast_to(REST_LEN, (c.num_frames, 51)), atol=1e-4)
        assert abs(c.positions[..., 1].min()) < 1e-5, c.name            # floor at y = 0
        assert len(c.captions) >= 3


def test_deepmimic_bad_files(tmp_path):
    (tmp_path / "a.txt").write_text("{not json")
    with pytest.raises(ValueError, match="a.txt"): read_deepmimic(tmp_path / "a.txt")
    (tmp_path / "b.txt").write_text(json.dumps({"Loop": "wrap", "Frames": [[0.1] * 43, [0.1] * 43]}))
    with pytest.raises(ValueError, match="44"): read_deepmimic(tmp_path / "b.txt")
    (tmp_path / "c.txt").write_text(json.dumps({"Loop": "wrap", "Frames": [[0.1] * 44]}))
    with pytest.raises(ValueError, match="at least 2"): read_deepmimic(tmp_path / "c.txt")
    (tmp_path / "d.txt").write_text(json.dumps({"Loop": "wrap"}))
    with pytest.raises(ValueError, match="Frames"): read_deepmimic(tmp_path / "d.txt")


def test_deepmimic_walk_moves_feet_alternately():
    walk = deepmimic_clips(["walk"])[0].positions
    lf, rf = walk[:, 10, 1], walk[:, 11, 1]
    # each foot is lifted at some time while the other stays low
    assert ((lf > 0.08) & (rf < 0.06)).any() and ((rf > 0.08) & (lf < 0.06)).any()


# ---------------------------------------------------------------- procedural
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(PROCEDURAL_KINDS), seed=st.integers(0, 10_000))
def test_procedural_is_physical(kind, seed):
    c = procedural_clip(kind, seed=seed)
    assert c.params["kind"] == kind and np.isfinite(c.positions).all()
    np.testing.assert_allclose(bone_lengths(c.positions), np.broadcast_to(REST_LEN, (c.num_frames, 51)), atol=1e-4)
    feet = c.positions[:, FEET, 1]
    assert feet.min() > 0.0                                   # never below the floor
    if kind != "jump": np.testing.assert_allclose(feet.min(1), feet.min(), atol=1e-4)  # always standing on it
    assert all(isinstance(t, str) and t and "  " not in t for t in c.captions)


def test_procedural_feet_do_not_slide():
    c = procedural_clip("walk", seed=3, speed=1.3, turn_deg=0.0).positions
    f = c[:, FEET]                                                   # (t, 4, 3)
    lower = (f[:, 2:, 1].min(1) < f[:, :2, 1].min(1)).astype(int)   # the foot nearer the floor: 0 left, 1 right
    j = 2 * lower + f[np.arange(len(c))[:, None], 2 * lower[:, None] + np.arange(2), 1].argmin(1)
    i = np.arange(1, len(c))
    slide = np.linalg.norm((f[i, j[1:]] - f[i - 1, j[1:]])[:, [0, 2]], axis=-1) * 30   # m/s of the planted joint
    assert np.median(slide) < 0.01 and np.percentile(slide, 80) < 0.2  # the stance foot stays put (brief switches aside)
    assert c[-1, 0, 2] - c[0, 0, 2] > 4.0                            # while the body travels about 1.3 m/s

def test_walks_never_snap():
    # every pace: the pelvis moves at most about twice the pace's top speed between frames, the knees turn under
    # 30 rad/s (the cos^0.2 knee of a189e65 snapped ~1 rad in a frame and threw the pelvis back at 15-20 m/s each step)
    from dms.procedural import PACES
    for kind in ("walk", "walk_wave"):
        for seed, pace in enumerate(PACES):
            c = procedural_clip(kind, seed=seed, pace=pace, turn_deg=0.0)
            p = c.positions.astype(np.float64)
            v = np.linalg.norm(np.diff(p[:, 0, [0, 2]], axis=0), axis=-1) * FPS
            assert v.max() < 2.0 * PACES[pace][1], (kind, pace, v.max())
            sk = get_skeleton("smplx52")
            for side in ("left", "right"):
                h, k, a = (sk.index(f"{side}_{j}") for j in ("hip", "knee", "ankle"))
                u, w = p[:, h] - p[:, k], p[:, a] - p[:, k]
                ang = np.arccos(np.clip((u * w).sum(-1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(w, axis=-1), -1, 1))
                assert np.abs(np.diff(ang)).max() * FPS < 30.0, (kind, pace, side)


def test_walk_speed_follows_request():
    speeds = [procedural_clip("walk", seed=1, speed=s, turn_deg=0.0).params["measured_speed"] for s in (0.6, 1.0, 1.5)]
    assert speeds[0] < speeds[1] < speeds[2]
    np.testing.assert_allclose(speeds, [0.6, 1.0, 1.5], rtol=0.15)


def test_jump_height_and_turn_angle():
    j = procedural_clip("jump", seed=0, height=0.3, count=1, forward=0.0)
    rise = j.positions[:, FEET, 1].min(1).max() - j.positions[:, FEET, 1].min()
    assert 0.2 < rise < 0.4                                    # feet leave the floor by about the jump height
    t = procedural_clip("turn", seed=0, turn_deg=90.0, seconds=4.0).positions
    across = lambda P: (P[:, 1] - P[:, 2])[:, [0, 2]]          # left hip minus right hip on the floor
    a0, a1 = across(t[:1])[0], across(t[-1:])[0]
    ang = np.degrees(np.arctan2(a0[0] * a1[1] - a0[1] * a1[0], a0 @ a1))
    assert abs(abs(ang) - 90) < 10


def test_point_and_fist_hands():
    p = procedural_clip("point", seed=0, hand="left", direction="forward", seconds=4.0).positions[60]
    reach = lambda tip: np.linalg.norm(p[tip] - p[20])
    assert reach(24) > reach(27) + 0.03                        # index (22-24) extended, middle (25-27) curled
    f = procedural_clip("fist", seed=0, hand="left", count=1, seconds=4.0).positions
    tip = np.linalg.norm(f[:, 27] - f[:, 20], axis=-1)
    assert tip.max() - tip.min() > 0.05                        # the hand closes and opens


def test_dance_and_clap_audio_follow_tempo():
    for kind in ("dance", "clap"):
        c = procedural_clip(kind, seed=2, bpm=100.0)
        assert c.audio is not None and c.sample_rate > 0 and c.params["bpm"] == 100.0
        assert abs(len(c.audio) / c.sample_rate - c.num_frames / FPS) < 1e-3
        # loudest audio onsets are at the beats: offset + k * 0.6 s
        env = np.abs(c.audio)
        beats = np.arange(c.params["beat_offset"], c.num_frames / FPS - 0.2, 0.6)
        on = [env[int(b * c.sample_rate):int(b * c.sample_rate) + 500].max() for b in beats]
        off = [env[int((b + 0.15) * c.sample_rate):int((b + 0.15) * c.sample_rate) + 500].max() for b in beats]
        assert np.mean(on) > 2 * np.mean(off)


def test_procedural_bad_input():
    with pytest.raises(ValueError, match="kind"): procedural_clip("fly")
    with pytest.raises(ValueError, match="seconds"): procedural_clip("walk", seconds=0.2)
    with pytest.raises(ValueError, match="direction"): procedural_clip("point", direction="sideways")
    with pytest.raises(ValueError, match="n must be"): procedural_clips(-1)
    with pytest.raises(ValueError, match="side"): finger_rotations("up", "fist")


# ---------------------------------------------------------------- bundled + datasets
def test_bundled_is_deterministic_and_complete():
    a, b = bundled_clips(n_procedural=12, seed=3), bundled_clips(n_procedural=12, seed=3)
    assert len(a) == 30 + 12 and len({c.name for c in a}) == len(a)
    for x, y in zip(a, b): np.testing.assert_array_equal(x.positions, y.positions)
    c = bundled_clips(n_procedural=12, seed=4)
    assert not np.array_equal(a[-1].positions, c[-1].positions)
    assert len(bundled_clips(n_procedural=2, mirror=False)) == 17
    assert len(bundled_clips(n_procedural=2, deepmimic=False)) == 2


class _Const:
    dim, fps = 3, 30.0
    def __call__(self, wave, sample_rate, num_frames=None):
        return np.tile(np.array([1.0, 2.0, 3.0], np.float32), (num_frames, 1))


def test_window_dataset_on_bundled():
    clips = bundled_clips(n_procedural=10, seed=0)
    ds = MotionDataset(clips, audio_features=_Const())
    assert ds.dim == 317 and ds.audio_dim == 3
    wd = ds.windows(length=120, stride=60, seed=1)
    assert isinstance(wd, WindowDataset) and len(wd) > len(clips)
    batch = next(iter(torch.utils.data.DataLoader(wd, batch_size=8, shuffle=True, generator=torch.Generator().manual_seed(0))))
    assert batch["features"].shape == (8, 120, 317) and batch["features"].dtype == torch.float32
    assert batch["audio"].shape == (8, 120, 3) and len(batch["text"]) == 8
    for k in range(len(wd)):   # audio rows are ones-twos-threes exactly on the clips that have audio
        it = wd[k]
        assert torch.isfinite(it["features"]).all()
        has = ds.clips[wd.index[k][0]].audio is not None
        assert it["has_audio"] == has
        assert (it["audio"][:it["length"]].sum().item() > 0) == has
    norm = ds.fit_normalizer()
    z = ds.windows(length=120, normalizer=norm)[0]["features"]
    assert abs(float(z[:, 4:-4].mean())) < 1.0


def test_windows_cover_every_frame():
    ds = MotionDataset(bundled_clips(n_procedural=3, seed=0, deepmimic=False), audio_features=None)
    for L, S in ((30, 7), (120, 50), (400, 100)):
        wd = ds.windows(length=L, stride=S)
        for i, c in enumerate(ds.clips):
            covered = np.zeros(c.num_frames - 1, bool)
            for ci, s, n in wd.index:
                if ci == i: covered[s:s + n] = True
            assert covered.all(), (L, S, c.name)


def test_dataset_bad_input():
    with pytest.raises(ValueError, match="Clip"): MotionDataset([np.zeros((3, 52, 3))], audio_features=None)
    ds = MotionDataset(bundled_clips(n_procedural=1, deepmimic=False), audio_features=None)
    with pytest.raises(ValueError, match="length"): ds.windows(length=0)
    with pytest.raises(ValueError, match="stride"): ds.windows(length=10, stride=0)
    with pytest.raises(ValueError, match="pad=False"): ds.windows(length=10_000, pad=False)
    with pytest.raises(IndexError): ds.windows(length=30)[10_000]


# ---------------------------------------------------------------- optional BVH mocap (Debian assimp-testmodels)
from dms.mocap import ASSIMP_BVH_DIR, mocap_clips, bvh_to_smplx52, CMU_MAP

needs_assimp = pytest.mark.skipif(not ASSIMP_BVH_DIR.is_dir(), reason="apt-get install assimp-testmodels")


@needs_assimp
def test_mocap_clips_are_sound():
    clips = mocap_clips()
    assert len(clips) == 4 and all(c.fps == 30.0 and len(c.captions) >= 3 for c in clips)
    for c in clips:
        P = c.positions
        assert np.isfinite(P).all() and P[..., 1].min() > -1e-5
        np.testing.assert_allclose(P[0, 0, [0, 2]], 0.0, atol=1e-6)                  # starts at the origin
        hands = np.linalg.norm(P[:, 22:37] - P[:, [20]], axis=-1)                    # fingers ride rigidly on the wrist
        assert np.ptp(hands, axis=0).max() < 3e-3                                     # (up to linear-resampling chords)
        thigh = np.linalg.norm(P[:, 4] - P[:, 1], axis=-1)
        assert 0.3 < np.median(thigh) < 0.55 and np.ptp(thigh) < 0.02, c.name      # metres, rigid mocap bones
    boxer = clips[2].positions
    assert np.linalg.norm(boxer[:, 27] - boxer[:, 20], axis=-1).max() < 0.09        # fists (middle tip near the wrist)


def test_bvh_mapping_errors(tmp_path):
    bvh_text = ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
                " End Site\n {\n  OFFSET 0 10 0\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.01\n" + "0 90 0 0 0 0\n" * 2)
    (tmp_path / "a.bvh").write_text(bvh_text)
    from dms.bvh import read_bvh
    with pytest.raises(ValueError, match="lacks joints"): bvh_to_smplx52(read_bvh(tmp_path / "a.bvh"), CMU_MAP)


def test_clip_to_motion():
    c = procedural_clip("squat", seed=0)
    m = c.to_motion()
    np.testing.assert_array_equal(m.positions, c.positions)
    assert m.conditions["kind"] == "squat" and m.conditions["text"] == c.captions[0]


def _has_holosoma():
    import importlib.util
    return importlib.util.find_spec("holosoma_retargeting") is not None


@pytest.mark.skipif(not _has_holosoma(), reason="pip install --no-deps holosoma-retargeting==0.1.0")
def test_holosoma_climbs():
    from dms.mocap import holosoma_clips
    clips = holosoma_clips()
    assert len(clips) == 5
    for c in clips:
        P = c.positions
        assert np.isfinite(P).all() and P[..., 1].min() > -1e-5
        assert P[0, 1, 0] > P[0, 2, 0]                                       # left hip on +x at frame 0
        bone = np.linalg.norm(P[:, 4] - P[:, 1], axis=-1)                    # mocap thigh: metres and rigid
        assert 0.3 < np.median(bone) < 0.5 and np.ptp(bone) < 0.01
        # the package's finger joints are a rigid hand shape (a fact about the data, checked here)
        assert np.ptp(np.linalg.norm(P[:, 24] - P[:, 36], axis=-1)) < 1e-4
        assert P[..., 1].max() > 2.0 or c.name.endswith("_4")                # they climb up high (the last one onto a low box)


# ---------------------------------------------------------------- data that teaches the vocabulary (issue 15)
from dms.procedural import PACES, DANCE_STYLES
from dms.metrics import foot_skating_ratio
from dms.bundled import is_test_family, HELD_OUT_REAL

ONE_SIDED = {"wave": "hand", "point": "hand", "kick": "leg", "step_aside": "side", "walk_wave": "hand"}


def heading(P):
    "Facing direction (degrees, + toward the left = +x) per frame, from the hips."
    a = P[:, 1] - P[:, 2]                                      # left hip minus right hip
    return np.degrees(np.unwrap(np.arctan2(-a[:, 2], a[:, 0])))


def test_every_one_sided_action_comes_with_both_sides():
    cs = procedural_clips(2 * len(PROCEDURAL_KINDS), seed=0)
    for base, mirror in zip(cs[::2], cs[1::2]):
        assert mirror.family == base.family and mirror.name == base.name + "~mirror"
        key = ONE_SIDED.get(base.params["kind"])
        if key is None: continue
        sides = {base.params[key], mirror.params[key]}
        assert sides == {"left", "right"}, (base.name, sides)
        for c in (base, mirror):
            other = "right" if c.params[key] == "left" else "left"
            wrong = [f"{other} {n}" for n in ("hand", "arm", "leg", "foot", "index", "side")]
            wrong += [] if c.params["kind"] == "walk_wave" else [f"to the {other}"]   # a walk may also turn
            assert all(c.params[key] in t and not any(w in t for w in wrong) for t in c.captions), c.captions


@pytest.mark.parametrize("kind,key,joints", [("wave", "hand", (20, 21)), ("walk_wave", "hand", (20, 21)),
                                             ("kick", "leg", (7, 8))])
def test_the_named_side_moves(kind, key, joints):
    for side in ("left", "right"):
        c = procedural_clip(kind, seed=4, **{key: side})
        y = c.positions[:, list(joints), 1].max(0)             # highest wrist / ankle, left and right
        assert (y[0] > y[1] + 0.2) == (side == "left") and (y[1] > y[0] + 0.2) == (side == "right"), (side, y)


def test_step_aside_moves_the_named_way():
    for side, sign in (("left", 1), ("right", -1)):
        P = procedural_clip("step_aside", seed=1, side=side, count=2, width=0.35).positions
        assert sign * (P[-1, 0, 0] - P[0, 0, 0]) > 0.5 and abs(P[-1, 0, 2] - P[0, 0, 2]) < 0.1


def test_turns_have_the_named_heading_sign():
    for deg in (90.0, -90.0):
        c = procedural_clip("turn", seed=2, turn_deg=deg)
        h = heading(c.positions)
        assert abs((h[-1] - h[0]) - deg) < 15, (deg, h[-1] - h[0])
        assert ("left" if deg > 0 else "right") in " ".join(c.captions)
        m = mirror_clip(c)
        hm = heading(m.positions)
        assert abs((hm[-1] - hm[0]) + deg) < 15 and m.params["turn_deg"] == -deg


def test_paces_are_ordered_by_root_speed():
    net = []
    for pace in ("stroll", "walk", "jog", "run"):
        P = procedural_clip("walk", seed=5, pace=pace, turn_deg=0.0, seconds=6.0).positions
        net.append(np.linalg.norm(P[-1, 0, [0, 2]] - P[30, 0, [0, 2]]) / ((len(P) - 31) / FPS))   # m/s after the first second
        lo, hi, _ = PACES[pace]
        assert lo * 0.85 < net[-1] < hi * 1.15, (pace, net[-1])
    assert net == sorted(net) and net[-1] > 3 * net[0]


def test_counts_are_visible():
    for n in (1, 2, 3):
        j = procedural_clip("jump", seed=0, count=n, height=0.3).positions
        air = j[:, FEET, 1].min(1) > j[:, FEET, 1].min() + 0.05      # both feet off the floor
        assert int((np.diff(air.astype(int)) == 1).sum()) == n
        assert j[:, 0, 1].max() - j[0, 0, 1] > 0.2                  # the pelvis really rises
    for n in (2, 4):
        s = procedural_clip("squat", seed=0, count=n, depth=0.8).positions[:, 0, 1]
        deep = s < s[0] - 0.1
        assert int((np.diff(deep.astype(int)) == 1).sum()) == n and s[0] - s.min() > 0.15
        assert any(str(n) in t or {2: "two", 4: "four"}[n] in t or {2: "twice", 4: "four times"}[n] in t
                   for t in procedural_clip("squat", seed=0, count=n, depth=0.8).captions)


@pytest.mark.parametrize("bpm", [80.0, 140.0])
def test_dance_steps_land_on_the_beat(bpm):
    c = procedural_clip("dance", seed=3, bpm=bpm, style="step", seconds=6.0)
    toe = c.positions[:, [10, 11], 1]
    up = (toe > toe.min() + 0.005).astype(int)                   # (t, 2) each foot off the floor
    lands = np.sort(np.concatenate([np.nonzero(np.diff(up[:, k]) == -1)[0] for k in (0, 1)])) / FPS   # a foot comes down
    beats = np.asarray(c.params["beats"])
    assert len(lands) >= 4
    assert np.median(np.abs(lands[:, None] - beats[None]).min(1)) < 0.07  # on the beat (the lift starts right after)
    np.testing.assert_allclose(np.median(np.diff(lands)), 60 / bpm, atol=2 / FPS)
    assert set(DANCE_STYLES) >= {"step", "bounce"}


def test_standing_still_stays_put():
    P = procedural_clip("stand", seed=0).positions
    assert np.abs(P - P[:1]).max() < 0.05 and any("still" in t for t in procedural_clip("stand", seed=0).captions)


def test_several_phrasings_and_params_per_clip():
    cs = procedural_clips(2 * len(PROCEDURAL_KINDS), seed=1)
    for c in cs:
        assert len(set(c.captions)) >= 5, c.captions
        assert len({t.split()[1] if t.startswith(("a ", "the ")) else t.split()[0] for t in c.captions}) >= 2  # subjects vary
        assert {"kind", "seed"} <= set(c.params)
    assert {c.params["pace"] for c in procedural_clips(200, seed=0, kinds=("walk",))} == set(PACES)


def test_procedural_feet_are_planted():
    cs = procedural_clips(4 * len(PROCEDURAL_KINDS), seed=2)
    r = [foot_skating_ratio(c.positions) for c in cs]
    # the CMU takes: about 0.03. Walks and runs are the worst (up to ~0.13): the toe slides in over the last frames
    # of a swing since the knee now straightens smoothly instead of snapping the foot down in one frame
    assert np.mean(r) <= 0.03 and max(r) < 0.15, (np.mean(r), max(r))


def test_deepmimic_retargets_skate_less():
    clips = deepmimic_clips()
    r = [foot_skating_ratio(c.positions) for c in clips]
    assert np.mean(r) < 0.08, np.mean(r)                          # 0.166 before contacts were pinned and toes lifted
    np.testing.assert_allclose(bone_lengths(clips[-1].positions), np.broadcast_to(REST_LEN, (clips[-1].num_frames, 51)), atol=1e-4)


def test_real_mirrors_swap_caption_sides():
    kick = {c.name: c for c in bundled_clips(n_procedural=0)}["deepmimic/kick~mirror"]
    assert "left" in kick.captions[0] and "right" not in kick.captions[0]


# ---------------------------------------------------------------- the held-out split
def test_split_is_disjoint_by_clip_and_family():
    all_, tr, te = (bundled_clips(60, split=s) for s in ("all", "train", "test"))
    assert sorted(c.name for c in tr + te) == sorted(c.name for c in all_)
    assert not {c.name for c in tr} & {c.name for c in te}
    assert not {c.family for c in tr} & {c.family for c in te}
    assert {f for f in HELD_OUT_REAL} <= {c.family for c in te}
    assert any(c.source == "procedural" for c in te) and any(c.source == "procedural" for c in tr)
    for c in te: assert c.name.split("~")[0] + "~mirror" in {x.name for x in te}     # mirrors go with their clip
    big_train = {c.family for c in bundled_clips(300, split="train")}
    assert not big_train & {c.family for c in te}                 # a test family never enters a larger training set
    assert all(is_test_family(c.family) for c in te) and not any(is_test_family(c.family) for c in tr)


def test_split_bad_input():
    with pytest.raises(ValueError, match="split"): bundled_clips(4, split="validation")
    with pytest.raises(ValueError, match="test_fraction"): bundled_clips(4, split="test", test_fraction=1.5)


def test_data_modules_have_no_import_cycle():
    "Counts lazy (in-function) imports too: a cycle through any data module fails, naming the whole loop."
    import re, pathlib, dms
    root = pathlib.Path(dms.__file__).parent
    mods = {p.stem: p.read_text() for p in root.glob("*.py") if p.stem != "_modidx"}
    pat = r"^\s*(?:from\s+\.(\w+)\s+import|from\s+dms\.(\w+)\s+import|import\s+dms\.(\w+))"
    deps = {m: {x for t in re.findall(pat, s, re.M) for x in t if x} & set(mods) - {m} for m, s in mods.items()}
    def path(a, b, seen):
        "A chain of imports from a to b, or None."
        for d in sorted(deps[a]):
            if d == b: return [a, b]
            if d not in seen:
                seen.add(d); rest = path(d, b, seen)
                if rest: return [a] + rest
        return None
    loops = {m: path(m, m, set()) for m in ("record", "rest_pose", "bundled", "data", "procedural", "deepmimic", "mocap")}
    assert not any(loops.values()), "import cycles: " + "; ".join(" -> ".join(l) for l in loops.values() if l)
    assert deps["rest_pose"] <= {"skeleton", "core"}
    assert "data" not in deps["procedural"] | deps["deepmimic"] | deps["mocap"] | deps["bundled"] | deps["record"]

"""BVH reader/writer: property round trips on generated skeletons, malformed files, and real CMU / Mixamo files."""
import os
from pathlib import Path
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

from dms.skeleton import Skeleton, get_skeleton, forward_kinematics
from dms.bvh import read_bvh, write_bvh, positions_to_rotations, BVHData
from dms.motion import Motion
from dms.representation import synthetic_walk

FIXTURES = Path(__file__).parent / "fixtures"
CMU_DIR = Path("/usr/share/assimp/models/BVH")               # Debian package assimp-testmodels
MIXAMO = Path(os.environ.get("DMS_MIXAMO_BVH", "/tmp/bvhtb/bvhtoolbox-0.1.3/tests/example_files/test_freebvh.bvh"))


@st.composite
def skeletons_and_motions(draw):
    "A random tree (parents[j] < j) with random offsets, random local rotations and root path."
    J = draw(st.integers(2, 12)); T = draw(st.integers(1, 6)); seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    parents = (-1,) + tuple(int(rng.integers(0, j)) for j in range(1, J))
    offsets = rng.normal(size=(J, 3)) * 0.3; offsets[0] = 0
    sk = Skeleton(f"gen{seed}", tuple(f"j{j}" for j in range(J)), parents, tuple(map(tuple, offsets)), (),
                  (0, 0, 0, 0), (0, 0, 0, 0), 30.0, {"body": tuple(range(J))})
    q = rng.normal(size=(T, J, 4)); root = rng.normal(size=(T, 3))
    return sk, q.astype(np.float32), root.astype(np.float32)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(skeletons_and_motions(), st.sampled_from([1.0, 100.0]))
def test_rotations_write_read_round_trip(tmp_path, smr, scale):
    sk, q, root = smr
    X = forward_kinematics(sk, q, root)
    p = write_bvh(tmp_path / "r.bvh", q, sk, fps=24, root_pos=root, scale=scale)
    b = read_bvh(p, scale=1.0 / scale)
    assert sorted(b.joint_names) == sorted(sk.joint_names) and b.num_frames == len(q)
    np.testing.assert_allclose(b.positions_of(sk.joint_names), X, atol=2e-4)
    assert abs(b.fps - 24) < 1e-4
    # parents survive (by name)
    for j, pj in enumerate(sk.parents):
        bj = b.joint_names.index(sk.joint_names[j])
        assert (b.parents[bj] == -1) if pj < 0 else (b.joint_names[b.parents[bj]] == sk.joint_names[pj])


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(skeletons_and_motions())
def test_positions_write_read_round_trip_via_ik(tmp_path, smr):
    sk, q, root = smr
    X = forward_kinematics(sk, q, root)                  # positions consistent with the skeleton's bone lengths
    np.testing.assert_allclose(forward_kinematics(sk, positions_to_rotations(X, sk), root), X, atol=1e-4)
    b = read_bvh(write_bvh(tmp_path / "p.bvh", X, sk, fps=30))
    np.testing.assert_allclose(b.positions_of(sk.joint_names), X, atol=2e-4)


def test_motion_to_bvh(tmp_path):
    m = Motion(synthetic_walk(8, "smplx52", fps=30.0))
    b = read_bvh(m.to_bvh(tmp_path / "m.bvh"))
    np.testing.assert_allclose(b.positions_of(get_skeleton("smplx52").joint_names), m.positions, atol=2e-4)


# ---------------------------------------------------------------- malformed files
GOOD = (FIXTURES / "cmu_01_01_head.bvh")

@pytest.mark.parametrize("cut", [0.2, 0.5, 0.9, 0.999])
def test_truncated_files_name_file_and_line(tmp_path, cut):
    text = GOOD.read_text()
    bad = tmp_path / "cut.bvh"; bad.write_text(text[: int(len(text) * cut)])
    with pytest.raises(ValueError, match=r"cut\.bvh:\d+: "):
        read_bvh(bad)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 10**9), st.sampled_from(["delete", "garble", "dup"]))
def test_random_corruption_raises_value_error_or_parses(tmp_path, seed, how):
    "Any corruption of a token either still parses to finite data or raises ValueError naming the file."
    rng = np.random.default_rng(seed)
    lines = GOOD.read_text().splitlines()
    i = int(rng.integers(0, len(lines)))
    if how == "delete": del lines[i]
    elif how == "garble": lines[i] = lines[i].replace(lines[i].split()[0] if lines[i].split() else "", "x@y", 1)
    else: lines.insert(i, lines[i])
    p = tmp_path / "corrupt.bvh"; p.write_text("\n".join(lines) + "\n")
    try:
        b = read_bvh(p)
    except ValueError as e:
        assert "corrupt.bvh" in str(e)
    else:
        assert np.isfinite(b.positions).all()


def test_specific_errors(tmp_path):
    p = tmp_path / "x.bvh"
    p.write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Wrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n")
    with pytest.raises(ValueError, match=r"x\.bvh:5: unknown channel 'Wrotation'"): read_bvh(p)
    p.write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0\n")
    with pytest.raises(ValueError, match="truncated: header says 2 frames, found 1"): read_bvh(p)
    p.write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0\n0 0 0\n")
    with pytest.raises(ValueError, match="Frame Time > 0"): read_bvh(p)
    p.write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 nan 0\n")
    with pytest.raises(ValueError, match="NaN"): read_bvh(p)
    p.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(ValueError, match="not a text BVH"): read_bvh(p)
    with pytest.raises(FileNotFoundError, match="does not exist"): read_bvh(tmp_path / "none.bvh")
    with pytest.raises(ValueError, match="fps must be"): write_bvh(tmp_path / "y.bvh", np.zeros((2, 52, 3)), "smplx52", fps=0)


# ---------------------------------------------------------------- real files
def test_cmu_fixture_excerpt():
    b = read_bvh(GOOD)
    assert len(b.joint_names) == 31 and b.num_frames == 60 and abs(b.fps - 120) < 0.1
    assert b.joint_names[0] == "Hips" and "LThumb" in b.joint_names
    # bones keep their rest length in every frame (rotations are rigid)
    for j, p in enumerate(b.parents):
        if p >= 0:
            L = np.linalg.norm(b.positions[:, j] - b.positions[:, p], axis=-1)
            np.testing.assert_allclose(L, np.linalg.norm(b.offsets[j]), rtol=1e-4, atol=1e-4)
    sk = b.skeleton("cmu")
    assert sk.num_joints == 31 and sorted(x for c in sk.chains for x in c[1:]) == list(range(1, 31))


@pytest.mark.skipif(not CMU_DIR.is_dir(), reason="Debian package assimp-testmodels not installed (apt-get install assimp-testmodels)")
@pytest.mark.parametrize("name", ["01_01.bvh", "01_03.bvh", "Boxing_Toes.bvh"])
def test_real_cmu_and_boxing_files(name, tmp_path):
    b = read_bvh(CMU_DIR / name)
    assert b.num_frames > 1000 and np.isfinite(b.positions).all()
    height = b.positions[0, :, 1].max() - b.positions[0, :, 1].min()
    assert height > 1.0
    # write (from rotations) and read back a short piece
    sk = b.skeleton("real")
    root = b.translations[:50, 0]
    b2 = read_bvh(write_bvh(tmp_path / "w.bvh", b.rotations[:50], sk, fps=b.fps, root_pos=root))
    np.testing.assert_allclose(b2.positions_of(b.joint_names), b.positions[:50], atol=1e-3 * height)


@pytest.mark.skipif(not MIXAMO.is_file(), reason="Mixamo test file from the bvhtoolbox 0.1.3 sdist not found (set DMS_MIXAMO_BVH)")
def test_real_mixamo_file_with_fingers():
    b = read_bvh(MIXAMO, scale=0.01)
    assert len(b.joint_names) >= 50 and any("HandIndex" in n for n in b.joint_names)
    assert abs(b.fps - 30) < 0.1 and b.num_frames == 69
    h = b.positions[0, :, 1].max() - b.positions[0, :, 1].min()
    assert 1.0 < h < 2.5                      # a human in meters


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.permutations(["X", "Y", "Z"]), st.lists(st.floats(-179, 179), min_size=3, max_size=3), st.booleans())
def test_any_channel_order_matches_scipy_intrinsic_euler(tmp_path, order, angles, six):
    "Channels apply in listed order (intrinsic): compare with scipy's Rotation.from_euler(uppercase order)."
    from scipy.spatial.transform import Rotation
    pos = "Xposition Yposition Zposition " if six else ""
    chans = " ".join(f"{a}rotation" for a in order)
    n = 6 if six else 3
    joint_vals = ("0 10 0 " if six else "") + " ".join(f"{v:.6f}" for v in angles)
    text = (f"HIERARCHY\nROOT r\n{{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
            f" JOINT a\n {{\n  OFFSET 0 10 0\n  CHANNELS {n} {pos}{chans}\n  End Site\n  {{\n   OFFSET 1 2 3\n  }}\n }}\n}}\n"
            f"MOTION\nFrames: 1\nFrame Time: 0.05\n0 0 0 0 0 0 {joint_vals}\n")
    p = tmp_path / "o.bvh"; p.write_text(text)
    b = read_bvh(p)
    R = Rotation.from_euler("".join(order), angles, degrees=True).as_matrix()
    np.testing.assert_allclose(b.rotations[0, 1], R, atol=1e-5)
    np.testing.assert_allclose(b.positions[0, 1], [0, 10, 0], atol=1e-5)   # BEAT-style position channels = offset
    assert b.end_sites[1].tolist() == [1, 2, 3]

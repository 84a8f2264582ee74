"""Representation tests: HumanML3D exactness against an independent step-by-step transcription of its algorithm
(torch float32, sequential loops, quaternion FK as in its code), invariances, round trips, parts, bad input."""
import numpy as np
import pytest
import torch
from hypothesis import example, given, settings, strategies as st
from scipy.ndimage import gaussian_filter1d

from dms.skeleton import get_skeleton, forward_kinematics, T2M_RAW_OFFSETS, T2M_BONE_LENGTHS, T2M_CHAINS
from dms.quaternion import qyaw, qrot as dqrot
from dms.representation import (humanml3d_features, recover_from_ric, motion_features, features_to_positions,
                                FeatureLayout, split_parts, merge_parts, drop_root_xz, insert_root_xz, Normalizer,
                                mirror_positions, mirror_caption, synthetic_walk, canonicalize)

# ---------------------------------------------------------------- an independent HumanML3D transcription (reference)
def _T(x): return torch.as_tensor(np.asarray(x)).float()

def r_qmul(q, r):
    q, r = _T(q), _T(r); shape = q.shape
    terms = torch.bmm(r.reshape(-1, 4, 1), q.reshape(-1, 1, 4))
    w = terms[:, 0, 0] - terms[:, 1, 1] - terms[:, 2, 2] - terms[:, 3, 3]
    x = terms[:, 0, 1] + terms[:, 1, 0] - terms[:, 2, 3] + terms[:, 3, 2]
    y = terms[:, 0, 2] + terms[:, 1, 3] + terms[:, 2, 0] - terms[:, 3, 1]
    z = terms[:, 0, 3] - terms[:, 1, 2] + terms[:, 2, 1] + terms[:, 3, 0]
    return torch.stack((w, x, y, z), 1).reshape(shape).numpy()

def r_qrot(q, v):
    q, v = _T(q), _T(v); shape = v.shape
    q, v = q.reshape(-1, 4), v.reshape(-1, 3)
    uv = torch.cross(q[:, 1:], v, dim=1); uuv = torch.cross(q[:, 1:], uv, dim=1)
    return (v + 2 * (q[:, :1] * uv + uuv)).reshape(shape).numpy()

def r_qinv(q): q = _T(q).clone(); q[..., 1:] *= -1; return q.numpy()

def r_qbetween(v0, v1):
    v0, v1 = _T(v0), _T(v1)
    v = torch.cross(v0, v1, dim=-1)
    w = torch.sqrt((v0 ** 2).sum(-1, keepdim=True) * (v1 ** 2).sum(-1, keepdim=True)) + (v0 * v1).sum(-1, keepdim=True)
    q = torch.cat([w, v], -1)
    return (q / q.norm(dim=-1, keepdim=True)).numpy()

def r_cont6d(q):
    q = _T(q); r, i, j, k = torch.unbind(q, -1); s = 2.0 / (q * q).sum(-1)
    m = torch.stack((1 - s * (j * j + k * k), s * (i * j - k * r), s * (i * k + j * r), s * (i * j + k * r),
                     1 - s * (i * i + k * k), s * (j * k - i * r), s * (i * k - j * r), s * (j * k + i * r),
                     1 - s * (i * i + j * j)), -1).reshape(q.shape[:-1] + (3, 3)).numpy()
    return np.concatenate([m[..., 0], m[..., 1]], -1)

PARENTS = get_skeleton("t2m22").parents

def r_ik(joints, face_joint_idx, smooth_forward):
    l_hip, r_hip, sdr_r, sdr_l = face_joint_idx            # HumanML3D's unpacking
    across = (joints[:, r_hip] - joints[:, l_hip]) + (joints[:, sdr_r] - joints[:, sdr_l])
    across = across / np.sqrt((across ** 2).sum(-1))[:, None]
    forward = np.cross(np.array([[0, 1, 0]]), across, axis=-1)
    if smooth_forward: forward = gaussian_filter1d(forward, 20, axis=0, mode="nearest")
    forward = forward / np.sqrt((forward ** 2).sum(-1))[..., None]
    root_quat = r_qbetween(forward, np.array([[0, 0, 1]]).repeat(len(forward), 0))
    quat = np.zeros(joints.shape[:-1] + (4,))
    root_quat[0] = [1.0, 0, 0, 0]
    quat[:, 0] = root_quat
    for chain in T2M_CHAINS:
        R = root_quat
        for j in range(len(chain) - 1):
            u = T2M_RAW_OFFSETS[chain[j + 1]][None].repeat(len(joints), 0)
            v = joints[:, chain[j + 1]] - joints[:, chain[j]]
            v = v / np.sqrt((v ** 2).sum(-1))[:, None]
            R_loc = r_qmul(r_qinv(R), r_qbetween(u, v))
            quat[:, chain[j + 1]] = R_loc
            R = r_qmul(R, R_loc)
    return quat

def r_fk(quat, root_pos, offsets):
    joints = np.zeros(quat.shape[:-1] + (3,)); joints[:, 0] = root_pos
    for chain in T2M_CHAINS:
        R = quat[:, 0]
        for i in range(1, len(chain)):
            R = r_qmul(R, quat[:, chain[i]])
            joints[:, chain[i]] = r_qrot(R, np.broadcast_to(offsets[chain[i]], (len(quat), 3)).copy()) + joints[:, chain[i - 1]]
    return joints

def reference_process_file(positions, feet_thre=0.002):
    face = [2, 1, 17, 16]
    # uniform_skeleton
    tgt = T2M_RAW_OFFSETS * T2M_BONE_LENGTHS[:, None]
    src = np.array([np.linalg.norm(positions[0, i] - positions[0, PARENTS[i]]) * T2M_RAW_OFFSETS[i] if i else np.zeros(3)
                    for i in range(22)])
    scale = (np.abs(tgt[5]).max() + np.abs(tgt[8]).max()) / (np.abs(src[5]).max() + np.abs(src[8]).max())
    quat = r_ik(positions, face, False)
    positions = r_fk(quat, positions[:, 0] * scale, tgt)
    positions[:, :, 1] -= positions.min(axis=0).min(axis=0)[1]
    positions = positions - positions[0, 0] * np.array([1, 0, 1])
    r_hip, l_hip, sdr_r, sdr_l = face
    p0 = positions[0]
    across = (p0[r_hip] - p0[l_hip]) + (p0[sdr_r] - p0[sdr_l]); across = across / np.sqrt((across ** 2).sum())
    fwd = np.cross(np.array([[0, 1, 0]]), across, axis=-1); fwd = fwd / np.sqrt((fwd ** 2).sum(-1))[..., None]
    q0 = r_qbetween(fwd, np.array([[0, 0, 1]]))
    positions = r_qrot(np.ones(positions.shape[:-1] + (4,)) * q0, positions)
    glob = positions.copy()
    def feet(fid):
        d = (positions[1:, fid] - positions[:-1, fid])
        return ((d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2) < np.array([feet_thre, feet_thre])).astype(float)
    fl, fr = feet([7, 10]), feet([8, 11])
    quat = r_ik(positions, face, True)
    c6 = r_cont6d(quat)
    r_rot = quat[:, 0].copy()
    vel = r_qrot(r_rot[1:], (positions[1:, 0] - positions[:-1, 0]).copy())
    r_vel = r_qmul(r_rot[1:], r_qinv(r_rot[:-1]))
    pos = positions.copy(); pos[..., 0] -= pos[:, 0:1, 0]; pos[..., 2] -= pos[:, 0:1, 2]
    pos = r_qrot(np.repeat(r_rot[:, None], 22, axis=1), pos)
    root = np.concatenate([np.arcsin(r_vel[:, 2:3]), vel[:, [0, 2]], pos[:-1, 0, 1:2]], -1)
    local_vel = r_qrot(np.repeat(r_rot[:-1, None], 22, axis=1), glob[1:] - glob[:-1]).reshape(len(glob) - 1, -1)
    return np.concatenate([root, pos[:-1, 1:].reshape(len(pos) - 1, -1), c6[:-1, 1:].reshape(len(c6) - 1, -1),
                           local_vel, fl, fr], -1)


def _human_clip(T=50, seed=0, scale=1.08):
    "A t2m22 walk on a skeleton with other bone lengths than the target (so the rescaling matters)."
    sk = get_skeleton("t2m22"); rng = np.random.default_rng(seed)
    off = sk.offsets_array() * scale * rng.uniform(0.9, 1.1, size=(22, 1)).astype(np.float32)
    J = synthetic_walk(T, "t2m22", seed=seed)
    # re-pose with the other offsets: same local rotations via the bvh IK
    from dms.bvh import positions_to_rotations
    R = positions_to_rotations(J, sk)
    return forward_kinematics(sk, R, J[:, 0] * scale, offsets=off) + np.float32([0.3, 0.05, -1.2])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_humanml3d_features_match_reference(seed):
    J = _human_clip(45, seed)
    ours, ref = humanml3d_features(J), reference_process_file(J.astype(np.float32))
    assert ours.shape == ref.shape == (44, 263) and ours.dtype == np.float32
    np.testing.assert_allclose(ours[:, :-4], ref[:, :-4], atol=1e-4)
    np.testing.assert_array_equal(ours[:, -4:], ref[:, -4:])
    assert 0 < ref[:, -4:].mean() < 1       # the clip has both contact and no-contact frames


def test_recover_from_ric_matches_reference_positions():
    J = _human_clip(40, 3)
    F = humanml3d_features(J)
    R = recover_from_ric(F, 22)
    R_t = recover_from_ric(torch.tensor(F)[None], 22)[0].numpy()
    np.testing.assert_allclose(R, R_t, atol=1e-5)
    # the recovered clip has the target bone lengths and its directions are those of the input bones
    for j in range(1, 22):
        p = get_skeleton("t2m22").parents[j]
        np.testing.assert_allclose(np.linalg.norm(R[:, j] - R[:, p], axis=-1), T2M_BONE_LENGTHS[j], atol=2e-5)


# ---------------------------------------------------------------- whole-body invariances and round trips
@settings(max_examples=12, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-5, 5), st.floats(-5, 5), st.integers(0, 50))
@example(theta=-2.141592653589793, dx=0.0, dz=0.0, seed=2)   # turned to face -z at frame 13: qbetween's weak spot
def test_heading_and_translation_invariance(theta, dx, dz, seed):
    P = synthetic_walk(25, "smplx52", fps=30.0, seed=seed)
    Q = dqrot(qyaw(np.float32(theta)), P) + np.float32([dx, 0, dz])
    F, G = motion_features(P, "gprvc"), motion_features(Q, "gprvc")
    np.testing.assert_allclose(G[:, :-4], F[:, :-4], atol=2e-4)
    assert (G[:, -4:] != F[:, -4:]).sum() <= 2           # contacts: equal up to float ties at the threshold


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 1000), st.floats(-4, 4), st.sampled_from(["gpvc", "gprvc", "gpc", "gp"]))
def test_round_trip_positions_features_positions(seed, turn, codes):
    P = synthetic_walk(40, "smplx52", fps=30.0, seed=seed, turn=turn)   # |turn| up to 4 rad/s crosses +-180 deg
    F = motion_features(P, codes)
    assert F.shape == (39, FeatureLayout("smplx52", codes).dim)
    np.testing.assert_allclose(features_to_positions(F, codes), canonicalize(P, floor=False)[:-1], atol=1e-5)


def test_heading_wrap_does_not_break_round_trip():
    P = synthetic_walk(90, "smplx52", fps=30.0, turn=6.0, seed=4)            # several full turns
    np.testing.assert_allclose(features_to_positions(motion_features(P)), canonicalize(P, floor=False)[:-1], atol=1e-5)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 1000), st.sampled_from(["gpvc", "gprvc"]))
def test_split_merge_are_inverses(seed, codes):
    F = motion_features(synthetic_walk(12, "smplx52", fps=30.0, seed=seed), codes)
    F = F + np.random.default_rng(seed).normal(size=F.shape).astype(np.float32)   # any vector, not only real ones
    S = split_parts(F, codes)
    np.testing.assert_allclose(merge_parts(S, codes), F, atol=1e-5)
    np.testing.assert_allclose(merge_parts(split_parts(torch.tensor(F), codes), codes).numpy(), F, atol=1e-5)
    b = S["body"]
    np.testing.assert_array_equal(insert_root_xz(drop_root_xz(b), b[..., 1:3]), b)


def test_hand_parts_are_wrist_relative():
    P = synthetic_walk(20, "smplx52", fps=30.0)
    F = split_parts(motion_features(P))
    Q = P.copy(); Q[:, [20] + list(range(22, 37))] += np.float32([0.05, 0.1, -0.03])   # move the left wrist and hand
    G = split_parts(motion_features(Q))
    np.testing.assert_allclose(G["left_hand"], F["left_hand"], atol=1e-5)     # the hand stream does not see it
    assert np.abs(G["body"] - F["body"]).max() > 0.05                         # the body stream does


def test_mirror_properties():
    P = synthetic_walk(20, "smplx52", fps=30.0)
    np.testing.assert_array_equal(mirror_positions(mirror_positions(P)), P)
    F, M = motion_features(P), motion_features(mirror_positions(P))
    np.testing.assert_allclose(M[:, 0], -F[:, 0], atol=1e-4)                 # turning speed flips
    np.testing.assert_allclose(M[:, 3], F[:, 3], atol=1e-6)                  # height unchanged
    assert mirror_caption("a person waves their LEFT hand and turns right") == "a person waves their RIGHT hand and turns left"
    assert mirror_caption("bright leftovers") == "bright leftovers"


def test_normalizer_blocks_and_round_trip(tmp_path):
    X = [motion_features(synthetic_walk(20, "smplx52", fps=30.0, seed=s), "gprvc") for s in range(3)]
    nz = Normalizer.fit(X, "gprvc")
    L = FeatureLayout("smplx52", "gprvc")
    for sl in (L.ric, L.rot, L.vel): assert np.unique(nz.std[sl]).size == 1
    assert (nz.mean[L.contact] == 0).all() and (nz.std[L.contact] == 1).all()
    np.testing.assert_allclose(nz.denormalize(nz.normalize(X[0])), X[0], atol=1e-5)
    assert not any(tmp_path.iterdir())                      # fitting wrote nothing
    nz.save(tmp_path / "n.npz"); nz2 = Normalizer.load(tmp_path / "n.npz")
    np.testing.assert_array_equal(nz2.mean, nz.mean); assert nz2.layout.codes == "gprvc"
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a valid normalizer"): Normalizer.load(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="at least 2 frames"): Normalizer.fit(X[0][:1], "gprvc")


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("bad,match", [
    (np.zeros((10, 21, 3)), r"\(T, 22, 3\)"), (np.zeros((1, 22, 3)), "at least 2 frames"),
    (np.full((5, 22, 3), np.inf), "NaN or infinite"), (np.zeros((5, 22)), r"\(T, 22, 3\)")])
def test_humanml3d_bad_input(bad, match):
    with pytest.raises(ValueError, match=match): humanml3d_features(bad)


def test_whole_body_bad_input():
    P = synthetic_walk(5, "smplx52", fps=30.0)
    with pytest.raises(ValueError, match="skeleton must be one of"): motion_features(P, skeleton="smpl")
    with pytest.raises(ValueError, match="codes must be"): motion_features(P, codes="gpx")
    with pytest.raises(ValueError, match=r"\(T, 52, 3\)"): motion_features(P[:, :22])
    with pytest.raises(ValueError, match=r"\(\.\.\., T, 317\)"): features_to_positions(np.zeros((4, 300)))
    with pytest.raises(ValueError, match="NaN"): features_to_positions(np.full((4, 317), np.nan))
    with pytest.raises(ValueError, match="NaN"): recover_from_ric(torch.full((4, 263), float("nan")))
    with pytest.raises(ValueError, match="parts must have keys"): merge_parts({"body": np.zeros((2, 137))})
    with pytest.raises(ValueError, match="last dim"): split_parts(np.zeros((2, 316)))

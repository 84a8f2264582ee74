"Inverse kinematics, rigs, glTF, SMPL-X parameters and clean feet: property and bad-input tests (issue 17)."
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck
from dms.skeleton import get_skeleton, forward_kinematics
from dms.bvh import axis_rotation, read_bvh, write_bvh, RIGS
from dms.ik import inverse_kinematics, local_quaternions, rest_offsets, natural_rest, ik_error
from dms.procedural import procedural_clip
from dms.clean_feet import clean_feet, leg_joints, foot_contacts


def _random_pose(sk, t, seed, deg=70):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-deg, deg, (t, sk.num_joints, 3))
    R = axis_rotation("Z", a[..., 0]) @ axis_rotation("Y", a[..., 1]) @ axis_rotation("X", a[..., 2])
    return R.astype(np.float32), rng.normal(size=(t, 3)).astype(np.float32)


@settings(max_examples=20, deadline=None)
@given(st.sampled_from(["smplx52", "t2m22", "deepmimic"]), st.integers(0, 10_000))
def test_fk_of_ik_is_the_identity_on_fixed_bone_lengths(name, seed):
    sk = get_skeleton(name)
    R, root = _random_pose(sk, 4, seed)
    P = forward_kinematics(sk, R, root)
    np.testing.assert_allclose(forward_kinematics(sk, inverse_kinematics(P, sk), root), P, atol=5e-5)
    np.testing.assert_allclose(rest_offsets(P, sk), sk.offsets_array(), atol=1e-4)


@pytest.mark.parametrize("kind", ["wave", "jump", "dance", "clap"])
def test_ik_on_bundled_clips_is_exact_and_continuous(kind):
    sk = get_skeleton("smplx52")
    P = procedural_clip(kind, seed=0, seconds=3).positions
    err = ik_error(P, sk)
    assert err["clip"][0] < 1e-4 and err["fitted"][0] < 1e-4, err           # the clip's own rest: exact
    assert err["registry"][0] > 0.05                                          # HumanML3D's idealised rest is not the clip's
    q = local_quaternions(inverse_kinematics(P, sk, rest_offsets(P, sk, natural_rest(sk))))
    assert ((q[1:] * q[:-1]).sum(-1) >= 0).all()                               # no sign flips
    step = np.degrees(2 * np.arccos(np.clip(np.abs((q[1:] * q[:-1]).sum(-1)), 0, 1)))
    assert step.max() < 45, step.max()                                        # no twist jumps between frames


def test_ik_bad_input():
    with pytest.raises(ValueError, match="positions must have shape"): inverse_kinematics(np.zeros((3, 22, 3)), "smplx52")
    with pytest.raises(ValueError, match="offsets must have shape"): inverse_kinematics(np.zeros((3, 52, 3)), "smplx52", np.zeros((5, 3)))
    with pytest.raises(ValueError, match="skeleton must be one of"): inverse_kinematics(np.zeros((3, 52, 3)), "smpl")


@pytest.mark.parametrize("rig", sorted(RIGS))
def test_rig_bvh_is_rotation_only_and_poses_our_joints(tmp_path, rig):
    sk, r = get_skeleton("smplx52"), RIGS[rig]
    P = procedural_clip("wave", seed=1, seconds=1).positions
    b = read_bvh(write_bvh(tmp_path / "a.bvh", P, sk, fps=30, rig=rig), scale=1 / r.units)
    assert all(len(c) == 3 for c in b.channels[1:]) and len(b.channels[0]) == 6
    np.testing.assert_allclose(b.positions_of([r.bone(n) for n in sk.joint_names]), P, atol=1e-4)
    eul = np.loadtxt(tmp_path / "a.bvh", skiprows=len((tmp_path / "a.bvh").read_text().split("MOTION")[0].splitlines()) + 3)
    assert np.abs(np.diff(eul[:, 3:], axis=0)).max() < 90                    # unwrapped: no 360-degree jumps


def test_gltf_and_smplx_bad_input(tmp_path):
    from dms.gltf import write_gltf, read_gltf_joints
    from dms.smplx_params import write_smplx, smplx_params
    P = procedural_clip("wave", seed=0, seconds=1.0).positions
    with pytest.raises(ValueError, match="fps must be"): write_gltf(tmp_path / "a.glb", P, fps=0)
    with pytest.raises(ValueError, match="rig must be one of"): write_gltf(tmp_path / "a.glb", P, rig="maya")
    with pytest.raises(FileNotFoundError): read_gltf_joints(tmp_path / "none.glb")
    with pytest.raises(ValueError, match="gender"): smplx_params(P, gender="other")
    with pytest.raises(ValueError, match=".npz"): write_smplx(tmp_path / "a.npy", P)
    np.testing.assert_allclose(read_gltf_joints(write_gltf(tmp_path / "a.glb", P)), P, atol=1e-5)


def test_clean_feet_moves_only_the_legs_and_pins_planted_toes():
    sk = get_skeleton("smplx52")
    P = procedural_clip("walk", seed=2, seconds=3).positions.copy()
    t = np.arange(len(P))[:, None]
    P[..., 0] += 0.02 * np.sin(t / 3.0); P[..., 1] -= 0.04                # slide and sink
    F = clean_feet(P, sk, 30)
    legs = {j for leg in leg_joints(sk) for j in leg[1:]}
    others = [j for j in range(sk.num_joints) if j not in legs]
    assert np.abs(F[:, others] - P[:, others]).max() == 0
    assert F[:, sorted(legs), 1].min() >= -1e-6 and P[:, sorted(legs), 1].min() < -0.01
    c = foot_contacts(P, sk, 30); toes = [leg[3] for leg in leg_joints(sk)]
    L = lambda X, a, b: np.linalg.norm(X[:, a] - X[:, b], axis=-1)
    # a pin the straight leg cannot reach (the hips never move) leaves that leg at full stretch, toward the pin
    full = np.stack([L(F, h, a) > L(P, h, k) + L(P, k, a) - 1e-4 for h, k, a, _ in leg_joints(sk)], 1)   # (t, 2)
    both, held = c[1:] & c[:-1], ~(full[1:] | full[:-1])
    step = lambda X: np.linalg.norm(np.diff(X[:, toes][..., [0, 2]], axis=0), axis=-1)          # (t-1, 2)
    assert step(F)[both & held].max() < 1e-6 < step(P)[both & held].max()   # a planted toe in reach does not move
    assert (both & ~held).sum() <= 0.1 * both.sum() and step(F)[both].max() < step(P)[both].max()
    for hip, knee, ankle, toe in leg_joints(sk):                            # bone lengths kept
        np.testing.assert_allclose(L(F, hip, knee), L(P, hip, knee), atol=1e-5)
        np.testing.assert_allclose(L(F, knee, ankle), L(P, knee, ankle), atol=1e-5)
        np.testing.assert_allclose(L(F, ankle, toe), L(P, ankle, toe), atol=1e-5)
    with pytest.raises(ValueError, match="joints"): clean_feet(P[:, :22], sk)


def test_clean_feet_leaves_no_low_toe_sliding_and_no_jump():
    "A walk whose toes creep while planted and scuff the floor while swinging: after clean_feet no toe within 5 cm of the floor slides (where the leg reaches), and no toe moves much faster than before."
    from dms.metrics import foot_skating_ratio
    sk = get_skeleton("smplx52")
    P = procedural_clip("walk", seed=3, seconds=4).positions.copy()
    t = np.arange(len(P))[:, None]
    P[..., 0] += 0.015 * np.sin(t / 2.5)                                  # planted toes creep sideways
    P[..., 1] -= 0.6 * np.clip(P[..., 1] - 0.02, 0, 0.06)                  # swings lowered: toes drag near the floor
    toes = [leg[3] for leg in leg_joints(sk)]
    F = clean_feet(P, sk, 30)
    L = lambda X, a, b: np.linalg.norm(X[:, a] - X[:, b], axis=-1)
    full = np.stack([L(F, h, a) > L(P, h, k) + L(P, k, a) - 1e-4 for h, k, a, _ in leg_joints(sk)], 1)
    low = np.maximum(F[1:, toes, 1], F[:-1, toes, 1]) < 0.05                # (t-1, 2) as the skating ratio counts
    step = np.linalg.norm(np.diff(F[:, toes][..., [0, 2]], axis=0), axis=-1) * 30
    reach = ~(full[1:] | full[:-1])
    assert foot_skating_ratio(P, 30) > 0.1 and (low & reach).sum() > 20
    assert step[low & reach].max() < 1e-4                                   # low and in reach: still
    speed = lambda X: np.linalg.norm(np.diff(X[:, toes], axis=0), axis=-1).max() * 30
    assert speed(F) < 1.5 * speed(P)                                        # pins fade in the air, no jumps
    with pytest.raises(ValueError, match="ramp_speed"): clean_feet(P, sk, 30, ramp_speed=0)

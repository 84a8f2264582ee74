"""`dms generate --out x.glb | x.npz | x.bvh --rig R` and `Motion.to_gltf / to_bvh(rig=) / to_smplx()`: each written
file is read back and checked against the generated joints; the SMPL-X file is read the way aitviewer and the
SMPL-X Blender add-on read AMASS files."""
import numpy as np
import pytest
import torch

from dms.cli import main
from dms.motion import Motion
from dms.skeleton import get_skeleton, forward_kinematics
from dms.ik import fit_skeleton, rest_offsets, natural_rest
from dms.bvh import read_bvh, RIGS

torch.set_num_threads(1)
SK = get_skeleton("smplx52")
GEN = ["--text", "a person waves", "--seconds", 1, "--steps", 2, "--seed", 3, "--quiet"]


def run(*argv): return main([str(a) for a in argv])


# the `ckpt` fixture (a saved tiny random pipeline) is in conftest.py


@pytest.fixture(scope="module")
def generated(ckpt, tmp_path_factory):
    "The seeded clip as positions (.npy), the reference every other format is checked against."
    out = tmp_path_factory.mktemp("gen") / "m.npy"
    assert run("generate", *GEN, "--checkpoint", ckpt, "--out", out) == 0
    pos = np.load(out)
    assert pos.shape == (30, 52, 3)
    return pos


def on_rest(pos, arm_angle):
    "The clip on fixed bone lengths in a rig's rest pose: what a rotation-only file can hold (FK of IK)."
    return fit_skeleton(pos, SK, rest_offsets(pos, SK, natural_rest(SK, arm_angle)))


@pytest.mark.parametrize("rig", ["mixamo", "unreal"])
def test_generate_bvh_on_a_rig(ckpt, generated, tmp_path, rig):
    out = tmp_path / f"m_{rig}.bvh"
    assert run("generate", *GEN, "--checkpoint", ckpt, "--out", out, "--rig", rig) == 0
    r = RIGS[rig]
    b = read_bvh(out, scale=1.0 / r.units)                                       # centimetres back to metres
    names = [r.bone(n) for n in SK.joint_names]
    assert sorted(b.joint_names) == sorted(names) and b.num_frames == 30 and b.fps == pytest.approx(30.0)
    assert (names[0], names[1]) == {"mixamo": ("mixamorig:Hips", "mixamorig:LeftUpLeg"), "unreal": ("pelvis", "thigh_l")}[rig]
    assert len(b.channels[0]) == 6 and all(len(c) == 3 for c in b.channels[1:])  # rotation-only below the root
    np.testing.assert_allclose(b.positions_of(names), on_rest(generated, r.arm_angle), atol=1e-3)   # 1 mm
    # the rest pose is the rig's: T-pose arms level for Mixamo, 45 degrees down for Unreal
    arm = b.offsets[b.joint_names.index(r.bone("left_elbow"))]
    assert np.degrees(np.arctan2(-arm[1], abs(arm[0]))) == pytest.approx(r.arm_angle, abs=1.0)


def test_generate_glb(ckpt, generated, tmp_path):
    import pygltflib as G
    from dms.gltf import read_gltf_joints, gltf_offsets
    out = tmp_path / "m.glb"
    assert run("generate", *GEN, "--checkpoint", ckpt, "--out", out) == 0
    g = G.GLTF2().load(str(out))
    assert len(g.skins[0].joints) == 52 and g.meshes[0].primitives[0].attributes.JOINTS_0 is not None
    times = g.accessors[g.animations[0].samplers[0].input]
    assert times.count == 30 and times.max[0] == pytest.approx(29 / 30)
    want = fit_skeleton(generated, SK, gltf_offsets(generated, SK))
    np.testing.assert_allclose(read_gltf_joints(out), want, atol=1e-4)


def smplx_fk(z, pos):
    "Our joints from the parameters: their rotations on the rest `writer` used without a model file, z up undone."
    from scipy.spatial.transform import Rotation
    from dms.body_model import SMPLX_TO_SMPLX52
    from dms.smplx_params import Y_TO_Z_UP
    t = len(z["poses"])
    L = Rotation.from_rotvec(z["poses"].reshape(-1, 3).astype(np.float64)).as_matrix().reshape(t, 55, 3, 3)
    L = L[:, list(SMPLX_TO_SMPLX52)]
    L[:, 0] = Y_TO_Z_UP.T @ L[:, 0]
    return forward_kinematics(SK, L, z["trans"] @ Y_TO_Z_UP, rest_offsets(pos, SK, natural_rest(SK, 0.0)))


def test_generate_npz_smplx_parameters(ckpt, generated, tmp_path):
    out = tmp_path / "m.npz"
    assert run("generate", *GEN, "--checkpoint", ckpt, "--out", out) == 0
    z = np.load(out, allow_pickle=False)
    assert z["poses"].shape == (30, 165) and z["poses"].dtype == np.float32 and z["trans"].shape == (30, 3)
    assert z["betas"].shape == (16,) and str(z["gender"]) == "neutral" and float(z["mocap_frame_rate"]) == 30.0
    np.testing.assert_allclose(smplx_fk(z, generated), on_rest(generated, 0.0), atol=1e-4)


def read_like_aitviewer(path, num_body_joints=21, num_hand_joints=15):
    """The key reads of aitviewer's `SMPLSequence.from_amass` (aitviewer/renderables/smpl.py, eth-ait/aitviewer),
    re-done here: np.load, gender via .item(), poses sliced by the layer's joint counts, betas gets a batch axis,
    trans (t, 3), mocap_framerate printed on load and resampled from with .tolist()."""
    d = np.load(path)
    gender = d["gender"].item()
    poses, trans, fps = d["poses"], d["trans"], d["mocap_framerate"].tolist()
    info = (poses.shape[0], poses.shape[1], trans.shape[1], d["betas"].shape[0])   # its log line reads all four
    i_body = 3 + num_body_joints * 3; i_left = i_body + num_hand_joints * 3
    return dict(gender=gender, fps=fps, info=info, root=poses[:, :3], body=poses[:, 3:i_body],
                left=poses[:, i_body:i_left], right=poses[:, i_left:i_left + num_hand_joints * 3],
                betas=d["betas"][np.newaxis], trans=trans)


def read_like_blender_addon(path, target_framerate=30, model_joints=(55, 52, 24)):
    """The key reads of the SMPL-X Blender add-on's animation import (SMPLXAddAnimation.execute; Meshcapade
    SMPL_blender_addon): the five required keys, str(gender), int(frame rate) >= target, betas iterated, the
    model picked by poses.shape[1] // 3, one keyframe per step of trans."""
    with np.load(path) as d:
        if any(k not in d for k in ("trans", "gender", "betas", "poses")) or \
                ("mocap_frame_rate" not in d and "mocap_framerate" not in d):
            raise ValueError("Invalid AMASS animation data file")
        trans, gender, betas, poses = d["trans"], str(d["gender"]), d["betas"], d["poses"]
        rate = int(d["mocap_frame_rate"]) if "mocap_frame_rate" in d else int(d["mocap_framerate"])
    if rate < target_framerate: raise ValueError(f"Mocap framerate ({rate}) below target framerate ({target_framerate})")
    if gender not in ("female", "male", "neutral"): raise ValueError(f"no {gender!r} model")
    if poses.shape[1] // 3 not in model_joints: raise ValueError(f"Unsupported joint count {poses.shape[1] // 3}")
    step = int(rate / target_framerate)
    frames = [(trans[f], poses[f].reshape(-1, 3)) for f in range(0, trans.shape[0], step)]
    return dict(gender=gender, shape_keys=[float(b) for b in betas], joints=poses.shape[1] // 3, frames=frames)


def test_smplx_file_reads_like_aitviewer_and_the_blender_addon(generated, tmp_path):
    z = Motion(generated).to_smplx(tmp_path / "m.npz")
    a = read_like_aitviewer(z)
    assert a["gender"] == "neutral" and a["fps"] == 30.0 and a["info"] == (30, 165, 3, 16)
    assert a["betas"].shape == (1, 16) and a["body"].shape == (30, 63) and a["right"].shape == (30, 45)
    p = np.load(z)["poses"]
    np.testing.assert_array_equal(a["root"], p[:, :3]); np.testing.assert_array_equal(a["body"], p[:, 3:66])
    b = read_like_blender_addon(z)
    assert b["gender"] == "neutral" and b["joints"] == 55 and len(b["frames"]) == 30 and len(b["shape_keys"]) == 16
    np.testing.assert_array_equal(b["frames"][7][1], p[7].reshape(55, 3))
    # AMASS SMPL-X's per-part keys, which other loaders read, are views of `poses`
    d = np.load(z)
    for key, cols in dict(root_orient=(0, 3), pose_body=(3, 66), pose_jaw=(66, 69), pose_eye=(69, 75), pose_hand=(75, 165)).items():
        np.testing.assert_array_equal(d[key], p[:, slice(*cols)], err_msg=key)


def test_readers_reject_a_file_missing_their_keys(generated, tmp_path):
    "The re-implemented readers can fail: a file without the frame rate or at 20 fps is turned away."
    z = dict(np.load(Motion(generated).to_smplx(tmp_path / "m.npz")))
    del z["mocap_frame_rate"], z["mocap_framerate"]
    np.savez(tmp_path / "bad.npz", **z)
    with pytest.raises(ValueError, match="Invalid AMASS"): read_like_blender_addon(tmp_path / "bad.npz")
    with pytest.raises(KeyError): read_like_aitviewer(tmp_path / "bad.npz")
    slow = Motion(generated, fps=20.0).to_smplx(tmp_path / "slow.npz")
    with pytest.raises(ValueError, match="below target framerate"): read_like_blender_addon(slow)


def test_motion_methods_write_what_the_cli_writes(ckpt, generated, tmp_path):
    "Motion.to_gltf / to_bvh(rig=) / to_smplx() give the same files as `dms generate` of the same seed."
    m = Motion(generated)
    for suffix, write, rig in ((".glb", m.to_gltf, "unreal"), (".bvh", m.to_bvh, "unreal"), (".npz", m.to_smplx, None)):
        cli = tmp_path / f"cli{suffix}"
        assert run("generate", *GEN, "--checkpoint", ckpt, "--out", cli, *(["--rig", rig] if rig else [])) == 0
        ours = write(tmp_path / f"api{suffix}", **({"rig": rig} if rig else {}))
        if suffix == ".npz":
            a, b = np.load(ours), np.load(cli)
            assert sorted(a.files) == sorted(b.files)
            for k in a.files: np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        else: assert ours.read_bytes() == cli.read_bytes(), suffix
    with pytest.raises(ValueError, match="smplx52"): Motion(generated[:, :22], skeleton="t2m22").to_smplx(tmp_path / "x.npz")

"""Integration, property and bad-input tests for dms.skeleton and dms.quaternion."""
import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from dms.skeleton import (SKELETONS, Skeleton, get_skeleton, register_skeleton, forward_kinematics, T2M_BONE_LENGTHS,
                          DEEPMIMIC_TO_DMS)
from dms.quaternion import (qmul, qinv, qrot, qbetween, qnormalize, quat_to_matrix, matrix_to_quat, quat_to_cont6d,
                            cont6d_to_matrix, qyaw)

finite = st.floats(-3, 3, allow_nan=False, width=32)


def test_registry_contents():
    assert {"smplx52", "t2m22", "deepmimic"} <= set(SKELETONS)
    sk = get_skeleton("smplx52")
    assert sk.num_joints == 52 and sk.offsets_array().shape == (52, 3)
    assert sk.parts["body"] == tuple(range(22)) and sk.parts["left_hand"] == tuple(range(22, 37))
    assert sk.feet == (7, 10, 8, 11) and sk.face_joints == (2, 1, 17, 16)
    # every non-root joint is the child in exactly one chain step (the IK relies on it)
    children = [b for c in sk.chains for b in c[1:]]
    assert sorted(children) == list(range(1, 52))
    t2m = get_skeleton("t2m22")
    assert sorted(b for c in t2m.chains for b in c[1:]) == list(range(1, 22))
    np.testing.assert_allclose(np.linalg.norm(t2m.offsets_array(), axis=1), T2M_BONE_LENGTHS, atol=1e-7)


@pytest.mark.parametrize("name", ["smplx52", "t2m22", "deepmimic"])
def test_mirror_maps_left_names_to_right(name):
    sk = get_skeleton(name)
    for j, m in enumerate(sk.mirror):
        n = sk.joint_names[j]
        expect = n.replace("left", "#").replace("right", "left").replace("#", "right")
        assert sk.joint_names[m] == expect


def test_left_side_on_plus_x_at_rest():
    for name in ("smplx52", "t2m22", "deepmimic"):
        sk = get_skeleton(name)
        rest = forward_kinematics(sk, np.tile(np.eye(3), (1, sk.num_joints, 1, 1)), np.zeros((1, 3)))[0]
        for j, n in enumerate(sk.joint_names):
            if n.startswith("left_"): assert rest[j, 0] > 0, (name, n)
            if n.startswith("right_"): assert rest[j, 0] < 0, (name, n)
    np.testing.assert_allclose(DEEPMIMIC_TO_DMS @ [0, 0, 1], [-1, 0, 0])   # pybullet's right (+z) -> dms -x


def test_bad_skeletons_and_lookups():
    with pytest.raises(ValueError, match="skeleton must be one of"): get_skeleton("nope")
    with pytest.raises(ValueError, match="parents"):
        Skeleton("bad", ("a", "b"), (-1, 1), ((0, 0, 0), (0, 1, 0)), (), (0, 0, 0, 0), (0, 0, 0, 0))
    with pytest.raises(ValueError, match="same length"):
        Skeleton("bad", ("a", "b"), (-1,), ((0, 0, 0),), (), (0, 0, 0, 0), (0, 0, 0, 0))
    with pytest.raises(ValueError, match="outside"):
        Skeleton("bad", ("a", "b"), (-1, 0), ((0, 0, 0), (0, 1, 0)), ((0, 5),), (0, 0, 0, 0), (0, 0, 0, 0))
    with pytest.raises(ValueError, match="already registered"):
        register_skeleton(Skeleton("smplx52", ("a",), (-1,), ((0, 0, 0),), (), (0, 0, 0, 0), (0, 0, 0, 0)))
    with pytest.raises(ValueError, match="no joint"): get_skeleton("t2m22").index("tail")


def test_fk_bad_inputs():
    q = np.zeros((3, 52, 4)); q[..., 0] = 1
    with pytest.raises(ValueError, match="NaN"): forward_kinematics("smplx52", np.full((3, 52, 4), np.nan), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="local_rot must have shape"): forward_kinematics("smplx52", q[:, :51], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="root_pos"): forward_kinematics("smplx52", q, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="offsets"): forward_kinematics("smplx52", q, np.zeros((3, 3)), offsets=np.zeros((22, 3)))


@settings(max_examples=25, deadline=None)
@given(arrays(np.float32, (4, 22, 4), elements=finite).filter(lambda a: (np.linalg.norm(a, axis=-1) > 0.1).all()),
       arrays(np.float32, (4, 3), elements=finite))
def test_fk_preserves_bone_lengths_and_is_translation_equivariant(q, root):
    sk = get_skeleton("t2m22")
    X = forward_kinematics(sk, q, root)
    for j, p in enumerate(sk.parents):
        if p >= 0:
            np.testing.assert_allclose(np.linalg.norm(X[:, j] - X[:, p], axis=-1), T2M_BONE_LENGTHS[j], atol=1e-5)
    X2 = forward_kinematics(sk, q, root + np.float32([1, 2, 3]))
    np.testing.assert_allclose(X2 - X, np.broadcast_to([1, 2, 3], X.shape), atol=1e-5)
    # matrices and quaternions give the same result
    np.testing.assert_allclose(forward_kinematics(sk, quat_to_matrix(q), root), X, atol=1e-5)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float32, (8, 4), elements=finite).filter(lambda a: (np.linalg.norm(a, axis=-1) > 0.1).all()),
       arrays(np.float32, (8, 3), elements=finite))
def test_quaternion_identities(q, v):
    q = qnormalize(q)
    R = quat_to_matrix(q)
    np.testing.assert_allclose(qrot(q, v), np.einsum("nij,nj->ni", R, v), atol=1e-4)
    np.testing.assert_allclose(qrot(qinv(q), qrot(q, v)), v, atol=1e-4)
    q2 = matrix_to_quat(R)
    np.testing.assert_allclose(np.abs((q2 * q).sum(-1)), 1.0, atol=1e-5)           # same rotation up to sign
    np.testing.assert_allclose(cont6d_to_matrix(quat_to_cont6d(q)), R, atol=1e-5)
    r = qnormalize(np.roll(q, 1, axis=0))
    np.testing.assert_allclose(qrot(qmul(q, r), v), qrot(q, qrot(r, v)), atol=1e-4)  # q*r applies r first
    # torch agrees with numpy
    np.testing.assert_allclose(qmul(torch.tensor(q), torch.tensor(r)).numpy(), qmul(q, r), atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float32, (6, 3), elements=finite).filter(lambda a: (np.linalg.norm(a, axis=-1) > 0.1).all()),
       arrays(np.float32, (6, 3), elements=finite).filter(lambda a: (np.linalg.norm(a, axis=-1) > 0.1).all()))
def test_qbetween_maps_directions(a, b):
    an, bn = a / np.linalg.norm(a, axis=-1, keepdims=True), b / np.linalg.norm(b, axis=-1, keepdims=True)
    ok = (an * bn).sum(-1) > -0.999          # antiparallel pairs have no unique shortest arc
    q = qbetween(a, b)
    np.testing.assert_allclose(qrot(q, an)[ok], bn[ok], atol=1e-3)
    assert (q[:, 0] >= 0).all()


def test_qyaw_is_a_heading_rotation():
    np.testing.assert_allclose(qrot(qyaw(np.float32(np.pi / 2)), [0, 0, 1]), [1, 0, 0], atol=1e-6)

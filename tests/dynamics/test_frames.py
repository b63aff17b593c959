import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from formation_env.dynamics.frames import (
    check_unit_quaternion,
    dcm_to_quat,
    lvlh_basis,
    quat_angle,
    quat_conj,
    quat_mul,
    quat_T,
    quat_to_dcm,
    quat_to_rotvec,
    rot_x,
    rot_z,
    rotvec_to_quat,
    skew,
)

finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = (
    arrays(np.float64, 4, elements=finite)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: q / np.linalg.norm(q))
)
vecs = arrays(np.float64, 3, elements=st.floats(-10, 10))


@given(vecs, vecs)
def test_skew_is_cross_product(a, b):
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-12)
    np.testing.assert_allclose(skew(a), -skew(a).T)


@given(quats, quats)
def test_dcm_is_a_homomorphism_and_orthonormal(p, q):
    R = quat_to_dcm(p)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(quat_to_dcm(quat_mul(p, q)), R @ quat_to_dcm(q), atol=1e-12)
    np.testing.assert_allclose(quat_to_dcm(quat_conj(p)), R.T, atol=1e-12)
    np.testing.assert_allclose(quat_to_dcm(-p), R, atol=1e-12)


@given(quats)
def test_dcm_to_quat_round_trip_up_to_sign(q):
    q2 = dcm_to_quat(quat_to_dcm(q))
    assert q2[0] >= 0
    assert np.isclose(abs(q2 @ q), 1.0, atol=1e-9)


@given(quats, vecs)
@settings(max_examples=50)
def test_kinematics_T_matches_the_quaternion_product(q, w):
    qdot = quat_T(q) @ w
    np.testing.assert_allclose(qdot, 0.5 * quat_mul(q, np.r_[0.0, w]), atol=1e-12)
    np.testing.assert_allclose(quat_T(q).T @ quat_T(q), np.eye(3) / 4, atol=1e-12)
    # docs/model.md, correction 6: omega = 4 T(q)^T q_dot
    np.testing.assert_allclose(4 * quat_T(q).T @ qdot, w, atol=1e-10)


def test_kinematics_rotate_body_vectors_as_the_dcm_says():
    # a body spinning about its z axis at rate w: R(q(t)) = Rz(w t) when q(0) = identity
    w, t = 0.3, 2.0
    q = rotvec_to_quat(np.array([0.0, 0.0, w * t]))
    np.testing.assert_allclose(quat_to_dcm(q), rot_z(w * t), atol=1e-14)
    np.testing.assert_allclose(rot_x(0.4) @ [0, 1, 0], [0, np.cos(0.4), np.sin(0.4)])


@given(quats)
def test_angle_and_rotvec_respect_the_double_cover(q):
    assert np.isclose(quat_angle(q), quat_angle(-q))
    if abs(q[0]) > 1e-9:  # at exactly 180 deg, +-pi axis are the same rotation
        np.testing.assert_allclose(quat_to_rotvec(q), quat_to_rotvec(-q), atol=1e-12)
    assert np.isclose(np.linalg.norm(quat_to_rotvec(q)), quat_angle(q), atol=1e-9)
    q2 = rotvec_to_quat(quat_to_rotvec(q))
    assert np.isclose(abs(q2 @ q), 1.0, atol=1e-9)


def test_lvlh_basis_axes():
    r = np.array([7000e3, 0.0, 0.0])
    v = np.array([0.0, 7.5e3, 0.1e3])
    R = lvlh_basis(r, v)
    np.testing.assert_allclose(R[:, 0], [1, 0, 0])
    assert R[1, 1] > 0.99  # along-track close to the velocity
    np.testing.assert_allclose(R[:, 2], np.cross(r, v) / np.linalg.norm(np.cross(r, v)))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)


@pytest.mark.parametrize("bad", [[1, 0, 0, 0.1], [0, 0, 0, 0], [np.nan, 0, 0, 1]])
def test_non_unit_quaternion_is_rejected_by_name(bad):
    with pytest.raises(ValueError, match="q_test"):
        check_unit_quaternion(bad, "q_test")
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 4\)"):
        check_unit_quaternion([1, 0, 0], "q")

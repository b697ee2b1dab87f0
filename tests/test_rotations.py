import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from swarmgnc.core import rotations as rot

rng = np.random.default_rng(7)
QUATS = [q / np.linalg.norm(q) for q in rng.normal(size=(25, 4))]


def scipy_quat(q):
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])  # scipy is scalar-last


@pytest.mark.parametrize("q", QUATS)
def test_quat_to_rot_matches_scipy(q):
    np.testing.assert_allclose(rot.quat_to_rot(q), scipy_quat(q).as_matrix(), atol=1e-12)


@pytest.mark.parametrize("q", QUATS)
def test_rot_to_quat_roundtrip(q):
    back = rot.rot_to_quat(rot.quat_to_rot(q))
    assert back[0] >= 0
    np.testing.assert_allclose(back, q * np.sign(q[0]), atol=1e-12)


@pytest.mark.parametrize("q", QUATS[:10])
def test_euler_zyx_matches_scipy(q):
    # scipy's intrinsic "ZYX" = R = Rz(yaw) Ry(pitch) Rx(roll)
    yaw, pitch, roll = scipy_quat(q).as_euler("ZYX")
    np.testing.assert_allclose(rot.quat_to_euler_zyx(q), [roll, pitch, yaw], atol=1e-10)
    np.testing.assert_allclose(rot.euler_zyx_to_rot(roll, pitch, yaw), scipy_quat(q).as_matrix(), atol=1e-12)


def test_quat_mul_is_rotation_composition():
    a, b = QUATS[0], QUATS[1]
    np.testing.assert_allclose(rot.quat_to_rot(rot.quat_mul(a, b)), rot.quat_to_rot(a) @ rot.quat_to_rot(b), atol=1e-12)
    ident = rot.quat_mul(a, rot.quat_conj(a))
    np.testing.assert_allclose(ident, [1, 0, 0, 0], atol=1e-12)


def test_quat_exp_matches_rotvec():
    for phi in rng.normal(size=(10, 3)):
        np.testing.assert_allclose(rot.quat_to_rot(rot.quat_exp(phi)), Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)
    small = rot.quat_exp(np.array([1e-14, 0.0, 0.0]))
    assert abs(np.linalg.norm(small) - 1) < 1e-15


def test_skew_vex_identities():
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(rot.skew(a) @ b, np.cross(a, b), atol=1e-14)
    np.testing.assert_allclose(rot.vex(rot.skew(a)), a, atol=1e-14)
    R = rot.quat_to_rot(QUATS[3])
    np.testing.assert_allclose(R @ rot.skew(a) @ R.T, rot.skew(R @ a), atol=1e-12)  # R S(x) Rᵀ = S(Rx)
    u3 = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(rot.skew(u3) @ rot.skew(u3), np.outer(u3, u3) - np.eye(3), atol=1e-15)


def test_wrap_angle_range():
    for a in np.linspace(-20, 20, 401):
        w = rot.wrap_angle(a)
        assert -np.pi < w <= np.pi
        assert abs(np.sin(w) - np.sin(a)) < 1e-9 and abs(np.cos(w) - np.cos(a)) < 1e-9
    assert rot.wrap_angle(np.pi) == pytest.approx(np.pi)
    assert rot.wrap_angle(-np.pi) == pytest.approx(np.pi)

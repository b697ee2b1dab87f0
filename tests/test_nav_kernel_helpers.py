"""The allocation-free helpers of the navigation and sensor kernels give the same numbers as the array
code they replace: the quaternion / rotation helpers bit for bit, the matrix-vector products with one
rounding per fused multiply-add in the documented order (and so to rounding of ``R @ v``)."""

import math
from fractions import Fraction

import numpy as np
import pytest

from swarmgnc.core.jit import njit
from swarmgnc.core.rotations import euler_zyx_to_quat, fma, quat_exp, quat_mul, quat_to_euler_zyx, quat_to_rot
from swarmgnc.navigation import attitude as att
from swarmgnc.sensors import imu
from swarmgnc.vehicles.ground_robot import level_quat

rng = np.random.default_rng(42)


def random_unit_quats(n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def exact_fma(a, b, c):
    return float(Fraction(a) * Fraction(b) + Fraction(c))


@njit
def _fma_compiled(a, b, c):
    return fma(a, b, c)  # the one fma the sensor and navigation kernels share


def test_fma_rounds_once():
    # 1 + 2^-30 squared is 1 + 2^-29 + 2^-60: a separate multiply rounds the 2^-60 away, a fused one keeps it
    a = 1.0 + 2.0 ** -30
    assert _fma_compiled(a, a, -1.0) == 2.0 ** -29 + 2.0 ** -60
    assert a * a - 1.0 == 2.0 ** -29


def test_matrix_vector_products_follow_the_documented_fma_order():
    for q in random_unit_quats(300):
        v = rng.normal(size=3) * 10.0 ** rng.uniform(-3, 3)
        R = att.rot_tuple(q)
        r = [[R[3 * i + j] for j in range(3)] for i in range(3)]
        want = [exact_fma(r[i][2], v[2], exact_fma(r[i][0], v[0], r[i][1] * v[1])) for i in range(3)]
        assert att.mat_vec(R, v) == tuple(want)
        want_t = [exact_fma(r[2][i], v[2], exact_fma(r[1][i], v[1], r[0][i] * v[0])) for i in range(3)]
        assert att.mat_t_vec(R, v) == tuple(want_t)
        assert imu.rot_t_vec(q, v) == tuple(want_t)
        M = quat_to_rot(q)
        scale = np.linalg.norm(v)
        np.testing.assert_allclose(att.mat_vec(R, v), M @ v, rtol=0, atol=4e-16 * scale)
        np.testing.assert_allclose(att.mat_t_vec(R, v), M.T @ v, rtol=0, atol=4e-16 * scale)


def test_rotation_and_quaternion_helpers_are_bit_identical_to_core():
    for q in random_unit_quats(300):
        assert np.array_equal(np.array(att.rot_tuple(q)), quat_to_rot(q).ravel())
        assert att.yaw_of_quat(q) == quat_to_euler_zyx(q)[2]
        p = q[1:] * 10.0 ** rng.uniform(-14, 0)  # down to the small-angle series branch
        assert np.array_equal(np.array(att.quat_exp_tuple(p[0], p[1], p[2])), quat_exp(p))
        b = random_unit_quats(1)[0]
        assert np.array_equal(np.array(att.quat_mul_tuple(q, b)), quat_mul(q, b))
        a, c = rng.normal(size=3), rng.normal(size=3)
        assert np.array_equal(np.array(att.cross_tuple(a, c)), np.cross(a, c))


@pytest.mark.parametrize("psi", [0.0, -0.0, 1e-300, math.pi / 2, -math.pi / 2, 2.0, -2.0, 3.0, math.pi, -math.pi,
                                 math.nextafter(math.pi, 0.0), 7.5, -100.0])
def test_level_quat_is_euler_zyx_to_quat_bit_for_bit(psi):
    assert np.array_equal(np.array(level_quat(psi)), euler_zyx_to_quat(0.0, 0.0, psi))


def test_level_quat_random_headings():
    for psi in rng.uniform(-4 * math.pi, 4 * math.pi, 500):
        assert np.array_equal(np.array(level_quat(psi)), euler_zyx_to_quat(0.0, 0.0, psi))

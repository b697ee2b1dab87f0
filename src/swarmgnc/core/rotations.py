"""Rotations: Hamilton quaternions (scalar first, body-to-world), rotation matrices (body-to-world),
ZYX Euler angles, skew / vex and angle wrapping. All compiled; all take and return float64 arrays.

ZYX Euler: R = Rz(psi) Ry(theta) Rx(phi) (MATH_SPEC §0.1).

The ``*_into`` variants write into caller-provided arrays (no allocation, for the per-step path) and give
the same numbers as their allocating twins: ``quat_to_rot_into`` as ``quat_to_rot``, ``rot_apply_into`` and
``rot_apply_t_into`` as the BLAS products ``R @ v`` and ``R.T @ v`` that the kernels used before (the
fused multiply-adds in OpenBLAS's order for a 3x3 ``dgemv``, see ``fma``).
"""

from fractions import Fraction

import numpy as np
from numba import config as _numba_config
from numba.core import types as _types
from numba.extending import intrinsic as _intrinsic

from swarmgnc.core.jit import njit


@_intrinsic
def _llvm_fma(typingctx, a, b, c):
    sig = _types.float64(_types.float64, _types.float64, _types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(args[0], args[1], args[2])

    return sig, codegen


if _numba_config.DISABLE_JIT:
    def fma(a, b, c):
        """a * b + c rounded once (exact rational arithmetic when the JIT is off)."""
        return float(Fraction(float(a)) * Fraction(float(b)) + Fraction(float(c)))
else:
    @njit
    def fma(a, b, c):
        """a * b + c rounded once (LLVM's llvm.fma: the hardware instruction, or libm's exact fma).

        The kernels' 3x3 products ``R @ v`` went through OpenBLAS, whose small-``dgemv`` code is compiled
        with fused multiply-adds; reproducing that order keeps the results bit-identical without a BLAS
        call and its result array."""
        return _llvm_fma(float(a), float(b), float(c))


@njit
def skew(v):
    """S(v) with S(v) @ y = v x y."""
    S = np.zeros((3, 3))
    S[0, 1] = -v[2]
    S[0, 2] = v[1]
    S[1, 0] = v[2]
    S[1, 2] = -v[0]
    S[2, 0] = -v[1]
    S[2, 1] = v[0]
    return S


@njit
def vex(M):
    """Inverse of skew for the antisymmetric part of M: vex(S(v)) = v."""
    out = np.empty(3)
    out[0] = 0.5 * (M[2, 1] - M[1, 2])
    out[1] = 0.5 * (M[0, 2] - M[2, 0])
    out[2] = 0.5 * (M[1, 0] - M[0, 1])
    return out


@njit
def wrap_angle(a):
    """Wrap an angle to (-pi, pi]."""
    w = np.fmod(a + np.pi, 2.0 * np.pi)
    if w <= 0.0:
        w += 2.0 * np.pi
    return w - np.pi


@njit
def cross(a, b):
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit
def quat_mul(a, b):
    """Hamilton product a ⊗ b."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@njit
def quat_conj(q):
    out = np.empty(4)
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]
    return out


@njit
def quat_normalize(q):
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n


@njit
def quat_exp(phi):
    """Unit quaternion of the rotation vector phi (axis * angle)."""
    out = np.empty(4)
    a = np.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    if a < 1e-12:
        # second-order series keeps the result unit to rounding
        out[0] = 1.0 - a * a / 8.0
        out[1] = 0.5 * phi[0]
        out[2] = 0.5 * phi[1]
        out[3] = 0.5 * phi[2]
        return quat_normalize(out)
    s = np.sin(0.5 * a) / a
    out[0] = np.cos(0.5 * a)
    out[1] = s * phi[0]
    out[2] = s * phi[1]
    out[3] = s * phi[2]
    return out


@njit
def quat_to_rot(q):
    """Body-to-world rotation matrix of a unit quaternion."""
    R = np.empty((3, 3))
    _rot_into(q[0], q[1], q[2], q[3], R)
    return R


@njit
def _rot_into(w, x, y, z, R):
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit
def quat_to_rot_into(q, R):
    """``quat_to_rot`` written into ``R`` (3, 3); ``q`` may also be a 4-tuple."""
    _rot_into(q[0], q[1], q[2], q[3], R)


@njit
def normalized_quat_to_rot_into(q, R):
    """``quat_to_rot(quat_normalize(q))`` written into ``R`` (3, 3), without the normalised copy."""
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    _rot_into(q[0] / n, q[1] / n, q[2] / n, q[3] / n, R)


@njit
def rot_apply_into(R, v, out):
    """out = R v for a (3, 3) R, rounded as OpenBLAS's dgemv computes ``R @ v`` (row i: the middle
    product first, then the first and last fused in). ``v``: a 3-array or a 3-tuple, not aliasing ``out``."""
    for i in range(3):
        out[i] = fma(R[i, 2], v[2], fma(R[i, 0], v[0], R[i, 1] * v[1]))


@njit
def rot_apply_t_into(R, v, out):
    """out = Rᵀ v for a (3, 3) R, rounded as OpenBLAS's dgemv computes ``R.T @ v`` (column i summed in
    order with fused multiply-adds). ``v``: a 3-array or a 3-tuple, not aliasing ``out``."""
    for i in range(3):
        out[i] = fma(R[2, i], v[2], fma(R[1, i], v[1], R[0, i] * v[0]))


# ---- tuple forms (no heap arrays), for the per-sample sensor and navigation kernels ----------------
# Those kernels keep 3-vectors and the
# rotation matrix as tuples (no heap arrays, no BLAS call). ``R @ v`` on a (3, 3) array called OpenBLAS's
# dgemv, whose kernel (its Haswell one, also run on AMD Zen) rounds each row as
# fma(r2, v2, fma(r0, v0, r1 v1)) and each column of
# ``R.T @ v`` as fma(r2, v2, fma(r1, v1, r0 v0)) (found by matching it bit for bit); ``mat_vec`` and
# ``mat_t_vec`` do exactly that, so the filters give the numbers they gave with ``@``, and now the same
# numbers on every machine whatever BLAS it has.


@njit
def rot_tuple(q):
    """``quat_to_rot(q)`` as a row-major 9-tuple (r00, r01, r02, r10, …, r22), the same arithmetic."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


@njit
def mat_vec(R, v):
    """R v for a 9-tuple R (``rot_tuple``) and a 3-vector v (array or tuple): a 3-tuple."""
    return (fma(R[2], v[2], fma(R[0], v[0], R[1] * v[1])),
            fma(R[5], v[2], fma(R[3], v[0], R[4] * v[1])),
            fma(R[8], v[2], fma(R[6], v[0], R[7] * v[1])))


@njit
def mat_t_vec(R, v):
    """Rᵀ v for a 9-tuple R (``rot_tuple``) and a 3-vector v: a 3-tuple."""
    return (fma(R[6], v[2], fma(R[3], v[1], R[0] * v[0])),
            fma(R[7], v[2], fma(R[4], v[1], R[1] * v[0])),
            fma(R[8], v[2], fma(R[5], v[1], R[2] * v[0])))


@njit
def cross_tuple(a, b):
    """a × b as a 3-tuple (``core.rotations.cross``'s arithmetic)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit
def quat_exp_tuple(p0, p1, p2):
    """``core.rotations.quat_exp`` of the rotation vector (p0, p1, p2) as a 4-tuple, the same arithmetic."""
    a = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if a < 1e-12:
        w = 1.0 - a * a / 8.0
        x = 0.5 * p0
        y = 0.5 * p1
        z = 0.5 * p2
        n = np.sqrt(w * w + x * x + y * y + z * z)
        return (w / n, x / n, y / n, z / n)
    s = np.sin(0.5 * a) / a
    return (np.cos(0.5 * a), s * p0, s * p1, s * p2)


@njit
def quat_mul_tuple(a, b):
    """Hamilton product a ⊗ b as a 4-tuple (``core.rotations.quat_mul``'s arithmetic)."""
    return (a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


@njit
def rot_to_quat(R):
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, branch on the largest term)."""
    q = np.empty(4)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q[0] = 0.25 * s
        q[1] = (R[2, 1] - R[1, 2]) / s
        q[2] = (R[0, 2] - R[2, 0]) / s
        q[3] = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q[0] = (R[2, 1] - R[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (R[0, 1] + R[1, 0]) / s
        q[3] = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q[0] = (R[0, 2] - R[2, 0]) / s
        q[1] = (R[0, 1] + R[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q[0] = (R[1, 0] - R[0, 1]) / s
        q[1] = (R[0, 2] + R[2, 0]) / s
        q[2] = (R[1, 2] + R[2, 1]) / s
        q[3] = 0.25 * s
    if q[0] < 0.0:
        q = -q
    return quat_normalize(q)


@njit
def quat_rotate(q, v):
    """q ⊗ [0, v] ⊗ q*: a body vector expressed in the world frame."""
    return quat_to_rot(q) @ v


@njit
def euler_zyx_to_rot(roll, pitch, yaw):
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.empty((3, 3))
    R[0, 0] = cy * cp
    R[0, 1] = cy * sp * sr - sy * cr
    R[0, 2] = cy * sp * cr + sy * sr
    R[1, 0] = sy * cp
    R[1, 1] = sy * sp * sr + cy * cr
    R[1, 2] = sy * sp * cr - cy * sr
    R[2, 0] = -sp
    R[2, 1] = cp * sr
    R[2, 2] = cp * cr
    return R


@njit
def rot_to_euler_zyx(R):
    """(roll, pitch, yaw) with roll = atan2(R32, R33), pitch = -asin(R31), yaw = atan2(R21, R11)."""
    out = np.empty(3)
    out[0] = np.arctan2(R[2, 1], R[2, 2])
    out[1] = -np.arcsin(min(1.0, max(-1.0, R[2, 0])))
    out[2] = np.arctan2(R[1, 0], R[0, 0])
    return out


@njit
def euler_zyx_to_quat(roll, pitch, yaw):
    return rot_to_quat(euler_zyx_to_rot(roll, pitch, yaw))


@njit
def quat_to_euler_zyx(q):
    return rot_to_euler_zyx(quat_to_rot(q))


@njit
def quat_angle_between(a, b):
    """Rotation angle (rad, in [0, pi]) of a^-1 ⊗ b."""
    d = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * np.arccos(min(1.0, d))


@njit
def quats_to_euler_zyx(Q):
    """Row-wise quat_to_euler_zyx for an (N, 4) array: an (N, 3) array of roll, pitch, yaw."""
    out = np.empty((Q.shape[0], 3))
    for i in range(Q.shape[0]):
        out[i] = quat_to_euler_zyx(Q[i])
    return out

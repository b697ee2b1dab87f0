"""Control allocation for the X-frame quadrotor: wrench [T, τx, τy, τz] → rotor speeds (MATH_SPEC §1.2).

The exact inverse of the mixer gives Ω_i² = ¼ [T/c_t + s_x,i τx/(d c_t) + s_y,i τy/(d c_t) + s_z,i τz/c_q].
When that leaves [Ω_min², Ω_max²] the allocator gives up authority in the order yaw, then thrust, then
roll/pitch (roll/pitch has the highest priority, as in PX4), and raises a flag per axis so that the
controllers' anti-windup stops integrating into the saturation.

Saturation flags (float64 array of ``N_SAT_FLAGS``, 1.0 = saturated), per axis and direction so that an
integrator is frozen only in the direction it cannot push further:
``SAT_T_HIGH`` / ``SAT_T_LOW`` collective thrust clipped high / low; ``SAT_TX_POS`` / ``SAT_TX_NEG`` the
delivered τx is smaller / larger than requested (roll scaled down); likewise ``SAT_TY_*`` and ``SAT_TZ_*``.
"""

import math

import numpy as np

from swarmgnc.core.jit import njit

# the allocator's parameter array (``QuadrotorParams.allocator_array()`` packs it in this order)
A_CT = 0  # c_t (N s²)
A_ARM = 1  # moment arm d = ℓ_arm/√2 (m)
A_CQ = 2  # c_q (N m s²)
A_OMEGA_MIN = 3  # rad/s
A_OMEGA_MAX = 4  # rad/s
A_SIZE = 5

SAT_T_HIGH = 0
SAT_T_LOW = 1
SAT_TX_POS = 2
SAT_TX_NEG = 3
SAT_TY_POS = 4
SAT_TY_NEG = 5
SAT_TZ_POS = 6
SAT_TZ_NEG = 7
N_SAT_FLAGS = 8

# sign pattern of M (rotors 1 front-right, 2 front-left, 3 rear-left, 4 rear-right)
S_X = np.array([-1.0, 1.0, 1.0, -1.0])
S_Y = np.array([1.0, 1.0, -1.0, -1.0])
S_Z = np.array([1.0, -1.0, 1.0, -1.0])


def mixer_matrix(P) -> np.ndarray:
    """M with [T, τx, τy, τz] = M [Ω1², Ω2², Ω3², Ω4²]; ``P`` is the allocator array (A_*)."""
    ct, d, cq = P[A_CT], P[A_ARM], P[A_CQ]
    return np.array([np.full(4, ct), d * ct * S_X, d * ct * S_Y, cq * S_Z])


def mixer_inverse(P) -> np.ndarray:
    """The exact inverse of ``mixer_matrix`` (its rows' sign patterns are orthogonal)."""
    ct, d, cq = P[A_CT], P[A_ARM], P[A_CQ]
    return 0.25 * np.column_stack([np.full(4, 1.0 / ct), S_X / (d * ct), S_Y / (d * ct), S_Z / cq])


@njit
def _min4(a, b, c, d):
    """The smallest, scanning in order as numpy's ``min`` does (the first of equal values wins)."""
    m = a
    if b < m:
        m = b
    if c < m:
        m = c
    if d < m:
        m = d
    return m


@njit
def _max4(a, b, c, d):
    m = a
    if b > m:
        m = b
    if c > m:
        m = c
    if d > m:
        m = d
    return m


@njit
def allocate(u, P, omega_cmd, flags):
    """Rotor-speed commands for the wrench ``u``, saturated with priority roll/pitch > thrust > yaw.

    ``P``: the allocator array (``A_*``, from ``QuadrotorParams.allocator_array()``)."""
    ct = P[A_CT]
    d = P[A_ARM]
    cq = P[A_CQ]
    lo = P[A_OMEGA_MIN] * P[A_OMEGA_MIN]
    hi = P[A_OMEGA_MAX] * P[A_OMEGA_MAX]
    for i in range(N_SAT_FLAGS):
        flags[i] = 0.0

    base_t = 0.25 * u[0] / ct
    # per-rotor roll/pitch and yaw parts as tuples (registers, not arrays: this runs every control step)
    rp0, rp1, rp2, rp3 = (0.25 * (S_X[0] * u[1] + S_Y[0] * u[2]) / (d * ct),
                          0.25 * (S_X[1] * u[1] + S_Y[1] * u[2]) / (d * ct),
                          0.25 * (S_X[2] * u[1] + S_Y[2] * u[2]) / (d * ct),
                          0.25 * (S_X[3] * u[1] + S_Y[3] * u[2]) / (d * ct))
    yw = (0.25 * S_Z[0] * u[3] / cq, 0.25 * S_Z[1] * u[3] / cq, 0.25 * S_Z[2] * u[3] / cq,
          0.25 * S_Z[3] * u[3] / cq)

    # 1. roll/pitch must fit inside the rotor range on its own
    rp_min = _min4(rp0, rp1, rp2, rp3)
    rp_max = _max4(rp0, rp1, rp2, rp3)
    spread = rp_max - rp_min
    if spread > hi - lo:
        scale = (hi - lo) / spread
        rp0 *= scale
        rp1 *= scale
        rp2 *= scale
        rp3 *= scale
        rp_min *= scale
        rp_max *= scale
        if u[1] > 0.0:
            flags[SAT_TX_POS] = 1.0
        elif u[1] < 0.0:
            flags[SAT_TX_NEG] = 1.0
        if u[2] > 0.0:
            flags[SAT_TY_POS] = 1.0
        elif u[2] < 0.0:
            flags[SAT_TY_NEG] = 1.0
    rp = (rp0, rp1, rp2, rp3)

    # 2. shift the collective so that every rotor fits
    t_hi = hi - rp_max
    t_lo = lo - rp_min
    if base_t > t_hi:
        base_t = t_hi
        flags[SAT_T_HIGH] = 1.0
    elif base_t < t_lo:
        base_t = t_lo
        flags[SAT_T_LOW] = 1.0

    # 3. as much yaw as the remaining headroom allows
    k = 1.0
    for i in range(4):
        b = base_t + rp[i]
        if yw[i] > 0.0:
            k = min(k, (hi - b) / yw[i])
        elif yw[i] < 0.0:
            k = min(k, (lo - b) / yw[i])
    if k < 1.0:
        k = max(k, 0.0)
        flags[SAT_TZ_POS if u[3] > 0.0 else SAT_TZ_NEG] = 1.0

    for i in range(4):
        w2 = base_t + rp[i] + k * yw[i]
        w2 = min(max(w2, lo), hi)
        omega_cmd[i] = math.sqrt(w2)

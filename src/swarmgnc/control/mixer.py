"""Control allocation: wrench [T, τx, τy, τz] → rotor speeds (MATH_SPEC §1.2), for the X-frame quadrotor
and for any balanced frame of N rotors (4 ≤ N ≤ 8) given as data.

X quadrotor: the exact inverse of the mixer gives
Ω_i² = ¼ [T/c_t + s_x,i τx/(d c_t) + s_y,i τy/(d c_t) + s_z,i τz/c_q].
N rotors: Ω² = B⁺ u with B (4, N) the control-effectiveness matrix of the hubs and spins
(``QuadrotorParams.effectiveness``) and B⁺ = Bᵀ(BBᵀ)⁻¹ its pseudo-inverse, the least-squares (smallest
Σ Ω⁴) split. In a balanced frame B⁺'s thrust column is 1/(N c_t) on every rotor, so the collective is one
number as on the quadrotor and the desaturation below is the same, rotor by rotor.
When that leaves [Ω_min², Ω_max²] the allocator gives up authority in the order yaw, then thrust, then
roll/pitch (roll/pitch has the highest priority, as in PX4), and raises a flag per axis so that the
controllers' anti-windup stops integrating into the saturation.

Saturation flags (float64 array of ``SAT.size``, 1.0 = saturated), per axis and direction so that an
integrator is frozen only in the direction it cannot push further:
``SAT.t_high`` / ``SAT.t_low`` collective thrust clipped high / low; ``SAT.tx_pos`` / ``SAT.tx_neg`` the
delivered τx is smaller / larger than requested (roll scaled down); likewise ``SAT.ty_*`` and ``SAT.tz_*``.
"""

import math
from collections import namedtuple

import numpy as np

from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.vehicles.quadrotor import ALLOC  # the allocator's array, packed from the plant's parameters

# saturation flags, one per direction the allocator could not deliver (the PID's anti-windup reads them):
# collective thrust clipped high / low, then each torque that could not be increased (pos) / decreased (neg)
SAT = Layout("mixer_saturation", t_high=1, t_low=1, tx_pos=1, tx_neg=1, ty_pos=1, ty_neg=1, tz_pos=1, tz_neg=1)

# sign pattern of M (rotors 1 front-right, 2 front-left, 3 rear-left, 4 rear-right)
S_X = np.array([-1.0, 1.0, 1.0, -1.0])
S_Y = np.array([1.0, 1.0, -1.0, -1.0])
S_Z = np.array([1.0, -1.0, 1.0, -1.0])


def mixer_matrix(P) -> np.ndarray:
    """M with [T, τx, τy, τz] = M [Ω1², Ω2², Ω3², Ω4²]; ``P`` is an X quadrotor's allocator array."""
    ct, d, cq = P[ALLOC.ct], P[ALLOC.arm], P[ALLOC.cq]
    return np.array([np.full(4, ct), d * ct * S_X, d * ct * S_Y, cq * S_Z])


def mixer_inverse(P) -> np.ndarray:
    """The exact inverse of ``mixer_matrix`` (its rows' sign patterns are orthogonal)."""
    ct, d, cq = P[ALLOC.ct], P[ALLOC.arm], P[ALLOC.cq]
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

    ``P``: the allocator array (``ALLOC``, from ``QuadrotorParams.allocator_array()``, layout ``ALLOC``)."""
    if P[ALLOC.general] != 0.0:
        _allocate_n(u, P, omega_cmd, flags)
        return
    ct = P[ALLOC.ct]
    d = P[ALLOC.arm]
    cq = P[ALLOC.cq]
    lo = P[ALLOC.omega_min] * P[ALLOC.omega_min]
    hi = P[ALLOC.omega_max] * P[ALLOC.omega_max]
    for i in range(SAT.size):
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
        _flag_roll_pitch(u, flags)
    rp = (rp0, rp1, rp2, rp3)

    # 2. shift the collective so that every rotor fits
    t_hi = hi - rp_max
    t_lo = lo - rp_min
    if base_t > t_hi:
        base_t = t_hi
        flags[SAT.t_high] = 1.0
    elif base_t < t_lo:
        base_t = t_lo
        flags[SAT.t_low] = 1.0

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
        flags[SAT.tz_pos if u[3] > 0.0 else SAT.tz_neg] = 1.0

    for i in range(4):
        w2 = base_t + rp[i] + k * yw[i]
        w2 = min(max(w2, lo), hi)
        omega_cmd[i] = math.sqrt(w2)


@njit
def _flag_roll_pitch(u, flags):
    if u[1] > 0.0:
        flags[SAT.tx_pos] = 1.0
    elif u[1] < 0.0:
        flags[SAT.tx_neg] = 1.0
    if u[2] > 0.0:
        flags[SAT.ty_pos] = 1.0
    elif u[2] < 0.0:
        flags[SAT.ty_neg] = 1.0


@njit
def _allocate_n(u, P, omega_cmd, flags):
    """``allocate`` for N rotors: Ω² = B⁺ u split into the collective (one number in a balanced frame), the
    roll/pitch and the yaw parts, desaturated in the same order as the X quadrotor's."""
    n = int(P[ALLOC.n_rotors])
    lo = P[ALLOC.omega_min] * P[ALLOC.omega_min]
    hi = P[ALLOC.omega_max] * P[ALLOC.omega_max]
    for i in range(SAT.size):
        flags[i] = 0.0
    base_t = u[0] / (n * P[ALLOC.ct])
    rp = omega_cmd  # holds the roll/pitch parts until the commands overwrite them, rotor by rotor
    rp_min = np.inf
    rp_max = -np.inf
    for i in range(n):
        row = ALLOC.pinv + 4 * i
        rp[i] = P[row + 1] * u[1] + P[row + 2] * u[2]
        rp_min = min(rp_min, rp[i])
        rp_max = max(rp_max, rp[i])
    # 1. roll/pitch must fit inside the rotor range on its own
    spread = rp_max - rp_min
    if spread > hi - lo:
        scale = (hi - lo) / spread
        for i in range(n):
            rp[i] *= scale
        rp_min *= scale
        rp_max *= scale
        _flag_roll_pitch(u, flags)
    # 2. shift the collective so that every rotor fits
    if base_t > hi - rp_max:
        base_t = hi - rp_max
        flags[SAT.t_high] = 1.0
    elif base_t < lo - rp_min:
        base_t = lo - rp_min
        flags[SAT.t_low] = 1.0
    # 3. as much yaw as the remaining headroom allows
    k = 1.0
    for i in range(n):
        b = base_t + rp[i]
        yw = P[ALLOC.pinv + 4 * i + 3] * u[3]
        if yw > 0.0:
            k = min(k, (hi - b) / yw)
        elif yw < 0.0:
            k = min(k, (lo - b) / yw)
    if k < 1.0:
        k = max(k, 0.0)
        flags[SAT.tz_pos if u[3] > 0.0 else SAT.tz_neg] = 1.0
    for i in range(n):
        w2 = base_t + rp[i] + k * P[ALLOC.pinv + 4 * i + 3] * u[3]
        omega_cmd[i] = math.sqrt(min(max(w2, lo), hi))


# the allocator as the quadrotor's part (core.parts): ``matrix`` its ALLOC array, ``wrench`` (4) in,
# ``omega`` (N) rotor speed commands out, ``sat`` (SAT.size) the saturation flags
Allocator = namedtuple("Allocator", "matrix wrench omega sat")

"""swarmgnc's frames ↔ ROS's (REP 103, REP 105).

swarmgnc: world NED (x north, y east, z down), body FRD (forward, right, down), quaternions Hamilton
scalar-first (w, x, y, z) rotating body → world. ROS: world ENU (x east, y north, z up), body FLU (forward,
left, up), quaternions (x, y, z, w) rotating body → world.

* world vectors: ``v_enu = M v_ned`` with ``M = [[0,1,0],[1,0,0],[0,0,-1]]`` (swap x/y, negate z);
* body vectors: ``v_flu = B v_frd`` with ``B = diag(1,-1,-1)`` (negate y and z);
* attitude: ``R_enu_flu = M R_ned_frd B``; with ``q_M = (0, s, s, 0)`` and ``q_B = (0, 1, 0, 0)``, s = 1/√2,
  ``q_M ⊗ q ⊗ q_B = −s (w+z, x+y, x−y, w−z)``; the sign is dropped (q and −q are one rotation), which makes
  the map its own inverse;
* 3×3 covariances: ``C' = T C Tᵀ`` with T = M or B (both are their own inverse).
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.errors import UserError

NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])
_S = math.sqrt(0.5)


def check_vec3(v, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise UserError(f"{what} must be 3 finite numbers, got {v!r}")
    return a


def _cov3(c, what: str) -> np.ndarray:
    a = np.asarray(c, dtype=float)
    if a.shape == (9,):
        a = a.reshape(3, 3)
    if a.shape != (3, 3) or not np.isfinite(a).all():
        raise UserError(f"{what} must be a finite 3×3 matrix (or 9 numbers, row-major), got shape {a.shape}")
    return a


def ned_to_enu(v) -> np.ndarray:
    return NED_TO_ENU @ check_vec3(v, "a world vector")


enu_to_ned = ned_to_enu  # the swap is its own inverse


def frd_to_flu(v) -> np.ndarray:
    return FRD_TO_FLU @ check_vec3(v, "a body vector")


flu_to_frd = frd_to_flu


def world_cov_ned_to_enu(c) -> np.ndarray:
    return NED_TO_ENU @ _cov3(c, "a world covariance") @ NED_TO_ENU.T


world_cov_enu_to_ned = world_cov_ned_to_enu


def body_cov_frd_to_flu(c) -> np.ndarray:
    return FRD_TO_FLU @ _cov3(c, "a body covariance") @ FRD_TO_FLU.T


body_cov_flu_to_frd = body_cov_frd_to_flu


def check_quat(q, what: str) -> np.ndarray:
    a = np.asarray(q, dtype=float)
    if a.shape != (4,) or not np.isfinite(a).all() or abs(float(a @ a) - 1.0) > 1e-6:
        raise UserError(f"{what} must be a unit quaternion of 4 finite numbers, got {q!r}")
    return a


def _swap_attitude(q) -> np.ndarray:
    w, x, y, z = q
    return _S * np.array([w + z, x + y, x - y, w - z])


def quat_ned_frd_to_enu_flu(q_wxyz) -> np.ndarray:
    """Body→world attitude, swarmgnc (w, x, y, z) in NED/FRD → ROS (x, y, z, w) in ENU/FLU."""
    w, x, y, z = _swap_attitude(check_quat(q_wxyz, "an attitude (w, x, y, z)"))
    return np.array([x, y, z, w])


def quat_enu_flu_to_ned_frd(q_xyzw) -> np.ndarray:
    """Body→world attitude, ROS (x, y, z, w) in ENU/FLU → swarmgnc (w, x, y, z) in NED/FRD."""
    x, y, z, w = check_quat(q_xyzw, "a ROS quaternion (x, y, z, w)")
    return _swap_attitude((w, x, y, z))


"""Fourth-order reference model (MATH_SPEC §6.5): smooth C⁴ jets for the backstepping controller.

Per axis, states (p_r, v_r, a_r, j_r) in NED metres and seconds, input a_cmd (m/s²)::

    ṗ_r = v_r,  v̇_r = a_r,  ȧ_r = j_r,  j̇_r = ω_f² (a_cmd − a_r) − 2 ζ_f ω_f j_r

Outputs p_d = p_r, ṗ_d = v_r, p̈_d = a_r, p⃛_d = j_r and p⁗_d = j̇_r (algebraic in a_cmd), which is the
(5, 3) reference jet of the trajectory-tracking mode of the backstepping controller (γ ≡ t).

Compiled kernels:
    reference_model_step(state (4, 3), a_cmd (3,), omega_f, zeta_f, dt)   in place, RK4, a_cmd held
    reference_model_jet(state (4, 3), a_cmd (3,), omega_f, zeta_f, out (5, 3))
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.parts import implements
from swarmgnc.core.quad_steps import reference_begin, reference_end, reference_sample


@njit
def _snap(a, j, a_cmd, omega_f, zeta_f):
    return omega_f * omega_f * (a_cmd - a) - 2.0 * zeta_f * omega_f * j


@njit
def reference_model_step(state, a_cmd, omega_f, zeta_f, dt):
    """Advance ``state`` rows (p_r, v_r, a_r, j_r) by ``dt`` seconds with a_cmd held (RK4, exact to
    O((ω_f dt)⁵) since the model is linear)."""
    for ax in range(3):
        p = state[0, ax]
        v = state[1, ax]
        a = state[2, ax]
        j = state[3, ax]
        u = a_cmd[ax]
        k1p, k1v, k1a, k1j = v, a, j, _snap(a, j, u, omega_f, zeta_f)
        h = 0.5 * dt
        k2p, k2v, k2a = v + h * k1v, a + h * k1a, j + h * k1j
        k2j = _snap(a + h * k1a, j + h * k1j, u, omega_f, zeta_f)
        k3p, k3v, k3a = v + h * k2v, a + h * k2a, j + h * k2j
        k3j = _snap(a + h * k2a, j + h * k2j, u, omega_f, zeta_f)
        k4p, k4v, k4a = v + dt * k3v, a + dt * k3a, j + dt * k3j
        k4j = _snap(a + dt * k3a, j + dt * k3j, u, omega_f, zeta_f)
        s = dt / 6.0
        state[0, ax] = p + s * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
        state[1, ax] = v + s * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        state[2, ax] = a + s * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        state[3, ax] = j + s * (k1j + 2.0 * k2j + 2.0 * k3j + k4j)


@njit
def reference_model_jet(state, a_cmd, omega_f, zeta_f, out):
    """Fill ``out`` (5, 3) with p_d, ṗ_d, p̈_d, p⃛_d (the state) and p⁗_d = j̇_r (from a_cmd)."""
    for ax in range(3):
        for r in range(4):
            out[r, ax] = state[r, ax]
        out[4, ax] = _snap(state[2, ax], state[3, ax], a_cmd[ax], omega_f, zeta_f)


class ReferenceModel:
    """Python wrapper holding the (4, 3) state. ``omega_f`` (rad/s), ``zeta_f`` (-)."""

    def __init__(self, omega_f: float = 8.0, zeta_f: float = 1.0, p0=(0.0, 0.0, 0.0), v0=(0.0, 0.0, 0.0)):
        if not (omega_f > 0.0 and math.isfinite(omega_f)):
            raise UserError("omega_f: must be a positive number of rad/s")
        if not (zeta_f > 0.0 and math.isfinite(zeta_f)):
            raise UserError("zeta_f: must be positive")
        self.omega_f = float(omega_f)
        self.zeta_f = float(zeta_f)
        self.state = np.zeros((4, 3))
        self.reset(p0, v0)

    def reset(self, p, v=(0.0, 0.0, 0.0), a=(0.0, 0.0, 0.0), j=(0.0, 0.0, 0.0)) -> None:
        """Set p_r, v_r, a_r, j_r (NED, SI)."""
        for row, val in enumerate((p, v, a, j)):
            arr = np.asarray(val, dtype=float).reshape(-1)
            if arr.size != 3 or not np.all(np.isfinite(arr)):
                raise UserError("reference_model.reset: expected 3 finite numbers per vector")
            self.state[row] = arr

    def jet(self, a_cmd) -> np.ndarray:
        """The (5, 3) reference jet for the current state and the commanded acceleration (m/s²)."""
        out = np.empty((5, 3))
        reference_model_jet(self.state, np.asarray(a_cmd, dtype=float), self.omega_f, self.zeta_f, out)
        return out

    def step(self, a_cmd, dt: float) -> np.ndarray:
        """Return the jet at the current time for ``a_cmd``, then advance the state by ``dt`` seconds."""
        a = np.asarray(a_cmd, dtype=float)
        out = self.jet(a)
        reference_model_step(self.state, a, self.omega_f, self.zeta_f, float(dt))
        return out


# ---- as the quadrotor's reference part (core.parts) ------------------------------------------------------
# the onboard reference model driven by guidance's acceleration command ``command`` (held over a guidance
# period); ``params`` = (ω_f, ζ_f); ``jet`` (5, 3) the time jet the controller follows, ``yaw`` (3) the yaw
# reference, ``settings`` the controllers' settings array (yaw mode)
TrajectoryReference = namedtuple("TrajectoryReference", "model command params yaw settings jet")


@implements(reference_begin, TrajectoryReference)
def _trajectory_begin(ref):
    reference_model_jet(ref.model, ref.command, ref.params[0], ref.params[1], ref.jet)


@implements(reference_end, TrajectoryReference)
def _trajectory_end(ref, dt):
    reference_model_step(ref.model, ref.command, ref.params[0], ref.params[1], dt)


@implements(reference_sample, TrajectoryReference)
def _trajectory_sample(ref, t, dt, p, v):
    pass  # the jet is the model's, from reference_begin

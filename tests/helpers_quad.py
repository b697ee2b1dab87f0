"""Ideal quadrotor for controller tests: a rigid body with the wrench [T, τ] as direct input.

No drag, no motors, no gyroscopic torque (MATH_SPEC §1.1 inertial form, NED/FRD). State (13,):
p[0:3], v[3:6], q[6:10] (Hamilton, scalar first, body→world), ω[10:13]. Integrated with RK4; the
quaternion is renormalised after each step.
"""

import numpy as np

from swarmgnc.core.rotations import quat_mul, quat_to_rot

G = 9.80665
MASS = 1.3
J_DIAG = np.array([0.015, 0.015, 0.025])


def rigid_body_rate(x, wrench, mass=MASS, J=J_DIAG, force=None):
    """dx/dt of the ideal model for the wrench [T, τx, τy, τz] and an optional world force (N)."""
    q = x[6:10] / np.linalg.norm(x[6:10])
    R = quat_to_rot(q)
    w = x[10:13]
    dx = np.empty(13)
    dx[0:3] = x[3:6]
    acc = -wrench[0] * R[:, 2] / mass
    acc[2] += G
    if force is not None:
        acc += np.asarray(force) / mass
    dx[3:6] = acc
    dx[6:10] = 0.5 * quat_mul(q, np.array([0.0, w[0], w[1], w[2]]))
    dx[10:13] = (wrench[1:4] - np.cross(w, J * w)) / J
    return dx


def rk4_step(x, dt, wrench_fn, force=None):
    """One RK4 step. ``wrench_fn(stage_time_fraction, x)`` returns the wrench; pass a constant-returning
    function for a zero-order hold, or the controller itself for continuous-time control."""
    k1 = rigid_body_rate(x, wrench_fn(0.0, x), force=force)
    x2 = x + 0.5 * dt * k1
    k2 = rigid_body_rate(x2, wrench_fn(0.5, x2), force=force)
    x3 = x + 0.5 * dt * k2
    k3 = rigid_body_rate(x3, wrench_fn(0.5, x3), force=force)
    x4 = x + dt * k3
    k4 = rigid_body_rate(x4, wrench_fn(1.0, x4), force=force)
    xn = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    xn[6:10] /= np.linalg.norm(xn[6:10])
    return xn


def state13(p, v=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)):
    return np.concatenate([np.asarray(p, float), np.asarray(v, float), np.asarray(q, float),
                           np.asarray(w, float)])

"""The estimated-state kernels and the ground robot's fast loop allocate no heap memory per physics step
(DESIGN: no allocation in the per-step path): a compiled call over many steps allocates exactly what a
call over a single step does (the argument wrappers and the per-call scratch buffers)."""

import numba
import numpy as np
import pytest
from numba.core.runtime import _nrt_python, rtsys

from swarmgnc.guidance.ground_reference import GroundReference, SpeedProfile, rounded_square
from swarmgnc.sensors.gnss import GnssParams
from swarmgnc.sim import estimated_state as es
from swarmgnc.sim import ground_loop as gl
from swarmgnc.vehicles.ground_robot import indoor_diffdrive, outdoor_car

pytestmark = pytest.mark.skipif(numba.config.DISABLE_JIT, reason="counts the compiled runtime's allocations")

G = 9.80665
PHYSICS = 1000.0


@pytest.fixture
def allocation_counter():
    _nrt_python.memsys_enable_stats()
    try:
        yield lambda: rtsys.get_allocation_stats().alloc
    finally:
        _nrt_python.memsys_disable_stats()


def turning_flight(n):
    """Rest for 3.5 s (alignment, first fixes), then a level turn at 2 m/s (p, v, q, ω_body, f_body rows)."""
    t = np.arange(n) / PHYSICS
    rate = np.where(t > 3.5, 0.2, 0.0)
    psi = np.cumsum(rate) / PHYSICS
    speed = np.where(t > 3.5, 2.0, 0.0)
    P = np.zeros((n, 3))
    P[:, 0] = np.cumsum(speed * np.cos(psi)) / PHYSICS
    P[:, 1] = np.cumsum(speed * np.sin(psi)) / PHYSICS
    P[:, 2] = -5.0
    V = np.column_stack([speed * np.cos(psi), speed * np.sin(psi), np.zeros(n)])
    Q = np.column_stack([np.cos(psi / 2), np.zeros(n), np.zeros(n), np.sin(psi / 2)])
    W = np.column_stack([np.zeros(n), np.zeros(n), rate])
    F = np.tile([0.0, 0.0, -G], (n, 1))
    F[:, 1] = speed * rate  # centripetal, body y
    return P, V, Q, W, F


@pytest.mark.parametrize("tilt_aiding", [True, False])
def test_quad_estimator_allocates_nothing_per_step(allocation_counter, tilt_aiding):
    cfg = es.QuadEstimatorConfig(tilt_aiding=tilt_aiding,
                                 gnss=GnssParams(dropout_windows=[(5.0, 6.0)], outlier_probability=0.05))
    est = es.QuadEstimator(cfg, PHYSICS, seed=3)
    n0, n = 4000, 4000
    P, V, Q, W, F = turning_flight(n0 + n + 1)
    est.run(0, P[:n0], V[:n0], Q[:n0], W[:n0], F[:n0])  # aligned and flying on GNSS
    assert est.out[es.EST.valid] == 1.0
    log = np.zeros((n, es.EST.size))

    def call(k0, m):
        before = allocation_counter()
        es.quad_estimate_run(k0, 1.0 / PHYSICS, P[k0:k0 + m], V[k0:k0 + m], Q[k0:k0 + m], W[k0:k0 + m],
                             F[k0:k0 + m], est.prm, est.st, est.hist, est.streams, est.out, log[:m])
        return allocation_counter() - before

    one = call(n0, 1)
    many = call(n0 + 1, n - 1)  # IMU, magnetometer, barometer samples, fixes, the dropout and its end
    assert many == one
    ran = log[:n - 1]
    assert np.all(ran[:, es.EST.valid] == 1.0) and np.all(np.isfinite(ran[:, es.EST.p:es.EST.p + 3]))
    assert ran[:, es.EST.degraded].max() == 1.0 and ran[-1, es.EST.degraded] == 0.0  # the dropout was flown through
    assert np.abs(ran[-1, es.EST.p:es.EST.p + 2] - P[n0 + n - 1, :2]).max() < 2.0


def test_ground_estimator_allocates_nothing_per_step(allocation_counter):
    n0, n = 3000, 4000
    t = np.arange(n0 + n) / PHYSICS
    v = np.where(t > 2.0, 1.0, 0.0)
    omega = np.where(t > 2.0, 0.3, 0.0)
    psi = np.cumsum(omega) / PHYSICS
    X = np.column_stack([np.cumsum(v * np.cos(psi)) / PHYSICS, np.cumsum(v * np.sin(psi)) / PHYSICS, psi, v, omega,
                         (v - 0.15 * omega) / 0.05, (v + 0.15 * omega) / 0.05])
    est = es.GroundEstimator(es.GroundEstimatorConfig(), PHYSICS, seed=2)
    est.run(0, X[:n0])
    log = np.zeros((n, es.EST.size))

    def call(k0, m):
        before = allocation_counter()
        es.ground_estimate_run(k0, np.ascontiguousarray(X[k0:k0 + m]), est.prm, est.st, est.streams, est.out, log[:m])
        return allocation_counter() - before

    one = call(n0, 1)
    many = call(n0 + 1, n - 1)
    assert many == one
    assert log[n - 2, es.EST.valid] == 1.0 and abs(log[n - 2, es.EST.speed] - 1.0) < 0.2


@pytest.mark.parametrize("robot", [indoor_diffdrive(slip_fraction=0.03, slip_sigma=0.02), outdoor_car()],
                         ids=["diffdrive", "car"])
@pytest.mark.parametrize("controller", ["bs", "kanayama", "pid"])
def test_ground_loop_on_estimated_state_allocates_nothing_per_step(allocation_counter, robot, controller):
    ref = GroundReference(rounded_square(4.0, 0.5), SpeedProfile(1.0, ramp_s=1.0))
    sim = gl.GroundRobotSim(robot, controller, ref, state_source="estimated", seed=1, guidance_hz=1.0)
    sim.run(4.0)  # initialised and driving
    before = allocation_counter()
    sim.run(0.001)  # one step in one compiled call
    one = allocation_counter() - before
    before = allocation_counter()
    sim.run(0.999)  # the rest of the guidance period in one call: 999 steps, ~100 controller ticks
    many = allocation_counter() - before
    log = sim.run(1.0)
    assert many == one
    assert log["v"][-1] > 0.5  # it drives

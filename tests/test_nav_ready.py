"""Navigation readiness (SAFETY_SPEC §7, issue 10 item 2): the estimate before the first GNSS fix is the pose the
robot was placed at, not the origin; ``nav_ready`` comes after the GNSS gate's hold and the innovation checks;
a long GNSS dropout clears it; robots far from the origin behave like robots at it; motion-capture robots are
ready at once."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.navigation import readiness as rdy
from swarmgnc.sensors.gnss import GnssParams
from swarmgnc.sensors.imu import GRAVITY
from swarmgnc.sim import estimated_state as es

FS = 500.0  # physics rate of the estimator-only runs (Hz)
FIRST_FIX = 0.11  # the first fix is taken at t = 0 and arrives after the receiver's 0.11 s latency


def _quad_at_rest(p0, seconds, config=None, seed=1, yaw=0.3):
    """A quadrotor estimator fed the truth of a vehicle at rest at ``p0`` (NED) with heading ``yaw``."""
    est = es.QuadEstimator(config or es.QuadEstimatorConfig(), FS, seed=seed)
    n = int(round(seconds * FS))
    q = np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])
    P = np.tile(np.asarray(p0, float), (n, 1))
    log = est.run(0, P, np.zeros((n, 3)), np.tile(q, (n, 1)), np.zeros((n, 3)), np.tile([0.0, 0.0, -GRAVITY], (n, 1)))
    return est, log, np.arange(n) / FS


def _first(mask, t):
    assert mask.any()
    return t[np.argmax(mask)]


@pytest.mark.parametrize("p0", [(40.0, -40.3, -5.0), (3000.0, -4000.0, -5.0)])  # 57 m and 5 km from the origin
def test_quad_estimate_is_the_placement_until_seeded_then_ready_after_the_hold(p0):
    p0 = np.array(p0)
    est, log, t = _quad_at_rest(p0, 16.0)
    valid = log[:, es.EST.valid] > 0
    before = ~valid
    assert before[0] and before.sum() >= 0.1 * FS  # the filters need ~0.1 s
    # before the first fix: exactly the pose the vehicle was placed at, at rest (the drones had (0, 0, 0))
    assert np.array_equal(log[before][:, es.EST.p:es.EST.p + 3], np.tile(p0, (before.sum(), 1)))
    assert np.all(log[before][:, es.EST.v:es.EST.v + 3] == 0.0)
    assert np.allclose(log[before][:, es.EST.psi], 0.3, atol=0.05)  # the placement's, then the magnetometer's
    # seeded by the first fix, then nav_ready after the GNSS hold (10 s) and 1 s of small innovations
    ready = log[:, es.EST.nav_ready] > 0
    t_ready = _first(ready, t)
    assert FIRST_FIX + 10.0 + 1.0 - 0.01 <= t_ready <= FIRST_FIX + 10.0 + 1.0 + 0.5
    assert np.all(ready[t >= t_ready])  # and it stays
    assert np.all(np.isnan(log[~ready, es.EST.nav_ready_t]))
    assert np.allclose(log[ready, es.EST.nav_ready_t], t_ready, atol=1e-9)
    assert est.nav_ready and est.nav_ready_time == pytest.approx(t_ready, abs=1e-9)
    # after nav_ready the estimate is within 1 m of the truth horizontally, wherever the vehicle is; the height
    # is referenced to the GNSS height at seeding, so it is as good as the receiver's vertical (0.9 m 1σ)
    err = log[ready][:, es.EST.p:es.EST.p + 3] - p0
    assert np.hypot(err[:, 0], err[:, 1]).max() < 1.0
    assert np.abs(err[:, 2]).max() < 2.5
    # the attitude was seeded from the accelerometer and magnetometer: heading within a few degrees
    assert abs(log[-1, es.EST.psi] - 0.3) < math.radians(5.0)


def test_far_from_the_origin_matches_the_origin_run():
    """Same seed, same sensor errors: the estimate about p0 = 5 km is the estimate about 0 shifted by p0 (local
    NED in float64: nothing is linearised at the origin)."""
    p_far = np.array([3000.0, -4000.0, -5.0])
    _, near, _ = _quad_at_rest((0.0, 0.0, -5.0), 14.0)
    _, far, _ = _quad_at_rest(p_far, 14.0)
    d = far[:, es.EST.p:es.EST.p + 3] - near[:, es.EST.p:es.EST.p + 3] - (p_far - (0.0, 0.0, -5.0))
    assert np.abs(d).max() < 1e-6
    assert np.array_equal(far[:, es.EST.nav_ready], near[:, es.EST.nav_ready])


def test_given_initial_pose_is_the_prior():
    est = es.QuadEstimator(es.QuadEstimatorConfig(), FS, initial_position=(12.0, 34.0, -2.0), initial_yaw=-1.0)
    assert np.array_equal(est.out[es.EST.p:es.EST.p + 3], (12.0, 34.0, -2.0))
    assert est.out[es.EST.psi] == pytest.approx(-1.0)
    assert not est.nav_ready and math.isnan(est.nav_ready_time)
    with pytest.raises(UserError):
        es.QuadEstimator(es.QuadEstimatorConfig(), FS, initial_position=(1.0, float("nan"), 0.0))


def test_gnss_hold_is_a_parameter():
    cfg = es.QuadEstimatorConfig()
    cfg.readiness = rdy.ReadinessParams.for_receiver(cfg.gnss, gnss_hold_s=3.0)
    _, log, t = _quad_at_rest((40.0, -40.3, -5.0), 8.0, config=cfg)
    t_ready = _first(log[:, es.EST.nav_ready] > 0, t)
    assert FIRST_FIX + 3.0 + 1.0 - 0.01 <= t_ready <= FIRST_FIX + 3.0 + 1.0 + 0.5


def test_a_receiver_failing_the_gate_never_seeds_nor_readies():
    """4 satellites (< 6): no fix is good, so the filters are not seeded and the estimate stays the placement."""
    cfg = es.QuadEstimatorConfig(gnss=GnssParams(n_sat=4.0))
    p0 = np.array([40.0, -40.3, -5.0])
    _, log, _ = _quad_at_rest(p0, 13.0, config=cfg)
    assert not np.any(log[:, es.EST.nav_ready] > 0) and not np.any(log[:, es.EST.valid] > 0)
    assert np.array_equal(log[-1, es.EST.p:es.EST.p + 3], p0)


def test_dropout_longer_than_the_limit_clears_nav_ready_and_a_short_one_does_not():
    cfg = es.QuadEstimatorConfig(gnss=GnssParams(dropout_windows=[(15.0, 17.0), (20.0, 30.0)]))
    est, log, t = _quad_at_rest((3000.0, -4000.0, -5.0), 45.0, config=cfg)
    ready = log[:, es.EST.nav_ready] > 0
    t_ready = _first(ready, t)
    assert t_ready < 12.0
    assert np.all(ready[(t >= t_ready) & (t < 24.5)])  # the 2 s outage at 15 s is bridged (limit 5 s)
    # no good fix after the last one before 20 s: lost once the dead reckoning exceeds 5 s
    t_lost = _first(~ready & (t > t_ready), t)
    assert 24.9 <= t_lost <= 25.4
    # regained only after the whole gate hold again: first fix at 30.11 s + 10 s + 1 s
    t_back = _first(ready & (t > t_lost), t)
    assert 30.0 + FIRST_FIX + 11.0 - 0.01 <= t_back <= 30.0 + FIRST_FIX + 11.5
    assert est.readiness_state[rdy.STATE.n_lost] == 1.0
    assert est.readiness_state[rdy.STATE.t_first_ready] == pytest.approx(t_ready)
    assert est.nav_ready_time == pytest.approx(t_back, abs=1e-9)


def _ground_run(pose0, seconds_rest, seconds_drive, speed=1.0, gnss=None, seed=2, accel=1.0):
    """A ground robot (wheel radius 0.05 m) at rest at ``pose0`` then speeding up at ``accel`` m/s² to ``speed`` and
    driving straight on."""
    cfg = es.GroundEstimatorConfig(gnss=gnss or GnssParams())
    est = es.GroundEstimator(cfg, FS, seed=seed)
    x0, y0, psi = pose0
    n_rest, n_drive = int(seconds_rest * FS), int(seconds_drive * FS)
    t = np.arange(n_rest + n_drive) / FS
    v = np.clip((t - seconds_rest) * accel, 0.0, speed)
    s = np.cumsum(v) / FS
    X = np.column_stack([x0 + s * math.cos(psi), y0 + s * math.sin(psi), np.full_like(s, psi), v, np.zeros_like(s),
                         v / cfg.wheel_radius_m, v / cfg.wheel_radius_m])
    return est, est.run(0, X), t, X


@pytest.mark.parametrize("pose0", [(-45.0, 35.0, 0.5), (4000.0, 3000.0, 0.5), (50.0, 20.0, math.pi / 2)])
def test_ground_robot_prior_readiness_and_accuracy(pose0):
    est, log, t, X = _ground_run(pose0, 13.0, 10.0)
    before = log[:, es.EST.valid] == 0
    assert before[0]
    assert np.array_equal(log[before][:, es.EST.p:es.EST.p + 2], np.tile(pose0[:2], (before.sum(), 1)))
    ready = log[:, es.EST.nav_ready] > 0
    t_ready = _first(ready, t)
    assert FIRST_FIX + 11.0 - 0.01 <= t_ready <= FIRST_FIX + 11.5
    assert np.all(ready[t >= t_ready])  # also while driving
    err = np.hypot(log[ready, es.EST.p] - X[ready, 0], log[ready, es.EST.p + 1] - X[ready, 1])
    assert err.max() < 1.0


def test_ground_robot_dropout_clears_nav_ready():
    est, log, t, _ = _ground_run((-45.0, 35.0, 0.5), 20.0, 10.0, gnss=GnssParams(dropout_windows=[(14.0, 30.0)]))
    ready = log[:, es.EST.nav_ready] > 0
    t_lost = _first(~ready & (t > 12.0), t)
    assert 18.9 <= t_lost <= 19.4
    assert not ready[-1]


def test_nav_ready_flags_from_fleet_arrays():
    """Estimated robots report their estimator's flag; motion capture and truth are ready from t = 0."""
    est_ready, log, _ = _quad_at_rest((40.0, -40.3, -5.0), 12.0)
    est_not, _, _ = _quad_at_rest((40.0, -40.3, -5.0), 5.0)
    rows = np.vstack([est_ready.out, est_not.out, np.zeros(es.EST.size)])
    ready, when = es.nav_ready_flags([True, True, False], rows, t=12.0)
    assert ready.tolist() == [True, False, True]
    assert when[0] == pytest.approx(est_ready.nav_ready_time) and math.isnan(when[1]) and when[2] == 0.0
    # into a team's arrays at given rows (what a fleet's write_estimates calls)
    team_ready, team_t = np.zeros(5, dtype=np.bool_), np.full(5, -1.0)
    es.nav_ready_into(np.array([True, False]), rows[[1, 2]], 0.0, np.array([4, 0]), team_ready, team_t)
    assert team_ready.tolist() == [True, False, False, False, False] and team_t[0] == 0.0 and math.isnan(team_t[4])


def test_quad_fleet_estimates_start_at_the_placement():
    """Through the fleet: drones on estimated state 57 m and 5 km out report their placement before the first
    fix (what guidance plans routes from), then the filter's estimate; mocap drones are ready at once."""
    from swarmgnc.sim.fleet import QuadFleet
    from swarmgnc.sim.quad_loop import SRC_ESTIMATED, QuadSim, QuadSimConfig
    from swarmgnc.vehicles.quadrotor import QuadrotorParams, hover_state

    prm = QuadrotorParams.preset("aero")
    starts = [(40.0, -40.3, -5.0), (3000.0, -4000.0, -5.0)]

    def fleet(source, tell_pose=False):
        sims = [QuadSim(QuadSimConfig(path=None, initial_state=hover_state(p, 0.2, prm), state_source=source,
                                      seed=5, name=f"d{i}")) for i, p in enumerate(starts)]
        if tell_pose:  # what QuadSim can do when it builds its estimator (the report's wiring)
            for s, p in zip(sims, starts):
                s.estimator.set_prior(p, 0.2)
        return QuadFleet(sims)

    rows = np.arange(2)
    out = tuple(np.full((2, w), np.nan) for w in (3, 3, 4, 3))
    told = fleet("estimated", tell_pose=True)
    told.write_estimates(rows, *out)
    assert np.array_equal(out[0], np.array(starts))  # before any step: the placement, never the origin
    assert np.allclose(out[3], 0.0) and np.allclose(out[2][:, 3], math.sin(0.1))
    f = fleet("estimated")  # not told: the placement is taken at the first step
    estimated = f.block["src_kind"] == SRC_ESTIMATED
    ready, when = np.zeros(2, dtype=np.bool_), np.zeros(2)
    es.nav_ready_into(estimated, f.block["est_arrays"][4], 0.0, rows, ready, when)
    assert not ready.any() and np.all(np.isnan(when))
    f.advance()
    f.write_estimates(rows, *out)
    assert np.linalg.norm(out[0] - np.array(starts), axis=1).max() < 2.0

    m = fleet("mocap")
    es.nav_ready_into(m.block["src_kind"] == SRC_ESTIMATED, m.block["est_arrays"][4], 0.0, rows, ready, when)
    assert ready.all() and np.all(when == 0.0)


def test_gyro_bias_seeded_from_the_rest_window():
    """At rest, the attitude initialisation takes the mean gyro as the bias: right after it (0.1 s) the bias
    estimate is already within the noise of the mean, not 0."""
    from swarmgnc.sensors.imu import ImuParams

    bias = np.array([0.02, -0.015, 0.01])  # rad/s, ~1.5 °/s
    cfg = es.QuadEstimatorConfig(imu=ImuParams(gyro_bias=tuple(bias), gyro_turn_on_bias_sigma=0.0))
    est, log, t = _quad_at_rest((40.0, -40.3, -5.0), 0.6, config=cfg)  # seeded after a confirming fix (~0.31 s)
    k = np.argmax(log[:, es.EST.valid] > 0)
    b_hat = log[k, es.EST.gyro_bias:es.EST.gyro_bias + 3]
    assert np.abs(b_hat - est.true_gyro_bias).max() < 0.003
    assert np.abs(est.true_gyro_bias - bias).max() < 1e-3  # the fixed bias plus a small random walk


@pytest.mark.parametrize("hold", [False, True])
def test_ground_robot_in_a_mission_stands_still_until_nav_ready(hold):
    """``hold_until_nav_ready`` (set for mission robots): no command before nav_ready, not only before the fusion
    is seeded; without it the robot drives as soon as the first fix seeds the fusion (~0.1 s)."""
    from swarmgnc.sim.ground_loop import GroundRobotSim
    from swarmgnc.vehicles.ground_robot import preset

    robot = preset("outdoor_car")

    class Ahead:  # a point running east at 0.5 m/s from (5, 7)
        def sample(self, t):
            t = np.asarray(t, float)
            return np.column_stack([5.0 + 0.0 * t, 7.0 + 0.5 * t, np.full_like(t, math.pi / 2), np.full_like(t, 0.5),
                                    0.0 * t])

    sim = GroundRobotSim(robot, "bs", reference=Ahead(), pose0=(5.0, 7.0, math.pi / 2), state_source="estimated",
                         seed=3, hold_until_nav_ready=hold)
    assert np.array_equal(sim.nav_arrays[3][es.EST.p:es.EST.p + 2], (5.0, 7.0))  # the prior is the placement
    log = sim.run(14.0)
    t_ready = sim.nav_arrays[3][es.EST.nav_ready_t]
    assert 11.0 < t_ready < 11.7
    moved = np.hypot(log["x"] - 5.0, log["y"] - 7.0)
    before = log["t"] < t_ready - 0.05
    if hold:
        assert moved[before].max() < 1e-9 and np.all(log["mode"][before] == -1)
        assert moved[-1] > 0.3  # and it drives once ready
    else:
        assert moved[before].max() > 1.0

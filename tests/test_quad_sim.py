"""The quadrotor fast loop and the paper's quadrotor experiments (issue: foundation)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.guidance.paths import Circle
from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
from swarmgnc.vehicles.wind import WindParams


def _gusty(seed, controller="bs"):
    wind = WindParams(mean=(1.0, 0.0, 0.0), gust_model="gauss_markov", gust_sigma=(0.5, 0.5, 0.2))
    return QuadSim(QuadSimConfig(controller=controller, path=Circle(center=(0, 0, -1.2), radius=1.5), speed=2.0,
                                 state_source="mocap", wind=wind, seed=seed))


def test_same_seed_same_numbers():
    a = _gusty(5).run(3.0)
    b = _gusty(5).run(3.0)
    np.testing.assert_array_equal(a.p, b.p)
    np.testing.assert_array_equal(a.wrench, b.wrench)
    c = _gusty(6).run(3.0)
    assert np.max(np.abs(a.p - c.p)) > 1e-6


def test_advance_in_pieces_equals_one_run():
    a = _gusty(1)
    a.run(2.0)
    b = _gusty(1)
    for _ in range(100):
        b.advance()  # one guidance period (20 ms) at a time
    np.testing.assert_array_equal(a.log.p, b.log.p)


def test_trajectory_mode_goes_to_a_point():
    for controller in ("bs", "pid"):
        sim = QuadSim(QuadSimConfig(controller=controller, state_source="truth"))
        target = np.array([2.0, -1.0, -2.0])
        for _ in range(400):  # 8 s of a simple PD acceleration command on the reference model's state
            pr, vr = sim.refm_state[0], sim.refm_state[1]
            sim.set_acceleration_command(np.clip(1.0 * (target - pr) - 1.6 * vr, -2, 2))
            sim.advance()
        log = sim.log
        assert np.linalg.norm(log.p[-1] - target) < 0.1, controller


def test_rates_must_divide_the_physics_rate():
    with pytest.raises(UserError, match="control_hz: 300 Hz does not divide"):
        QuadSim(QuadSimConfig(control_hz=300))
    with pytest.raises(UserError, match="state_source"):
        QuadSim(QuadSimConfig(state_source="gps"))


def test_quad_compare_backstepping_beats_pid(tmp_path):
    from swarmgnc.experiments import quad_compare

    payload = quad_compare.run(tmp_path, quiet=True)
    rows = {(r["controller"], r["speed_mps"]): r for r in payload["rows"]}
    gaps = []
    for speed in (1.0, 3.0, 4.0):
        b, p = rows[("bs", speed)], rows[("pid", speed)]
        assert b["finite"] and p["finite"]
        assert b["mse_xy"] < p["mse_xy"] and b["mse_vxy"] < p["mse_vxy"]
        gaps.append(p["mse_xy"] - b["mse_xy"])
        for r in (b, p):
            assert all(np.isfinite(r[k]) for k in ("mse_xy", "mse_vxy", "mse_z", "mse_vz"))
            assert 0.0 <= r["saturated_fraction"] <= 1.0
    assert gaps[0] < gaps[1] < gaps[2]  # the gap grows with speed
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["experiment"] == "quad-compare" and len(saved["rows"]) == 12
    assert saved["rows"][0]["paper_mse_xy"] == pytest.approx(0.0996)
    assert (tmp_path / "paths.png").stat().st_size > 10_000
    assert "| bs | 1.0 |" in (tmp_path / "summary.md").read_text()


def test_fan_estimator_keeps_backstepping_close(tmp_path):
    from swarmgnc.experiments import fan

    payload = fan.run(tmp_path, quiet=True)
    dev = {r["controller"]: r["max_deviation_m"] for r in payload["rows"]}
    assert dev["pid"] == pytest.approx(0.42, abs=0.02)
    assert dev["bs"] < 0.08
    assert dev["bs"] < dev["bs_no_estimator"] < dev["pid"]


def test_cli_bad_value_is_one_line_exit_2():
    r = subprocess.run([sys.executable, "-m", "swarmgnc.cli", "experiment", "quad-compare", "--speeds", "1,-3"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "--speeds" in r.stderr


def test_runs_without_jit():
    code = ("from swarmgnc.guidance.paths import Circle\n"
            "from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig\n"
            "log = QuadSim(QuadSimConfig(path=Circle(center=(0,0,-1),radius=1.0), speed=1.0)).run(0.1)\n"
            "import numpy as np; assert np.all(np.isfinite(log.p)) and len(log.t) == 10\n")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]


def test_backstepping_still_ahead_on_estimated_state(tmp_path):
    """Outdoor sensors (IMU + magnetometer + GNSS + barometer through the filters) instead of mocap."""
    from swarmgnc.experiments import quad_compare

    payload = quad_compare.run(tmp_path, speeds=(1.0, 3.0, 4.0), state_source="estimated", seed=1, quiet=True,
                               controllers=("pid", "bs"))
    rows = {(r["controller"], r["speed_mps"]): r for r in payload["rows"]}
    assert sorted(rows) == [(c, s) for c in ("bs", "pid") for s in (1.0, 3.0, 4.0)]  # only those asked for
    for speed in (1.0, 3.0, 4.0):
        b, p = rows[("bs", speed)], rows[("pid", speed)]
        assert b["finite"] and p["finite"] and 0 < b["nav_rmse_m"] < 5
        # what the controller can act on: its tracking error in its own navigation frame
        assert b["nav_frame_mse_xy"] < p["nav_frame_mse_xy"] and b["nav_frame_mse_vxy"] < p["nav_frame_mse_vxy"]
    for speed in (3.0, 4.0):  # against the truth too, where the navigation error does not swamp it
        assert rows[("bs", speed)]["mse_xy"] < rows[("pid", speed)]["mse_xy"]
        assert rows[("bs", speed)]["mse_vxy"] < rows[("pid", speed)]["mse_vxy"]


def test_drag_feedforward_lowers_the_tracking_error():
    """The BS controller's nominal rotor drag at the reference velocity, fed forward (MATH_SPEC §3.5's MAY)."""
    from swarmgnc.experiments.common import tracking_metrics

    errs = {}
    for ff in (False, True):
        sim = QuadSim(QuadSimConfig(controller="bs", path=Circle(center=(0, 0, -1.2), radius=1.5), speed=3.0,
                                    state_source="truth", bs_drag_feedforward=ff, bs_estimator=False))
        log = sim.run(8.0)
        late = log.t > 4.0
        errs[ff] = tracking_metrics(log.p[late], log.v[late], log.p_ref[late], log.v_ref[late])["mse_xy"]
    assert errs[True] < 0.3 * errs[False]


def test_mocap_source_gyro_is_sampled_at_the_control_steps_with_its_noise():
    from swarmgnc.navigation.mocap_fusion import SOURCE
    sigma = 0.01
    sim = QuadSim(QuadSimConfig(state_source="mocap", gyro_noise=sigma, control_hz=250, seed=4))  # every 4th step
    sim.set_acceleration_command((0.4, -0.3, 0.0))
    errors, unchanged = [], []
    for k in range(4000):
        omega_before = sim.x[10:13].copy()  # the gyro reads the body rates at the start of the step
        gyro_before = sim.src[SOURCE.w:SOURCE.w + 3].copy()
        sim.advance(1)
        if k % 4 == 0:
            errors.append(sim.src[SOURCE.w:SOURCE.w + 3] - omega_before)
        else:
            unchanged.append(np.array_equal(sim.src[SOURCE.w:SOURCE.w + 3], gyro_before))
    errors = np.array(errors)
    assert all(unchanged)  # no gyro sample between the control steps
    assert np.std(errors) == pytest.approx(sigma, rel=0.05)  # 3000 draws: the estimate's spread is ~1.3 %
    assert np.abs(errors.mean(axis=0)).max() < 4 * sigma / np.sqrt(len(errors))
    assert np.ptp(sim.x[10:13]) > 0 and np.linalg.norm(sim.x[3:6]) > 0.5  # it flew


def test_a_lone_gnss_outlier_never_seeds_the_navigation():
    """readiness_seed (here with 2 confirming fixes): a fix seeds only when the two good fixes before it agree with it (3σ of the difference of
    two fixes: √2·EPH horizontally, √2·EPV vertically); an outlier restarts the run instead of becoming the seed."""
    from swarmgnc.navigation import readiness as rdy

    prm = rdy.ReadinessParams(seed_confirm_fixes=2).to_array()  # EPH 0.45 m, EPV 0.9 m: gates 1.91 m, 3.82 m
    st = rdy.new_state()
    v0 = np.zeros(3)
    fixes = [(5.6, 0.0, -10.6), (0.1, 0.0, 0.2), (0.0, 0.2, -0.1), (0.2, 0.1, 0.0)]
    seeded = [rdy.readiness_seed(prm, st, 0.2 * k, np.array(f), v0) for k, f in enumerate(fixes)]
    assert seeded == [False, False, False, True]  # the outlier, then three agreeing fixes
    # the velocity carries the previous fix on: a vehicle moving at 5 m/s still seeds
    st = rdy.new_state()
    v = np.array([5.0, 0.0, 0.0])
    assert [rdy.readiness_seed(prm, st, 0.2 * k, np.array([1.0 * k, 0.0, 0.0]), v) for k in range(3)] == \
        [False, False, True]
    np.testing.assert_allclose(st[rdy.STATE.seed_mean:rdy.STATE.seed_mean + 3], [2.0, 0.0, 0.0], atol=1e-12)  # moved on
    # just outside the vertical gate: no seed; a failing gate message breaks the run
    st = rdy.new_state()
    assert not any(rdy.readiness_seed(prm, st, 0.2 * k, np.array([0.0, 0.0, 3.9 * (k % 2)]), v0) for k in range(4))
    st = rdy.new_state()
    rdy.readiness_seed(prm, st, 0.0, np.zeros(3), v0)
    rdy.readiness_seed(prm, st, 0.2, np.zeros(3), v0)
    rdy.readiness_gnss(prm, st, 0.4, 0.0, 0.0, 99.0, np.full(3, np.nan), False)  # no fix
    assert not rdy.readiness_seed(prm, st, 0.6, np.zeros(3), v0)
    # the default, one confirming fix: the second of an agreeing pair seeds, an outlier never does
    prm1 = rdy.ReadinessParams().to_array()
    st = rdy.new_state()
    assert [rdy.readiness_seed(prm1, st, 0.2 * k, np.array(f), v0) for k, f in enumerate(fixes)] == \
        [False, False, True, True]
    # the seed is the run's mean: the last three agreeing fixes (the outlier started the run over)
    np.testing.assert_allclose(st[rdy.STATE.seed_mean:rdy.STATE.seed_mean + 3], np.mean(fixes[1:], axis=0), atol=1e-12)
    with pytest.raises(UserError, match="seed_confirm_fixes"):
        rdy.ReadinessParams(seed_confirm_fixes=1.5)


def test_seed_49_whose_first_fix_is_an_outlier_flies_at_5_m():
    """Seed 49's first good GNSS fix is a 10 m outlier; seeded from it the drone flew into the ground at 5 m."""
    from swarmgnc.sim import estimated_state as es

    sim = QuadSim(QuadSimConfig(controller="bs", path=Circle(center=(0, 0, -5.0), radius=1.5), speed=1.0,
                                state_source="estimated", seed=49))
    log = sim.run(sim.config.navigation_align_s + 6.0)
    assert sim.estimator.st[es.QS.gnss + es.gnss.STATE.n_outliers] >= 1  # the outlier happened
    assert not sim.crashed
    settled = log.t > sim.config.navigation_align_s
    assert np.max(np.abs(log.p_est[settled, 2] - log.p[settled, 2])) < 2.5  # the receiver's vertical, not 10 m
    assert np.max(np.linalg.norm((log.p_est - log.p)[settled, :2], axis=1)) < 2.0
    assert np.min(-log.p[settled, 2]) > 3.0

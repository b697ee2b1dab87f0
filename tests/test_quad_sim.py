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
    assert saved["experiment"] == "quad-compare" and len(saved["rows"]) == 9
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

    payload = quad_compare.run(tmp_path, speeds=(1.0, 3.0, 4.0), state_source="estimated", seed=1, quiet=True)
    rows = {(r["controller"], r["speed_mps"]): r for r in payload["rows"]}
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
    from swarmgnc.sim.quad_loop import S_W
    sigma = 0.01
    sim = QuadSim(QuadSimConfig(state_source="mocap", gyro_noise=sigma, control_hz=250, seed=4))  # every 4th step
    sim.set_acceleration_command((0.4, -0.3, 0.0))
    errors, unchanged = [], []
    for k in range(4000):
        omega_before = sim.x[10:13].copy()  # the gyro reads the body rates at the start of the step
        gyro_before = sim.src[S_W:S_W + 3].copy()
        sim.advance(1)
        if k % 4 == 0:
            errors.append(sim.src[S_W:S_W + 3] - omega_before)
        else:
            unchanged.append(np.array_equal(sim.src[S_W:S_W + 3], gyro_before))
    errors = np.array(errors)
    assert all(unchanged)  # no gyro sample between the control steps
    assert np.std(errors) == pytest.approx(sigma, rel=0.05)  # 3000 draws: the estimate's spread is ~1.3 %
    assert np.abs(errors.mean(axis=0)).max() < 4 * sigma / np.sqrt(len(errors))
    assert np.ptp(sim.x[10:13]) > 0 and np.linalg.norm(sim.x[3:6]) > 0.5  # it flew

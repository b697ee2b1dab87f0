"""The ground robot's fast loop: determinism, state sources, rates, and the car on a 1 km route."""

import numpy as np
import pytest

from swarmgnc.control.ugv_kanayama import MODE_BS
from swarmgnc.core.errors import UserError
from swarmgnc.guidance.ground_reference import GroundReference, LineArcPath, SpeedProfile, rounded_square
from swarmgnc.guidance.paths import Polyline
from swarmgnc.sim.ground_loop import GroundRobotSim
from swarmgnc.vehicles.ground_robot import indoor_diffdrive, outdoor_car

SQUARE = rounded_square(4.0, 0.5)


def _sim(**kw):
    ref = GroundReference(SQUARE, SpeedProfile(2.0, ramp_s=1.0))
    robot = kw.pop("robot", indoor_diffdrive(slip_fraction=0.03, slip_sigma=0.02))
    return GroundRobotSim(robot, kw.pop("controller", "bs"), ref, **kw)


def test_same_seed_same_numbers_and_split_runs_match():
    a = _sim(state_source="mocap", seed=5).run(6.0)
    b = _sim(state_source="mocap", seed=5).run(6.0)
    c = _sim(state_source="mocap", seed=6).run(6.0)
    assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["omega_cmd"], b["omega_cmd"])
    assert not np.array_equal(a["x"], c["x"])
    # two runs of 3 s continue exactly where one run of 6 s goes
    sim = _sim(state_source="mocap", seed=5)
    first, second = sim.run(3.0), sim.run(3.0)
    assert np.array_equal(np.concatenate([first["x"], second["x"]]), a["x"])
    assert np.array_equal(np.concatenate([first["t"], second["t"]]), a["t"])


def test_log_rate_and_reference_is_synchronous():
    log = _sim(log_hz=50).run(2.0)
    assert log["t"].size == 100 and np.allclose(np.diff(log["t"]), 0.02)
    expected = GroundReference(SQUARE, SpeedProfile(2.0, ramp_s=1.0)).sample(log["t"])
    assert np.allclose(log["x_d"], expected[:, 0]) and np.allclose(log["omega_d"], expected[:, 4])


def test_mocap_source_is_delayed_noisy_truth():
    log = _sim(state_source="mocap", robot=indoor_diffdrive()).run(5.0)
    ok = log["t"] > 0.5
    # 10 ms latency at 2 m/s ≈ 2 cm behind, never more than latency + one frame (≈ 1.9 cm + 1.7 cm)
    lag = np.hypot(log["x_est"] - log["x"], log["y_est"] - log["y"])[ok]
    assert 0.005 < np.median(lag) < 0.04
    truth = _sim(state_source="truth", robot=indoor_diffdrive()).run(5.0)
    assert np.array_equal(truth["x_est"], truth["x"])
    # the controller still tracks on mocap
    err = np.hypot(log["x"] - log["x_d"], log["y"] - log["y_d"])[ok]
    assert np.sqrt(np.mean(err**2)) < 0.05


def test_rates_must_divide_and_sources_are_checked():
    with pytest.raises(UserError, match="control_hz"):
        _sim(control_hz=300)
    with pytest.raises(UserError, match="log_hz"):
        _sim(control_hz=100, log_hz=200)
    with pytest.raises(UserError, match="state_source"):
        _sim(state_source="gnss")
    with pytest.raises(UserError, match="controller"):
        _sim(controller="mpc")


def test_car_follows_a_1km_polyline_route_at_5mps():
    waypoints = np.array([[0, 0], [150, 0], [150, 100], [250, 160], [250, 290], [120, 330], [50, 230],
                          [0, 260], [-80, 190], [-80, 60]], float)
    route = Polyline(np.column_stack([waypoints, np.zeros(len(waypoints))]))
    path = LineArcPath(route.waypoints[:, :2], corner_radius_m=8.0)  # the route with 8 m fillets
    assert path.length > 1000.0
    ref = GroundReference(path, SpeedProfile(5.0, ramp_s=2.0))
    sim = GroundRobotSim(outdoor_car(), "bs", ref, control_hz=50, log_hz=10)
    log = sim.run(path.length / 5.0 + 8.0)
    # it reaches the end of the route and stops there
    assert np.hypot(log["x"][-1] - waypoints[-1, 0], log["y"][-1] - waypoints[-1, 1]) < 0.2
    cross = path.distance(np.column_stack([log["x"], log["y"]]))
    assert np.sqrt(np.mean(cross**2)) < 0.3
    assert np.mean(log["mode"] == MODE_BS) > 0.9
    cruising = log["v_d"] > 4.99
    assert np.mean(np.abs(log["v"][cruising] - 5.0)) < 0.05

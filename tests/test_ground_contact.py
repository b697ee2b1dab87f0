"""The ground in the quadrotor fast loop (SAFETY_SPEC §6): contact, crash, the LANDED latch, arming and
attitude recovery; fleets and single simulators agree on all of it."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.sim.fleet import QuadFleet
from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
from swarmgnc.vehicles.quadrotor import GRAVITY, QuadrotorParams, hover_state

P = QuadrotorParams.preset("aero")


def _sim(position=(0.0, 0.0, -5.0), roll_deg=0.0, ground_z=0.0, log_hz=1000, **kw):
    x = hover_state(position, 0.3, P)
    if roll_deg:
        h = math.radians(roll_deg) / 2
        q = np.array([math.cos(h), math.sin(h), 0.0, 0.0])  # body roll, then the heading
        yaw = np.array([math.cos(0.15), 0.0, 0.0, math.sin(0.15)])
        w = yaw[0] * q[0] - yaw[3] * q[3]
        x[6:10] = (w, yaw[0] * q[1] - yaw[3] * q[2], yaw[0] * q[2] + yaw[3] * q[1], yaw[0] * q[3] + yaw[3] * q[0])
    return QuadSim(QuadSimConfig(initial_state=x, ground_z=ground_z, log_hz=log_hz, **kw))


def _fly_reference(sim, z_of_t, duration, x_y=(0.0, 0.0), vz=0.0):
    """Trajectory mode: hold (x, y) and follow z_of_t(t) with vertical speed vz, one guidance period at a time."""
    n = int(round(duration * sim.config.guidance_hz))
    for _ in range(n):
        t = sim.time
        sim.set_reference((x_y[0], x_y[1], z_of_t(t)), (0.0, 0.0, vz), (0.0, 0.0, 0.0))
        sim.advance()
    return sim.log


def test_free_fall_from_5_m_crashes_at_the_impact_speed_and_stays_there():
    gz = 0.7  # a ground that is not at z = 0
    # no drag, quick motors: the fall is ballistic, v = sqrt(2 g h)
    sim = _sim((1.0, -2.0, gz - 5.0), ground_z=gz,
               overrides=dict(rotor_drag=(0.0, 0.0, 0.0), body_drag=(0.0, 0.0, 0.0), motor_time_constant=0.002))
    assert sim.armed and not sim.landed
    sim.set_armed(False)  # the kill switch in flight
    log = sim.run(4.0)
    st = sim.status()
    assert st["crashed"] and not st["armed"] and not st["landed"]
    info = st["crash_info"]
    assert info["cause"] == "vertical_speed"
    assert info["impact_vz"] == pytest.approx(math.sqrt(2 * GRAVITY * 5.0), abs=0.05)
    assert info["time"] == pytest.approx(math.sqrt(2 * 5.0 / GRAVITY), abs=0.01)
    assert info["impact_vh"] < 1e-9 and info["tilt_deg"] < 1e-6
    assert np.isfinite(log.p).all() and np.isfinite(log.v).all() and np.isfinite(log.q).all()
    assert log.p[:, 2].max() <= gz + 1e-12  # never below the ground
    after = log.t > info["time"] + 0.01
    np.testing.assert_allclose(log.p[after], [[1.0, -2.0, gz]] * after.sum(), atol=1e-12)
    assert np.abs(log.v[after]).max() == 0.0
    assert log.rotors[-1].max() < 1e-6  # motors off
    assert st["below_ground_clamps"] == 0
    with pytest.raises(UserError, match="crashed"):
        sim.set_armed(True)


def test_a_drone_built_on_the_ground_is_landed_disarmed_and_stays_put():
    sim = _sim((2.0, 3.0, 0.0))
    assert sim.landed and not sim.armed and not sim.crashed
    x0 = sim.x.copy()
    log = sim.run(10.0)
    assert sim.landed and not sim.crashed
    np.testing.assert_array_equal(sim.x[0:13], x0[0:13])
    assert np.abs(log.p - x0[0:3]).max() == 0.0
    assert np.abs(log.rotors).max() == 0.0
    # the mocap estimate sees a robot at rest
    p, v, _, _ = sim.estimate()
    assert np.abs(p - x0[0:3]).max() < 0.01 and np.abs(v).max() < 0.05


@pytest.mark.parametrize("controller", ["bs", "pid"])
def test_slow_descent_under_control_lands_and_arming_plus_climb_lifts_off(controller):
    sim = _sim((0.0, 0.0, -2.0), controller=controller)
    # descend at 0.3 m/s to 0.5 m below the ground (a land task keeps pushing down at touchdown)
    log = _fly_reference(sim, lambda t: min(-2.0 + 0.3 * t, 0.5), 10.0, vz=0.3)
    st = sim.status()
    assert st["landed"] and not st["crashed"] and st["below_ground_clamps"] == 0
    assert log.p[:, 2].max() <= 1e-3  # the feet's springs give way by less than a millimetre
    assert sim.x[2] == 0.0 and abs(sim.x[7]) == 0.0 and abs(sim.x[8]) == 0.0  # level, on the ground
    # disarm on the ground, then arm and command a climb to 2 m
    sim.set_armed(False)
    sim.run(1.0)
    assert sim.landed and np.abs(sim.x[13:17]).max() < 1.0
    sim.set_armed(True)
    log = _fly_reference(sim, lambda t: -2.0, 6.0)
    st = sim.status()
    assert not st["landed"] and not st["crashed"] and st["armed"]
    assert sim.x[2] == pytest.approx(-2.0, abs=0.15)


def test_landing_too_fast_horizontally_is_a_crash():
    sim = _sim((0.0, 0.0, -1.0))
    sim.set_armed(False)
    sim.x[2] = -0.02  # 2 cm up: it touches at 0.6 m/s down ...
    sim.x[3] = 2.0  # ... sliding in at 2 m/s
    sim.run(1.0)
    info = sim.crash_info()
    assert info is not None and info["cause"] == "horizontal_speed"
    assert info["impact_vh"] == pytest.approx(2.0, abs=0.1) and info["impact_vz"] < 1.0


def test_a_drone_thrown_to_100_deg_roll_at_5_m_recovers_in_the_air():
    sim = _sim((0.0, 0.0, -5.0), roll_deg=100.0)
    log = _fly_reference(sim, lambda t: -5.0, 6.0)
    st = sim.status()
    assert st["recoveries"] >= 1 and not st["recovering"] and not st["crashed"]
    assert log.p[:, 2].max() < -1.0  # never near the ground
    assert log.tilt[-1] < math.radians(5.0) and np.degrees(log.tilt[:50]).max() > 95.0
    assert np.isfinite(log.p).all()
    assert sim.x[2] == pytest.approx(-5.0, abs=0.3)  # and then back to position control


def test_a_drone_at_170_deg_roll_at_1_m_crashes_without_nan():
    sim = _sim((0.0, 0.0, -1.0), roll_deg=170.0)
    log = _fly_reference(sim, lambda t: -1.0, 3.0)
    st = sim.status()
    assert st["crashed"] and not st["armed"]
    assert st["crash_info"]["time"] < 1.0
    assert np.isfinite(log.p).all() and np.isfinite(log.q).all() and np.isfinite(sim.x).all()
    assert log.p[:, 2].max() <= 1e-3
    # it rests where it fell: the last second does not move
    late = log.t > log.t[-1] - 1.0
    assert np.ptp(log.p[late], axis=0).max() == 0.0


def _mixed(n=3):
    sims = [_sim((2.0 * i, 0.0, -3.0 if i != 2 else 0.0), log_hz=100) for i in range(n)]
    return sims


@pytest.mark.parametrize("threads", [1, 2])
def test_fleets_and_single_sims_agree_on_the_ground(threads):
    alone, in_fleet = _mixed(), _mixed()
    fleet = QuadFleet(in_fleet, threads=threads)
    for s in (alone[0], in_fleet[0]):
        s.set_armed(False)  # falls and crashes
    for k in range(150):
        if k == 40:
            alone[2].set_armed(True)
            fleet.set_armed(2, True)
        z = -3.0 if k < 40 else -1.5
        for i, s in enumerate(alone):
            s.set_reference((2.0 * i, 0.0, z), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            s.advance()
        for i, s in enumerate(in_fleet):
            s.set_reference((2.0 * i, 0.0, z), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        fleet.advance()
    st = fleet.status()
    for i, s in enumerate(alone):
        assert np.array_equal(s.x, fleet.block["x"][i])
        assert np.array_equal(s.gnd, fleet.block["gnd"][i], equal_nan=True)
    assert st["crashed"].tolist() == [True, False, False]
    assert st["landed"].tolist() == [False, False, False]  # robot 2 lifted off after arming
    assert fleet.block["x"][2, 2] < -1.0
    assert st["crash_info"][0]["cause"] == "vertical_speed" and st["crash_info"][1] is None


def test_team_status_and_estimate_flags_in_robot_order():
    from swarmgnc.sim.agents import Team, _Hold
    from swarmgnc.sim.ground_loop import GroundRobotSim
    from swarmgnc.vehicles.ground_robot import preset as ground_preset

    sims = _mixed()
    sims[0].set_armed(False)
    car = GroundRobotSim(ground_preset("indoor_diffdrive"), "bs", reference=_Hold(5.0, 5.0, 0.0), pose0=(5.0, 5.0, 0.0),
                         control_hz=100, guidance_hz=50, log_hz=100, state_source="truth", seed=1, name="car")
    sims.insert(1, car)  # robot order: a, car, b, c
    kinds = ["quadrotor", "ground", "quadrotor", "quadrotor"]
    poses = [((0.0, 0.0, -3.0), 0.0), ((5.0, 5.0, 0.0), 0.0), ((2.0, 0.0, -3.0), 0.0), ((4.0, 0.0, 0.0), 0.0)]
    team = Team(["a", "car", "b", "c"], kinds, sims, poses)
    for _ in range(100):
        team.advance()
    st = team.status()
    assert st["crashed"].tolist() == [True, False, False, False]
    assert st["armed"].tolist() == [False, True, True, False]
    assert st["landed"].tolist() == [False, False, False, True]
    assert np.isnan(st["crash_time"][1:]).all() and 0.78 < st["crash_time"][0] < 0.85  # 3 m: 0.78 s without drag and spin-down
    assert list(st["crash_info"]) == ["a"] and st["crash_info"]["a"]["cause"] == "vertical_speed"
    assert st["below_ground_clamps"].tolist() == [0, 0, 0, 0]
    assert np.all(sims[0].x[13:17] == 0.0)  # its motors stopped (not spinning down into subnormal numbers)
    est = team.estimates(2.0)
    assert est.crashed.tolist() == [True, False, False, False]
    assert est.landed.tolist() == [False, False, False, True]
    assert est.armed.tolist() == [False, True, True, False]
    team.set_armed(3, True)
    assert team.status()["armed"].tolist() == [False, True, True, True]
    with pytest.raises(UserError, match="ground robot"):
        team.set_armed(1, False)
    with pytest.raises(UserError, match="crashed"):
        team.set_armed(0, True)


@pytest.mark.parametrize("drop_m, crashes", [(0.03, False), (0.045, False), (0.06, True), (0.3, True)])
def test_the_crash_speed_is_1_m_per_s_down(drop_m, crashes):
    # dropped with the rotors off: touches at sqrt(2 g h) = 0.77, 0.94, 1.08, 2.4 m/s
    sim = _sim((0.0, 0.0, -2.0),
               overrides=dict(rotor_drag=(0.0, 0.0, 0.0), body_drag=(0.0, 0.0, 0.0), motor_time_constant=0.002))
    sim.set_armed(False)
    sim.x[2] = -drop_m
    sim.x[13:17] = 0.0
    log = sim.run(1.0)
    assert sim.crashed == crashes
    assert sim.landed == (not crashes)
    assert log.p[:, 2].max() <= 1e-3 and sim.x[2] == 0.0
    if crashes:
        assert sim.crash_info()["impact_vz"] == pytest.approx(math.sqrt(2 * GRAVITY * drop_m), rel=0.02)


def test_a_run_far_from_the_ground_does_not_depend_on_it():
    # the ground is one comparison per step away: 1 km below or at z = 0, a flight at 5 m is the same to the bit
    from swarmgnc.vehicles.wind import WindParams

    wind = WindParams(mean=(1.0, 0.0, 0.0), gust_model="gauss_markov", gust_sigma=(0.5, 0.5, 0.2))
    logs = []
    for gz in (0.0, 1000.0):
        sim = _sim((0.0, 0.0, -5.0), ground_z=gz, wind=wind, seed=4)
        logs.append(_fly_reference(sim, lambda t: -5.0 + 0.5 * math.sin(t), 4.0, x_y=(1.0, 0.5)))
        assert sim.status()["recoveries"] == 0
    np.testing.assert_array_equal(logs[0].p, logs[1].p)
    np.testing.assert_array_equal(logs[0].rotors, logs[1].rotors)


def test_team_nav_ready_waits_for_the_estimator_and_the_alignment():
    from swarmgnc.sim.agents import Team

    sims = [_sim((0.0, 0.0, 0.0), log_hz=100), _sim((3.0, 0.0, 0.0), state_source="estimated", log_hz=100)]
    team = Team(["m", "e"], ["quadrotor"] * 2, sims, [((0.0, 0.0, 0.0), 0.0), ((3.0, 0.0, 0.0), 0.0)])
    seen = []
    for k in range(750):  # 15 s on the ground
        team.advance()
        t = (k + 1) / 50
        est = team.estimates(t)
        seen.append((t, bool(est.nav_ready[1])))
        assert est.nav_ready[0]  # motion capture: ready from the start
        assert est.nav_ready[1] == (sims[1].estimator.nav_ready and t >= sims[1].config.navigation_align_s)
    assert not any(r for t, r in seen if t < 3.0) and seen[-1][1]  # (ready after the GNSS gate's hold, ~11 s)
    ready, when = team.nav_ready(15.0)
    assert ready[0] and when[0] == 0.0
    assert ready[1] == sims[1].estimator.nav_ready
    assert sims[1].landed and sims[1].x[2] == 0.0  # disarmed on the ground all along


def test_no_ground_for_controller_studies_and_bad_ground_values():
    sim = _sim((0.0, 0.0, -1.0), ground_z=None)
    sim.set_armed(False)
    log = sim.run(1.5)
    assert not sim.crashed and log.p[-1, 2] > 5.0  # fell through where the ground would be
    for bad in (float("nan"), "0", True):
        with pytest.raises(UserError, match="ground_z"):
            _sim(ground_z=bad)

"""Ground-robot controllers: MATH_SPEC §11 test 5 (V̇ ≤ 0 for BS and Kanayama along simulated
trajectories; the singular-region switch at a 120° heading error), the other §4.3 singularity rules,
and the PID of §5.2."""

import math

import numpy as np
import pytest

from swarmgnc.control.ugv_backstepping import MEMORY as BS_MEMORY
from swarmgnc.control.ugv_backstepping import BacksteppingUGVParams, backstepping_control
from swarmgnc.control.ugv_kanayama import (
    MODE_BS,
    MODE_KANAYAMA,
    MODE_POSTURE,
    MODE_TURN_IN_PLACE,
    KanayamaParams,
    kanayama_control,
)
from swarmgnc.control.ugv_pid import MEMORY as PID_MEMORY
from swarmgnc.control.ugv_pid import PIDUGVParams, pid_control
from swarmgnc.core.errors import UserError
from swarmgnc.guidance.ground_reference import GroundReference, SpeedProfile, rounded_square
from swarmgnc.guidance.paths import Circle
from swarmgnc.sim.ground_loop import GroundRobotSim
from swarmgnc.vehicles.ground_robot import indoor_diffdrive

IDEAL = indoor_diffdrive(wheel_lag_s=0.0, accel_max_mps2=1e6, v_max_mps=20, omega_max_radps=50,
                         wheel_speed_max_radps=1e4)


def _circle_reference(speed=1.0):
    return GroundReference(Circle(center=(0.0, 0.0, 0.0), radius=2.0), SpeedProfile(speed, ramp_s=0.0))


@pytest.mark.parametrize("controller", ["bs", "kanayama"])
def test_lyapunov_is_non_increasing_along_a_simulated_trajectory(controller):
    ref = _circle_reference(1.0)
    r0 = ref.sample([0.0])[0]
    # behind the reference point and off to the side, heading 0.4 rad off: D stays well above D_min
    sim = GroundRobotSim(IDEAL, controller, ref, pose0=(r0[0] + 0.3, r0[1] - 0.3, r0[2] + 0.4),
                         physics_hz=1000, control_hz=1000, log_hz=1000)
    log = sim.run(8.0)
    expected = MODE_BS if controller == "bs" else MODE_KANAYAMA
    assert np.all(log["mode"] == expected)
    V = log["lyapunov"]
    assert V[0] > 0.05  # a real initial error
    steps = np.diff(V)
    # exact V̇ ≤ 0 in continuous time; the discrete loop may add O(dt²) only
    assert np.max(steps / np.maximum(V[:-1], 1e-12)) < 1e-5
    assert np.count_nonzero(steps > 1e-12) == 0
    assert V[-1] < 1e-3 * V[0]


def test_bs_lyapunov_derivative_matches_its_formula():
    """V̇ of MATH_SPEC §4.3 (−K_x ε1² − |v_d| ε2 ρ − k_z z²) from a finite difference of V along the loop."""
    g = BacksteppingUGVParams()
    ref = _circle_reference(1.0)
    r0 = ref.sample([0.0])[0]
    sim = GroundRobotSim(IDEAL, "bs", ref, pose0=(r0[0] + 0.2, r0[1] - 0.3, r0[2] - 0.3),
                         physics_hz=2000, control_hz=2000, log_hz=2000)
    log = sim.run(1.0)
    x, y, psi = log["x"], log["y"], log["psi"]
    dx, dy = log["x_d"] - x, log["y_d"] - y
    e1 = dx * np.cos(psi) + dy * np.sin(psi)
    e2 = -dx * np.sin(psi) + dy * np.cos(psi)
    e3 = np.angle(np.exp(1j * (log["psi_d"] - psi)))
    rho = g.a * g.k * e2 / np.sqrt(1 + g.k**2 * e2**2)
    z = np.sin(e3) + rho
    vdot = -g.k_x * e1**2 - np.abs(log["v_d"]) * e2 * rho - g.k_z * z**2
    fd = np.diff(log["lyapunov"]) * 2000
    mid = 0.5 * (vdot[1:] + vdot[:-1])
    assert np.max(np.abs(fd - mid)) < 2e-3 * np.max(np.abs(vdot))


@pytest.mark.parametrize("turn_in_place", [True, False])
def test_120_degree_heading_error_triggers_the_singular_region_switch_and_converges(turn_in_place):
    ref = GroundReference(rounded_square(4.0, 0.5), SpeedProfile(1.0, ramp_s=1.0))
    r0 = ref.sample([0.0])[0]
    params = BacksteppingUGVParams(turn_in_place=turn_in_place, v_max_mps=5.0, omega_max_radps=12.0)
    sim = GroundRobotSim(indoor_diffdrive(), params, ref, pose0=(r0[0], r0[1], r0[2] + math.radians(120)))
    log = sim.run(20.0)
    modes = log["mode"]
    if turn_in_place:
        assert modes[0] == MODE_TURN_IN_PLACE  # rule 3: rotate in place first
        turning = np.nonzero(modes == MODE_TURN_IN_PLACE)[0]
        assert np.all(np.abs(log["v_cmd"][turning]) < 1e-12)
    else:
        # rule 2 first (the reference starts at rest), then rule 1: D ≈ cos ε3 < D_min
        assert modes[0] == MODE_POSTURE
        assert np.any(modes[:50] == MODE_KANAYAMA)
        assert sim.mem[BS_MEMORY.events] >= 1
    assert np.count_nonzero(modes == MODE_BS) > 0.8 * modes.size  # back to BS after the switch
    err = np.hypot(log["x"] - log["x_d"], log["y"] - log["y_d"])
    late = log["t"] > 12.0
    assert np.max(err[late]) < 0.02
    assert np.all(np.isfinite(log["v_cmd"])) and np.all(np.isfinite(log["omega_cmd"]))


def test_reference_that_stops_and_restarts_gives_no_nan_and_no_jump():
    robot = indoor_diffdrive()
    profile = SpeedProfile(2.0, ramp_s=1.0, stops=((4.0, 2.0),))
    ref = GroundReference(rounded_square(4.0, 0.5), profile)
    sim = GroundRobotSim(robot, "bs", ref, state_source="mocap", control_hz=100, log_hz=100)
    log = sim.run(12.0)
    v_cmd, w_cmd = log["v_cmd"], log["omega_cmd"]
    assert np.all(np.isfinite(v_cmd)) and np.all(np.isfinite(w_cmd))
    assert np.max(np.abs(v_cmd)) <= robot.v_max_mps and np.max(np.abs(w_cmd)) <= robot.omega_max_radps
    stopped = (log["t"] > 5.2) & (log["t"] < 7.0)
    assert np.all(log["mode"][stopped] == MODE_POSTURE)
    # the posture law closes the remaining along-track gap, then the robot stands still
    assert np.max(np.abs(log["v"][(log["t"] > 6.2) & (log["t"] < 7.0)])) < 0.02
    # no command jump beyond what the reference itself asks for (ω_d steps at the corners)
    assert np.max(np.abs(np.diff(v_cmd))) < 0.1
    assert np.max(np.abs(np.diff(w_cmd) - np.diff(log["omega_d"]))) < 1.0
    switches = np.nonzero(np.diff(log["mode"]) != 0)[0]
    assert switches.size >= 2
    for k in switches:
        # posture ↔ BS differ by the feed-forward v_d cos ε3, below v_min = 0.05 m/s at the switch
        assert abs(w_cmd[k + 1] - w_cmd[k]) < 0.3 and abs(v_cmd[k + 1] - v_cmd[k]) < 0.08
    err = np.hypot(log["x"] - log["x_d"], log["y"] - log["y_d"])
    assert np.max(err[log["t"] > 9.0]) < 0.1  # back on track (corner transients at 2 m/s included)


def _call(fn, gains, meas, ref, mem=None, dt=0.01):
    out = np.zeros(4)
    mem = np.zeros(4) if mem is None else mem
    fn(np.asarray(meas, float), np.asarray(ref, float), gains, mem, dt, out)
    return out, mem


def test_d_min_switch_has_hysteresis():
    g = BacksteppingUGVParams(turn_in_place=False).to_array()
    mem = np.zeros(4)
    ref = [0.0, 0.0, 0.0, 1.0, 0.0]
    # reference 1 m behind a robot on its axis: ε1 = −1, D = 1 − ρ'(0) = 1 − a k < D_min
    out, mem = _call(backstepping_control, g, [1.0, 0.0, 0.0, 0.0], ref, mem)
    assert out[2] == MODE_KANAYAMA
    # D = 0.35: inside the hysteresis band, stays in Kanayama
    e1 = -(1.0 - 0.35) / 1.8
    out, mem = _call(backstepping_control, g, [-e1, 0.0, 0.0, 0.0], ref, mem)
    assert out[2] == MODE_KANAYAMA
    # D = 0.45 > D_min + 0.1: back to BS
    e1 = -(1.0 - 0.45) / 1.8
    out, mem = _call(backstepping_control, g, [-e1, 0.0, 0.0, 0.0], ref, mem)
    assert out[2] == MODE_BS
    # D = 0.35 again from BS: stays in BS (above D_min)
    e1 = -(1.0 - 0.35) / 1.8
    out, mem = _call(backstepping_control, g, [-e1, 0.0, 0.0, 0.0], ref, mem)
    assert out[2] == MODE_BS


def test_posture_mode_and_output_saturation():
    g = BacksteppingUGVParams(v_max_mps=1.0, omega_max_radps=2.0).to_array()
    out, _ = _call(backstepping_control, g, [0.0, 0.0, 0.0, 0.0], [0.3, 0.2, 0.4, 0.0, 0.0])
    assert out[2] == MODE_POSTURE
    assert out[0] == pytest.approx(2.0 * 0.3) and out[1] == pytest.approx(2.0 * math.sin(0.4))
    # a large command is scaled by one factor, curvature kept
    raw, _ = _call(backstepping_control, BacksteppingUGVParams().to_array(), [0.0, 0.0, 0.0, 0.0],
                   [2.0, 0.5, 0.3, 3.0, 1.0])
    sat, _ = _call(backstepping_control, g, [0.0, 0.0, 0.0, 0.0], [2.0, 0.5, 0.3, 3.0, 1.0])
    assert abs(sat[0]) <= 1.0 + 1e-12 and abs(sat[1]) <= 2.0 + 1e-12
    assert sat[1] / sat[0] == pytest.approx(raw[1] / raw[0])


def test_kanayama_law_values():
    g = KanayamaParams().to_array()
    out, _ = _call(kanayama_control, g, [0.0, 0.0, 0.0, 0.0], [0.1, -0.2, 0.3, 1.5, 0.5])
    assert out[0] == pytest.approx(1.5 * math.cos(0.3) + 2.0 * 0.1)
    assert out[1] == pytest.approx(0.5 + 1.5 * 4.0 * -0.2 + 1.5 * 4.0 * math.sin(0.3))
    assert out[3] == pytest.approx(0.5 * (0.01 + 0.04) + (1 - math.cos(0.3)) / 4.0)


def test_pid_law_and_conditional_integration():
    p = PIDUGVParams()
    g = p.to_array()
    mem = np.zeros(4)
    # robot heading North at the origin, reference 0.2 m ahead and 0.1 m to the right (East)
    out, mem = _call(pid_control, g, [0.0, 0.0, 0.0, 0.3], [0.2, 0.1, 0.1, 1.0, 0.2], mem, dt=0.01)
    e_psi = 0.1 + math.atan(1.5 * 0.1)
    assert out[0] == pytest.approx(1.0 + 1.5 * 0.2)
    assert out[1] == pytest.approx(0.2 + 4.0 * e_psi - 0.1 * (0.3 - 0.2))
    assert mem[PID_MEMORY.i_v] == pytest.approx(0.3 * 0.2 * 0.01) and mem[PID_MEMORY.i_psi] == pytest.approx(0.2 * e_psi * 0.01)
    # saturated output pushing further: integrators frozen
    mem2 = np.zeros(4)
    _call(pid_control, PIDUGVParams(v_max_mps=0.5).to_array(), [0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.0, 0.0], mem2)
    assert mem2[PID_MEMORY.i_v] == 0.0
    # clamp
    mem3 = np.array([0.99, 0.0, 0.0, 0.0])
    for _ in range(100):
        _call(pid_control, g, [0.0, 0.0, 0.0, 0.0], [0.5, 0.0, 0.0, 0.0, 0.0], mem3, dt=1.0)
    assert mem3[PID_MEMORY.i_v] == pytest.approx(p.i_lim)


def test_gain_validation():
    with pytest.raises(UserError, match="controller.bs.a"):
        BacksteppingUGVParams(a=1.2)
    with pytest.raises(UserError, match="controller.kanayama.k_y"):
        KanayamaParams(k_y=-1.0)
    with pytest.raises(UserError, match="controller.pid.k_iv"):
        PIDUGVParams(k_iv=-0.1)

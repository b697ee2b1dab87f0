"""The ground robot's onboard GNC outside the simulator (issue 11, item 5): replaying the samples a
GroundRobotSim fed its onboard step through GroundOnboard gives the same commands and estimates, bit for bit
(the same compiled step on the same inputs)."""

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.guidance.ground_reference import GroundReference, SpeedProfile, rounded_square
from swarmgnc.onboard.ground import GroundOnboard
from swarmgnc.onboard.ground_sources import SAMPLES
from swarmgnc.sim.ground_loop import GroundRobotSim
from swarmgnc.vehicles.ground_robot import indoor_diffdrive

PHYSICS_HZ = 1000.0
CONTROL_HZ = 100.0
DT = 1.0 / PHYSICS_HZ  # the simulator's clock is k * dt (k / rate rounds differently)


def _split(row, source):
    out, at = {}, 0
    for name, size in SAMPLES[source]:
        out[name] = row[at:at + size]
        at += size
    return out


@pytest.mark.parametrize("source, controller, duration", [("mocap", "bs", 3.0), ("mocap", "pid", 3.0),
                                                          ("estimated", "bs", 8.0), ("estimated", "kanayama", 8.0),
                                                          ("truth", "kanayama", 2.0)])
def test_onboard_replays_the_simulators_samples_bit_for_bit(source, controller, duration):
    robot = indoor_diffdrive(slip_fraction=0.03, slip_sigma=0.02)
    ref = GroundReference(rounded_square(4.0, 0.5), SpeedProfile(1.5, ramp_s=1.0))
    sim = GroundRobotSim(robot, controller, ref, state_source=source, seed=4, physics_hz=PHYSICS_HZ,
                         control_hz=CONTROL_HZ, log_hz=CONTROL_HZ)
    log = sim.run(duration, record_samples=True)
    samples = log["samples"]
    refs = np.column_stack([log[c] for c in ("x_d", "y_d", "psi_d", "v_d", "omega_d")])

    onboard = GroundOnboard(robot, controller, source, physics_hz=PHYSICS_HZ, control_hz=CONTROL_HZ,
                            pose0=sim.pose0)
    commands, estimates = [], []
    j = 0
    for k in range(samples.shape[0]):
        tick = onboard.next_is_tick
        command, estimate = onboard.step(k * DT, _split(samples[k], source), refs[j] if tick else None)
        if tick:
            commands.append(command)
            estimates.append(estimate)
            j += 1
    commands, estimates = np.array(commands), np.array(estimates)

    assert j == len(log["t"])
    for col, name in enumerate(("v_cmd", "omega_cmd", "mode", "lyapunov")):
        np.testing.assert_array_equal(commands[:, col], log[name], err_msg=name)
    for col, name in enumerate(("x_est", "y_est", "psi_est", "omega_est", "v_est", "degraded")):
        np.testing.assert_array_equal(estimates[:, col], log[name], err_msg=name)
    if source == "estimated":
        np.testing.assert_array_equal(onboard.navigation_output, sim.nav_arrays[3])
    # a real drive, not two idle loops agreeing: the controller ran and the robot followed the square
    driving = log["mode"] >= 0
    assert driving[-100:].all()
    assert np.max(log["v"]) > 1.0
    # it tracks the reference with the pose it believes (the estimated source's GNSS-aided estimate is off by
    # up to a metre: the truth then too)
    assert np.max(np.hypot(log["x_est"] - log["x_d"], log["y_est"] - log["y_d"])[-50:]) < 0.5
    assert np.max(np.hypot(log["x_est"] - log["x"], log["y_est"] - log["y"])[-50:]) < 1.5

def test_onboard_checks_its_inputs():
    onboard = GroundOnboard("indoor_diffdrive", "bs", "mocap")
    with pytest.raises(UserError, match="missing"):
        onboard.step(0.0, {"imu": np.zeros(8)}, np.zeros(5))
    with pytest.raises(UserError, match="8 values"):
        onboard.step(0.0, {"mocap": np.zeros(3)}, np.zeros(5))
    with pytest.raises(UserError, match="reference"):
        onboard.step(0.0, {"mocap": np.zeros(8)}, None)
    with pytest.raises(UserError, match="state_source"):
        GroundOnboard("indoor_diffdrive", "bs", "gps")


def test_onboard_stands_still_until_a_mocap_sample_arrives():
    onboard = GroundOnboard("indoor_diffdrive", "bs", "mocap", control_hz=1000.0)
    none_yet = np.zeros(8)
    none_yet[0] = -1.0  # no sample delivered
    command, estimate = onboard.step(0.0, none_yet, np.array([1.0, 0.0, 0.0, 0.5, 0.0]))
    assert command[0] == 0.0 and command[2] == -1 and estimate[-1] == 0.0
    sample = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # at the origin facing North
    command, estimate = onboard.step(0.001, sample, np.array([1.0, 0.0, 0.0, 0.5, 0.0]))
    assert command[0] > 0.5 and estimate[-1] == 1.0  # drives toward the reference 1 m ahead

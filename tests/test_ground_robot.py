"""Ground-robot plants (MATH_SPEC §2): NED kinematics, curvature-keeping saturation, lag, slip, car model."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.vehicles.ground_robot import (
    PLANT,
    STATE,
    GroundRobot,
    GroundRobotParams,
    indoor_diffdrive,
    outdoor_car,
    preset,
    saturate_command,
)

IDEAL = dict(wheel_lag_s=0.0, accel_max_mps2=1e6)


def test_left_wheel_faster_turns_clockwise_toward_east():
    robot = GroundRobot(indoor_diffdrive(**IDEAL))
    p = robot.params
    # wheel speeds from the NED inverse: ω_R = (v − ω d/2)/r, ω_L = (v + ω d/2)/r with ω > 0
    robot.step(1.0, 0.5, 0.001, 1)
    assert robot.state[STATE.act2] > robot.state[STATE.act1]  # left faster
    assert robot.state[STATE.act1] == pytest.approx((1.0 - 0.5 * p.track_m / 2) / p.wheel_radius_m)
    robot.step(1.0, 0.5, 0.001, 999)
    assert robot.state[STATE.psi] > 0 and robot.state[STATE.y] > 0  # heading and position swing East


def test_exact_arc_integration_closes_a_circle():
    robot = GroundRobot(indoor_diffdrive(**IDEAL))
    w = 1.0
    period = 2 * math.pi / w
    n = int(round(period / 0.001))
    robot.step(1.0, w, period / n, n)
    assert math.hypot(robot.state[STATE.x], robot.state[STATE.y]) < 1e-9
    # halfway the robot is 2R due East of the start (turning right from North)
    robot2 = GroundRobot(indoor_diffdrive(**IDEAL))
    robot2.step(1.0, w, period / n, n // 2)
    assert robot2.state[STATE.y] == pytest.approx(2.0, abs=1e-6)


def test_saturation_keeps_curvature_and_every_limit():
    params = indoor_diffdrive()
    arr = params.to_array()
    out = np.zeros(2)
    for v, w in [(8.0, 3.0), (4.0, 20.0), (-6.0, 9.0), (4.5, 11.0)]:
        scale = saturate_command(v, w, arr, out)
        assert scale <= 1.0
        assert out[1] / out[0] == pytest.approx(w / v)
        assert abs(out[0]) <= params.v_max_mps + 1e-12 and abs(out[1]) <= params.omega_max_radps + 1e-12
        r, half = params.wheel_radius_m, params.track_m / 2
        wheels = np.abs([(out[0] - out[1] * half) / r, (out[0] + out[1] * half) / r])
        assert wheels.max() <= params.wheel_speed_max_radps + 1e-9
    # a feasible command passes untouched
    assert saturate_command(1.0, 1.0, arr, out) == 1.0 and out[0] == 1.0 and out[1] == 1.0


def test_wheel_lag_is_first_order_with_time_constant():
    robot = GroundRobot(indoor_diffdrive(wheel_lag_s=0.05, accel_max_mps2=1e6))
    robot.step(1.0, 0.0, 0.0005, 100)  # one time constant
    assert robot.state[STATE.v] == pytest.approx(1.0 - math.exp(-1.0), abs=2e-3)


def test_acceleration_limit():
    robot = GroundRobot(indoor_diffdrive(wheel_lag_s=0.0, accel_max_mps2=2.0))
    robot.step(4.0, 0.0, 0.001, 500)
    assert robot.state[STATE.v] == pytest.approx(1.0, abs=1e-9)  # 2 m/s² for 0.5 s


def test_slip_loses_its_fraction_and_noise_is_seeded():
    base = GroundRobot(indoor_diffdrive(**IDEAL))
    slip = GroundRobot(indoor_diffdrive(slip_fraction=0.1, **IDEAL))
    base.step(2.0, 0.0, 0.001, 1000)
    slip.step(2.0, 0.0, 0.001, 1000)
    assert slip.state[STATE.x] == pytest.approx(0.9 * base.state[STATE.x], rel=1e-9)
    noisy = [GroundRobot(indoor_diffdrive(slip_fraction=0.05, slip_sigma=0.03, **IDEAL), seed=s) for s in (1, 1, 2)]
    for r in noisy:
        r.step(2.0, 0.0, 0.001, 2000)
    assert noisy[0].state[STATE.x] == noisy[1].state[STATE.x]
    assert noisy[0].state[STATE.x] != noisy[2].state[STATE.x]
    assert 0.8 * 4.0 < noisy[0].state[STATE.x] < 4.0
    assert abs(noisy[0].state[STATE.y]) > 1e-6  # unequal wheel slip makes the robot veer


def test_car_steering_from_yaw_rate_and_its_limit():
    car = GroundRobot(outdoor_car(wheel_lag_s=0.0, steer_lag_s=0.0, accel_max_mps2=1e6, steer_rate_max_degps=1e6))
    L = car.params.wheelbase_m
    car.step(2.0, 0.5, 0.001, 10)
    assert car.state[STATE.act2] == pytest.approx(math.atan(0.5 * L / 2.0))
    assert car.state[STATE.w] == pytest.approx(0.5)
    # a yaw rate beyond the steering limit gives the minimum turn radius
    car.step(2.0, 2.9, 0.001, 10)
    assert car.state[STATE.act2] == pytest.approx(math.radians(car.params.steer_max_deg))
    assert car.state[STATE.v] / car.state[STATE.w] == pytest.approx(car.params.min_turn_radius_m())
    # at a standstill the car cannot turn
    still = GroundRobot(outdoor_car())
    still.step(0.0, 1.0, 0.001, 1000)
    assert still.state[STATE.psi] == 0.0 and still.state[STATE.x] == 0.0


def test_presets_reach_paper_speeds():
    indoor = preset("indoor_diffdrive")
    car = preset("outdoor_car")
    assert indoor.v_max_mps >= 4.0 and car.v_max_mps >= 5.0
    out = np.zeros(2)
    # 4 m/s on a 0.5 m corner (ω = 8 rad/s) is feasible for the indoor robot
    assert saturate_command(4.0, 8.0, indoor.to_array(), out) == 1.0
    assert car.kind == "car" and car.min_turn_radius_m() < 2.0


def test_validation_names_the_field():
    with pytest.raises(UserError, match="ground_robot.track_m"):
        GroundRobotParams(track_m=0.0)
    with pytest.raises(UserError, match="ground_robot.kind"):
        GroundRobotParams(kind="tank")
    with pytest.raises(UserError, match="slip_fraction"):
        indoor_diffdrive(slip_fraction=0.95)
    with pytest.raises(UserError, match="preset"):
        preset("hovercraft")

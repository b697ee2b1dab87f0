"""Ground-robot odometry (MATH_SPEC §9, Eq. 24) and its fusion with IMU heading and GNSS."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.navigation.odometry import (
    OdometryFusion,
    OdometryFusionParams,
    WheelParams,
    odometry_step,
    odometry_step_3d,
    wheel_increments,
)


def test_wheel_increments_ned_sign():
    p = WheelParams(radius=0.1, track=0.5, ticks_per_rev=1000, gear=2.0).to_array()
    ds, dpsi = wheel_increments(2000.0, 2000.0, p)  # one wheel revolution each
    assert ds == pytest.approx(2 * math.pi * 0.1) and dpsi == 0.0
    # left wheel faster: in NED (z down) the robot turns right, i.e. positive heading change
    _, dpsi = wheel_increments(0.0, 2000.0, p)
    assert dpsi == pytest.approx(2 * math.pi * 0.1 / 0.5)


@pytest.mark.parametrize("exact", [False, True])
def test_circle_closes(exact):
    # a full circle of radius 2 m in 200 steps: the midpoint rule is second-order, the arc exact
    pose = np.zeros(3)
    n = 200
    R = 2.0
    for _ in range(n):
        odometry_step(pose, 2 * math.pi * R / n, 2 * math.pi / n, exact)
    tol = 1e-9 if exact else 2e-3
    assert abs(pose[0]) < tol and abs(pose[1]) < tol
    # a quarter turn ends at (R, R) (heading 0 = north, turning towards east)
    pose = np.zeros(3)
    for _ in range(n // 4):
        odometry_step(pose, 2 * math.pi * R / n, 2 * math.pi / n, exact)
    assert pose[0] == pytest.approx(R, abs=10 * tol) and pose[1] == pytest.approx(R, abs=10 * tol)


def test_terrain_odometry_climbs():
    pose = np.zeros(4)
    odometry_step_3d(pose, 1.0, 0.0, math.radians(30.0))
    assert pose[0] == pytest.approx(math.cos(math.radians(30))) and pose[2] == pytest.approx(-0.5)


def _drive(scale_true=1.05, heading_err=math.radians(20.0), gnss_noise=0.3, dropout=None, seed=0, k_s=0.0):
    """A 1 m/s lawn-mower drive: wheel odometry reads 1/scale_true of the true distance; the IMU heading
    increments are exact but the initial heading is 20° off. GNSS 5 Hz."""
    rng = np.random.default_rng(seed)
    dt = 0.02
    f = OdometryFusion(OdometryFusionParams(t_gnss=0.2, k_p=0.5, k_s=k_s), psi0=heading_err)
    pose = np.zeros(3)
    errs = []
    t = 0.0
    for k in range(int(240 / dt)):
        t = k * dt
        # 40 m legs with U-turns of radius 3 m
        leg = int(t // 50.0)
        phase = t - 50.0 * leg
        w = 0.0 if phase < 40.0 else (math.pi / (10.0 / 1.0)) * (1 if leg % 2 == 0 else -1) * 1.0
        ds_true = 1.0 * dt
        dpsi = w * dt
        odometry_step(pose, ds_true, dpsi, True)
        f.predict(ds_true / scale_true, dpsi, dt)
        if k % 10 == 0 and not (dropout and dropout[0] <= t < dropout[1]):
            f.gnss(pose[:2] + rng.normal(0, gnss_noise, 2))
        errs.append((t, math.hypot(*(f.pose[:2] - pose[:2])), abs(math.remainder(f.pose[2] - pose[2], 2 * math.pi))))
    return np.array(errs), f


def test_fusion_tracks_and_fixes_heading():
    e, f = _drive()
    late = e[:, 0] > 60
    assert e[late, 1].mean() < 0.3
    assert np.degrees(e[late, 2]).max() < 3.0  # initial 20° heading error removed by track matching


def test_scale_estimate():
    _, f = _drive(k_s=0.05, seed=3)
    assert f.scale == pytest.approx(1.05, abs=0.02)


def test_dropout_dead_reckoning_and_recovery():
    e, f = _drive(dropout=(100.0, 130.0))
    during = (e[:, 0] >= 100) & (e[:, 0] < 130)
    after = e[:, 0] > 150
    # 30 m without GNSS, the 5 % scale error unestimated: drift of about 5 % of the distance
    assert 0.5 < e[during, 1].max() < 3.0
    assert e[after, 1].mean() < 0.3


def test_params_validation():
    with pytest.raises(UserError, match="k_p"):
        OdometryFusionParams(k_p=10.0, t_gnss=0.2)
    with pytest.raises(UserError, match="radius"):
        WheelParams(radius=0.0)

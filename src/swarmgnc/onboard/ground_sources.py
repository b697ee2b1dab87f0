"""A ground robot's state sources as parts (``core.parts``): what the onboard computer makes of its sensor
samples — the pose the controller uses.

Each source is a named tuple of its own class; ``source_update(src, t, tick, samples)`` feeds it one instant's
samples (a tuple of arrays, below) and, on a controller tick, writes ``src.pose`` and returns whether the
controller may use it (False: the robot stands still). Frames and units: world NED (m), heading ψ from North
toward East (rad), body FRD, yaw rate about +z down (rad/s), quaternions Hamilton scalar-first body→world.

Samples per source (one tuple per instant, the arrays in this order; ``SAMPLES`` names them):

- ``truth``: one ``TRUTH_SAMPLE`` ``[t, x, y, ψ, ω]`` (the plant's pose at time t s). Read on ticks.
- ``mocap``: one ``MOCAP_SAMPLE`` ``[t, p_n, p_e, p_d, q_w, q_x, q_y, q_z]``: the newest delivered motion-capture
  pose (t: its capture time s, −1 while none has arrived). Read on ticks; the heading is the quaternion's yaw,
  the yaw rate successive headings differenced and low-passed at 15 Hz.
- ``estimated``: the sensor records of ``swarmgnc.sensors`` (field ``new`` = 1.0 on the instant a sample is
  taken, else 0.0; ``t`` its time stamp s): ``imu.OUT`` [new, t, gyro FRD rad/s (3), accel FRD m/s² (3)],
  ``magnetometer.OUT`` [new, t, field FRD T (3)], GNSS (``gnss.OUT``, 11: new, t_meas, fix type,
  NED position m (3), NED velocity m/s (3), satellites, HDOP), ``encoders.OUT`` [new, t, cumulative ticks R, L,
  Δticks R, L, Δwheel angle R, L rad, Δt s]. Fed every instant to the navigation of
  ``navigation.ground_nav`` (attitude filter, odometry fusion with GNSS, readiness).

``POSE`` (every source's output): x, y (m), ψ (rad), ω (rad/s), v (m/s, NaN where the source has none),
degraded (0/1), valid (1 when the controller had a pose on the last tick).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from swarmgnc.control.ugv_kanayama import MEAS
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import WXYZ, XYZ, Layout
from swarmgnc.core.parts import implements, part_function
from swarmgnc.core.rotations import wrap_angle
from swarmgnc.navigation.attitude import yaw_of_quat
from swarmgnc.navigation.ground_nav import GE, GROUND_EST_PARAMS, ground_nav_update, nav_idle
from swarmgnc.navigation.quad_nav import EST
from swarmgnc.sensors import encoders as enc
from swarmgnc.sensors import gnss
from swarmgnc.sensors import imu
from swarmgnc.sensors import magnetometer as mag
from swarmgnc.navigation import estimated_source as es

# the controller reads a pose as its measurement: the first four fields are MEAS's
POSE = Layout("ground_pose", x=1, y=1, psi=1, w=1, v=1, degraded=1, valid=1)
assert (POSE.x, POSE.y, POSE.psi, POSE.w) == (MEAS.x, MEAS.y, MEAS.psi, MEAS.w)

TRUTH_SAMPLE = Layout("ground_truth_sample", t=1, x=1, y=1, psi=1, w=1)
MOCAP_SAMPLE = Layout("ground_mocap_sample", t=1, p=XYZ, q=WXYZ)
SAMPLES = {  # source -> ((sample name, length), ...) in the order of the samples tuple
    "truth": (("truth", TRUTH_SAMPLE.size),),
    "mocap": (("mocap", MOCAP_SAMPLE.size),),
    "estimated": (("imu", imu.OUT.size), ("magnetometer", mag.OUT.size), ("gnss", gnss.OUT.size),
                  ("encoders", enc.OUT.size)),
}

# the mocap source's filter memory
MOCAP_FILTER = Layout("ground_mocap_filter", have=1, psi=1, t=1, w=1, qw=WXYZ)  # qw: the last quaternion seen
_YAW_RATE_CUTOFF_HZ = 15.0  # low-pass on the differenced mocap heading

TruthSource = namedtuple("TruthSource", "pose")
MocapSource = namedtuple("MocapSource", "filt pose")
# prm, st: the ground navigation's arrays (``navigation.estimated_source.GroundNavigation``: the sensors' regions
# first, the navigation's from GP.nav / GS.nav on; onboard only the navigation's is used); out (EST.size,)
EstimatedSource = namedtuple("EstimatedSource", "prm st out pose")


def new_pose() -> np.ndarray:
    pose = np.zeros(POSE.size)
    pose[POSE.v] = np.nan
    return pose


def make_source(state_source: str, robot, physics_hz: float, navigation=None, pose0=(0.0, 0.0, 0.0),
                hold_until_nav_ready: bool = False):
    """The part of ``state_source`` for a robot (``GroundRobotParams``) stepped at ``physics_hz``; with the
    ``estimated`` source also its ``GroundNavigation`` (else None; the simulator adds its sensors' regions,
    ``sim.estimated_state.add_ground_sensors``). ``pose0``: where the robot was placed."""
    if state_source == "truth":
        return TruthSource(new_pose()), None
    if state_source == "mocap":
        return MocapSource(np.zeros(MOCAP_FILTER.size), new_pose()), None
    if state_source != "estimated":
        raise UserError(f"state_source: must be one of {sorted(SAMPLES)}, got {state_source!r}")
    cfg = navigation or es.GroundEstimatorConfig(wheel_radius_m=robot.wheel_radius_m, track_m=robot.track_m)
    nav = es.GroundNavigation(cfg, physics_hz, initial_pose=pose0)
    nav.prm[es.GP.nav_est + GROUND_EST_PARAMS.hold_until_ready] = 1.0 if hold_until_nav_ready else 0.0
    return EstimatedSource(nav.prm, nav.st, nav.out, new_pose()), nav


@part_function
def source_update(src, t, tick, samples):
    """Feed the samples of instant ``t`` (s); on a controller tick (``tick``) write ``src.pose`` and return
    whether the controller may use it."""


@implements(source_update, TruthSource)
def _truth_update(src, t, tick, samples):
    if tick:
        s = samples[0]
        pose = src.pose
        pose[POSE.x] = s[TRUTH_SAMPLE.x]
        pose[POSE.y] = s[TRUTH_SAMPLE.y]
        pose[POSE.psi] = s[TRUTH_SAMPLE.psi]
        pose[POSE.w] = s[TRUTH_SAMPLE.w]
        pose[POSE.valid] = 1.0
    return True


@njit
def mocap_filter(t, sample, filt, pose):
    """The pose from the newest delivered mocap sample; the yaw rate from successive samples. False before any."""
    if sample[MOCAP_SAMPLE.t] < 0.0:
        return False
    q4 = sample[MOCAP_SAMPLE.q:MOCAP_SAMPLE.q + 4]
    new = filt[MOCAP_FILTER.have] == 0.0
    for i in range(4):
        if q4[i] != filt[MOCAP_FILTER.qw + i]:
            new = True
    if new:
        psi = yaw_of_quat(q4)
        if filt[MOCAP_FILTER.have] != 0.0 and t > filt[MOCAP_FILTER.t]:
            rate = wrap_angle(psi - filt[MOCAP_FILTER.psi]) / (t - filt[MOCAP_FILTER.t])
            alpha = 1.0 - math.exp(-2.0 * math.pi * _YAW_RATE_CUTOFF_HZ * (t - filt[MOCAP_FILTER.t]))
            filt[MOCAP_FILTER.w] += alpha * (rate - filt[MOCAP_FILTER.w])
        filt[MOCAP_FILTER.have] = 1.0
        filt[MOCAP_FILTER.psi] = psi
        filt[MOCAP_FILTER.t] = t
        for i in range(4):
            filt[MOCAP_FILTER.qw + i] = q4[i]
    pose[POSE.x] = sample[MOCAP_SAMPLE.p]
    pose[POSE.y] = sample[MOCAP_SAMPLE.p + 1]
    pose[POSE.psi] = filt[MOCAP_FILTER.psi]
    pose[POSE.w] = filt[MOCAP_FILTER.w]
    return True


@implements(source_update, MocapSource)
def _mocap_update(src, t, tick, samples):
    if not tick:
        return False
    have = mocap_filter(t, samples[0], src.filt, src.pose)
    src.pose[POSE.valid] = 1.0 if have else 0.0
    return have


_GP_HOLD = es.GP.nav_est + GROUND_EST_PARAMS.hold_until_ready


@implements(source_update, EstimatedSource)
def _estimated_update(src, t, tick, samples):
    out = src.out
    if not nav_idle(samples[0], samples[1], samples[2], samples[3], out):
        ground_nav_update(t, samples[0], samples[1], samples[2], samples[3], src.prm[es.GP.nav:es.GP.size],
                          src.st[es.GS.nav:es.GS.size], out)
    else:  # most physics steps: no sample is new, the estimate only ages (ground_nav_update's own short path)
        out[EST.t_since_fix] = t - src.st[es.GS.nav_est + GE.t_fix]
    if not tick:
        return False
    have = out[EST.valid] != 0.0
    if src.prm[_GP_HOLD] != 0.0:
        # in a mission: still until navigation is ready (creeping on a fresh, noisy fix drove loops)
        have = out[EST.nav_ready] != 0.0
    pose = src.pose
    pose[POSE.x] = out[EST.p]
    pose[POSE.y] = out[EST.p + 1]
    pose[POSE.psi] = out[EST.psi]
    pose[POSE.w] = out[EST.w + 2]
    pose[POSE.v] = out[EST.speed]
    pose[POSE.degraded] = out[EST.degraded]
    pose[POSE.valid] = 1.0 if have else 0.0
    return have

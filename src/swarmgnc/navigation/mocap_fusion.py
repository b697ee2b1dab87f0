"""Motion-capture fusion: the ``mocap`` state source's position/velocity filter, fed with samples.

A small complementary filter (the position-only variant of MATH_SPEC §8.2, triple pole at −ω_c): p̂, v̂ are
predicted every physics step with the accelerometer sample rotated by the attitude of the last mocap sample
fused; each mocap sample, when it becomes visible (after its latency), corrects them against the estimate
back-propagated to the sample's time stamp. The attitude is the newest sample's; the body rates are the gyro
sample. The simulator (``sim.quad_loop``) draws the samples from the plant and calls these kernels.

State ``src`` (``SOURCE.size``); a mocap sample is a row ``(stamp, p (3), q (4))`` (``sensors.mocap``).

As the quadrotor's ``mocap`` state source part (``MocapSource``, core.parts), the filter reads its inputs from a
sample array laid out by ``MOCAP_SAMPLES`` (what ``onboard.QuadOnboard`` takes as ``samples``).
"""

from __future__ import annotations

from collections import namedtuple

import numba

from swarmgnc.core.jit import njit
from swarmgnc.core.layout import XYZ, Layout
from swarmgnc.core.parts import implements
from swarmgnc.core.quad_steps import (
    estimate_into, pose_into, source_begin, source_estimate, source_holds, source_log, source_measure, source_update)
from swarmgnc.core.rotations import quat_to_rot_into, rot_apply_into
from swarmgnc.sensors.imu import GRAVITY
from swarmgnc.sensors.mocap import SAMPLE

SOURCE = Layout(
    "mocap_fusion_source",
    p=3,  # p̂ (3)
    v=3,  # v̂ (3)
    q=4,  # attitude from the last mocap sample (4)
    w=3,  # measured body rates (3), sampled at the control steps
    last=1,  # time stamp of the last mocap sample fused
    valid=1,  # 1 once a sample has been fused
    f=3,  # measured specific force, body (3)
    seen=1,  # how many mocap samples were visible (old enough) at the last step (sensors.mocap_visible_count)
)


# a state source's parameters ("src_par" array), the mocap and the estimated sources'
SOURCE_PARAMS = Layout(
    "quad_loop_source_params",
    omega_c=1,  # complementary-filter bandwidth (rad/s)
    gyro_sigma=1,  # gyro white noise per sample (rad/s)
    acc_sigma=1,  # accelerometer white noise per sample (m/s²)
    align=1,  # estimated source: hold the rotor commands until this time (s), while navigation aligns
)

# the mocap source's sensor samples at one physics step (time t): what the filter reads
MOCAP_SAMPLES = Layout(
    "mocap_samples",
    accel=XYZ,  # accelerometer: specific force (m/s², body FRD), sampled every step
    gyro=XYZ,  # gyro: body rates (rad/s, body FRD) ...
    gyro_new=1,  # ... 1 when sampled at this step (the control steps)
    pose_new=1,  # 1 when a mocap pose became visible (after its latency) at this step ...
    pose=("t", "n", "e", "d", "qw", "qx", "qy", "qz"),  # ... that pose: its stamp (s), p (m, NED), q (body→NED)
    visible=1,  # how many poses have become visible so far
    prior=13,  # until a first pose: the state (p, v, q, ω as the plant's) the controller flies on
)


# inlined into the fast loop's body: it runs every physics step, and a call of its own costs the handling of
# its array arguments each time
@numba.njit(cache=True, nogil=True, inline="always")
def mocap_predict(src, R, dt, vec):
    """One physics step of prediction with the accelerometer sample ``src[SOURCE.f]`` rotated by ``R`` (3, 3), the
    attitude of the last sample fused; ``vec`` (3) is scratch. Nothing before the first sample."""
    if src[SOURCE.valid] != 0.0:
        rot_apply_into(R, (src[SOURCE.f], src[SOURCE.f + 1], src[SOURCE.f + 2]), vec)
        vec[2] += GRAVITY
        for i in range(3):
            src[SOURCE.p + i] += dt * src[SOURCE.v + i] + 0.5 * dt * dt * vec[i]
            src[SOURCE.v + i] += dt * vec[i]


@njit
def mocap_fuse(t, sample, src, omega_c, R):
    """Fuse a mocap ``sample`` (stamp, p (3), q (4)) that has just become visible at ``t``: the first one
    initialises p̂ (v̂ = 0), later ones correct p̂, v̂ against the estimate back-propagated to the sample's
    stamp (gains 3ω_c T, 3ω_c² T over the sample interval T); the attitude is the sample's, ``R`` its rotation."""
    stamp = sample[SAMPLE.t]
    if src[SOURCE.valid] == 0.0:
        for i in range(3):
            src[SOURCE.p + i] = sample[SAMPLE.p + i]
            src[SOURCE.v + i] = 0.0
        src[SOURCE.valid] = 1.0
    elif stamp > src[SOURCE.last]:
        tm = stamp - src[SOURCE.last]
        lag = t - stamp
        kp = min(3.0 * omega_c * tm, 1.0)
        kv = 3.0 * omega_c * omega_c * tm
        for i in range(3):
            innov = sample[SAMPLE.p + i] - (src[SOURCE.p + i] - lag * src[SOURCE.v + i])
            src[SOURCE.p + i] += kp * innov
            src[SOURCE.v + i] += kv * innov
    else:
        return
    for i in range(4):
        src[SOURCE.q + i] = sample[SAMPLE.q + i]
    src[SOURCE.last] = stamp
    quat_to_rot_into((src[SOURCE.q], src[SOURCE.q + 1], src[SOURCE.q + 2], src[SOURCE.q + 3]), R)


# ---- as the quadrotor's state source part (core.parts) ---------------------------------------------------
# ``src`` the filter state (SOURCE), ``params`` SOURCE_PARAMS, ``samples`` MOCAP_SAMPLES, ``rot`` (3, 3) the
# rotation of the attitude last fused, ``vec`` (3) scratch
MocapSource = namedtuple("MocapSource", "src params samples rot vec")


@implements(source_begin, MocapSource)
def _mocap_begin(source):
    src = source.src
    quat_to_rot_into((src[SOURCE.q], src[SOURCE.q + 1], src[SOURCE.q + 2], src[SOURCE.q + 3]), source.rot)


@implements(source_update, MocapSource)
def _mocap_update(source, t, dt, landed):
    src = source.src  # (one per statement: core.parts)
    smp = source.samples
    for i in range(3):
        src[SOURCE.f + i] = smp[MOCAP_SAMPLES.accel + i]
    if smp[MOCAP_SAMPLES.gyro_new] != 0.0:
        for i in range(3):
            src[SOURCE.w + i] = smp[MOCAP_SAMPLES.gyro + i]
    mocap_predict(src, source.rot, dt, source.vec)
    if smp[MOCAP_SAMPLES.pose_new] != 0.0:
        src[SOURCE.seen] = smp[MOCAP_SAMPLES.visible]
        mocap_fuse(t, smp[MOCAP_SAMPLES.pose:MOCAP_SAMPLES.pose + 8], src, source.params[SOURCE_PARAMS.omega_c],
                   source.rot)


@implements(source_holds, MocapSource)
def _mocap_holds(source, t):
    return False


@implements(source_measure, MocapSource)
def _mocap_measure(source, x):
    if source.src[SOURCE.valid] == 0.0:  # before a first pose: the prior
        for i in range(13):
            x[i] = source.samples[MOCAP_SAMPLES.prior + i]
    else:
        estimate_into(source.src, SOURCE.p, SOURCE.v, SOURCE.q, SOURCE.w, x[0:3], x[3:6], x[6:10], x[10:13])


@implements(source_log, MocapSource)
def _mocap_log(source, p, v, q):
    pose_into(source.src, SOURCE.p, SOURCE.v, SOURCE.q, p, v, q)
    return 0.0


@implements(source_estimate, MocapSource)
def _mocap_estimate(source, x, p, v, q, w):
    if source.src[SOURCE.valid] == 0.0:
        estimate_into(x, 0, 3, 6, 10, p, v, q, w)
    else:
        estimate_into(source.src, SOURCE.p, SOURCE.v, SOURCE.q, SOURCE.w, p, v, q, w)

"""Motion-capture fusion: the ``mocap`` state source's position/velocity filter, fed with samples.

A small complementary filter (the position-only variant of MATH_SPEC §8.2, triple pole at −ω_c): p̂, v̂ are
predicted every physics step with the accelerometer sample rotated by the attitude of the last mocap sample
fused; each mocap sample, when it becomes visible (after its latency), corrects them against the estimate
back-propagated to the sample's time stamp. The attitude is the newest sample's; the body rates are the gyro
sample. The simulator (``sim.quad_loop``) draws the samples from the plant and calls these kernels.

State ``src`` (``SOURCE.size``), indices ``S_*``; a mocap sample is a row ``(stamp, p (3), q (4))`` (``sensors.mocap``).
"""

from __future__ import annotations

import numba

from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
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

"""Motion-capture fusion: the ``mocap`` state source's position/velocity filter, fed with samples.

A small complementary filter (the position-only variant of MATH_SPEC §8.2, triple pole at −ω_c): p̂, v̂ are
predicted every physics step with the accelerometer sample rotated by the attitude of the last mocap sample
fused; each mocap sample, when it becomes visible (after its latency), corrects them against the estimate
back-propagated to the sample's time stamp. The attitude is the newest sample's; the body rates are the gyro
sample. The simulator (``sim.quad_loop``) draws the samples from the plant and calls these kernels.

State ``src`` (``SRC_SIZE``), indices ``S_*``; a mocap sample is a row ``(stamp, p (3), q (4))`` (``sensors.mocap``).
"""

from __future__ import annotations

import numba

from swarmgnc.core.jit import njit
from swarmgnc.core.rotations import quat_to_rot_into, rot_apply_into
from swarmgnc.sensors.imu import GRAVITY

S_P = 0  # p̂ (3)
S_V = 3  # v̂ (3)
S_Q = 6  # attitude from the last mocap sample (4)
S_W = 10  # measured body rates (3), sampled at the control steps
S_LAST = 13  # time stamp of the last mocap sample fused
S_VALID = 14  # 1 once a sample has been fused
S_F = 15  # measured specific force, body (3)
S_SEEN = 18  # how many mocap samples were visible (old enough) at the last step (sensors.mocap_visible_count)
SRC_SIZE = 19


# inlined into the fast loop's body: it runs every physics step, and a call of its own costs the handling of
# its array arguments each time
@numba.njit(cache=True, nogil=True, inline="always")
def mocap_predict(src, R, dt, vec):
    """One physics step of prediction with the accelerometer sample ``src[S_F]`` rotated by ``R`` (3, 3), the
    attitude of the last sample fused; ``vec`` (3) is scratch. Nothing before the first sample."""
    if src[S_VALID] != 0.0:
        rot_apply_into(R, (src[S_F], src[S_F + 1], src[S_F + 2]), vec)
        vec[2] += GRAVITY
        for i in range(3):
            src[S_P + i] += dt * src[S_V + i] + 0.5 * dt * dt * vec[i]
            src[S_V + i] += dt * vec[i]


@njit
def mocap_fuse(t, sample, src, omega_c, R):
    """Fuse a mocap ``sample`` (stamp, p (3), q (4)) that has just become visible at ``t``: the first one
    initialises p̂ (v̂ = 0), later ones correct p̂, v̂ against the estimate back-propagated to the sample's
    stamp (gains 3ω_c T, 3ω_c² T over the sample interval T); the attitude is the sample's, ``R`` its rotation."""
    stamp = sample[0]
    if src[S_VALID] == 0.0:
        for i in range(3):
            src[S_P + i] = sample[1 + i]
            src[S_V + i] = 0.0
        src[S_VALID] = 1.0
    elif stamp > src[S_LAST]:
        tm = stamp - src[S_LAST]
        lag = t - stamp
        kp = min(3.0 * omega_c * tm, 1.0)
        kv = 3.0 * omega_c * omega_c * tm
        for i in range(3):
            innov = sample[1 + i] - (src[S_P + i] - lag * src[S_V + i])
            src[S_P + i] += kp * innov
            src[S_V + i] += kv * innov
    else:
        return
    for i in range(4):
        src[S_Q + i] = sample[4 + i]
    src[S_LAST] = stamp
    quat_to_rot_into((src[S_Q], src[S_Q + 1], src[S_Q + 2], src[S_Q + 3]), R)

"""A quadrotor's ground and arming status (the ``gnd`` array, ``GROUND``) and its rest pose on the ground.

The array is shared: the onboard step (``onboard.quadrotor``) reads armed and landed and writes the attitude
recovery's fields; the simulator's ground model (``sim.quad_loop``, SAFETY_SPEC §6) the rest. ``freeze_level``
is the LANDED latch's pose — level, heading kept, at rest — used by the ground model every step it holds and
wherever a drone is placed on the ground before it starts (``onboard.quad_setup``).
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.vehicles.quadrotor import GRAVITY

ON_GROUND_TOL = 0.05  # m: a drone built with its centre this close to the ground (or below) starts on it

# ground, arming and loss-of-control state of a quadrotor ("gnd" array, GROUND.size), SAFETY_SPEC §6: the
# onboard step reads armed and landed and writes recover and recoveries; the simulator's ground model the rest
GROUND = Layout(
    "quad_loop_ground",
    z=1,  # NED height of the flat ground (m)
    armed=1,  # 1 = armed (rotors follow the controller), 0 = rotor commands 0
    landed=1,  # 1 while the LANDED latch holds the pose
    crashed=1,  # 1 once crashed: disarmed, resting where it fell, never moves again
    crash_t=1,  # time of the crash (s; NaN = none)
    crash_vz=1,  # vertical speed at the impact (m/s, down positive)
    crash_vh=1,  # horizontal speed at the impact (m/s)
    crash_tilt=1,  # tilt at the impact (rad)
    cause=1,  # CAUSE_* code
    clamps=1,  # how many steps the last-resort clamp put the body back on the ground
    contact=1,  # 1 while a foot touched the ground at the last step
    recover=1,  # 1 while attitude recovery replaces the controller's output
    recoveries=1,  # how many times attitude recovery started
    tilt_since=1,  # time the true tilt passed 60° in the air (NaN = it is below)
    loc=1,  # 1 = loss of control (tilt > 60° for 0.3 s in the air), cleared when recovery ends
    loc_count=1,  # how many loss-of-control episodes
    rest_p=3,  # pose it rests in, crashed or latched landed: position (3) ...
    rest_q=4,  # ... and attitude (4)
    near=1,  # lowest centre z at which no foot can touch: GROUND.z − arm length (the one test per step)
)


def new_ground_state(ground_z: float = 0.0, armed: bool = True, landed: bool = False,
                     arm_length: float = 0.0) -> np.ndarray:
    g = np.zeros(GROUND.size)
    g[GROUND.z] = ground_z
    g[GROUND.armed] = 1.0 if armed else 0.0
    g[GROUND.landed] = 1.0 if landed else 0.0
    g[GROUND.contact] = 1.0 if landed else 0.0
    g[GROUND.crash_t] = np.nan
    g[GROUND.tilt_since] = np.nan
    g[GROUND.near] = ground_z - arm_length - 0.01  # (1 cm so that a foot exactly at arm's length is still tested)
    return g


@njit
def freeze_level(x, gnd, spec_force, entering):
    """The LANDED latch: on the ground, level, heading kept, at rest (rotor speeds untouched). ``entering``: the
    rest pose is taken from ``x`` (and kept in gnd, so that a long rest does not drift by rounding)."""
    if entering:
        qw, qx, qy, qz = x[6], x[7], x[8], x[9]
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        gnd[GROUND.rest_p] = x[0]
        gnd[GROUND.rest_p + 1] = x[1]
        gnd[GROUND.rest_p + 2] = gnd[GROUND.z]
        gnd[GROUND.rest_q] = math.cos(0.5 * yaw)
        gnd[GROUND.rest_q + 1] = 0.0
        gnd[GROUND.rest_q + 2] = 0.0
        gnd[GROUND.rest_q + 3] = math.sin(0.5 * yaw)
    hold_rest_pose(x, gnd)
    spec_force[0] = 0.0
    spec_force[1] = 0.0
    spec_force[2] = -GRAVITY


@njit
def hold_rest_pose(x, gnd):
    """The body at the rest pose kept in ``gnd`` (latched landed, or crashed), at rest (rotor speeds untouched)."""
    for i in range(3):
        x[i] = gnd[GROUND.rest_p + i]
        x[3 + i] = 0.0
        x[10 + i] = 0.0
    for i in range(4):
        x[6 + i] = gnd[GROUND.rest_q + i]

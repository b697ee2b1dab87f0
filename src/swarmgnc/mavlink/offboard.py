"""Offboard setpoints and PX4's offboard-loss failsafe (PROTOCOLS.md §5).

type_mask bits set = ignored: 1 X, 2 Y, 4 Z, 8 VX, 16 VY, 32 VZ, 64..256 AX..AZ, 512 FORCE, 1024 YAW,
2048 YAW_RATE. What PX4 does with them, in two steps:

- its MAVLink receiver (``mavlink_receiver.cpp``, ``handle_message_set_position_target_local_ned`` /
  ``_global_int``) takes frames LOCAL_NED (1) and BODY_NED (8: velocity and acceleration rotated by the
  vehicle's attitude, position ignored; a vector with any of its bits set is dropped whole there) for LOCAL_NED,
  the global frames 0/5, 3/6, 10/11 for GLOBAL_INT; every other bit masks its component (NaN). It refuses —
  no setpoint, no proof of life — another frame, an acceleration with FORCE, and a message with no position,
  velocity or acceleration component left (yaw alone). Bits above 2048 are read by nobody (PX4 ≤ 1.10 read
  0x1000 takeoff, 0x2000 land, 0x3000 loiter, 0x4000 idle; the receiver cited here no longer does);
- its position controller (``PositionControl::_inputValid``) flies a setpoint only if every axis has a
  position, a velocity or an acceleration, and x and y come in pairs for each of the three; otherwise it flies
  its failsafe setpoint (``MulticopterPositionControl::failsafe``: stop, velocity 0). Such a setpoint still
  keeps the stream alive: ``flyable`` tells the two apart.
"""
from __future__ import annotations

import math

import numpy as np

from swarmgnc.mavlink.mission import AMSL_FRAMES, GLOBAL_FRAMES
from swarmgnc.mavlink.vehicle import Setpoint

LOCAL_NED, BODY_NED = 1, 8
FORCE, YAW, YAW_RATE = 512, 1024, 2048


def _vec(values, mask: int, shift: int) -> np.ndarray | None:
    """The three components under mask bits (1, 2, 4) << shift; None when all are ignored, NaN where one is."""
    bits = [(mask >> (shift + k)) & 1 for k in range(3)]
    if all(bits):
        return None
    return np.array([math.nan if b else float(v) for b, v in zip(bits, values)])


def _yaw(msg, mask: int) -> tuple[float | None, float | None]:
    return (None if mask & YAW else float(msg.yaw)), (None if mask & YAW_RATE else float(msg.yaw_rate))


def body_to_world(q) -> np.ndarray:
    """The rotation matrix of a Hamilton scalar-first quaternion body (FRD) → world (NED)."""
    w, x, y, z = (float(c) for c in q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _accepted(sp: Setpoint, mask: int) -> Setpoint | None:
    """PX4's receiver: an acceleration with FORCE, or nothing but yaw, is refused."""
    if sp.acceleration is not None and mask & FORCE:
        return None
    if sp.position is None and sp.velocity is None and sp.acceleration is None:
        return None
    return sp


def from_local(msg, attitude) -> Setpoint | None:
    """A Setpoint from SET_POSITION_TARGET_LOCAL_NED (``attitude`` the vehicle's quaternion, for BODY_NED), or
    None when PX4 would refuse it."""
    mask = int(msg.type_mask)
    if msg.coordinate_frame not in (LOCAL_NED, BODY_NED):
        return None
    pos = _vec((msg.x, msg.y, msg.z), mask, 0)
    vel = _vec((msg.vx, msg.vy, msg.vz), mask, 3)
    acc = _vec((msg.afx, msg.afy, msg.afz), mask, 6)
    if msg.coordinate_frame == BODY_NED:
        rot = body_to_world(attitude)
        pos = None
        # PX4 drops a body vector with any component masked, and rotates the rest by the whole attitude
        vel = None if vel is None or np.isnan(vel).any() else rot @ vel
        acc = None if acc is None or np.isnan(acc).any() else rot @ acc
    return _accepted(Setpoint(pos, vel, acc, *_yaw(msg, mask)), mask)


def from_global(msg, to_ned, home_alt: float) -> Setpoint | None:
    """A Setpoint from SET_POSITION_TARGET_GLOBAL_INT; `to_ned(lat, lon, alt_amsl)` converts the position."""
    mask = int(msg.type_mask)
    if msg.coordinate_frame not in GLOBAL_FRAMES:
        return None
    pos = None
    if (mask & 7) == 0:   # PX4 takes a global position whole or not at all
        alt = float(msg.alt) if msg.coordinate_frame in AMSL_FRAMES else float(msg.alt) + home_alt
        pos = np.asarray(to_ned(msg.lat_int / 1e7, msg.lon_int / 1e7, alt), dtype=float)
    vel = _vec((msg.vx, msg.vy, msg.vz), mask, 3)
    acc = _vec((msg.afx, msg.afy, msg.afz), mask, 6)
    return _accepted(Setpoint(pos, vel, acc, *_yaw(msg, mask)), mask)


def _given(v) -> np.ndarray:
    return np.zeros(3, dtype=bool) if v is None else np.isfinite(v)


def flyable(sp: Setpoint) -> bool:
    """PX4's position controller flies it: every axis has a position, velocity or acceleration, and x and y
    come in pairs for each."""
    p, v, a = _given(sp.position), _given(sp.velocity), _given(sp.acceleration)
    return bool((p | v | a).all() and p[0] == p[1] and v[0] == v[1] and a[0] == a[1])


class OffboardMonitor:
    """Proof of life of the setpoint stream and the loss failsafe.

    Every valid setpoint refreshes it, in any mode. In OFFBOARD, a gap longer than COM_OF_LOSS_T holds the
    vehicle for COM_FAIL_ACT_T and then runs COM_OBL_RC_ACT, as PX4's commander does (v1.14+).
    """

    def __init__(self):
        self.last_setpoint: float | None = None
        self.count_recent: list[float] = []
        self.lost_at: float | None = None

    def setpoint(self, t: float) -> None:
        self.last_setpoint = t
        self.count_recent = [s for s in self.count_recent if t - s <= 1.0] + [t]
        self.lost_at = None

    def ready(self, t: float, loss_s: float) -> bool:
        """PX4 needs a live stream (> 2 Hz) before it switches into OFFBOARD."""
        recent = [s for s in self.count_recent if t - s <= 1.0]
        return self.last_setpoint is not None and t - self.last_setpoint <= loss_s and len(recent) >= 2

    def check(self, t: float, in_offboard: bool, loss_s: float, delay_s: float) -> str | None:
        """'hold' when the stream is first lost, 'act' when the failsafe action is due, else None."""
        if self.lost_at is not None:
            if t - self.lost_at >= delay_s:
                self.lost_at = None
                self.last_setpoint = None
                return "act"
            return None
        if in_offboard and (self.last_setpoint is None or t - self.last_setpoint > loss_s):
            self.lost_at = t
            return "hold" if delay_s > 0 else self.check(t, in_offboard, loss_s, delay_s)
        return None

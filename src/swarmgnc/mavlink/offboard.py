"""Offboard setpoints and PX4's offboard-loss failsafe (PROTOCOLS.md §5; PX4 ``mavlink_receiver.cpp``).

type_mask bits set = ignored: 1 X, 2 Y, 4 Z, 8 VX, 16 VY, 32 VZ, 64..256 AX..AZ, 512 FORCE, 1024 YAW,
2048 YAW_RATE. Local frames: LOCAL_NED (1) and BODY_NED (8, velocity and acceleration rotated by the
vehicle's yaw, position ignored); GLOBAL_INT takes the global frames 0/5, 3/6, 10/11.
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


def from_local(msg, yaw_now: float) -> Setpoint | None:
    """A Setpoint from SET_POSITION_TARGET_LOCAL_NED, or None when PX4 would reject it."""
    mask = int(msg.type_mask)
    if msg.coordinate_frame not in (LOCAL_NED, BODY_NED):
        return None
    acc = _vec((msg.afx, msg.afy, msg.afz), mask, 6)
    if mask & FORCE and acc is not None:
        return None
    pos = _vec((msg.x, msg.y, msg.z), mask, 0)
    vel = _vec((msg.vx, msg.vy, msg.vz), mask, 3)
    if msg.coordinate_frame == BODY_NED:
        c, s = math.cos(yaw_now), math.sin(yaw_now)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        pos = None
        vel = None if vel is None else rot @ vel
        acc = None if acc is None else rot @ acc
    yaw, yaw_rate = _yaw(msg, mask)
    if pos is None and vel is None and acc is None and yaw is None and yaw_rate is None:
        return None
    return Setpoint(pos, vel, acc, yaw, yaw_rate)


def from_global(msg, to_ned, home_alt: float) -> Setpoint | None:
    """A Setpoint from SET_POSITION_TARGET_GLOBAL_INT; `to_ned(lat, lon, alt_amsl)` converts the position."""
    mask = int(msg.type_mask)
    if msg.coordinate_frame not in GLOBAL_FRAMES:
        return None
    acc = _vec((msg.afx, msg.afy, msg.afz), mask, 6)
    if mask & FORCE and acc is not None:
        return None
    pos = None
    if (mask & 7) != 7:
        alt = float(msg.alt) if msg.coordinate_frame in AMSL_FRAMES else float(msg.alt) + home_alt
        pos = np.asarray(to_ned(msg.lat_int / 1e7, msg.lon_int / 1e7, alt), dtype=float)
        pos[[k for k in range(3) if (mask >> k) & 1]] = math.nan
    vel = _vec((msg.vx, msg.vy, msg.vz), mask, 3)
    yaw, yaw_rate = _yaw(msg, mask)
    return Setpoint(pos, vel, acc, yaw, yaw_rate)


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

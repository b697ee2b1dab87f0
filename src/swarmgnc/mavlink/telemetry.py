"""Telemetry streams at PX4's default rates and the messages built from a VehicleState.

Rates: PX4 ``mavlink_main.cpp`` ``configure_streams_to_default`` (PROTOCOLS.md §2); the normal link ("gcs")
and the onboard link ("api") differ. ATTITUDE_QUATERNION and MISSION_CURRENT are not in PX4's normal set as
documented there; they are streamed here at the rates below so that clients need not request them.
"""
from __future__ import annotations

import math

import numpy as np

from swarmgnc.mavlink.modes import Mode
from swarmgnc.mavlink.vehicle import LandedState, VehicleState

GCS_RATES_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "BATTERY_STATUS": 0.5, "ATTITUDE": 15.0, "ATTITUDE_QUATERNION": 10.0,
    "LOCAL_POSITION_NED": 1.0, "GLOBAL_POSITION_INT": 5.0, "GPS_RAW_INT": 1.0, "HOME_POSITION": 0.5,
    "EXTENDED_SYS_STATE": 1.0, "VFR_HUD": 4.0, "MISSION_CURRENT": 1.0,
}
API_RATES_HZ = {**GCS_RATES_HZ, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0, "GLOBAL_POSITION_INT": 50.0,
                "LOCAL_POSITION_NED": 30.0, "EXTENDED_SYS_STATE": 5.0, "SYS_STATUS": 5.0}

MSG_IDS = {"HEARTBEAT": 0, "SYS_STATUS": 1, "GPS_RAW_INT": 24, "ATTITUDE": 30, "ATTITUDE_QUATERNION": 31,
           "LOCAL_POSITION_NED": 32, "GLOBAL_POSITION_INT": 33, "MISSION_CURRENT": 42, "VFR_HUD": 74,
           "BATTERY_STATUS": 147, "HOME_POSITION": 242, "EXTENDED_SYS_STATE": 245}
NAMES = {v: k for k, v in MSG_IDS.items()}

# SYS_STATUS sensor bits: gyro, accel, mag, baro, GPS, motor outputs, AHRS, battery, pre-arm check.
SENSORS = 0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x8000 | 0x200000 | 0x2000000 | 0x10000000


class Streams:
    """When each stream is next due. A stream late by more than its period restarts, never bursts."""

    def __init__(self, rates_hz: dict[str, float]):
        self.default = dict(rates_hz)
        self.period = {k: 1.0 / v for k, v in rates_hz.items()}
        self.next_t: dict[str, float] = {}

    def due(self, t: float) -> list[str]:
        out = []
        for name, period in self.period.items():
            nt = self.next_t.get(name)
            if nt is None or t >= nt:
                out.append(name)
                self.next_t[name] = t + period if nt is None or t - nt > period else nt + period
        return out

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: −1 off, 0 default, else the interval in µs."""
        name = NAMES.get(msg_id)
        if name is None or not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            self.period.pop(name, None)
        elif interval_us == 0:
            if name in self.default:
                self.period[name] = 1.0 / self.default[name]
        else:
            self.period[name] = interval_us * 1e-6
        self.next_t.pop(name, None)
        return True

    def interval_us(self, msg_id: int) -> int:
        name = NAMES.get(msg_id)
        return int(round(self.period[name] * 1e6)) if name in self.period else -1


def euler(q: np.ndarray) -> tuple[float, float, float]:
    """roll, pitch, yaw (ZYX) of a body→world quaternion w, x, y, z."""
    w, x, y, z = (float(c) for c in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _e7(deg: float) -> int:
    return int(round(deg * 1e7))


def build(mav, name: str, s: VehicleState, t: float):
    """The pymavlink message `name` for state `s` at time t (s since boot); None for names not built here."""
    ms = int(t * 1000) & 0xFFFFFFFF
    us = int(t * 1e6)
    roll, pitch, yaw = euler(s.quaternion)
    v = s.velocity_ned
    lat, lon, alt = s.lla
    hdg_deg = math.degrees(yaw) % 360.0
    if name == "SYS_STATUS":
        return mav.sys_status_encode(SENSORS, SENSORS, SENSORS, 0, int(s.battery_voltage * 1000),
                                     int(s.battery_current * 100), int(round(s.battery_remaining * 100)),
                                     0, 0, 0, 0, 0, 0)
    if name == "BATTERY_STATUS":
        cells = [min(int(s.battery_voltage * 1000), 65534)] + [65535] * 9
        return mav.battery_status_encode(0, 0, 1, 32767, cells, int(s.battery_current * 100),
                                         int(s.battery_consumed_mah), -1, int(round(s.battery_remaining * 100)))
    if name == "ATTITUDE":
        return mav.attitude_encode(ms, roll, pitch, yaw, *(float(r) for r in s.rates_frd))
    if name == "ATTITUDE_QUATERNION":
        return mav.attitude_quaternion_encode(ms, *(float(c) for c in s.quaternion),
                                              *(float(r) for r in s.rates_frd), [0.0, 0.0, 0.0, 0.0])
    if name == "LOCAL_POSITION_NED":
        return mav.local_position_ned_encode(ms, *(float(c) for c in s.position_ned), *(float(c) for c in v))
    if name == "GLOBAL_POSITION_INT":
        return mav.global_position_int_encode(ms, _e7(lat), _e7(lon), int(alt * 1000),
                                              int((alt - s.home_lla[2]) * 1000),
                                              *(int(round(c * 100)) for c in v), int(hdg_deg * 100))
    if name == "GPS_RAW_INT":
        cog = int((math.degrees(math.atan2(v[1], v[0])) % 360.0) * 100)
        return mav.gps_raw_int_encode(us, 3, _e7(lat), _e7(lon), int(alt * 1000), 80, 120,
                                      int(math.hypot(v[0], v[1]) * 100), cog, 12)
    if name == "HOME_POSITION":
        hl = s.home_lla
        return mav.home_position_encode(_e7(hl[0]), _e7(hl[1]), int(hl[2] * 1000), 0.0, 0.0, 0.0,
                                        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, us)
    if name == "EXTENDED_SYS_STATE":
        return mav.extended_sys_state_encode(0, int(s.landed))
    if name == "VFR_HUD":
        gs = math.hypot(v[0], v[1])
        throttle = 0 if s.landed == LandedState.ON_GROUND else 50
        return mav.vfr_hud_encode(gs, gs, int(hdg_deg), throttle, alt, -float(v[2]))
    return None


def mission_current(mav, s: VehicleState, total: int):
    mode = 1 if s.mode is Mode.MISSION else 2  # MISSION_MODE: 1 in mission mode, 2 suspended
    return mav.mission_current_encode(s.mission_seq, total, int(s.mission_state), mode)

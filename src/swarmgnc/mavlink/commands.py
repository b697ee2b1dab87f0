"""COMMAND_LONG / COMMAND_INT handling with PX4's semantics (PROTOCOLS.md §3).

Both are turned into one `Command` with params 1..7: COMMAND_INT's x, y become p5, p6 in degrees and a
relative-frame z becomes AMSL, as PX4 does. Unset parameters are NaN ("default").
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from swarmgnc.mavlink.mission import AMSL_FRAMES
from swarmgnc.mavlink.modes import CUSTOM_MODE_ENABLED, Mode

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

NAV_RTL, NAV_LAND, NAV_TAKEOFF = 20, 21, 22
DO_SET_MODE, DO_CHANGE_SPEED, DO_REPOSITION, DO_SET_MISSION_CURRENT = 176, 178, 192, 224
MISSION_START, ARM_DISARM, GET_HOME_POSITION = 300, 400, 410
GET_MESSAGE_INTERVAL, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE = 510, 511, 512
REQUEST_AUTOPILOT_CAPABILITIES = 520
FORCE_MAGIC = 21196
MODE_COMMANDS = frozenset({NAV_RTL, NAV_LAND, NAV_TAKEOFF, DO_SET_MODE, DO_REPOSITION, MISSION_START})
AUTOPILOT_VERSION = 148


@dataclass(frozen=True)
class Command:
    command: int
    params: tuple[float, float, float, float, float, float, float]

    def p(self, i: int) -> float:
        return self.params[i - 1]


def from_long(msg) -> Command:
    return Command(int(msg.command), tuple(float(getattr(msg, f"param{i}")) for i in range(1, 8)))


def from_int(msg, home_alt: float) -> Command:
    z = float(msg.z)
    if msg.frame not in AMSL_FRAMES and math.isfinite(z) and msg.command in (NAV_TAKEOFF, DO_REPOSITION):
        z += home_alt
    return Command(int(msg.command), (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
                                      msg.x / 1e7, msg.y / 1e7, z))


def _ok(taken: bool) -> int:
    return ACCEPTED if taken else TEMPORARILY_REJECTED


class CommandHandler:
    """Runs a Command against the endpoint's vehicle; returns the MAV_RESULT to ACK."""

    def __init__(self, endpoint):
        self.ep = endpoint

    def handle(self, cmd: Command, t: float) -> int:
        handler = getattr(self, f"_cmd_{cmd.command}", None)
        return UNSUPPORTED if handler is None else handler(cmd, t)

    def set_mode(self, mode: Mode | None, t: float) -> int:
        v = self.ep.vehicle
        if mode is None:
            return UNSUPPORTED
        if mode is Mode.OFFBOARD:
            if not self.ep.offboard.ready(t, self.ep.params.value("COM_OF_LOSS_T")):
                return DENIED
            return _ok(v.start_offboard())
        action = {Mode.HOLD: v.hold, Mode.MISSION: v.start_mission, Mode.RTL: v.return_to_launch,
                  Mode.LAND: v.land, Mode.TAKEOFF: self._takeoff_default, Mode.POSCTL: v.hold}.get(mode)
        return DENIED if action is None else _ok(action())

    def _takeoff_default(self) -> bool:
        return self.ep.vehicle.takeoff(self._takeoff_target(math.nan))

    def _takeoff_target(self, p7: float) -> float:
        """PX4: p7 (AMSL) if finite, else current altitude + MIS_TAKEOFF_ALT; never below the current altitude."""
        alt = self.ep.vehicle.state().lla[2]
        target = p7 if math.isfinite(p7) else alt + self.ep.params.value("MIS_TAKEOFF_ALT")
        return max(target, alt)

    def _cmd_400(self, cmd, t):  # ARM_DISARM
        force = cmd.p(2) == FORCE_MAGIC
        v = self.ep.vehicle
        if cmd.p(1) == 1:
            return _ok(v.arm(force))
        if cmd.p(1) == 0:
            return ACCEPTED if v.disarm(force) else DENIED
        return DENIED

    def _cmd_22(self, cmd, t):  # NAV_TAKEOFF
        return _ok(self.ep.vehicle.takeoff(self._takeoff_target(cmd.p(7))))

    def _cmd_21(self, cmd, t):  # NAV_LAND
        return _ok(self.ep.vehicle.land())

    def _cmd_20(self, cmd, t):  # NAV_RETURN_TO_LAUNCH
        return _ok(self.ep.vehicle.return_to_launch())

    def _cmd_300(self, cmd, t):  # MISSION_START
        if not self.ep.missions.mission:
            return DENIED
        first = cmd.p(1)
        return _ok(self.ep.vehicle.start_mission(int(first) if math.isfinite(first) and first > 0 else None))

    def _cmd_224(self, cmd, t):  # DO_SET_MISSION_CURRENT
        seq = cmd.p(1)
        if not (math.isfinite(seq) and 0 <= seq < len(self.ep.missions.mission)):
            return DENIED
        taken = self.ep.vehicle.set_mission_current(int(seq))
        self.ep.send_mission_current()
        return _ok(taken)

    def _cmd_176(self, cmd, t):  # DO_SET_MODE: p1 base_mode (custom bit), p2 main, p3 sub
        if not math.isfinite(cmd.p(1)) or not int(cmd.p(1)) & CUSTOM_MODE_ENABLED:
            return UNSUPPORTED
        sub = cmd.p(3) if math.isfinite(cmd.p(3)) else 0
        return self.set_mode(Mode.from_main_sub(int(cmd.p(2)), int(sub)), t)

    def _cmd_192(self, cmd, t):  # DO_REPOSITION: p1 speed, p2 bit0 → Hold, p5/p6 lat/lon, p7 AMSL
        s = self.ep.vehicle.state()
        lat = cmd.p(5) if math.isfinite(cmd.p(5)) else s.lla[0]
        lon = cmd.p(6) if math.isfinite(cmd.p(6)) else s.lla[1]
        alt = cmd.p(7) if math.isfinite(cmd.p(7)) else s.lla[2]
        speed = cmd.p(1) if math.isfinite(cmd.p(1)) and cmd.p(1) > 0 else None
        return _ok(self.ep.vehicle.reposition(lat, lon, alt, speed))

    def _cmd_178(self, cmd, t):  # DO_CHANGE_SPEED: p2 m/s (−1 keep, −2 default)
        speed = cmd.p(2)
        if not math.isfinite(speed) or speed == -1:
            return ACCEPTED
        if speed == -2:
            speed = self.ep.params.value("MPC_XY_CRUISE")
        return _ok(speed > 0 and self.ep.vehicle.set_speed(speed))

    def _cmd_512(self, cmd, t):  # REQUEST_MESSAGE: p1 message id
        return ACCEPTED if self.ep.send_requested(int(cmd.p(1)) if math.isfinite(cmd.p(1)) else -1, t) else DENIED

    def _cmd_520(self, cmd, t):  # REQUEST_AUTOPILOT_CAPABILITIES
        self.ep.send_requested(AUTOPILOT_VERSION, t)
        return ACCEPTED

    def _cmd_410(self, cmd, t):  # GET_HOME_POSITION
        self.ep.send_requested(242, t)
        return ACCEPTED

    def _cmd_511(self, cmd, t):  # SET_MESSAGE_INTERVAL: p1 id, p2 µs (−1 off, 0 default)
        if not math.isfinite(cmd.p(1)):
            return DENIED
        return ACCEPTED if self.ep.streams.set_interval(int(cmd.p(1)), cmd.p(2)) else DENIED

    def _cmd_510(self, cmd, t):  # GET_MESSAGE_INTERVAL
        if not math.isfinite(cmd.p(1)):
            return DENIED
        self.ep.mav.message_interval_send(int(cmd.p(1)), self.ep.streams.interval_us(int(cmd.p(1))))
        return ACCEPTED

"""One external MAVLink vehicle flown as a companion computer flies a PX4 drone (PX4 user guide, "Offboard
Mode" and "Companion Computers"): its telemetry is read, its motion is commanded by offboard setpoints.

``CompanionLink`` holds a pymavlink connection and what the vehicle last said: HEARTBEAT (armed, mode),
LOCAL_POSITION_NED, ATTITUDE_QUATERNION, EXTENDED_SYS_STATE (landed), BATTERY_STATUS (its pack: remaining
and voltage; the failsafe on it is the autopilot's own). ``drive`` is called once per guidance tick
with what swarmgnc wants (armed or not, a landing hand-off, the reference): it streams
SET_POSITION_TARGET_LOCAL_NED (position + velocity) at every tick and, as PX4's offboard rules ask, switches
to OFFBOARD only once the stream has run for ``STREAM_BEFORE_S``; commands (arm, disarm, offboard, land) are
re-sent every ``RETRY_S`` until the telemetry shows them done. Positions are turned from the vehicle's local
NED (its EKF origin) to the scenario's world NED by the offset that puts its first fix at the robot's initial
position. Times here are wall seconds.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.comms import mavlink_url as companion_url
from swarmgnc.mavlink.modes import CUSTOM_MODE_ENABLED, Mode

os.environ.setdefault("MAVLINK20", "1")   # MAVLink 2 frames from the first one (pymavlink reads it at import)
from pymavlink import mavutil  # noqa: E402

# MAVLink ids of the companion side (MAV_COMP_ID_ONBOARD_COMPUTER; a system id no ground station uses by default)
SOURCE_SYSTEM, SOURCE_COMPONENT = 199, 191
MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID = 6, 18, 8
ARMED_FLAG = 128
LANDED_ON_GROUND = 1   # MAV_LANDED_STATE_ON_GROUND
MAV_STATE_CRITICAL = 5  # HEARTBEAT.system_status while a failsafe is active
# commands
ARM_DISARM, DO_SET_MODE, NAV_LAND, SET_MESSAGE_INTERVAL = 400, 176, 21, 511
# position + velocity; acceleration, force, yaw and yaw rate ignored (POSITION_TARGET_TYPEMASK)
TYPE_MASK_POS_VEL = 0b1101_1100_0000
FRAME_LOCAL_NED = 1
# PX4 wants the setpoint stream live before OFFBOARD (≥ 2 Hz; PX4 1.14+ waits about 1 s of it)
STREAM_BEFORE_S = 1.0
RETRY_S = 1.0
# how long a sent arm / disarm is reported as done before the telemetry must show it
ARM_PENDING_S = 2.0
# a gap this long in swarmgnc's own setpoint stream (a stalled process) may trip PX4's offboard-loss failsafe
# (COM_OF_LOSS_T); a vehicle that leaves OFFBOARD within RECOVER_S after such a gap is taken back, not let go
STALL_S, RECOVER_S = 0.2, 3.0
# message id → rate (Hz) asked with SET_MESSAGE_INTERVAL: the estimate at the guidance rate
RATES_HZ = {32: 50.0, 31: 50.0, 245: 5.0, 0: 1.0, 147: 1.0}
# BATTERY_STATUS fields that mean "not known"
UNKNOWN_REMAINING, UNKNOWN_CELL_MV = -1, 65535


class CompanionLink:
    """The external vehicle of robot ``rid`` at ``url``; ``home_world`` is where the scenario puts the robot."""

    def __init__(self, rid: str, url: str, home_world, heartbeat_timeout_s: float, clock=time.monotonic):
        try:
            addr = companion_url.parse(url)
        except ValueError as exc:
            raise UserError(f"robots.{rid}.link.mavlink: {exc}") from None
        self.rid, self.url, self.timeout_s, self.clock = rid, url, float(heartbeat_timeout_s), clock
        self.home_world = np.asarray(home_world, dtype=float)
        try:
            self.conn = mavutil.mavlink_connection(addr.device, baud=addr.baud or 115200, source_system=SOURCE_SYSTEM,
                                                   source_component=SOURCE_COMPONENT, autoreconnect=True)
        except OSError as exc:
            raise UserError(f"robots.{rid}.link.mavlink: cannot open {url} ({exc})") from None
        self.target = None          # (system, component) of the autopilot, from its first HEARTBEAT
        self.offset = None          # world − local, fixed at the first LOCAL_POSITION_NED
        self.local = np.zeros(3)
        self.velocity = np.zeros(3)
        self.attitude = np.array([1.0, 0.0, 0.0, 0.0])
        self.rates = np.zeros(3)
        self.armed = False
        self.landed = True
        self.mode: Mode | None = None
        self.battery_remaining: float | None = None  # fraction of the pack left (BATTERY_STATUS id 0)
        self.battery_voltage: float | None = None    # V, the sum of the cells it reports
        self.last_heartbeat = None  # wall time of the last HEARTBEAT from the autopilot
        self.system_status = 0      # its MAV_STATE (5 CRITICAL: a failsafe holds it)
        self.gone: str | None = None  # why swarmgnc no longer flies it (None: it does)
        self.silent = False         # gone because it fell silent: its last telemetry stands
        self.at_loss = None         # (mode, armed) when it fell silent
        self._flown = False         # OFFBOARD reached in this flight (cleared once landed and disarmed)
        self._land_sent = False
        self.started = clock()
        self.stream_since = None    # wall time the setpoint stream began
        self._last_setpoint = None  # wall time of the last setpoint sent
        self._stall_t = None        # wall time the stream resumed after its last gap over STALL_S
        self._sent = {}             # what → wall time it was last sent
        self._arm_request = None    # (wanted, wall time) of the last arm / disarm sent
        self.counts = {"setpoints": 0, "arm": 0, "disarm": 0, "offboard": 0, "land": 0, "messages": 0, "stalls": 0,
                       "battery": 0}

    # ---- telemetry ------------------------------------------------------------------------------------------
    @property
    def fd(self):
        return self.conn.fd

    def poll(self) -> None:
        """Read every message waiting; the autopilot's (its system, component) only, once it is known."""
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            self._take(msg)

    def _take(self, msg) -> None:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            if msg.type in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER) or msg.autopilot == MAV_AUTOPILOT_INVALID:
                return   # a ground station or another companion on a routed link
            if self.target is None:
                self.target = src
                self._ask_rates()
            if src != self.target:
                return
            self.last_heartbeat = self.clock()
            self.system_status = int(msg.system_status)
            self.armed = bool(msg.base_mode & ARMED_FLAG)
            self.mode = Mode.from_custom_mode(int(msg.custom_mode))
            if self.mode is Mode.OFFBOARD:
                self._flown = True
            elif self.landed and not self.armed:
                self._flown = self._land_sent = False
        if src != self.target:
            return
        self.counts["messages"] += 1
        if kind == "LOCAL_POSITION_NED":
            self.local = np.array([msg.x, msg.y, msg.z])
            self.velocity = np.array([msg.vx, msg.vy, msg.vz])
            if self.offset is None:
                self.offset = self.home_world - self.local
        elif kind == "ATTITUDE_QUATERNION":
            q = np.array([msg.q1, msg.q2, msg.q3, msg.q4])
            n = float(np.linalg.norm(q))
            if n > 0.5:
                self.attitude = q / n
            self.rates = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed])
        elif kind == "EXTENDED_SYS_STATE":
            self.landed = msg.landed_state == LANDED_ON_GROUND
        elif kind == "BATTERY_STATUS" and msg.id == 0:
            self.counts["battery"] += 1
            if msg.battery_remaining != UNKNOWN_REMAINING:
                self.battery_remaining = max(0.0, min(1.0, msg.battery_remaining / 100.0))
            cells = [mv for mv in msg.voltages if mv != UNKNOWN_CELL_MV] + \
                [mv for mv in getattr(msg, "voltages_ext", ()) if mv not in (0, UNKNOWN_CELL_MV)]
            if cells:
                self.battery_voltage = sum(cells) / 1000.0

    def _ask_rates(self) -> None:
        for msg_id, hz in RATES_HZ.items():
            self._command(SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    @property
    def ready(self) -> bool:
        """Heard from, with a position and an attitude (what swarmgnc calls its navigation ready)."""
        return self.last_heartbeat is not None and self.offset is not None and self.gone is None

    def position(self) -> np.ndarray:
        """World NED position (the local one before the first fix)."""
        return self.local + (self.offset if self.offset is not None else 0.0)

    def silent_s(self) -> float:
        """Wall seconds since the last HEARTBEAT (since the link opened, before the first)."""
        return self.clock() - (self.last_heartbeat if self.last_heartbeat is not None else self.started)

    def taken_over(self) -> Mode | None:
        """The mode someone else put the vehicle in after swarmgnc had it in OFFBOARD — a pilot's switch, a
        ground station's command, PX4's own failsafe (offboard loss, low battery) — or None. swarmgnc then
        lets go of it rather than fight for it."""
        if not self._flown or self.mode in (None, Mode.OFFBOARD) or self._own_stall():
            return None
        return None if (self.mode is Mode.LAND and self._land_sent) else self.mode

    def lost(self) -> None:
        """Its HEARTBEATs stopped: silent from now on; what it was doing then is kept for ``retakeable``."""
        self.silent = True
        self.at_loss = (self.mode, self.armed)

    def retakeable(self) -> str | None:
        """After a link loss, with HEARTBEATs back: None when swarmgnc may fly the vehicle again, else why not.
        Only a vehicle nobody else has chosen a mode for meanwhile: one still in the mode and arming state it was
        in when the link went (nothing happened), or armed and in OFFBOARD (the gap was shorter than its
        COM_OF_LOSS_T, or its failsafe is off), or armed and in HOLD with its failsafe still on
        (MAV_STATE_CRITICAL: what PX4's offboard-loss failsafe left it in, COM_OBL_RC_ACT Hold, or the hold
        before its action). Never one a pilot or a ground station switched (POSCTL, manual, a HOLD chosen by
        hand), nor one its failsafe is bringing home or down (RTL, LAND): a PX4 user expects a mode they picked,
        or the failsafe they set, to stand."""
        if (self.mode, self.armed) == self.at_loss:
            return None
        if not self.armed:
            return "disarmed"
        if self.mode is Mode.OFFBOARD or (self.mode is Mode.HOLD and self.system_status == MAV_STATE_CRITICAL):
            return None
        name = self.mode.name if self.mode is not None else "an unknown mode"
        return f"in {name}" + (" chosen by someone else" if self.mode is Mode.HOLD else "")

    def retake(self) -> None:
        """Fly it again: a fresh setpoint stream, then OFFBOARD once it has run STREAM_BEFORE_S (PX4's rule)."""
        self.gone, self.silent = None, False
        self._flown = self._land_sent = False
        self.stream_since = self._last_setpoint = self._stall_t = None
        self._sent.pop("offboard", None)

    def _own_stall(self) -> bool:
        """swarmgnc's own stream has a gap now, or had one lately: a mode change now is PX4's offboard-loss
        failsafe."""
        now = self.clock()
        if self._last_setpoint is not None and now - self._last_setpoint > STALL_S:
            self._stall_t = now
        return self._stall_t is not None and now - self._stall_t < RECOVER_S

    def armed_reported(self) -> bool:
        """Armed as the telemetry says, except that an arm or disarm sent less than ARM_PENDING_S ago counts as
        done (the engine would otherwise ask, and log, it again at every tick until the HEARTBEAT shows it)."""
        req = self._arm_request
        if req is not None and req[0] != self.armed and self.clock() - req[1] < ARM_PENDING_S:
            return req[0]
        return self.armed

    def wait_ready(self, timeout_s: float) -> None:
        """Block until ``ready`` (heartbeats every second meanwhile); UserError after ``timeout_s``."""
        end = self.clock() + timeout_s
        while not self.ready:
            if self.clock() > end:
                what = "no HEARTBEAT" if self.last_heartbeat is None else "no LOCAL_POSITION_NED"
                raise UserError(f"robots.{self.rid}.link: {what} from {self.url} in {timeout_s:g} s")
            self.heartbeat()
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is not None:
                self._take(msg)
                self.poll()

    # ---- commanding ------------------------------------------------------------------------------------------
    def heartbeat(self) -> None:
        if self._due("heartbeat"):
            self.conn.mav.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 4)

    def _due(self, what: str, every: float = RETRY_S) -> bool:
        now = self.clock()
        if now - self._sent.get(what, -math.inf) < every:
            return False
        self._sent[what] = now
        return True

    def _command(self, cmd: int, *params: float) -> None:
        if self.target is None:
            return
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target[0], self.target[1], cmd, 0, *p)

    def setpoint(self, p_world, v_world) -> None:
        """Offboard position + velocity setpoint (world NED in; the vehicle's local NED out)."""
        if self.target is None or self.offset is None:
            return
        p = np.asarray(p_world, dtype=float) - self.offset
        v = np.asarray(v_world, dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            return
        ms = int(1000 * (self.clock() - self.started)) & 0xFFFFFFFF
        self.conn.mav.set_position_target_local_ned_send(ms, self.target[0], self.target[1], FRAME_LOCAL_NED,
                                                         TYPE_MASK_POS_VEL, *p, *v, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.counts["setpoints"] += 1
        now = self.clock()
        if self.stream_since is None:
            self.stream_since = now
        elif now - self._last_setpoint > STALL_S:
            self._stall_t = now
            self.counts["stalls"] += 1
        self._last_setpoint = now

    def drive(self, want_armed: bool, landing: bool, p_ref, v_ref) -> None:
        """One tick: the setpoint, then whichever command brings the vehicle to what swarmgnc wants —
        armed (ARM_DISARM), flown by swarmgnc (OFFBOARD once the stream is live; asked for once a flight, and
        again only after a failsafe its own stalled stream caused), or handed to the vehicle's own landing (NAV_LAND:
        PX4 lands better in AUTO.LAND than on setpoints), disarmed once landed."""
        self.heartbeat()
        if self.gone is not None or self.target is None:
            return
        self.setpoint(p_ref, v_ref)
        if want_armed and not self.armed and self._due("arm"):
            self._arm(True)
        elif not want_armed and self.armed and self.landed and self._due("disarm"):
            self._arm(False)
        streamed = self.stream_since is not None and self.clock() - self.stream_since >= STREAM_BEFORE_S
        if landing:
            if self.mode is not Mode.LAND and not self.landed and self._due("land"):
                self._command(NAV_LAND, 0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan)
                self._land_sent = True
                self.counts["land"] += 1
        elif (want_armed and self.armed and streamed and self.mode is not Mode.OFFBOARD
              and (not self._flown or self._own_stall()) and self._due("offboard")):
            main, sub = Mode.OFFBOARD.value
            self._command(DO_SET_MODE, float(CUSTOM_MODE_ENABLED), float(main), float(sub))
            self.counts["offboard"] += 1

    def _arm(self, on: bool) -> None:
        self._command(ARM_DISARM, 1.0 if on else 0.0)
        self._arm_request = (on, self.clock())
        self.counts["arm" if on else "disarm"] += 1

    def close(self) -> None:
        self.conn.close()

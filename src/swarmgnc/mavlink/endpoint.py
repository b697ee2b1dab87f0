"""A PX4-like MAVLink 2 vehicle on one UDP socket, serving a `Vehicle` (PROTOCOLS.md §1–§7).

Driven by `poll(t)` (t in seconds since the vehicle booted, monotonic): each call reads every waiting
datagram, acts on it, runs the offboard failsafe and sends the telemetry that is due. No threads.
"""
from __future__ import annotations

import socket
import struct
from collections import Counter

import pymap3d
from pymavlink.dialects.v20 import common as mavlink

from swarmgnc.mavlink import offboard as ob
from swarmgnc.mavlink import telemetry
from swarmgnc.mavlink.commands import ACCEPTED, DENIED, AUTOPILOT_VERSION, MODE_COMMANDS, CommandHandler, from_int, from_long
from swarmgnc.mavlink.mission import MissionServer
from swarmgnc.mavlink.modes import MAV_AUTOPILOT_PX4, MAV_TYPE_QUADROTOR, CUSTOM_MODE_ENABLED, Mode, base_mode
from swarmgnc.mavlink.params import INT32, REAL32, ParamServer
from swarmgnc.mavlink.ports import sitl_ports
from swarmgnc.mavlink.signing import SignatureChecker, now_timestamp
from swarmgnc.mavlink.vehicle import Param, Vehicle

# MAV_PROTOCOL_CAPABILITY: MISSION_FLOAT, PARAM_FLOAT, MISSION_INT, COMMAND_INT, SET_POSITION_TARGET_LOCAL_NED,
# SET_POSITION_TARGET_GLOBAL_INT, MAVLINK2, MISSION_FENCE, MISSION_RALLY (PX4's set minus FTP and attitude targets).
CAPABILITIES = 1 | 2 | 4 | 8 | 128 | 256 | 8192 | 16384 | 32768
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | 0xFF   # reported as PX4 v1.15.0 release
MISSION_MSGS = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                          "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL"})
# COM_OBL_RC_ACT → what the vehicle does after the offboard stream is lost
LOSS_ACTIONS = {3: "return_to_launch", 4: "land", 6: "disarm", 7: "disarm"}
BAD_VALUE = (ValueError, OverflowError, struct.error)


class _Writer:
    """The file pymavlink writes packed frames to: the endpoint's socket, towards the current peer."""

    def __init__(self, ep: "VehicleEndpoint"):
        self.ep = ep

    def write(self, buf: bytes) -> None:
        try:
            self.ep.sock.sendto(buf, self.ep.peer)
        except OSError:
            self.ep.counts["send_errors"] += 1


class VehicleEndpoint:
    """PX4 SITL instance `instance` on link "api" (binds 14580+i, sends to 14540+i) or "gcs" (18570+i → 14550).

    `local_port` / `remote` override the SITL layout (tests use free ports); the endpoint sends to `remote`
    until a peer speaks, then to the last address a valid packet came from. With `signing_key` (32 bytes),
    commands, missions, setpoints and PARAM_SET must be signed, and everything sent is signed.
    """

    def __init__(self, vehicle: Vehicle, instance: int = 0, link: str = "api", *, local_port: int | None = None,
                 remote: tuple[str, int] | None = None, host: str = "127.0.0.1", sysid: int | None = None,
                 compid: int = 1, signing_key: bytes | None = None, link_id: int = 0,
                 mav_type: int = MAV_TYPE_QUADROTOR):
        ports = sitl_ports(instance, link)
        self.sysid = ports.sysid if sysid is None else sysid
        if not 1 <= self.sysid <= 255 or not 1 <= compid <= 255:
            raise ValueError(f"system and component ids must be in 1..255, got {self.sysid}, {compid}")
        self.compid, self.mav_type, self.vehicle = compid, mav_type, vehicle
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, ports.local if local_port is None else local_port))
        self.sock.setblocking(False)
        self.peer = remote if remote is not None else ("127.0.0.1", ports.remote)
        self.mav = mavlink.MAVLink(_Writer(self), self.sysid, compid)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.signer = None
        if signing_key is not None:
            self.signer = SignatureChecker(bytes(signing_key))
            self.mav.signing.secret_key = bytes(signing_key)
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            # the signing clock starts at the wall clock (10 µs since 2015, the MAVLink spec), as PX4's does: a
            # receiver rejects a new stream more than a minute behind its own clock
            self.mav.signing.timestamp = now_timestamp()
        self.streams = telemetry.Streams(telemetry.API_RATES_HZ if link == "api" else telemetry.GCS_RATES_HZ)
        self.params = ParamServer({
            "COM_OF_LOSS_T": Param("COM_OF_LOSS_T", 1.0, REAL32),
            "COM_OBL_RC_ACT": Param("COM_OBL_RC_ACT", 0, INT32),
            "COM_FAIL_ACT_T": Param("COM_FAIL_ACT_T", 5.0, REAL32),
            "MIS_TAKEOFF_ALT": Param("MIS_TAKEOFF_ALT", 2.5, REAL32),
            "MAV_SYS_ID": Param("MAV_SYS_ID", self.sysid, INT32),
        }, vehicle)
        self.missions = MissionServer(vehicle.set_mission)
        self.offboard = ob.OffboardMonitor()
        self.commands = CommandHandler(self)
        self.counts: Counter = Counter()
        self.failsafe = False
        self._last_mission_current = None
        self._text_id = 0

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def close(self) -> None:
        self.sock.close()

    # ---- the loop -------------------------------------------------------------------------------------------
    def poll(self, t: float) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port-unreachable from an earlier send surfaces here on Linux
                self.counts["recv_errors"] += 1
                continue
            self._datagram(data, addr, t)
        self.missions.poll(self.mav, t)
        self._offboard_failsafe(t)
        self._vehicle_events()
        self._mission_current_if_changed()
        state = self.vehicle.state()
        for name in self.streams.due(t):
            self._send_stream(name, state, t)

    def _datagram(self, data: bytes, addr, t: float) -> None:
        self.counts["datagrams"] += 1
        try:
            msgs = self.rx.parse_buffer(data) or []
        except mavlink.MAVError:
            msgs = []
            self.counts["malformed"] += 1
        if self.rx.buf_len() > 0:   # a frame cut short: UDP never continues it in the next datagram
            self.counts["malformed"] += 1
        self.rx.buf, self.rx.buf_index = bytearray(), 0
        self.rx.expected_length = mavlink.HEADER_LEN_V1 + 2
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                self.counts["malformed"] += 1
            elif kind.startswith("UNKNOWN"):
                self.counts["unknown"] += 1
            else:
                self._message(m, addr, t)

    def _message(self, m, addr, t: float) -> None:
        if m.get_srcSystem() == self.sysid and m.get_srcComponent() == self.compid:
            self.counts["own_echo"] += 1
            return
        authentic = True
        if self.signer is not None:
            act, authentic = self.signer.admit(m.get_msgId(), m._msgbuf, m.get_srcSystem(), m.get_srcComponent())
            if not act:
                return
        if getattr(m, "target_system", 0) not in (0, self.sysid):
            self.counts["other_target"] += 1
            return
        if authentic:   # with a key, only a signed sender can redirect the telemetry
            self.peer = addr
        self.counts["messages"] += 1
        try:
            self._dispatch(m, t)
        except BAD_VALUE:
            self.counts["malformed"] += 1

    def _dispatch(self, m, t: float) -> None:
        kind = m.get_type()
        src = m.get_srcSystem(), m.get_srcComponent()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if m.target_component not in (0, self.compid):
                self.counts["other_target"] += 1
                return
            cmd = from_long(m) if kind == "COMMAND_LONG" else from_int(m, self.vehicle.state().home_lla[2])
            result = self.commands.handle(cmd, t)
            self.counts[f"cmd_{cmd.command}_{result}"] += 1
            if result == ACCEPTED and cmd.command in MODE_COMMANDS:
                self.failsafe = False
            self.mav.command_ack_send(cmd.command, result, 0, 0, *src)
            self._send_pending_request()
        elif kind == "SET_MODE":
            ok = m.base_mode & CUSTOM_MODE_ENABLED
            result = self.commands.set_mode(Mode.from_custom_mode(m.custom_mode), t) if ok else DENIED
            self.failsafe = self.failsafe and result != ACCEPTED
            self.mav.command_ack_send(11, result, 0, 0, *src)
        elif kind.startswith("PARAM_"):
            self.params.handle(self.mav, m)
        elif kind in MISSION_MSGS:
            self.missions.handle(self.mav, m, t, self.vehicle.state().mission_seq)
        elif kind == "MISSION_SET_CURRENT":
            if 0 <= m.seq < len(self.missions.mission):
                self.vehicle.set_mission_current(int(m.seq))
            self.send_mission_current()
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(ob.from_local(m, self.vehicle.state().quaternion), t)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            self._setpoint(ob.from_global(m, self._to_ned, self.vehicle.state().home_lla[2]), t)

    # ---- offboard -------------------------------------------------------------------------------------------
    def _setpoint(self, sp, t: float) -> None:
        if sp is None:
            self.counts["setpoints_rejected"] += 1
            return
        self.counts["setpoints"] += 1
        if not ob.flyable(sp):   # alive, but PX4's position controller flies its failsafe (stop) instead
            self.counts["setpoints_unflyable"] += 1
        self.offboard.setpoint(t)
        self.vehicle.offboard_setpoint(sp)

    def _to_ned(self, lat: float, lon: float, alt: float):
        h = self.vehicle.state().home_lla
        return pymap3d.geodetic2ned(lat, lon, alt, *h)

    def _offboard_failsafe(self, t: float) -> None:
        v = self.vehicle
        in_offboard = v.state().mode is Mode.OFFBOARD
        step = self.offboard.check(t, in_offboard, self.params.value("COM_OF_LOSS_T"),
                                   self.params.value("COM_FAIL_ACT_T"))
        if step is None:
            return
        self.failsafe = True
        if step == "hold":
            v.hold()
            self.statustext("Failsafe: offboard lost, holding", 4)
            return
        action = LOSS_ACTIONS.get(int(self.params.value("COM_OBL_RC_ACT")), "hold")
        if action == "disarm":
            v.disarm(True)
        else:
            getattr(v, action)()
        self.statustext(f"Failsafe: offboard lost, {action.replace('_', ' ')}", 4)

    # ---- outgoing -------------------------------------------------------------------------------------------
    def statustext(self, text: str, severity: int = 6) -> None:
        """STATUSTEXT, in 50-character chunks sharing an id when longer."""
        raw = text.encode("utf-8", errors="replace")
        chunks = [raw[i:i + 50] for i in range(0, max(len(raw), 1), 50)]
        msg_id = 0
        if len(chunks) > 1:
            self._text_id = self._text_id % 65535 + 1
            msg_id = self._text_id
        for k, chunk in enumerate(chunks):
            self.mav.statustext_send(severity, chunk, msg_id, k)

    def send_mission_current(self) -> None:
        s = self.vehicle.state()
        self._last_mission_current = (s.mission_seq, s.mission_state)
        self.mav.send(telemetry.mission_current(self.mav, s, len(self.missions.mission)))

    def _mission_current_if_changed(self) -> None:
        s = self.vehicle.state()
        if (s.mission_seq, s.mission_state) != self._last_mission_current:
            self.send_mission_current()

    def _vehicle_events(self) -> None:
        for ev in self.vehicle.events():
            if ev.kind == "reached":
                self.mav.mission_item_reached_send(ev.seq)
            elif ev.kind == "text":
                self.statustext(ev.text, ev.severity)

    def _heartbeat(self, s):
        if not s.armed:
            self.failsafe = False
            status = 3
        else:
            status = 5 if self.failsafe else 4
        return self.mav.heartbeat_encode(self.mav_type, MAV_AUTOPILOT_PX4, base_mode(s.mode, s.armed),
                                         s.mode.custom_mode, status)

    def _send_stream(self, name: str, state, t: float) -> None:
        if self.signer is not None:   # keep our signing clock ahead of every stream we accepted
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, self.signer.timestamp)
        if name == "HEARTBEAT":
            msg = self._heartbeat(state)
        elif name == "MISSION_CURRENT":
            msg = telemetry.mission_current(self.mav, state, len(self.missions.mission))
        else:
            msg = telemetry.build(self.mav, name, state, t)
        if msg is not None:
            self.mav.send(msg)

    _pending_request: int | None = None

    def send_requested(self, msg_id: int, t: float) -> bool:
        """REQUEST_MESSAGE: true when msg_id can be sent; it goes out after the COMMAND_ACK."""
        if msg_id != AUTOPILOT_VERSION and msg_id not in telemetry.NAMES:
            return False
        self._pending_request = (msg_id, t)
        return True

    def _send_pending_request(self) -> None:
        if self._pending_request is None:
            return
        msg_id, t = self._pending_request
        self._pending_request = None
        if msg_id == AUTOPILOT_VERSION:
            uid = 0x534E43_00000000 + self.sysid - 1
            self.mav.autopilot_version_send(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                            0, 0, uid)
        else:
            self._send_stream(telemetry.NAMES[msg_id], self.vehicle.state(), t)

"""The mission protocol, vehicle side (mavlink.io "Mission Protocol"; PROTOCOLS.md §4).

Upload is driven by the vehicle with MISSION_REQUEST_INT (never the deprecated MISSION_REQUEST, which
MAVSDK refuses); a missing item is re-requested after 0.25 s and the transfer dropped after 5 s, as PX4 does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from swarmgnc.mavlink.vehicle import MissionItem

# MAV_MISSION_RESULT
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE, INVALID_SEQUENCE = 0, 1, 2, 3, 4, 13

NAV_WAYPOINT, NAV_RTL, NAV_LAND, NAV_TAKEOFF, NAV_DELAY = 16, 20, 21, 22, 93
DO_CHANGE_SPEED, DO_DIGICAM_CONTROL, DO_SET_CAM_TRIGG_DIST, DO_SET_CAM_TRIGG_INTERVAL = 178, 203, 206, 214
IMAGE_START_CAPTURE, IMAGE_STOP_CAPTURE = 2000, 2001
GIMBAL_PITCHYAW, GIMBAL_CONFIGURE, VIDEO_START, VIDEO_STOP = 1000, 1001, 2500, 2501
NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF})
SUPPORTED = NAV_COMMANDS | {NAV_RTL, NAV_DELAY, DO_CHANGE_SPEED, DO_DIGICAM_CONTROL, DO_SET_CAM_TRIGG_DIST,
                            DO_SET_CAM_TRIGG_INTERVAL, IMAGE_START_CAPTURE, IMAGE_STOP_CAPTURE,
                            GIMBAL_PITCHYAW, GIMBAL_CONFIGURE, VIDEO_START, VIDEO_STOP}
# global frames: 0 / 5 AMSL, 3 / 6 relative to home, 10 / 11 above terrain (flat at home here)
AMSL_FRAMES, RELATIVE_FRAMES = frozenset({0, 5}), frozenset({3, 6, 10, 11})
GLOBAL_FRAMES = AMSL_FRAMES | RELATIVE_FRAMES
INT_FRAMES = {0: 5, 3: 6, 10: 11}   # MISSION_ITEM (float) frames → their _INT twins
MAX_ITEMS = 1000
RETRY_S, TIMEOUT_S = 0.25, 5.0


def item_amsl(item: MissionItem, home_alt: float) -> float:
    """The item's altitude in m AMSL."""
    return item.z if item.frame in AMSL_FRAMES else item.z + home_alt


def check_item(item: MissionItem) -> int:
    if item.command not in SUPPORTED:
        return UNSUPPORTED
    if item.command in NAV_COMMANDS and item.frame not in GLOBAL_FRAMES:
        return UNSUPPORTED_FRAME
    return ACCEPTED


def from_message(msg) -> MissionItem:
    """A MissionItem from MISSION_ITEM_INT, or from the float MISSION_ITEM (x, y in degrees)."""
    if msg.get_type() == "MISSION_ITEM_INT":
        x, y, frame = int(msg.x), int(msg.y), int(msg.frame)
    else:
        frame = INT_FRAMES.get(int(msg.frame), int(msg.frame))
        global_ = frame in GLOBAL_FRAMES
        x = int(round(msg.x * 1e7)) if global_ and math.isfinite(msg.x) else 0
        y = int(round(msg.y * 1e7)) if global_ and math.isfinite(msg.y) else 0
    return MissionItem(int(msg.seq), frame, int(msg.command), float(msg.param1), float(msg.param2),
                       float(msg.param3), float(msg.param4), x, y, float(msg.z), int(msg.autocontinue),
                       int(msg.current), int(getattr(msg, "mission_type", 0)))


@dataclass
class _Upload:
    sysid: int
    compid: int
    mission_type: int
    count: int
    items: list
    last_request: float
    last_progress: float


class MissionServer:
    """Stores mission, fence and rally lists and runs transfers; a new mission goes to `on_mission(items)`."""

    def __init__(self, on_mission):
        self.stores: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        self.on_mission = on_mission
        self.upload: _Upload | None = None

    @property
    def mission(self) -> list[MissionItem]:
        return self.stores[0]

    def handle(self, mav, msg, t: float, current_seq: int = 0) -> None:
        kind = msg.get_type()
        src = msg.get_srcSystem(), msg.get_srcComponent()
        mtype = int(getattr(msg, "mission_type", 0))
        if kind == "MISSION_COUNT":
            self._start_upload(mav, src, mtype, int(msg.count), t)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._receive_item(mav, src, from_message(msg), t)
        elif kind == "MISSION_REQUEST_LIST":
            mav.mission_count_send(*src, len(self.stores.get(mtype, [])), mtype)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._send_item(mav, src, mtype, int(msg.seq), kind == "MISSION_REQUEST_INT", current_seq)
        elif kind == "MISSION_CLEAR_ALL":
            for k in (self.stores if mtype == 255 else [mtype]):
                if k in self.stores:
                    self._commit(k, [])
            mav.mission_ack_send(*src, ACCEPTED, mtype)

    def poll(self, mav, t: float) -> None:
        up = self.upload
        if up is None:
            return
        if t - up.last_progress > TIMEOUT_S:
            self.upload = None
        elif t - up.last_request > RETRY_S:
            self._request(mav, up, t)

    def _start_upload(self, mav, src, mtype: int, count: int, t: float) -> None:
        if mtype not in self.stores:
            mav.mission_ack_send(*src, UNSUPPORTED, mtype)
        elif count > MAX_ITEMS:
            mav.mission_ack_send(*src, NO_SPACE, mtype)
        elif count <= 0:
            self.upload = None
            self._commit(mtype, [])
            mav.mission_ack_send(*src, ACCEPTED, mtype)
        else:
            self.upload = _Upload(src[0], src[1], mtype, count, [], t, t)
            self._request(mav, self.upload, t)

    def _request(self, mav, up: _Upload, t: float) -> None:
        up.last_request = t
        mav.mission_request_int_send(up.sysid, up.compid, len(up.items), up.mission_type)

    def _receive_item(self, mav, src, item: MissionItem, t: float) -> None:
        up = self.upload
        if up is None or src != (up.sysid, up.compid) or item.mission_type != up.mission_type:
            return
        if item.seq != len(up.items):
            if item.seq > len(up.items):
                self._request(mav, up, t)
            return
        result = check_item(item)
        if result != ACCEPTED:
            self.upload = None
            mav.mission_ack_send(up.sysid, up.compid, result, up.mission_type)
            return
        up.items.append(item)
        up.last_progress = t
        if len(up.items) < up.count:
            self._request(mav, up, t)
            return
        self.upload = None
        self._commit(up.mission_type, up.items)
        mav.mission_ack_send(up.sysid, up.compid, ACCEPTED, up.mission_type)

    def _commit(self, mtype: int, items: list[MissionItem]) -> None:
        self.stores[mtype] = [replace(it, current=int(i == 0)) for i, it in enumerate(items)]
        if mtype == 0:
            self.on_mission(self.stores[0])

    def _send_item(self, mav, src, mtype: int, seq: int, as_int: bool, current_seq: int) -> None:
        items = self.stores.get(mtype, [])
        if not 0 <= seq < len(items):
            mav.mission_ack_send(*src, INVALID_SEQUENCE, mtype)
            return
        it = items[seq]
        cur = int(seq == current_seq)
        if as_int:
            mav.mission_item_int_send(*src, seq, it.frame, it.command, cur, it.autocontinue, it.param1, it.param2,
                                      it.param3, it.param4, it.x, it.y, it.z, mtype)
        else:
            float_frame = {v: k for k, v in INT_FRAMES.items()}.get(it.frame, it.frame)
            mav.mission_item_send(*src, seq, float_frame, it.command, cur, it.autocontinue, it.param1, it.param2,
                                  it.param3, it.param4, it.x / 1e7, it.y / 1e7, it.z, mtype)

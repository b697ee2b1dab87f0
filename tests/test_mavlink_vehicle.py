"""The PX4-like MAVLink vehicle endpoint against a pymavlink client on 127.0.0.1 (issue 13, item 1)."""
from __future__ import annotations

import math
import socket
import struct
import time

import numpy as np
import pytest

mavutil = pytest.importorskip("pymavlink.mavutil")

from swarmgnc.mavlink.endpoint import VehicleEndpoint  # noqa: E402
from swarmgnc.mavlink.fake import FakeVehicle  # noqa: E402
from swarmgnc.mavlink.modes import Mode  # noqa: E402
from swarmgnc.mavlink.runner import RealTimeLoop  # noqa: E402
from swarmgnc.mavlink.signing import key_from_passphrase  # noqa: E402

NAN = math.nan
# how long to wait for a reply or a 1 Hz message: long for a loaded machine (the vehicle's thread or this one
# paused for seconds), free when things go well (every wait returns as soon as it has what it waits for)
REPLY_S = 10.0


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Served:
    """A FakeVehicle behind an endpoint in a thread, and a pymavlink GCS (255/190) it speaks to first."""

    def __init__(self, link="gcs", key=None, client_key=None, **vehicle_kw):
        cport = free_port()
        self.vehicle = FakeVehicle(**vehicle_kw)
        self.ep = VehicleEndpoint(self.vehicle, 0, link, local_port=0, remote=("127.0.0.1", cport), signing_key=key)
        self.c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{cport}", source_system=255, source_component=190)
        if client_key is not None:
            self.c.setup_signing(client_key, sign_outgoing=True)
        self.loop = RealTimeLoop(self.ep, self.vehicle).start()
        assert self.recv("HEARTBEAT") is not None
        self.c.mav.heartbeat_send(6, 8, 0, 0, 4)   # a GCS heartbeat: the endpoint latches onto us

    def recv(self, kind, timeout=REPLY_S, cond=lambda m: True):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.c.recv_match(type=kind, blocking=True, timeout=max(0.0, end - time.monotonic()))
            if m is not None and cond(m):
                return m
        return None

    def landed_state(self, state, timeout=REPLY_S):
        """The next EXTENDED_SYS_STATE (1 Hz) with this landed state (1 on ground, 2 in air, 4 landing). The long
        timeout is for a machine loaded enough that the vehicle's thread or the 1 Hz stream runs late; it returns as
        soon as the state is seen."""
        return self.recv("EXTENDED_SYS_STATE", timeout, lambda m: m.landed_state == state)

    def command(self, cmd, *params, timeout=REPLY_S):
        p = list(params) + [0.0] * (7 - len(params))
        self.c.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = self.recv("COMMAND_ACK", timeout, lambda m: m.command == cmd)
        return None if ack is None else ack.result

    def mode(self, timeout=REPLY_S):
        hb = self.recv("HEARTBEAT", timeout, lambda m: m.get_srcSystem() == 1)
        return Mode.from_custom_mode(hb.custom_mode), bool(hb.base_mode & 128)

    def set_param(self, name, value, mav_type, timeout=REPLY_S):
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if mav_type == 6 else value
        self.c.mav.param_set_send(1, 1, name.encode(), wire, mav_type)
        return self.recv("PARAM_VALUE", timeout, lambda m: m.param_id == name)

    def until(self, cond, timeout=REPLY_S) -> bool:
        """Whether cond() (read under the loop's lock) holds within timeout s; True as soon as it does."""
        end = time.monotonic() + timeout
        while True:
            with self.loop.lock:
                if cond():
                    return True
            if time.monotonic() > end:
                return False
            time.sleep(0.01)

    def close(self):
        self.loop.stop()
        self.ep.close()
        self.c.close()


@pytest.fixture
def served(request):
    s = Served(**getattr(request, "param", {}))
    yield s
    s.close()


def bytewise_int(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def test_heartbeat_and_default_gcs_rates(served):
    hb = served.recv("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.system_status, hb.mavlink_version) == (2, 12, 3, 3)
    assert hb.base_mode & 1 and not hb.base_mode & 128
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert Mode.from_custom_mode(hb.custom_mode) is Mode.HOLD
    window, t0, seen = 3.0, time.monotonic(), {}
    while time.monotonic() - t0 < window:
        m = served.c.recv_match(blocking=True, timeout=0.2)
        if m is not None:
            seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
    for name, hz in {"HEARTBEAT": 1, "SYS_STATUS": 1, "ATTITUDE": 15, "ATTITUDE_QUATERNION": 10,
                     "GLOBAL_POSITION_INT": 5, "VFR_HUD": 4, "EXTENDED_SYS_STATE": 1, "GPS_RAW_INT": 1,
                     "LOCAL_POSITION_NED": 1, "MISSION_CURRENT": 1}.items():
        assert abs(seen.get(name, 0) - hz * window) <= 0.2 * hz * window + 1, (name, seen.get(name))
    assert 1 <= seen.get("BATTERY_STATUS", 0) <= 2 and 1 <= seen.get("HOME_POSITION", 0) <= 2
    served.command(511, 30, 1e6 / 50)              # ATTITUDE at 50 Hz
    t0, n = time.monotonic(), 0
    while time.monotonic() - t0 < 1.0:
        n += served.c.recv_match(type="ATTITUDE", blocking=True, timeout=0.2) is not None
    assert 35 <= n <= 60


def test_capabilities_and_requests(served):
    assert served.command(512, 148) == 0
    av = served.recv("AUTOPILOT_VERSION")
    assert av.capabilities & 4 and av.capabilities & 8192 and not av.capabilities & 32   # MISSION_INT, v2, no FTP
    assert served.command(512, 242) == 0 and served.recv("HOME_POSITION").altitude == 488000
    assert served.command(512, 9999) == 2           # unknown message: DENIED
    assert served.command(31337) == 3               # unknown command: UNSUPPORTED


def upload(c, items):
    """Client side of a mission upload; returns the MISSION_ACK type."""
    c.mav.mission_count_send(1, 1, len(items), 0)
    while True:
        m = c.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=REPLY_S)
        assert m is not None and m.get_type() != "MISSION_REQUEST", m
        if m.get_type() == "MISSION_ACK":
            return m.type
        c.mav.mission_item_int_send(1, 1, *items[m.seq])


def download(c):
    c.mav.mission_request_list_send(1, 1, 0)
    count = c.recv_match(type="MISSION_COUNT", blocking=True, timeout=REPLY_S).count
    out = []
    for seq in range(count):
        c.mav.mission_request_int_send(1, 1, seq, 0)
        m = c.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=REPLY_S)
        assert m.seq == seq
        out.append((m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3,
                    m.param4, m.x, m.y, m.z, m.mission_type))
    c.mav.mission_ack_send(1, 1, 0, 0)
    return out


def item(seq, frame, cmd, p=(0, 0, 0, 0), lat=0.0, lon=0.0, z=0.0):
    return (seq, frame, cmd, int(seq == 0), 1, *p, int(round(lat * 1e7)), int(round(lon * 1e7)), z, 0)


@pytest.mark.parametrize("served", [dict(cruise=8.0, climb=5.0, land_speed=3.0)], indirect=True)
def test_arm_takeoff_mission_items_reached_then_landed(served):
    lat0, lon0 = 47.397742, 8.545594
    dlat = 20.0 / 111_200.0
    dlon = 20.0 / (111_200.0 * math.cos(math.radians(lat0)))
    items = [item(0, 6, 22, (NAN, NAN, NAN, NAN), z=5.0),
             item(1, 2, 178, (1, 10.0, -1, 0)),
             item(2, 2, 206, (5.0, 0, 1, 0)),                       # a photo every 5 m
             item(3, 6, 16, (0, 1, 0, NAN), lat0 + dlat, lon0, 5.0),
             item(4, 3, 16, (0, 1, 0, NAN), lat0 + dlat, lon0 + dlon, 5.0),
             item(5, 2, 206, (0.0, 0, 1, 0)),
             item(6, 6, 21, (0, 0, 0, NAN), lat0 + dlat, lon0 + dlon, 0.0)]
    assert served.command(400, 1) == 0
    assert served.command(22, NAN, 0, 0, NAN, NAN, NAN, 488.0 + 3.0) == 0
    assert served.landed_state(2) is not None
    assert upload(served.c, items) == 0
    got = download(served.c)
    assert len(got) == len(items)
    for a, b in zip(got, items):
        assert a[:5] == b[:5] and a[9:11] == b[9:11] and a[11] == pytest.approx(b[11])
        assert all((math.isnan(x) and math.isnan(y)) or x == pytest.approx(y) for x, y in zip(a[5:9], b[5:9]))
    assert served.command(176, 1 | 4 | 8 | 16, 4, 4) == 0          # AUTO.MISSION, as MAVSDK starts a mission
    reached, t0 = [], time.monotonic()
    while len(reached) < len(items) and time.monotonic() - t0 < 30:   # about 6 s of flight
        m = served.recv("MISSION_ITEM_REACHED", 1.0)
        if m is not None:
            reached.append(m.seq)
    assert reached == list(range(len(items)))
    assert served.recv("MISSION_CURRENT", cond=lambda m: m.mission_state == 5) is not None
    assert served.landed_state(1) is not None
    assert served.recv("HEARTBEAT", cond=lambda m: not m.base_mode & 128) is not None   # auto-disarmed
    with served.loop.lock:
        pos, photos = served.vehicle.pos.copy(), len(served.vehicle.photos)
    assert np.allclose(pos, [20.0, 20.0, 0.0], atol=0.5)
    assert 7 <= photos <= 9            # 40 m of legs, one photo per 5 m
    assert served.ep.counts["malformed"] == 0


def test_parameters_round_trip_with_types(served):
    served.c.mav.param_request_list_send(1, 1)
    values = {}
    while (m := served.recv("PARAM_VALUE")) is not None:   # the whole list, or what came of it
        values[m.param_id] = m
        if len(values) == m.param_count:
            break
    count = next(iter(values.values())).param_count
    assert len(values) == count and sorted(m.param_index for m in values.values()) == list(range(count))
    assert values["MAV_SYS_ID"].param_type == 6 and bytewise_int(values["MAV_SYS_ID"].param_value) == 1
    echo = served.set_param("MPC_XY_CRUISE", 7.25, 9)
    assert echo.param_type == 9 and echo.param_value == pytest.approx(7.25)
    echo = served.set_param("COM_OBL_RC_ACT", 4, 6)
    assert echo.param_type == 6 and bytewise_int(echo.param_value) == 4
    served.c.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
    assert served.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_XY_CRUISE").param_value == pytest.approx(7.25)
    served.c.mav.param_request_read_send(1, 1, b"", values["COM_OBL_RC_ACT"].param_index)
    assert bytewise_int(served.recv("PARAM_VALUE").param_value) == 4
    assert served.set_param("NO_SUCH_PARAM", 1.0, 9, timeout=2.0) is None
    assert served.set_param("BAT1_CAPACITY", 0.0, 9).param_value == pytest.approx(5000.0)   # refused, echoed
    with served.loop.lock:
        assert served.vehicle.table.get("MPC_XY_CRUISE") == pytest.approx(7.25)
        assert served.ep.params.value("COM_OBL_RC_ACT") == 4


@pytest.mark.parametrize("served", [dict(climb=6.0)], indirect=True)
def test_offboard_velocity_then_loss_failsafe(served):
    served.set_param("COM_FAIL_ACT_T", 0.5, 9)
    served.set_param("COM_OBL_RC_ACT", 4, 6)                      # land after the hold
    assert served.command(176, 1, 6, 0) == 2                      # no setpoint stream yet: DENIED
    assert served.command(400, 1) == 0
    assert served.command(22, NAN, 0, 0, NAN, NAN, NAN, 488.0 + 3.0) == 0
    assert served.landed_state(2) is not None

    def velocity_north(seconds, check_mode=False):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            served.c.mav.set_position_target_local_ned_send(0, 1, 1, 1, 2503, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.05)

    velocity_north(0.5)
    with served.loop.lock:
        n0 = served.vehicle.pos[0]
    assert served.command(176, 1, 6, 0) == 0
    velocity_north(2.0)
    with served.loop.lock:
        n1, mode = served.vehicle.pos[0], served.vehicle.mode
    assert mode is Mode.OFFBOARD
    assert n1 - n0 == pytest.approx(4.0, abs=0.8)
    t_lost = time.monotonic()
    t_hold = t_land = None
    while time.monotonic() - t_lost < 3.0 and t_land is None:
        with served.loop.lock:
            mode = served.vehicle.mode
        if mode is Mode.HOLD and t_hold is None:
            t_hold = time.monotonic() - t_lost
        if mode is Mode.LAND:
            t_land = time.monotonic() - t_lost
        time.sleep(0.01)
    assert t_hold == pytest.approx(1.0, abs=0.3)                 # COM_OF_LOSS_T
    assert t_land == pytest.approx(1.5, abs=0.3)                 # + COM_FAIL_ACT_T
    assert served.recv("STATUSTEXT", cond=lambda m: "offboard lost" in m.text) is not None
    assert served.recv("HEARTBEAT", cond=lambda m: m.system_status == 5) is not None   # CRITICAL: in failsafe
    assert served.ep.counts["setpoints"] >= 45


KEY = key_from_passphrase("swarmgnc test key")


@pytest.mark.parametrize("served", [dict(key=KEY, client_key=KEY)], indirect=True)
def test_signing_accepts_signed_ignores_unsigned_and_wrong(served):
    signer = served.ep.signer
    hb = served.recv("HEARTBEAT")
    assert hb._signed                                        # telemetry is signed
    assert served.command(400, 1) == 0 and signer.accepted == 1
    served.c.mav.signing.sign_outgoing = False
    assert served.command(400, 0, timeout=0.6) is None and signer.ignored_unsigned == 1
    served.c.mav.param_request_read_send(1, 1, b"MAV_SYS_ID", -1)   # reads need no signature
    assert served.recv("PARAM_VALUE") is not None
    served.c.mav.signing.sign_outgoing = True
    served.c.mav.signing.secret_key = key_from_passphrase("another key")
    assert served.command(400, 0, timeout=0.6) is None and signer.ignored_bad == 1
    served.c.mav.signing.secret_key = KEY
    frame = served.c.mav.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0).pack(served.c.mav)
    served.c.write(frame)
    assert served.recv("COMMAND_ACK", cond=lambda m: m.command == 400).result == 0
    served.c.write(frame)                                    # a replay of an accepted frame
    assert served.recv("COMMAND_ACK", 0.6, lambda m: m.command == 400) is None
    assert (signer.accepted, signer.ignored_unsigned, signer.ignored_bad) == (2, 1, 2)
    peer = served.ep.peer
    intruder = mavutil.mavlink_connection(f"udpout:127.0.0.1:{served.ep.port}", source_system=200)
    intruder.mav.heartbeat_send(6, 8, 0, 0, 4)                # unsigned: must not take the telemetry
    time.sleep(0.2)
    intruder.close()
    assert served.ep.peer == peer and served.ep.counts["messages"] > 0
    with served.loop.lock:
        assert not served.vehicle.armed


def test_malformed_packets_are_counted_not_fatal(served):
    c, ep = served.c, served.ep
    good = c.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(c.mav)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = (0x39, 0x30, 0x00)                        # message id 12345, which no dialect has
    for junk in (b"\x00\x01garbage", good[:9], bytes(bad_crc), bytes(unknown), b"\xfd\xff\x04"):
        c.write(junk)
    c.mav.command_long_send(1, 1, 400, 0, NAN, 0, 0, 0, 0, 0, 0)    # NaN arm flag: DENIED, not a crash
    assert served.recv("COMMAND_ACK", cond=lambda m: m.command == 400).result == 2
    c.mav.command_int_send(1, 1, 6, 192, 0, 0, NAN, 0, 0, NAN, 2**31 - 1, -2**31, NAN)
    assert served.recv("COMMAND_ACK", cond=lambda m: m.command == 192) is not None
    c.mav.mission_item_int_send(1, 1, 3, 6, 16, 0, 1, 0, 0, 0, 0, 0, 0, 5.0)   # no upload running: ignored
    assert served.command(224, math.inf) == 2
    c.write(good)
    assert served.recv("COMMAND_ACK", cond=lambda m: m.command == 400).result == 0
    time.sleep(0.1)
    assert ep.counts["malformed"] >= 4 and ep.counts["unknown"] == 1
    assert served.loop._thread.is_alive()


def run_mavsdk_client(run: str):
    """The FakeVehicle on the API link here, tests/mavsdk_client.py `run` in a subprocess; its JSON, the vehicle."""
    pytest.importorskip("mavsdk")
    import json
    import subprocess
    import sys
    from pathlib import Path
    cport = free_port()
    v = FakeVehicle(cruise=10.0, climb=5.0, land_speed=3.0, rtl_alt=5.0)
    ep = VehicleEndpoint(v, 0, "api", local_port=0, remote=("127.0.0.1", cport))
    loop = RealTimeLoop(ep, v).start()
    try:
        p = subprocess.run([sys.executable, str(Path(__file__).with_name("mavsdk_client.py")), str(cport), run],
                           capture_output=True, text=True, timeout=180)
    finally:
        loop.stop()
        ep.close()
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1]), v, ep


def test_mavsdk_client_flies_a_mission_and_returns():
    """MAVSDK-Python 4 in a subprocess: telemetry, parameters, upload, arm, takeoff, mission, RTL."""
    out, v, ep = run_mavsdk_client("mission")
    assert out["connected"] and out["landed_state"] == "ON_GROUND" and out["flight_mode"] == "HOLD"
    assert out["position"] == pytest.approx([47.397742, 8.545594, 0.0], abs=1e-6)
    assert out["battery_percent"] == pytest.approx(100.0, abs=1.0)
    assert 35 <= out["position_hz"] <= 60               # GLOBAL_POSITION_INT on the API link: 50 Hz
    assert out["cruise"] == pytest.approx(9.0) and out["obl_act"] == 3
    assert out["downloaded"] == 3
    assert out["progress"][-1] == [3, 3] and out["finished"]
    assert [c for c, _ in out["progress"]] == sorted(c for c, _ in out["progress"])
    assert out["rtl_mode"] == "RETURN_TO_LAUNCH"
    assert out["landed_at"] == pytest.approx([0.0, 0.0], abs=0.5)
    assert len(v.photos) == 2 and v.pos[2] == 0.0 and v.mode is Mode.RTL
    assert ep.counts["malformed"] == 0


# land at 1 m/s: the 4 m descent lasts 4 s, so the 1 Hz EXTENDED_SYS_STATE shows LANDING however late it comes
@pytest.mark.parametrize("served", [dict(cruise=10.0, climb=6.0, land_speed=1.0)], indirect=True)
def test_commands_reposition_set_mode_speed_and_land(served):
    c = served.c
    assert served.command(400, 0) == 0                          # disarm on the ground: accepted
    assert served.command(22, NAN, 0, 0, NAN, NAN, NAN, 488.0 + 3.0) == 0   # takeoff before arming, as QGC does
    assert served.mode()[0] is Mode.TAKEOFF
    assert served.command(400, 1) == 0
    assert served.landed_state(2) is not None
    assert served.command(400, 0) == 2                          # disarm in the air without force: DENIED
    lat, lon = 47.397742 + 10.0 / 111_200.0, 8.545594           # 10 m north, 4 m up (relative frame 6)
    c.mav.command_int_send(1, 1, 6, 192, 0, 0, -1, 1, 0, NAN, int(lat * 1e7), int(lon * 1e7), 4.0)
    assert served.recv("COMMAND_ACK", cond=lambda m: m.command == 192).result == 0
    assert served.until(lambda: served.vehicle.mode is Mode.HOLD   # there after about 1 s at 10 m/s
                        and np.allclose(served.vehicle.pos, [10.0, 0.0, -4.0], atol=0.2)), served.vehicle.pos
    assert served.command(178, 1, 2.5, -1, 0) == 0
    with served.loop.lock:
        assert served.vehicle.speed == 2.5
    c.mav.set_mode_send(1, 1, Mode.LAND.custom_mode)            # SET_MODE #11 with the packed custom mode
    assert served.recv("COMMAND_ACK", cond=lambda m: m.command == 11).result == 0
    assert served.landed_state(4, 3.0) is not None   # during the 4 s descent
    assert served.landed_state(1) is not None
    assert served.mode() == (Mode.LAND, True)
    assert served.command(176, 0, 4, 3) == 3                    # no custom-mode bit: UNSUPPORTED
    assert served.command(176, 1, 1, 0) == 3                    # MANUAL has no meaning here


def test_mission_protocol_details(served):
    c = served.c
    items = [item(0, 6, 22, (NAN, NAN, NAN, NAN), z=5.0), item(1, 6, 16, (0, 1, 0, NAN), 47.3978, 8.5456, 5.0),
             item(2, 2, 20)]
    c.mav.mission_count_send(1, 1, len(items), 0)
    first = served.recv("MISSION_REQUEST_INT")
    again = served.recv("MISSION_REQUEST_INT", 1.0)             # unanswered: re-requested after 0.25 s
    assert first.seq == again.seq == 0
    for seq in range(len(items)):
        if seq:
            assert served.recv("MISSION_REQUEST_INT", cond=lambda m: m.seq == seq) is not None
        c.mav.mission_item_int_send(1, 1, *items[seq])
    assert served.recv("MISSION_ACK").type == 0
    c.mav.mission_set_current_send(1, 1, 2)
    cur = served.recv("MISSION_CURRENT", cond=lambda m: m.seq == 2)
    assert cur is not None and cur.total == 3 and cur.mission_state == 2      # NOT_STARTED
    assert served.command(224, 1) == 0 and served.recv("MISSION_CURRENT", cond=lambda m: m.seq == 1)
    c.mav.mission_request_int_send(1, 1, 7, 0)
    assert served.recv("MISSION_ACK").type == 13                # INVALID_SEQUENCE
    bad = [item(0, 6, 31000)]                                   # a command the vehicle does not fly
    c.mav.mission_count_send(1, 1, 1, 0)
    served.recv("MISSION_REQUEST_INT")
    c.mav.mission_item_int_send(1, 1, *bad[0])
    assert served.recv("MISSION_ACK").type == 3                 # UNSUPPORTED, and the old mission stays
    assert len(served.ep.missions.mission) == 3
    wrong_frame = item(0, 1, 16)                                # a waypoint in a local frame
    c.mav.mission_count_send(1, 1, 1, 0)
    served.recv("MISSION_REQUEST_INT")
    c.mav.mission_item_int_send(1, 1, *wrong_frame)
    assert served.recv("MISSION_ACK").type == 2                 # UNSUPPORTED_FRAME
    c.mav.mission_clear_all_send(1, 1, 0)
    assert served.recv("MISSION_ACK").type == 0
    c.mav.mission_request_list_send(1, 1, 0)
    assert served.recv("MISSION_COUNT").count == 0
    assert served.recv("MISSION_CURRENT", cond=lambda m: m.mission_state == 1) is not None   # NO_MISSION
    assert served.command(300, 0, 0) == 2                       # nothing to start: DENIED


class _Msg:
    def __init__(self, **kw):
        self.__dict__.update(kw)


LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
EAST = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])   # yaw 90°


def test_setpoint_masks_and_frames():
    from swarmgnc.mavlink import offboard as ob
    base = dict(x=1.0, y=2.0, z=-3.0, vx=0.5, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=0.3, yaw_rate=0.1)
    sp = ob.from_local(_Msg(coordinate_frame=1, type_mask=2552, **base), LEVEL)     # MAVSDK position NED
    assert np.allclose(sp.position, [1, 2, -3]) and sp.velocity is None and sp.yaw == 0.3 and sp.yaw_rate is None
    sp = ob.from_local(_Msg(coordinate_frame=1, type_mask=2503, **base), LEVEL)     # MAVSDK velocity NED
    assert sp.position is None and np.allclose(sp.velocity, [0.5, 0, 0]) and sp.yaw == 0.3
    sp = ob.from_local(_Msg(coordinate_frame=8, type_mask=1479, **base), EAST)   # body velocity, yaw 90°
    assert sp.position is None and np.allclose(sp.velocity, [0, 0.5, 0]) and sp.yaw_rate == 0.1
    sp = ob.from_local(_Msg(coordinate_frame=1, type_mask=0b110111111110, **base), LEVEL)  # x only
    assert sp.position[0] == 1.0 and np.isnan(sp.position[1:]).all()
    assert ob.from_local(_Msg(coordinate_frame=7, type_mask=2552, **base), LEVEL) is None     # a frame PX4 refuses
    assert ob.from_local(_Msg(coordinate_frame=1, type_mask=512 | 7 | 56, **base), LEVEL) is None   # force
    g = dict(base, lat_int=int(47.3978 * 1e7), lon_int=int(8.5456 * 1e7), alt=10.0)
    g.pop("x"), g.pop("y"), g.pop("z")
    sp = ob.from_global(_Msg(coordinate_frame=6, type_mask=2552, **g), lambda la, lo, a: (la, lo, a), 488.0)
    assert np.allclose(sp.position, [47.3978, 8.5456, 498.0])
    assert ob.from_global(_Msg(coordinate_frame=1, type_mask=2552, **g), lambda *a: a, 488.0) is None


def test_px4s_accepted_and_flown_type_masks():
    """PX4's two steps (offboard.py): the receiver refuses FORCE with an acceleration and yaw alone; the
    position controller flies only setpoints with every axis covered and x, y paired."""
    from swarmgnc.mavlink import offboard as ob
    base = dict(x=1.0, y=2.0, z=-3.0, vx=0.5, vy=0.0, vz=0.0, afx=0.2, afy=-0.1, afz=0.0, yaw=0.3, yaw_rate=0.1)

    def local(mask, frame=1, q=LEVEL):
        return ob.from_local(_Msg(coordinate_frame=frame, type_mask=mask, **base), q)
    acc_only = local(0b110000111111)                      # MAVSDK set_acceleration_ned: 3135
    assert acc_only.position is None and acc_only.velocity is None
    assert np.allclose(acc_only.acceleration, [0.2, -0.1, 0])
    full = local(0)                                       # position, velocity and acceleration: feed-forwards
    assert all(v is not None for v in (full.position, full.velocity, full.acceleration)) and full.yaw == 0.3
    assert local(0b001111111111) is None                  # yaw and yaw rate alone: "invalid", no proof of life
    assert local(0b111111111111) is None
    assert local(512 | 0b110000111111) is None            # force
    assert local(512 | 0b110111000111) is not None        # FORCE set but no acceleration given: PX4 takes it
    body = local(0b110111000000 | 1 << 4, frame=8, q=EAST)   # body frame, vy masked: PX4 drops the whole velocity
    assert body is None                                   # (position ignored too: nothing left)
    body = local(0b110000000111, frame=8, q=EAST)         # body velocity and acceleration: rotated by the attitude
    assert np.allclose(body.velocity, [0, 0.5, 0]) and np.allclose(body.acceleration, [0.1, 0.2, 0])
    assert local(0x2000 | 2552).position is not None      # old PX4's "land" bit: read by nobody now
    # flown, or PX4's failsafe setpoint (stop)
    assert ob.flyable(acc_only) and ob.flyable(full) and ob.flyable(local(2552)) and ob.flyable(local(2503))
    assert ob.flyable(local(0b110111111000 ^ 0b100100))   # x, y positions and a z velocity: every axis covered
    assert not ob.flyable(local(0b110111111110))          # x only
    assert not ob.flyable(local(0b110111111100))          # x and y, nothing for z
    assert not ob.flyable(local(0b110111110101 ^ 0b10000))   # x position with y velocity: not paired
    g = dict(base, lat_int=int(47.3978 * 1e7), lon_int=int(8.5456 * 1e7), alt=10.0)
    g.pop("x"), g.pop("y"), g.pop("z")
    part = ob.from_global(_Msg(coordinate_frame=6, type_mask=0b110111111100 ^ 0b100000, **g),
                          lambda la, lo, a: (la, lo, a), 488.0)   # lat/lon without alt: PX4 takes none of it
    assert part.position is None and np.allclose(part.velocity, [np.nan, np.nan, 0.0], equal_nan=True)


def test_acceleration_yaw_rate_and_refused_masks_flown_by_pymavlink(served):
    """An acceleration-only stream accelerates the vehicle at about that rate with a yaw rate turning it; the
    masks PX4 refuses are ignored and counted, the ones it would not fly stop it (counted too)."""
    assert served.command(400, 1) == 0
    assert served.command(22, NAN, 0, 0, NAN, NAN, NAN, 488.0 + 3.0) == 0
    assert served.landed_state(2) is not None
    time.sleep(1.0)

    def stream(seconds, mask, *, a=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0), yaw_rate=0.0) -> int:
        end, sent = time.monotonic() + seconds, 0
        while time.monotonic() < end:
            served.c.mav.set_position_target_local_ned_send(0, 1, 1, 1, mask, 0, 0, 0, *v, *a, 0, yaw_rate)
            sent += 1
            time.sleep(0.05)
        return sent

    acc, hold = 0b010000111111, 0b110111000111          # acceleration and yaw rate; velocity
    stream(0.5, hold)
    assert served.command(176, 1, 6, 0) == 0
    with served.loop.lock:   # the vehicle's own clock: a loaded machine steps it late, not less
        v0, yaw0, t0 = served.vehicle.vel.copy(), served.vehicle.yaw, served.vehicle._t
    stream(1.5, acc, a=(1.0, 0.0, 0.0), yaw_rate=0.5)
    with served.loop.lock:
        v1, yaw1, mode, t1 = served.vehicle.vel.copy(), served.vehicle.yaw, served.vehicle.mode, served.vehicle._t
    dt = t1 - t0
    assert mode is Mode.OFFBOARD
    assert (v1 - v0)[0] == pytest.approx(dt, rel=0.15) and abs((v1 - v0)[1]) < 1e-6
    assert yaw1 - yaw0 == pytest.approx(0.5 * dt, rel=0.15)
    before = dict(served.ep.counts)
    forced = stream(0.5, 512 | 0b110000111111, a=(5.0, 0.0, 0.0))   # force: refused, so the vehicle coasts on
    unflyable = stream(0.3, 0b110111111100, v=(3.0, 0.0, 0.0))      # x and y, nothing for z: PX4 would stop it
    served.until(lambda: served.ep.counts["setpoints_unflyable"] - before.get("setpoints_unflyable", 0) >= unflyable)
    with served.loop.lock:   # (after the endpoint's last poll)
        v2 = served.vehicle.vel.copy()
    counts = served.ep.counts
    # every one of them, and nothing else (localhost UDP at 20 Hz loses none)
    assert counts["setpoints_rejected"] - before.get("setpoints_rejected", 0) == forced
    assert counts["setpoints_unflyable"] - before.get("setpoints_unflyable", 0) == unflyable
    assert np.allclose(v2, 0.0)
    # the refused ones kept nothing alive: still OFFBOARD only thanks to the unflyable ones (proof of life)
    assert served.mode()[0] is Mode.OFFBOARD


def test_offboard_landing_on_a_setpoint_then_auto_disarm(served):
    """A position setpoint at the ground lands the vehicle in OFFBOARD; COM_DISARM_LAND later it disarms."""
    assert served.command(400, 1) == 0
    assert served.command(22, NAN, 0, 0, NAN, NAN, NAN, 488.0 + 1.0) == 0
    assert served.landed_state(2) is not None
    time.sleep(0.5)
    end = time.monotonic() + 10.0   # a unit-gain position loop: 1 m to within GROUND_TOL_M in about 4 s
    landed_at = disarmed_at = None
    while time.monotonic() < end and disarmed_at is None:
        served.c.mav.set_position_target_local_ned_send(0, 1, 1, 1, 2552, 0, 0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)
        if served.vehicle.mode is not Mode.OFFBOARD:
            served.command(176, 1, 6, 0, timeout=0.2)
        with served.loop.lock:   # the vehicle's own clock: a loaded machine steps it late, not less
            landed, armed, now = served.vehicle.landed, served.vehicle.armed, served.vehicle._t
        if landed == 1 and landed_at is None and served.vehicle.mode is Mode.OFFBOARD:
            landed_at = now
        if landed_at is not None and not armed:
            disarmed_at = now
        time.sleep(0.05)
    assert landed_at is not None and disarmed_at is not None
    assert disarmed_at - landed_at == pytest.approx(2.0, abs=0.15)   # COM_DISARM_LAND, read every 50 ms
    assert served.vehicle.mode is Mode.OFFBOARD and served.vehicle.pos[2] == 0.0


def test_takeoff_at_the_default_climb_leaves_the_ground_at_the_runners_rate():
    """Stepped every 5 ms (RealTimeLoop's 200 Hz) a takeoff at the default 3 m/s rises 1.5 cm a step, under the
    2 cm within which a vehicle at rest is put on the ground: it climbs (it used to be snapped back every step and
    stay on the ground until a step came late) and lands again on a LAND."""
    from swarmgnc.mavlink.vehicle import LandedState
    v = FakeVehicle()
    assert v.arm() and v.takeoff(v.home[2] + 3.0)
    for k in range(1, 401):   # 2 s
        v.step(k * 0.005)
    assert v.pos[2] == pytest.approx(-3.0, abs=0.06) and v.landed == LandedState.IN_AIR and v.mode is Mode.HOLD
    assert v.land()
    for k in range(401, 1401):  # 3 m at 1 m/s, then on the ground
        v.step(k * 0.005)
    assert v.pos[2] == 0.0 and v.landed == LandedState.ON_GROUND


def test_sitl_ports_and_bad_ids():
    from swarmgnc.mavlink.ports import sitl_ports
    assert (sitl_ports(0, "api").local, sitl_ports(0, "api").remote, sitl_ports(0).sysid) == (14580, 14540, 1)
    assert (sitl_ports(3, "gcs").local, sitl_ports(3, "gcs").remote, sitl_ports(3).sysid) == (18573, 14550, 4)
    assert sitl_ports(12, "api").remote == 14549
    with pytest.raises(ValueError, match="instance"):
        sitl_ports(-1)
    with pytest.raises(ValueError, match="link"):
        sitl_ports(0, "radio")
    with pytest.raises(ValueError, match="ids"):
        VehicleEndpoint(FakeVehicle(), local_port=0, sysid=0)


def test_mavsdk_offboard_velocity():
    """MAVSDK Offboard: 2 m/s north for 3 s at its 20 Hz setpoint stream, then stop → Hold."""
    out, v, ep = run_mavsdk_client("offboard")
    assert out["mode_during"] == "OFFBOARD" and out["active"] and out["mode_after"] == "HOLD"
    assert out["north_m"] == pytest.approx(6.0, abs=1.0)
    assert 70 <= ep.counts["setpoints"] <= 95                  # 20 Hz for 1 s before the switch and 3 s in it


WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t5.0\t1
2\t0\t3\t16\t0\t1\t0\t0\t47.3978769\t8.545594\t5.0\t1
3\t0\t3\t21\t0\t0\t0\t0\t47.3978769\t8.545594\t0.0\t1
"""


def test_mavproxy_loads_a_waypoint_file_and_the_vehicle_completes_it(tmp_path):
    """MAVProxy (its own process, fed on stdin): wp load, arm, AUTO.MISSION, the mission completes."""
    from mavproxy_driver import MavProxy
    (tmp_path / "wp.txt").write_text(WPL)
    cport = free_port()
    v = FakeVehicle(cruise=10.0, climb=5.0, land_speed=3.0)
    ep = VehicleEndpoint(v, 0, "gcs", local_port=0, remote=("127.0.0.1", cport))
    loop = RealTimeLoop(ep, v).start()
    mp = None
    try:
        mp = MavProxy(cport, tmp_path)
        assert mp.expect("online system 1", 60.0)   # MAVProxy's start: seconds on a loaded machine
        mp.send(f"wp load {tmp_path / 'wp.txt'}")
        assert mp.expect("MISSION_ACK: TYPE_MISSION: ACCEPTED")
        mp.send("arm throttle")
        assert mp.expect("ARMED")
        # `mode MISSION` fails in MAVProxy 1.8 for PX4 (it passes pymavlink's mode tuple as a float),
        # so the mode is set the way pymavlink's set_mode_px4 means to: DO_SET_MODE base, main 4, sub 4
        mp.send("long DO_SET_MODE 29 4 4")
        assert mp.expect("Mission finished", 15.0)
        assert mp.expect("waypoint 3")
    finally:
        if mp is not None:
            mp.close()
        loop.stop()
        ep.close()
    assert [it.command for it in ep.missions.mission] == [16, 22, 16, 21]
    assert v.mission_state.name == "COMPLETE" and np.allclose(v.pos[:2], [15.0, 0.0], atol=0.3)

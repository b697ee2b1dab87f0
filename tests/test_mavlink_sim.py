"""`swarmgnc run SCENARIO --mavlink` in a subprocess, flown by real clients (issue 13, item 1).

Each test starts the run on 127.0.0.1 (any free local port, the drones sending to free ports the clients listen
on), flies it with MAVSDK-Python in subprocesses (tests/mavsdk_sim_client.py) or pymavlink, stops it with
SIGTERM and reads its metrics.json. The runs go faster than real time (``--speed``); the protocol's times are
simulated seconds, so they scale with it.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

mavutil = pytest.importorskip("pymavlink.mavutil")

HERE = Path(__file__).parent
ORIGIN = "{lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}"
# a cold kernel cache compiles for minutes before the first tick (jit.py); a warm one starts in seconds
READY_TIMEOUT_S = 900.0


def scenario(tmp_path: Path, positions, tasks: str = "[]") -> Path:
    robots = "\n".join(f"  - {{id: d{k + 1}, kind: quadrotor, preset: aero, initial: {{position: [{n}, {e}, 0.0]}}, "
                       f"state_source: estimated}}" for k, (n, e) in enumerate(positions))
    path = tmp_path / "live.yaml"
    path.write_text(f"name: live\ndescription: drones waiting for ground stations\nworld:\n  origin: {ORIGIN}\n"
                    f"robots:\n{robots}\ntasks: {tasks}\n"
                    "run: {duration_s: 60, physics_hz: 500, guidance_hz: 50, log_hz: 10}\n")
    return path


def free_ports(n: int) -> int:
    """A base port with n consecutive free UDP ports on 127.0.0.1."""
    for _ in range(200):
        base = random.randint(20000, 60000 - n)
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP ports")


def env():
    """The subprocesses import the swarmgnc this test imports (a checkout's src/ or the installed one): the same
    files, so the compiled kernels cached for one serve the other."""
    import swarmgnc

    root = str(Path(swarmgnc.__file__).resolve().parents[1])
    e = dict(os.environ, NUMBA_NUM_THREADS="1")
    e["PYTHONPATH"] = os.pathsep.join([root] + ([e["PYTHONPATH"]] if e.get("PYTHONPATH") else []))
    return e


class LiveRun:
    """`swarmgnc run FILE --mavlink` in a subprocess; `stop()` ends it (SIGTERM) and returns its metrics."""

    def __init__(self, tmp_path: Path, yaml: Path, n: int, speed: float, duration: float = 600.0, extra=()):
        self.out_dir, self.remote = tmp_path / "run", free_ports(n)
        self.p = subprocess.Popen([sys.executable, "-m", "swarmgnc.cli", "run", str(yaml), "--mavlink", "--quiet",
                                   "--speed", str(speed), "--duration", str(duration), "--mavlink-port-base", "0",
                                   "--mavlink-remote-base", str(self.remote), "--out", str(self.out_dir), *extra],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env())
        self.lines, self.err = [], []
        threading.Thread(target=lambda: self.lines.extend(iter(self.p.stdout.readline, "")), daemon=True).start()
        threading.Thread(target=lambda: self.err.extend(iter(self.p.stderr.readline, "")), daemon=True).start()
        end = time.monotonic() + READY_TIMEOUT_S
        while not any("mavlink: ready" in ln for ln in self.lines):
            if self.p.poll() is not None or time.monotonic() > end:
                self.p.kill()
                raise AssertionError("the run never became ready: " + "".join(self.err)[-2000:])
            time.sleep(0.1)

    def stop(self) -> dict:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
        try:
            rc = self.p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.p.kill()
            raise
        assert rc in (0, 4, 130), "".join(self.err)[-2000:]
        return json.loads((self.out_dir / "metrics.json").read_text())


def mavsdk_client(port: int, speed: float, *args):
    return subprocess.Popen([sys.executable, str(HERE / "mavsdk_sim_client.py"), str(port), str(speed), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env())


def result(p, timeout=120.0) -> dict:
    out, err = p.communicate(timeout=timeout)
    assert p.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def test_mavsdk_flies_a_survey_offboard_and_returns(tmp_path):
    """One drone: telemetry, parameters, a lawn-mower mission to completion, 5 s offboard, RTL and land."""
    pytest.importorskip("mavsdk")
    speed = 3.0
    run = LiveRun(tmp_path, scenario(tmp_path, [(0.0, 0.0)]), 1, speed)
    try:
        out = result(mavsdk_client(run.remote, speed, "survey"))
    finally:
        metrics = run.stop()
    assert out["connected"] and out["landed_state"] == "ON_GROUND" and out["flight_mode"] == "HOLD"
    # the estimate at the launch point: within the navigation's error of the origin, on the ground
    assert out["position"][:2] == pytest.approx([47.397742, 8.545594], abs=2e-5)
    assert abs(out["position"][2]) < 0.5 and out["position"][3] == pytest.approx(488.0, abs=0.5)
    assert out["attitude_norm"] == pytest.approx(1.0, abs=1e-3) and out["battery_percent"] == pytest.approx(100, abs=1)
    assert out["kp_default"] == pytest.approx(1.0) and out["kp_set"] == pytest.approx(1.5)
    assert out["rtl_alt"] == pytest.approx(5.0) and out["downloaded"] == 3 and out["armed"]
    assert out["takeoff_mode"] == "TAKEOFF" and out["after_takeoff"] == "HOLD"
    assert out["takeoff_alt"] == pytest.approx(3.0, abs=0.35)
    assert out["progress"][-1] == [3, 3] and out["finished"]
    assert [c for c, _ in out["progress"]] == sorted(c for c, _ in out["progress"])
    # the last waypoint is 0 m north, 8 m east, 5 m up (acceptance radius 1 m)
    assert abs(out["mission_end"][0]) < 1.5 and out["mission_end"][1] == pytest.approx(5.0, abs=1.0)
    # 2 m/s east for 5 simulated s, less the field's acceleration ramp
    assert 7.5 < out["offboard_east_m"] < 12.5 and abs(out["offboard_north_m"]) < 1.5
    assert out["offboard_mode"] == "OFFBOARD" and out["rtl_mode"] == "RETURN_TO_LAUNCH"
    assert out["landed_at"][:2] == pytest.approx([0.0, 0.0], abs=2.5) and abs(out["landed_at"][2]) < 0.5
    m = metrics["mission"]
    assert m["collisions"] == 0 and metrics["robots"]["d1"]["distance_m"] > 60.0
    assert m["events"]["photo"] == 2   # the two TAKE_PHOTO items (IMAGE_START_CAPTURE), as swarmgnc events
    assert 40.0 <= out["position_hz"] <= 55.0 and 40.0 <= out["attitude_hz"] <= 55.0   # 50 Hz ticks cap them


def test_mavsdk_offboard_acceleration_yaw_and_landing_on_setpoints(tmp_path):
    """MAVSDK's offboard setpoints flown through the field and the safety layer: a yaw, a yaw rate, an
    acceleration through where another drone hovers (kept apart), position + velocity, a landing on a setpoint below
    the ground (landed softly, then disarmed after COM_DISARM_LAND), and LAND in offboard."""
    pytest.importorskip("mavsdk")
    speed = 3.0
    path = tmp_path / "offboard.yaml"
    path.write_text(f"name: offboard\ndescription: one drone for MAVSDK, one hovering in its way\nworld:\n"
                    f"  origin: {ORIGIN}\nrobots:\n"
                    "  - {id: d1, kind: quadrotor, preset: aero, initial: {position: [0.0, 0.0, 0.0]}}\n"
                    "  - {id: d2, kind: quadrotor, preset: aero, initial: {position: [8.0, 0.0, 0.0]}}\n"
                    "tasks:\n  - {type: takeoff, robots: [d2], altitude_m: 3.0}\n"
                    "run: {duration_s: 60, physics_hz: 500, guidance_hz: 50, log_hz: 10}\n")
    run = LiveRun(tmp_path, path, 2, speed)
    try:
        out = result(mavsdk_client(run.remote, speed, "offboard"), timeout=240.0)
    finally:
        metrics = run.stop()
    print(json.dumps(out))
    print(json.dumps({"mission": metrics["mission"], "outcome": metrics["outcome"], "d2": metrics["robots"]["d2"]}))
    assert out["mode"] == "OFFBOARD"
    # the yaw setpoint: east, from north, slewed at MC_YAWRATE_MAX and settled in 4 s
    assert abs(out["yaw0"]) < 5.0 and out["yaw_set"] == pytest.approx(90.0, abs=5.0)
    assert np.allclose(out["held"][:2], [0.0, 0.0], atol=0.5) and out["held"][2] == pytest.approx(-3.0, abs=0.3)
    # 30 deg/s for 3 s
    assert out["yaw_turned"] == pytest.approx(90.0, abs=15.0)
    # 1 m/s² for 2 s: the field follows the accelerating carrot a little behind
    assert 1.2 < out["acc_dv"][0] < 2.4 and abs(out["acc_dv"][1]) < 0.5 and abs(out["acc_dv"][2]) < 0.5
    # on through d2, hovering 8 m north: the field and the safety layer keep them apart (d2, a swarmgnc drone,
    # gives way too), as for any other command
    m = metrics["mission"]
    assert m["collisions"] == 0 and metrics["outcome"]["crashes"] == 0 and metrics["outcome"]["below_ground"] == 0
    assert m["min_separation_m"] > 0.2 and m["repulsion_active_s"] > 0.0 and out["acc_end"][0] > 8.0
    # position + velocity: at the goal, heading north again
    assert np.allclose(out["pv_error"], 0.0, atol=0.5) and abs(out["yaw_back"]) < 5.0
    # the setpoint 1 m below the ground lands it where it is (no crash, never below the ground: checked above),
    # still in OFFBOARD; COM_DISARM_LAND (2 s) later, disarmed
    # (armed is read from the 1 Hz HEARTBEAT: up to a second late)
    assert out["landed_mode"] == "OFFBOARD" and abs(out["landed_at"][2]) < 0.3
    assert np.allclose(out["landed_at"][:2], [4.0, 0.0], atol=0.7)
    assert 1.5 < out["disarm_after_s"] < 4.0
    # LAND in offboard: AUTO.LAND, landed, disarmed the same COM_DISARM_LAND later
    assert out["land_mode"] == "LAND" and 1.5 < out["land_disarm_after_s"] < 4.0
    # a descent velocity: through the flight floor (0.3 m) to the ground, landed and disarmed where it was
    assert np.allclose(out["velocity_landed_at"], [4.0, 0.0, 0.0], atol=0.5)


def test_offboard_task_flies_px4s_combinations_per_axis():
    """The offboard task's targets (no simulator): acceleration alone integrated and leashed to the drone's
    velocity, acceleration as feed-forward through k_v (or k_p), an unflyable setpoint stopping it, a setpoint at
    the ground switching the ground row to its touchdown form once the drone is slow enough across the ground
    and, landed for COM_DISARM_LAND, disarming."""
    from types import SimpleNamespace

    from swarmgnc.guidance.safety_filter import GROUND_FLIGHT, GROUND_LANDING, GROUND_NONE
    from swarmgnc.mavlink.sim_tasks import OFFBOARD_VEL_LEASH, OffboardTask
    from swarmgnc.mavlink.vehicle import Setpoint

    nan = math.nan
    sp = [None]
    gains = [(1.0, 1.0, 1.0, 1.0)]
    task = OffboardTask("d1", lambda: sp[0], True, lambda: gains[0], ground_z=0.0, disarm_s=lambda: 2.0)
    me = SimpleNamespace(position=np.array([0.0, 0.0, -3.0]), velocity=np.zeros(3), landed=False, armed=True)
    task.start(0.0, me)
    dt = 0.02
    sp[0] = Setpoint(acceleration=np.array([1.0, 0.0, 0.0]))
    for k in range(25):   # 0.5 s: integrated
        p_tar, v_tar = task.target(k * dt, dt, me, {}, None)
    assert v_tar[0] == pytest.approx(0.5) and v_tar[1] == v_tar[2] == 0.0
    for k in range(25, 100):   # 1.5 s more, the drone held back: the carrot's speed stops at the leash
        p_tar, v_tar = task.target(k * dt, dt, me, {}, None)
    assert v_tar[0] == pytest.approx(OFFBOARD_VEL_LEASH)
    me.velocity = np.array([2.0, 0.0, 0.0])   # free again: the carrot accelerates on from its own speed
    p_tar, v_tar = task.target(2.0, dt, me, {}, None)
    assert v_tar[0] == pytest.approx(OFFBOARD_VEL_LEASH + 1.0 * dt)
    sp[0] = Setpoint(position=np.array([5.0, 0.0, -3.0]), velocity=np.array([1.0, 0.0, 0.0]),
                     acceleration=np.array([0.6, 0.0, 0.4]))
    p_tar, v_tar = task.target(1.1, dt, me, {}, None)
    # 2 K_v δv carries a: v shifted by a / (2 k_v)
    assert np.allclose(p_tar, [5.0, 0.0, -3.0]) and np.allclose(v_tar, [1.3, 0.0, 0.2])
    gains[0] = (2.0, 1.0, 0.0, 1.0)   # no velocity gain in xy: the position leads by a / (2 k_p)
    p_tar, v_tar = task.target(1.2, dt, me, {}, None)
    assert np.allclose(p_tar, [5.15, 0.0, -3.0]) and np.allclose(v_tar, [1.0, 0.0, 0.2])
    sp[0] = Setpoint(position=np.array([5.0, nan, nan]))   # x alone: PX4 stops
    p_tar, v_tar = task.target(1.3, dt, me, {}, None)
    assert np.allclose(v_tar, 0.0) and task.ground_mode == GROUND_FLIGHT
    # a position setpoint at the ground while it crosses at 2 m/s: the flight row still (a touchdown at speed is a
    # crash); slower than 0.5 m/s: the touchdown row, the carrot never above the drone
    sp[0] = Setpoint(position=np.array([5.0, 0.0, 0.0]))
    task.target(1.35, dt, me, {}, None)
    assert task.ground_mode == GROUND_FLIGHT and not task.landing
    me.velocity = np.array([0.3, 0.2, 0.0])
    p_tar, v_tar = task.target(1.4, dt, me, {}, None)
    assert task.ground_mode == GROUND_LANDING and p_tar[2] == 0.0 and v_tar[2] > 0.0
    me.position = np.array([5.0, 0.0, -0.05])
    p_tar, _ = task.target(1.5, dt, me, {}, None)
    assert p_tar[2] == pytest.approx(0.25)
    me.landed = True
    t = 1.5
    while task.wants_armed and t < 10.0:
        t += dt
        task.target(t, dt, me, {}, None)
    assert task.ground_mode == GROUND_NONE and t - 1.5 == pytest.approx(2.0, abs=1.5 * dt)


def test_three_drones_cross_and_the_safety_layer_keeps_them_apart(tmp_path):
    """Three drones 24 m apart, one MAVSDK client each, missions through the same point at the same height."""
    pytest.importorskip("mavsdk")
    speed = 2.0
    r = 12.0
    launch = [(r, 0.0), (-r / 2, r * 0.866), (-r / 2, -r * 0.866)]
    run = LiveRun(tmp_path, scenario(tmp_path, launch), 3, speed)
    try:
        clients = [mavsdk_client(run.remote + k, speed, "cross", str(-2 * n), str(-2 * e))
                   for k, (n, e) in enumerate(launch)]
        outs = [result(c, timeout=150.0) for c in clients]
    finally:
        metrics = run.stop()
    for out in outs:   # each got across, to within its landing's and its navigation's error
        assert abs(out["arrived"][0]) < 3.0 and abs(out["arrived"][1]) < 3.0
    m = metrics["mission"]
    assert m["collisions"] == 0
    # they met: the smallest clearance is far below their 24 m launch spacing, and still positive
    assert 0.0 < m["min_separation_m"] < 3.0 and m["repulsion_active_s"] > 0.0


def test_pymavlink_commands_signing_and_bad_input(tmp_path):
    """pymavlink on the GCS link of a signed run: heartbeat ids, an unsigned command ignored, takeoff/land by
    COMMAND_LONG, a refused disarm in the air, unsupported commands and garbage counted, never fatal."""
    from swarmgnc.mavlink.signing import key_from_passphrase

    run = LiveRun(tmp_path, scenario(tmp_path, [(0.0, 0.0), (0.0, 6.0)]), 2, 4.0,
                  extra=("--mavlink-link", "gcs", "--mavlink-passphrase", "swarm"))
    c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{run.remote + 1}", source_system=255, source_component=190)
    key = key_from_passphrase("swarm")
    try:
        hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert hb is not None and hb.get_srcSystem() == 2 and hb.autopilot == 12 and hb.type == 2
        # after the first MAVLink 2 frame (pymavlink then rebuilds its parser): check signatures, sign nothing yet
        c.setup_signing(key, sign_outgoing=False)
        hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert hb._signed and c.mav.signing.goodsig_count > 0   # telemetry is signed with the key

        def command(cmd, *p, timeout=5.0):
            c.mav.command_long_send(2, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
            ack = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout, condition=f"COMMAND_ACK.command=={cmd}")
            return None if ack is None else ack.result

        def pump(seconds):   # read on while waiting, as a ground station does: a full socket buffer drops an ACK
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                c.recv_match(blocking=True, timeout=0.1)

        assert command(22, timeout=1.0) is None   # unsigned: ignored, not answered
        c.setup_signing(key, sign_outgoing=True)
        c.mav.heartbeat_send(6, 8, 0, 0, 4)
        end = time.monotonic() + 30
        while command(400, 1) != 0:   # refused until the navigation is ready
            assert time.monotonic() < end
            time.sleep(0.2)
        assert command(22, 0, 0, 0, float("nan"), float("nan"), float("nan"), 488.0 + 4.0) == 0
        end = time.monotonic() + 20
        alt = 0.0
        while alt < 3.7 and time.monotonic() < end:
            m = c.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2)
            alt = m.relative_alt / 1000.0 if m is not None else alt
        assert alt >= 3.7
        assert command(400, 0) == 2          # disarm in the air: denied
        assert command(31000) == 3           # unknown: unsupported
        c.write(b"\xfd\x09garbage-that-is-no-frame")
        c.write(bytes(range(256)))
        # a ground station aims drone 2 at drone 1, idle on the ground 6 m west: the safety layer keeps them apart
        nan = float("nan")
        assert command(192, -1, 0, 0, nan, 47.397742, 8.545594, 488.3) == 0
        pump(12.0 / 4.0)
        east = 6.0 / (111_200.0 * math.cos(math.radians(47.397742)))
        assert command(192, -1, 0, 0, nan, 47.397742, 8.545594 + east, 492.0) == 0   # back over its home
        pump(8.0 / 4.0)
        assert command(21) == 0              # land
        ext = None
        end = time.monotonic() + 30
        while time.monotonic() < end:
            ext = c.recv_match(type="EXTENDED_SYS_STATE", blocking=True, timeout=2)
            if ext is not None and ext.landed_state == 1:
                break
        assert ext is not None and ext.landed_state == 1
    finally:
        c.close()
        metrics = run.stop()
    counts = json.loads(next(ln for ln in run.lines if ln.startswith("mavlink: counts "))[16:])
    assert counts["d2"]["malformed"] >= 2 and counts["d2"]["cmd_31000_3"] == 1 and counts["d1"].get("messages", 0) == 0
    assert counts["d2"]["ignored_unsigned"] == 1 and counts["d2"]["signed_accepted"] >= 5
    d2 = metrics["robots"]["d2"]
    assert metrics["mission"]["collisions"] == 0 and d2["distance_m"] > 7.0 + 2 * 4.0
    assert 0.0 < d2["min_separation_m"] < 1.5   # it came close, and no closer than the layer allows
    assert metrics["robots"]["d1"]["distance_m"] < 0.5   # the other drone never left the ground


SIM_WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t4.0\t1
2\t0\t3\t16\t0\t1\t0\t0\t47.3978499\t8.545594\t4.0\t1
3\t0\t3\t21\t0\t0\t0\t0\t47.3978499\t8.545594\t0.0\t1
"""


def test_mavproxy_loads_a_waypoint_file_and_the_drone_completes_it(tmp_path):
    """MAVProxy (its own process, fed on stdin) on the GCS link: wp load, arm, AUTO.MISSION, mission finished,
    landed and disarmed."""
    from mavproxy_driver import MavProxy
    (tmp_path / "wp.txt").write_text(SIM_WPL)
    speed = 3.0
    run = LiveRun(tmp_path, scenario(tmp_path, [(0.0, 0.0)]), 1, speed, extra=("--mavlink-link", "gcs"))
    mp = None
    try:
        mp = MavProxy(run.remote, tmp_path)
        assert mp.expect("online system 1", 30.0), mp.tail()
        mp.send(f"wp load {tmp_path / 'wp.txt'}")
        assert mp.expect("MISSION_ACK: TYPE_MISSION: ACCEPTED"), mp.tail()
        end = time.monotonic() + 30.0
        while not mp.expect("ARMED", 1.0, exact=True):   # refused until the drone's navigation is ready
            assert time.monotonic() < end, mp.tail()
            mp.send("arm throttle")
        # MAVProxy 1.8's `mode MISSION` fails on a PX4 (docs/mavlink.md): DO_SET_MODE base 29, main 4, sub 4
        mp.send("long DO_SET_MODE 29 4 4")
        assert mp.expect("Mission finished", 90.0 / speed), mp.tail()
        assert mp.expect("DISARMED", 20.0, exact=True), mp.tail()
    finally:
        if mp is not None:
            mp.close()
        metrics = run.stop()
    d1 = metrics["robots"]["d1"]
    assert metrics["mission"]["collisions"] == 0 and d1["distance_m"] > 12.0 + 2 * 4.0 - 1.0


def test_mission_items_become_swarmgnc_tasks():
    """The item → task mapping alone (no run): kinds, speeds from DO_CHANGE_SPEED, positionless items, and the
    takeoff PX4 inserts before a mission started on the ground."""
    import math

    import numpy as np

    from swarmgnc.mavlink.sim_mission import FlightSettings, build_steps
    from swarmgnc.mavlink.vehicle import MissionItem

    def world(it):   # x, y: metres north / east ×1e7 here, 0 = no position; z: height above the ground
        x = math.nan if it.x == 0 and it.y == 0 else it.x / 1e7
        y = math.nan if it.x == 0 and it.y == 0 else it.y / 1e7
        return np.array([x, y, -it.z])

    s = FlightSettings(cruise=5.0, takeoff_alt=2.5, takeoff_speed=1.5, descent_speed=1.5, land_speed=0.7, rtl_alt=10.0,
                       acceptance=1.0)
    items = [MissionItem(0, 3, 22, z=6.0), MissionItem(1, 3, 178, param2=3.0),
             MissionItem(2, 3, 16, param1=2.0, x=int(20e7), y=int(4e7), z=6.0), MissionItem(3, 3, 206, param1=5.0),
             MissionItem(4, 3, 16, z=8.0), MissionItem(5, 3, 21, x=int(20e7), y=int(4e7)), MissionItem(6, 3, 20)]
    steps = build_steps(items, 0, "d1", world, np.zeros(3), True, np.zeros(3), 0.0, s)
    assert [[tk.kind for tk in st.tasks] for st in steps] == [["takeoff"], [], ["goto", "delay"], [], ["goto"],
                                                               ["land"], ["return_to_launch"]]
    assert steps[0].tasks[0].altitude_m == pytest.approx(6.0)
    goto, delay = steps[2].tasks
    assert goto.speed == 3.0 and goto.raw_waypoints[-1].tolist() == [20.0, 4.0, -6.0] and delay.seconds == 2.0
    assert steps[4].tasks[0].raw_waypoints[-1].tolist() == [20.0, 4.0, -8.0]   # no position: where it was
    assert steps[1].done and not steps[2].done   # a DO item has no task: reached as soon as it is current
    # from the ground with a waypoint first: a takeoff to MIS_TAKEOFF_ALT, then the waypoint
    later = build_steps(items, 2, "d1", world, np.zeros(3), True, np.zeros(3), 0.0, s)
    assert [tk.kind for tk in later[0].tasks] == ["takeoff", "goto", "delay"] and later[0].tasks[1].speed == 5.0
    assert later[0].tasks[0].altitude_m == pytest.approx(2.5)
    # a NaN altitude (a client's bad item) keeps the height it flies at, never a NaN target
    odd = build_steps([MissionItem(0, 3, 16, x=int(5e7), y=1, z=math.nan)], 0, "d1", world, np.array([0.0, 0.0, -3.0]),
                      False, np.zeros(3), 0.0, s)
    assert odd[0].tasks[0].raw_waypoints[-1].tolist() == pytest.approx([5.0, 1e-7, -3.0])


@pytest.mark.parametrize("argv, said", [
    (["--speed", "2"], "--speed needs --mavlink"),
    (["--mavlink-link", "gcs"], "--mavlink-link needs --mavlink"),
    (["--mavlink", "--speed", "0"], "--speed"),
    (["--mavlink", "--mavlink-link", "radio"], "--mavlink-link"),
])
def test_mavlink_options_refused_in_one_line(tmp_path, capsys, argv, said):
    from swarmgnc.cli import main

    with contextlib.suppress(SystemExit):
        assert main(["run", str(scenario(tmp_path, [(0.0, 0.0)])), "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and said in err[0]


def test_parameters_reach_the_guidance_or_are_refused():
    """SG_* gains change the drone's row of the potential field in flight; out-of-range values, unknown names and
    non-positive flight settings are refused and leave everything as it was."""
    import numpy as np

    from swarmgnc.guidance import potential_field as pf
    from swarmgnc.mavlink.sim_params import SimParams

    g = pf.PotentialFieldGuidance([pf.PotentialFieldParams(), pf.PotentialFieldParams()], np.zeros(2, dtype=bool),
                                  np.full(2, 0.25), neighbour_search="brute")
    p = SimParams(g, 1)
    assert p.set("SG_KP_XY", 2.5) and g.prm[1, pf.PARAMS.k_p_xy] == 2.5 and g.prm[0, pf.PARAMS.k_p_xy] == 1.0
    assert g._prm[1, pf.PARAMS.k_p_xy] == 2.5 and g._param_group[0] != g._param_group[1]   # what the step reads
    assert p.set("SG_RHO0", 3.0) and g._reach_base == 3.0
    assert not p.set("SG_RHO0", 0.1)   # below rho_static (0.3 m): the field's own check
    assert p.get("SG_RHO0") == 3.0 and g.params[1].rho_0 == 3.0
    assert not p.set("SG_KP_XY", -1.0) and g.params[1].k_p_xy == 2.5
    assert not p.set("MPC_XY_CRUISE", 0.0) and p.get("MPC_XY_CRUISE") == 5.0
    assert not p.set("NO_SUCH_PARAM", 1.0)
    out = g.step(pf.RobotStates(np.array([[0.0, 0.0, -2.0], [10.0, 0.0, -2.0]]), np.zeros((2, 3))),
                 pf.Targets(np.array([[1.0, 0.0, -2.0], [11.0, 0.0, -2.0]]), np.zeros((2, 3))), None, 0.02)
    assert out.a_cmd[1, 0] > out.a_cmd[0, 0] > 0.0   # the stiffer attraction pulls harder toward the same offset


def test_controller_gains_are_served_and_set_the_array_the_loop_flies():
    """BS_* / SE3_* / PID_* parameters are the drone's controller's gains array: read from it, a set writes
    it (both x and y for a PID XY gain) and changes the flight from the next control step; bad values are
    refused by the controller's own checks and leave the array as it was."""
    import numpy as np

    from swarmgnc.control import backstepping as bs
    from swarmgnc.control import pid
    from swarmgnc.guidance import potential_field as pf
    from swarmgnc.guidance.paths import Circle
    from swarmgnc.mavlink.sim_params import SimParams
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig

    g = pf.PotentialFieldGuidance([pf.PotentialFieldParams()], np.zeros(1, dtype=bool), np.full(1, 0.25),
                                  neighbour_search="brute")
    gains = pid.PidGains().to_array()
    p = SimParams(g, 0, "pid", gains)
    k = pid.GAINS.k_pos
    assert p.get("PID_POS_XY") == gains[k] and p.get("PID_POS_Z") == gains[k + 2]
    assert p.set("PID_POS_XY", 0.5) and gains[k] == gains[k + 1] == 0.5 and gains[k + 2] != 0.5
    assert not p.set("PID_POS_Z", 0.0) and not p.set("PID_VEL_I_XY", -1.0) and p.set("PID_VEL_I_XY", 0.0)
    assert "BS_K1" not in {q.name for q in p.all()}   # only its own controller's

    def fly(k1=None):
        sim = QuadSim(QuadSimConfig(path=Circle(center=(0.0, 0.0, -1.2), radius=1.5), speed=1.5,
                                    state_source="truth", controller="bs", seed=5))
        sp = SimParams(g, 0, "bs", sim.robot.onboard.controller.gains)
        assert sp.get("BS_K1") == bs.BacksteppingGains().k1
        sim.advance(500)
        if k1 is not None:
            assert not sp.set("BS_K2", 0.2)   # k2 > 1/4: the controller's Lyapunov condition
            assert sp.set("BS_K1", k1) and sim.robot.onboard.controller.gains[bs.GAINS.k1] == k1
        sim.advance(2)   # the next control step
        omega = sim.omega_cmd.copy()
        sim.advance(498)
        return omega, sim.x[:3].copy()

    (w0, p0), (w1, p1) = fly(), fly(k1=6.0)
    # the loop flew the new gain: other rotor commands at once (a 1 mm error times 3× the gain), then elsewhere
    assert np.abs(w1 - w0).max() > 1e-3 and np.abs(p1 - p0).max() > 1e-5

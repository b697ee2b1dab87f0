"""Companion mode (issue 13, item 4): a scenario robot bound to an external MAVLink vehicle.

The external vehicle is `swarmgnc run ONE_DRONE --mavlink` in its own process (standing in for PX4 SITL: the
same PX4-like MAVLink 2 vehicle the MAVSDK tests fly); the mission is `swarmgnc run MISSION` in another, with
one of its three drones bound to that vehicle by `link: {mavlink: ...}`. Both run at the same `--speed`
(docs/mavlink.md: the two clocks must agree), faster than real time to keep the tests short.
"""
from __future__ import annotations

import contextlib
import json
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.comms.mavlink_url import parse
from swarmgnc.mission.schema import parse_scenario

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
from test_mavlink_sim import READY_TIMEOUT_S, LiveRun, env, free_ports, mavutil  # noqa: E402

SPEED = 3.0
# d1 and d3 fly head-on along east, the bound d2 crosses them along north: all three through the centre
LAUNCH = {"d1": (0.0, -8.0), "d2": (-8.0, 0.0), "d3": (0.0, 8.0)}


def test_url_forms_become_pymavlink_devices():
    assert parse("udp://:14540").device == "udpin:0.0.0.0:14540"
    assert parse("udpin://127.0.0.1:14541").device == "udpin:127.0.0.1:14541"
    assert parse("udpout://10.0.0.2:14550").device == "udpout:10.0.0.2:14550"
    assert parse("tcp://localhost:5760").device == "tcp:localhost:5760"
    assert parse("serial:///dev/ttyACM0:921600") == ("/dev/ttyACM0", 921600)
    assert parse("serial:///dev/ttyUSB0").baud == 57600
    for bad, why in (("14540", "SCHEME://"), ("http://x:1", "unknown scheme"), ("udp://:0", "port"),
                     ("udpout://:14550", "needs a host"), ("udp://host", "HOST:PORT")):
        with pytest.raises(ValueError, match=why):
            parse(bad)


def _scenario(robots: str, tasks: str = "[]") -> dict:
    import yaml

    return yaml.safe_load(f"name: c\nrobots:\n{robots}\ntasks: {tasks}\nrun: {{duration_s: 10}}\n")


def test_schema_validates_the_link():
    ok = parse_scenario(_scenario("  - {id: d1, kind: quadrotor, preset: aero, initial: {position: [0, 0, 0]}, "
                                  "link: {mavlink: 'udp://:14540', heartbeat_timeout_s: 2}}"), "c.yaml")
    assert ok.robots[0].link.mavlink == "udp://:14540" and ok.robots[0].link.heartbeat_timeout_s == 2.0
    cases = [("link: {mavlink: 'udp:14540'}", "expected SCHEME://ADDRESS"),
             ("link: {mavlink: 'udp://:1', timeout: 3}", "timeout"),
             ("link: {mavlink: 'udp://:1', heartbeat_timeout_s: 0}", "greater than 0")]
    for link, why in cases:
        with pytest.raises(UserError, match=why):
            parse_scenario(_scenario(f"  - {{id: d1, kind: quadrotor, preset: aero, initial: {{position: [0, 0, 0]}}, "
                                     f"{link}}}"), "c.yaml")
    with pytest.raises(UserError, match="only a drone can be bound"):
        parse_scenario(_scenario("  - {id: g1, kind: ground, preset: indoor_diffdrive, initial: {position: [0, 0, 0]}, "
                                 "link: {mavlink: 'udp://:14540'}}"), "c.yaml")


def test_a_bound_robot_is_refused_in_a_mavlink_run_and_a_silent_vehicle_in_one_line(tmp_path, capsys):
    from swarmgnc.cli import main
    from swarmgnc.mavlink.companion_link import CompanionLink

    path = tmp_path / "bound.yaml"
    path.write_text("name: bound\nrobots:\n  - {id: d1, kind: quadrotor, preset: aero, initial: {position: [0, 0, 0]},"
                    " link: {mavlink: 'udp://127.0.0.1:9'}}\ntasks: []\nrun: {duration_s: 10}\n")
    assert main(["run", str(path), "--mavlink", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "robots.d1.link: a run with a bound robot cannot also be a --mavlink run" in err and "\n" not in err
    link = CompanionLink("d1", f"udp://127.0.0.1:{free_ports(1)}", [0.0, 0.0, 0.0], 3.0)
    try:
        with pytest.raises(UserError, match=r"^robots\.d1\.link: no HEARTBEAT from udp://127\.0\.0\.1:\d+ in 0\.5 s$"):
            link.wait_ready(0.5)
    finally:
        link.close()


def _mission(tmp_path: Path, url: str, timeout_s: float = 3.0) -> Path:
    robots = []
    for rid, (n, e) in LAUNCH.items():
        link = f", link: {{mavlink: '{url}', heartbeat_timeout_s: {timeout_s}}}" if rid == "d2" else ""
        robots.append(f"  - {{id: {rid}, kind: quadrotor, preset: aero, initial: {{position: [{n}, {e}, 0.0]}}{link}}}")
    legs = "\n".join(f"  - {{type: waypoints, robots: [{rid}], speed: 2.0, waypoints: [[{-n}, {-e}, -3.0]]}}"
                     for rid, (n, e) in LAUNCH.items())
    path = tmp_path / "mission.yaml"
    path.write_text("name: companion-cross\ndescription: three drones cross, d2 an external vehicle\n"
                    "robots:\n" + "\n".join(robots) + "\ntasks:\n"
                    "  - {type: takeoff, robots: [d1, d2, d3], altitude_m: 3.0}\n" + legs + "\n"
                    "  - {type: land, robots: [d1, d2, d3]}\n"
                    "run: {duration_s: 120, physics_hz: 500, guidance_hz: 50, log_hz: 10}\n")
    return path


def _vehicle(tmp_path: Path, speed: float = SPEED) -> LiveRun:
    """The external vehicle: one drone waiting on the ground (mocap: its navigation is ready at once)."""
    path = tmp_path / "vehicle.yaml"
    path.write_text("name: vehicle\ndescription: the external vehicle\nrobots:\n"
                    "  - {id: v1, kind: quadrotor, preset: aero, initial: {position: [0.0, 0.0, 0.0]}}\ntasks: []\n"
                    "run: {duration_s: 600, physics_hz: 500, guidance_hz: 50, log_hz: 10}\n")
    (tmp_path / "vehicle").mkdir()
    return LiveRun(tmp_path / "vehicle", path, 1, speed)


class Mission:
    """`swarmgnc run MISSION --speed SPEED` in a subprocess, its output collected."""

    def __init__(self, tmp_path: Path, yaml: Path, speed: float = SPEED):
        self.out_dir = tmp_path / "mission-run"
        self.t0 = time.monotonic()
        self.p = subprocess.Popen([sys.executable, "-m", "swarmgnc.cli", "run", str(yaml), "--speed", str(speed),
                                   "--out", str(self.out_dir)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, env=env())
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(iter(self.p.stdout.readline, "")), daemon=True).start()

    def wait_for(self, text: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not any(text in ln for ln in self.lines):
            assert self.p.poll() is None and time.monotonic() < end, "".join(self.lines)[-3000:]
            time.sleep(0.05)

    def result(self, timeout: float = READY_TIMEOUT_S):   # from its start: it may compile first, as LiveRun's
        rc = self.p.wait(timeout=timeout)
        wall = time.monotonic() - self.t0
        time.sleep(0.2)   # the reader thread's last lines
        return rc, json.loads((self.out_dir / "metrics.json").read_text()), wall

    def kill(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10)


def _check_flown(rc, metrics, out: str, vehicle_metrics) -> None:
    assert rc == 0, out[-3000:]
    assert metrics["outcome"]["status"] == "ok" and metrics["mission"]["collisions"] == 0
    d2 = metrics["robots"]["d2"]
    assert d2["completed"] and d2["tasks"] == ["takeoff", "waypoints", "land"]
    # the bound drone crossed: 16 m along north and 3 m up and down, as the external vehicle's own record says
    if "behind_wall_clock_s" not in metrics["outcome"]:
        assert 20.0 < d2["distance_m"] < 32.0
    else:  # the mission fell behind its vehicle's clock (a loaded machine: CI's other worker): its headline says so
        assert "behind the wall clock" in metrics["outcome"]["headline"].split(";")[1]
    assert vehicle_metrics["robots"]["v1"]["distance_m"] == pytest.approx(d2["distance_m"], rel=0.25)
    # they met at the centre, and the safety layer kept them apart
    assert 0.0 < metrics["mission"]["min_separation_m"] < 4.0
    print("".join(ln for ln in out.splitlines(keepends=True) if ln.startswith("companion: ")))
    counts = json.loads(next(ln for ln in out.splitlines() if ln.startswith("companion: counts "))[18:])["d2"]
    assert counts["arm"] >= 1 and counts["offboard"] >= 1 and counts["land"] >= 1 and counts["setpoints"] > 500


def _mavproxy_exe() -> Path:
    exe = Path(sys.executable).with_name("mavproxy.py")
    if not exe.exists():
        pytest.skip("MAVProxy is not installed next to this Python (pip install MAVProxy)")
    return exe


@contextlib.contextmanager
def _mavproxy(tmp_path: Path, exe: Path, master_port: int, outs: int = 1):
    """MAVProxy as a router, non-interactive: from the vehicle (--master) to ``outs`` free ports (--out);
    yields the first (or all of them, with outs > 1)."""
    base = free_ports(outs)
    router = subprocess.Popen([str(exe), f"--master=udpin:127.0.0.1:{master_port}",
                               *(f"--out=udpout:127.0.0.1:{base + k}" for k in range(outs)), "--mav20",
                               "--non-interactive", f"--state-basedir={tmp_path}"], stdin=subprocess.DEVNULL,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    try:
        yield base if outs == 1 else [base + k for k in range(outs)]
    finally:
        router.terminate()
        try:
            router.wait(timeout=5)
        except subprocess.TimeoutExpired:
            router.kill()


def _fly_crossing(tmp_path: Path, label: str, mavproxy: Path | None = None) -> None:
    vehicle = _vehicle(tmp_path)
    mission = None
    try:
        route = contextlib.nullcontext(vehicle.remote) if mavproxy is None else \
            _mavproxy(tmp_path, mavproxy, vehicle.remote)
        with route as port:
            mission = Mission(tmp_path, _mission(tmp_path, f"udp://127.0.0.1:{port}"))
            rc, metrics, wall = mission.result()
    finally:
        if mission is not None:
            mission.kill()
        vm = vehicle.stop()
    print(f"companion {label}: mission {wall:.1f} s wall")
    _check_flown(rc, metrics, "".join(mission.lines), vm)


def test_a_mission_flies_one_drone_through_an_external_vehicle(tmp_path):
    """Three drones cross, d2 the external swarmgnc vehicle over UDP: the mission completes, 0 collisions."""
    _fly_crossing(tmp_path, "over UDP")


def test_the_same_through_mavproxy_as_a_router(tmp_path):
    """The same mission with MAVProxy between the mission and the vehicle."""
    _fly_crossing(tmp_path, "through MAVProxy", mavproxy=_mavproxy_exe())


def _check_let_go(rc, metrics, kind: str, why: str) -> None:
    """d2 let go of (``kind``), named first in the headline; d1 and d3 completed; no collision."""
    o = metrics["outcome"]
    assert rc == 4 and o["status"] == "failed" and o["lost"] == ["d2"] and o["collisions"] == 0
    assert re.match(rf"FAILED: 1 robot lost \(d2 at [0-9.]+ s: {why}\)", o["headline"]), o["headline"]
    # a loaded machine can stall the vehicle's process past the timeout before the loss this test makes: that one
    # is taken back (the vehicle is unchanged), so the loss the verdict names is the last one
    assert metrics["mission"]["events"][kind] >= 1
    for rid in ("d1", "d3"):
        r = metrics["robots"][rid]
        assert r["completed"] and r["distance_m"] > 20.0
    assert metrics["robots"]["d2"]["lost"] and metrics["robots"]["d2"]["completed"] is False


def test_link_loss_is_reported_first_and_the_others_carry_on(tmp_path):
    """The external vehicle dies in flight: `link_lost` leads the headline, d2 is counted lost, d1 and d3
    complete their legs and land."""
    vehicle = _vehicle(tmp_path)
    mission = None
    try:
        mission = Mission(tmp_path, _mission(tmp_path, f"udp://127.0.0.1:{vehicle.remote}", timeout_s=1.0))
        mission.wait_for("companion: d2 is system", READY_TIMEOUT_S)
        time.sleep(4.0)   # in the air, on its way
        vehicle.p.kill()
        rc, metrics, _ = mission.result()
    finally:
        if mission is not None:
            mission.kill()
        if vehicle.p.poll() is None:
            vehicle.p.kill()
    _check_let_go(rc, metrics, "link_lost", r"no HEARTBEAT for 1\.\d s")


class Relay:
    """A UDP relay on 127.0.0.1:``port`` (where the vehicle sends) to ``to_port`` (the mission) and back;
    ``cut`` drops everything both ways until ``restore``."""

    def __init__(self, port: int, to_port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.to, self.vehicle, self.open, self.running = ("127.0.0.1", to_port), None, True, True
        self.dropped = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while self.running:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (socket.timeout, OSError):
                continue
            if addr != self.to:
                self.vehicle = addr
            dst = self.vehicle if addr == self.to else self.to
            if not self.open:
                self.dropped += 1
            elif dst is not None:
                with contextlib.suppress(OSError):
                    self.sock.sendto(data, dst)

    def cut(self):
        self.open = False

    def restore(self):
        self.open = True

    def close(self):
        self.running = False
        self.thread.join(timeout=2)
        self.sock.close()


def test_a_lost_link_that_comes_back_is_taken_back(tmp_path):
    """The link through a relay is cut in flight for about 2.6 s (wall): `link_lost`; the vehicle's offboard-loss
    failsafe holds it (HOLD, CRITICAL); the HEARTBEATs come back and swarmgnc takes it back (`link_retaken`,
    OFFBOARD again), flies the task it was in (its climb or its leg, as the machine's load has it) and the rest
    again, and lands it: the mission completes, 0 collisions."""
    # at 2 × real time, not 3: the vehicle's 1 s COM_OF_LOSS_T is 0.5 s of wall clock, and both processes are
    # less often behind it on a loaded machine (a stall there is a loss too, not the one this test makes)
    speed = 2.0
    vehicle = _vehicle(tmp_path, speed)
    mission = relay = None
    port = free_ports(1)
    try:
        relay = Relay(vehicle.remote, port)
        # 2 s: a loaded machine can stall the vehicle's process for a second, which is not the loss to test
        mission = Mission(tmp_path, _mission(tmp_path, f"udp://127.0.0.1:{port}", timeout_s=2.0), speed)
        mission.wait_for("companion: d2 is system", READY_TIMEOUT_S)
        time.sleep(5.0)   # in the air, on its way
        relay.cut()
        mission.wait_for("no longer flown", 30.0)   # 2 s without a HEARTBEAT, then the mission's next tick
        time.sleep(0.6)
        relay.restore()
        rc, metrics, _ = mission.result()
    finally:
        if mission is not None:
            mission.kill()
        vm = vehicle.stop()
        if relay is not None:
            relay.close()
    out = "".join(mission.lines)
    print("".join(ln for ln in out.splitlines(keepends=True) if ln.startswith("companion: ")))
    assert relay.dropped > 20
    ev = metrics["mission"]["events"]
    print(json.dumps(ev))
    assert ev["link_lost"] == 1 and ev["link_retaken"] == 1 and "link_back" not in ev
    assert re.search(r"companion: d2 \(udp://[0-9.:]+\): HEARTBEAT back, (HOLD|OFFBOARD): taken back "
                     r"\((takeoff, )?waypoints, land again\)",
                     out), out[-3000:]
    o = metrics["outcome"]
    assert rc == 0 and o["status"] == "ok" and "lost" not in o and o["collisions"] == 0, o
    d2 = metrics["robots"]["d2"]
    assert d2["completed"] and d2["tasks"] == ["takeoff", "waypoints", "land"] and not d2.get("lost")
    counts = json.loads(next(ln for ln in out.splitlines() if ln.startswith("companion: counts "))[18:])["d2"]
    assert counts["offboard"] >= 2   # OFFBOARD asked again after the re-take
    # it got across: the vehicle's own record has the whole 16 m leg, up and down
    assert 20.0 < vm["robots"]["v1"]["distance_m"] < 34.0


def test_a_vehicle_someone_else_chose_a_mode_for_is_not_taken_back():
    """The re-take rule from the vehicle's HEARTBEAT: unchanged since the loss, or armed and in OFFBOARD or its
    failsafe's HOLD; a vehicle refused stays let go of, with a ``link_back`` event."""
    from swarmgnc.mavlink.companion import CompanionRun
    from swarmgnc.mavlink.companion_link import CompanionLink
    from swarmgnc.mavlink.modes import Mode, base_mode

    port = free_ports(1)
    ln = CompanionLink("d2", f"udp://127.0.0.1:{port}", [0.0, 0.0, 0.0], 3.0)
    px4 = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)

    def after(mode, armed, status):
        px4.mav.heartbeat_send(2, 12, base_mode(mode, armed), mode.custom_mode, status)
        end = time.monotonic() + 5.0
        while time.monotonic() < end and (ln.mode, ln.armed, ln.system_status) != (mode, armed, status):
            ln.poll()
            time.sleep(0.01)
        return ln.retakeable()

    try:
        after(Mode.OFFBOARD, True, 4)
        ln.lost()                                             # the link goes while it flies in OFFBOARD
        assert after(Mode.OFFBOARD, True, 4) is None           # the gap was shorter than its COM_OF_LOSS_T
        assert after(Mode.HOLD, True, 5) is None               # its offboard-loss failsafe holds it
        assert after(Mode.HOLD, True, 4) == "in HOLD chosen by someone else"
        assert after(Mode.POSCTL, True, 5) == "in POSCTL"      # a pilot has it
        assert after(Mode.RTL, True, 5) == "in RTL"            # its failsafe is bringing it home
        assert after(Mode.LAND, True, 5) == "in LAND"
        assert after(Mode.HOLD, False, 3) == "disarmed"
        after(Mode.HOLD, True, 4)
        ln.lost()                                             # the link goes before it ever reached OFFBOARD
        assert after(Mode.HOLD, True, 4) is None               # and nothing changed meanwhile
        assert after(Mode.POSCTL, True, 4) == "in POSCTL"
        # what the run does with it: not taken back, an event saying why, the tasks left alone
        events, taken = [], []
        run = object.__new__(CompanionRun)
        run.out, run._resume = None, {0: ["the tasks it had left"]}
        engine = type("E", (), {"ids": ["d2"], "bus": type("B", (), {"publish_event": staticmethod(events.append)})(),
                                "take_back": lambda self, rid, tasks, t: taken.append(tasks)})()
        ln.silent, ln.gone = True, "no HEARTBEAT for 2.0 s"
        after(Mode.POSCTL, True, 4)
        run._link_back(engine, 0, ln, 12.0)
        assert [(e.kind, e.data["retaken"], e.data["why"]) for e in events] == [("link_back", False, "in POSCTL")]
        assert taken == [] and ln.gone is not None and not ln.silent
    finally:
        px4.close()
        ln.close()


def test_a_pilot_switching_modes_takes_the_drone_over(tmp_path):
    """A ground station on a second MAVProxy output switches d2 to HOLD in flight: swarmgnc lets go of it
    (`taken_over`, not fought back into OFFBOARD), it keeps holding there, the others fly round it."""
    exe = _mavproxy_exe()
    vehicle = _vehicle(tmp_path)
    mission = None
    try:
        with _mavproxy(tmp_path, exe, vehicle.remote, outs=2) as (port, gcs_port):
            gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
            mission = Mission(tmp_path, _mission(tmp_path, f"udp://127.0.0.1:{port}"))
            mission.wait_for("companion: d2 is system", READY_TIMEOUT_S)
            assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None   # MAVProxy's address
            time.sleep(4.0)
            for _ in range(3):   # DO_SET_MODE: custom, AUTO (4), LOITER (3)
                gcs.mav.command_long_send(1, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0)
                time.sleep(0.2)
            rc, metrics, _ = mission.result()
            gcs.close()
    finally:
        if mission is not None:
            mission.kill()
        vm = vehicle.stop()
    _check_let_go(rc, metrics, "taken_over", "switched to HOLD by someone else")
    assert "link_lost" not in metrics["mission"]["events"]
    # it held where it was taken over: the vehicle's record ends far short of the 16 m leg's end
    assert vm["robots"]["v1"]["distance_m"] < 18.0


def test_the_vehicles_own_battery_is_read_and_reported_once_per_px4_level():
    """BATTERY_STATUS from the bound autopilot (its pack, not swarmgnc's model): remaining and voltage read, a
    ``battery`` event at each PX4 warning level it reaches, once; unknown fields and other senders ignored."""
    from swarmgnc.mavlink.companion import CompanionRun, vehicle_battery_level
    from swarmgnc.mavlink.companion_link import CompanionLink

    port = free_ports(1)
    ln = CompanionLink("d2", f"udp://127.0.0.1:{port}", [0.0, 0.0, 0.0], 3.0)
    px4 = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=7, source_component=1)
    events = []
    run = object.__new__(CompanionRun)
    run.out, run.links, run._battery_level = None, {}, {0: 0}
    engine = type("E", (), {"ids": ["d2"], "bus": type("B", (), {"publish_event": staticmethod(events.append)})()})()
    cells = [4100, 4100, 4100, 4100] + [65535] * 6

    def say(mav, remaining, volts=cells):
        mav.mav.battery_status_send(0, 0, 1, 250, volts, -1, -1, -1, remaining)
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            ln.poll()
            if ln.counts["battery"] > said[0]:
                said[0] = ln.counts["battery"]
                return
            time.sleep(0.01)

    said = [0]
    try:
        px4.mav.heartbeat_send(2, 12, 1, 0, 3)   # a PX4 quadrotor: the target from here on
        other.mav.battery_status_send(0, 0, 1, 250, cells, -1, -1, -1, 3)   # not the target: ignored
        said_before = ln.counts["battery"]
        say(px4, 40)
        assert said_before == 0 and ln.battery_remaining == 0.40 and ln.battery_voltage == pytest.approx(16.4)
        for remaining in (40, 14, 12, 6, 6, 4, 20):
            say(px4, remaining)
            run._battery(engine, 0, ln, float(remaining))
        say(px4, -1, [65535] * 10)   # nothing known: the last values stand
        assert ln.battery_remaining == 0.20 and ln.battery_voltage == pytest.approx(16.4)
    finally:
        for c in (px4, other):
            c.close()
        ln.close()
    assert [(e.t, e.data["level"], e.data["from"]) for e in events] == [
        (14.0, "low", "vehicle"), (6.0, "critical", "vehicle"), (4.0, "emergency", "vehicle")]
    assert [vehicle_battery_level(r) for r in (0.5, 0.15, 0.07, 0.05, 0.0)] == [0, 1, 2, 3, 3]

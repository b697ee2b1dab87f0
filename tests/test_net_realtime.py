"""Real time and the robots' ROS state (net/realtime.py, net/health.py): every Odometry and health sample a robot
process puts decodes with rosbags as its declared type, on rmw_zenoh's keys and tokens; the simulator paces to the
wall clock, holds late commands and counts them; a robot's guidance sees its neighbours as late as the link makes
them."""

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from swarmgnc.net import health as hl
from swarmgnc.net import ros2_messages as rm
from swarmgnc.net.attachment import Attachment
from swarmgnc.net.realtime import STATS_PREFIX, Pacer
from swarmgnc.net.ros2_names import PUBLISHER, RELIABLE_10, NodeName, data_key, gid

zenoh = pytest.importorskip("zenoh")
from swarmgnc.net.loopback import locator, open_peer  # noqa: E402

SRC = str(Path(__file__).resolve().parents[1] / "src")
IDS = ("ugv", "tracker", "traveller")  # paper-indoor-gnc
FLAGS = dict(armed=True, landed=False, crashed=False, nav_ready=True)


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("NUMBA_NUM_THREADS", "1")
    return env


# ---- offline -------------------------------------------------------------------------------------------------
def test_health_is_a_diagnostic_array_with_the_flags_and_a_level():
    counts = {"neighbours_heard": 2, "neighbour_oldest_s": 0.25}
    for flags, stale_s, level in ((FLAGS, 1.0, hl.OK), ({**FLAGS, "nav_ready": False}, 1.0, hl.WARN),
                                  (FLAGS, 0.2, hl.WARN), ({**FLAGS, "crashed": True}, 1.0, hl.ERROR)):
        got = hl.level_of(flags, counts["neighbour_oldest_s"], stale_s)
        assert got == level
        raw = rm.encode(hl.health_msg(1_500_000_000, "d1", flags, counts, got))
        back = hl.health_fields(rm.decode(raw, hl.DIAGNOSTIC_ARRAY))
        assert back == dict(t_ns=1_500_000_000, robot_id="d1", level=level, flags=flags,
                            counts={k: float(v) for k, v in counts.items()})


class _Pub:
    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append(msg)


class _Node:
    def __init__(self):
        self.pub = _Pub()

    def publisher(self, topic, ros_type, qos):
        assert (topic, ros_type, qos) == ("/d1/health", hl.DIAGNOSTIC_ARRAY, RELIABLE_10)
        return self.pub


def test_health_goes_at_one_hertz_and_at_once_on_a_change():
    node = _Node()
    h = hl.HealthPublisher(node, "d1")
    counts = {"neighbour_oldest_s": 0.0}
    sent = [h.update(k * 0.05, {**FLAGS, "landed": 2.0 <= k * 0.05 < 2.2}, counts) for k in range(60)]  # 3 s
    times = [round(k * 0.05, 2) for k, s in enumerate(sent) if s]
    assert times == [0.0, 1.0, 2.0, 2.2]  # once a second, the landing and the take-off at once (then 1 s on)
    assert h.sent == len(node.pub.sent) == 4


def test_the_pacer_keeps_to_the_wall_clock_and_says_how_late():
    p = Pacer(dt=0.001, speed=2.0)
    p.start()
    assert p.wait(40) == 0.0  # 40 ms simulated at 2x: 20 ms of wall time
    assert 0.019 <= time.monotonic() - p.t0 < 0.1
    time.sleep(0.03)
    behind = p.wait(60)
    assert 0.019 <= behind < 0.2  # due at 30 ms of wall time, now past 50 ms
    p.slip(behind)  # what the simulator does when late: the next ticks keep their full wall time
    t = time.monotonic()
    assert p.wait(70) == 0.0 and 0.004 <= time.monotonic() - t < 0.05  # 10 ms simulated later: 5 ms of wall


# ---- live: the processes of a scenario in real time, watched by a ROS-side observer ------------------------
class _Watcher:
    """A Zenoh peer that keeps every sample on the robots' odometry and health keys and every liveliness token."""

    def __init__(self, session):
        self.samples, self.tokens, self.lock = [], set(), threading.Lock()
        self._subs = [session.declare_subscriber("0/*/odometry/**", self._on),
                      session.declare_subscriber("0/*/health/**", self._on),
                      session.liveliness().declare_subscriber("@ros2_lv/0/**", self._on_token, history=True)]

    def _on(self, s):
        with self.lock:
            self.samples.append((str(s.key_expr), bytes(s.payload), bytes(s.attachment)))

    def _on_token(self, s):
        if "PUT" in str(s.kind):
            with self.lock:
                self.tokens.add(str(s.key_expr))

    def close(self):
        for s in self._subs:
            s.undeclare()


def _free_hub() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def test_robots_publish_ros_state_and_the_simulator_keeps_to_the_wall_clock(tmp_path):
    hub = _free_hub()
    me = [sys.executable, "-m", "swarmgnc.cli"]
    common = ["--duration", "4", "--realtime"]
    cmds = {"sim": [*me, "sim", "serve", "paper-indoor-gnc", "--listen", hub, *common]}
    for rid in IDS:
        cmds[rid] = [*me, "robot", rid, "--scenario", "paper-indoor-gnc", "--connect", hub, *common,
                     "--latency-ms", "150", "--loss", "0.2", "--network-seed", "3"]
    cmds["coordinator"] = [*me, "coordinator", "paper-indoor-gnc", "--out", str(tmp_path / "run"), "--connect", hub,
                           "--quiet", *common]
    procs, errs = {}, {}
    # every process dials the watcher too, so that it hears each publisher from its first sample (peers do not
    # route for each other: a watcher only known by gossip may miss the samples of tick 0)
    watcher_session = open_peer()
    watcher = _Watcher(watcher_session)
    for cmd in cmds.values():
        cmd += ["--connect", locator(watcher_session)]
    try:
        procs["sim"] = subprocess.Popen(cmds["sim"], env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                        text=True)
        time.sleep(0.5)
        for name in (*IDS, "coordinator"):
            procs[name] = subprocess.Popen(cmds[name], env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                           text=True)
        for name, p in procs.items():
            # (the simulator's first: it waits up to --start-timeout, 900 s, for the others to build their robots and,
            # on a cold kernel cache, compile them)
            _, errs[name] = p.communicate(timeout=900)
            assert p.returncode in ((0, 3, 4) if name == "coordinator" else (0,)), errs[name]
        watcher.close()
        watcher_session.close()
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    stats = {}
    for name, err in errs.items():
        for line in err.splitlines():
            if line.startswith(STATS_PREFIX):
                got = json.loads(line[len(STATS_PREFIX):])
                stats[got.pop("process")] = got

    # every sample decodes as the type its key declares, from a publisher whose token follows rmw_zenoh's format
    by_robot = {rid: {"odometry": [], "health": []} for rid in IDS}
    for key, payload, attachment in watcher.samples:
        rid, topic = key.split("/")[1:3]
        ros_type = rm.ODOMETRY if topic == "odometry" else hl.DIAGNOSTIC_ARRAY
        assert key == data_key(0, f"/{rid}/{topic}", ros_type, rm.type_hash(ros_type))
        msg = rm.decode(payload, ros_type)
        att = Attachment.decode(attachment)
        tokens = [t for t in watcher.tokens if gid(t) == att.gid]
        assert len(tokens) == 1, key  # the GID is the XXH3 of exactly one publisher token
        parts = tokens[0].split("/")
        node = NodeName(0, parts[2], int(parts[3]), f"/{rid}", "onboard")
        assert tokens[0] == node.entity_token(int(parts[4]), PUBLISHER, f"/{rid}/{topic}", ros_type,
                                              rm.type_hash(ros_type), RELIABLE_10)
        assert node.node_token() in watcher.tokens
        by_robot[rid][topic].append((att.sequence_number, msg))
    for rid, got in by_robot.items():
        odo = sorted(got["odometry"], key=lambda x: x[0])
        # 4 s at 50 Hz: the guidance ticks 0 … 200 (the simulator runs on until the coordinator's stop comes: a few
        # more), none lost on loopback
        assert 200 <= len(odo) <= 215 and [s for s, _ in odo] == list(range(1, len(odo) + 1))
        stamps = [rm.odometry_state(m)[0] * 1e-9 for _, m in odo]
        np.testing.assert_allclose(np.diff(stamps), 0.02, atol=1e-9)
        assert stamps[0] == 0.0 and 4.0 <= stamps[-1] <= 4.3
        health = [hl.health_fields(m) for _, m in got["health"]]
        assert 4 <= len(health) <= 12 and all(h["robot_id"] == rid for h in health)

    # the simulator ran at the wall clock and counted what it held; the links' latency is in the ages
    sim = stats["sim"]
    # it runs on, at the wall clock, until the coordinator's stop comes: a few ticks (as the Odometry stamps above)
    assert 4.0 - 1e-9 <= sim["simulated_s"] <= 4.3
    assert sim["achieved_speed"] <= 1.05, sim  # never ahead of the wall clock
    if sim["kept_up"]:
        assert sim["achieved_speed"] >= 0.9, sim
    else:  # a loaded machine (CI's other worker): it says so, and the wall time it lost is its clock's slip
        assert sim["late"] > 0 and sim["run_wall_s"] - sim["simulated_s"] / sim["speed"] <= sim["slipped_s"] + 0.3, sim
    for rid in ("tracker", "traveller"):  # the drones' control periods (500 Hz) are every period the simulator ran
        assert sim["held"][rid] + sim["fresh"][rid] == sim["periods"]
    assert sim["held"]["ugv"] + sim["fresh"]["ugv"] == sim["periods"] // 5  # 100 Hz
    for rid in IDS:
        r = stats[f"robot {rid}"]
        assert r["network"] == {"latency_ms": 150.0, "jitter_ms": 0.0, "loss": 0.2, "seed": 3}
        assert 0.10 < r["lost"] / (r["received"]) < 0.30  # of the ~400 states it heard
        # 150 ms of link (wall: in simulated s, times the speed achieved), then up to one guidance period (20 ms)
        # until the next tick uses it, plus the processes' own delays on a loaded machine (CI's other worker)
        ages = r["neighbour_age_s"]
        assert ages["p50"] <= 0.5, ages
        link_s = 0.15 * min(1.0, sim["achieved_speed"]) - 0.01
        if sim["kept_up"]:
            assert link_s <= ages["p50"], ages
        else:  # a robot process that fell behind uses its late ticks' states after they came: younger ages, but
            # the link's delay still shows in the oldest (a loaded machine, CI's other worker: p50 0.02, p99 0.24)
            assert link_s <= ages["p99"], ages


def test_a_scenario_carries_its_network_and_a_bad_one_is_a_one_line_error(tmp_path):
    import yaml

    from swarmgnc.core.errors import UserError
    from swarmgnc.mission.schema import load_scenario
    from swarmgnc.comms.impairments import NetworkConfig

    raw = yaml.safe_load((Path(SRC) / "swarmgnc" / "scenarios" / "paper-indoor-gnc.yaml").read_text())
    raw["network"] = {"latency_ms": 100, "loss": 0.1, "seed": 4, "topics": {"/tracker/odometry": {"latency_ms": 300}}}
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump(raw))
    cfg = NetworkConfig.from_dict(load_scenario(str(good)).network)
    assert cfg.for_topic("/ugv/odometry").latency_ms == 100 and cfg.for_topic("/tracker/odometry").latency_ms == 300
    assert cfg.for_topic("/tracker/odometry").loss == 0.1 and cfg.seed == 4
    raw["network"] = {"loss": 1.5}
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(raw))
    with pytest.raises(UserError, match="network loss is a probability") as err:
        load_scenario(str(bad))
    assert len(str(err.value).strip().splitlines()) == 1

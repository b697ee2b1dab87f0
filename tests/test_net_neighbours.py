"""The neighbour-state link and the transport's impairments (net/neighbours.py, comms/impairments.py), with real
Zenoh peers on 127.0.0.1 (ports picked by the OS, multicast scouting off)."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.net import ros2_messages as rm
from swarmgnc.net.attachment import Attachment
from swarmgnc.comms.impairments import DelayQueue, Impairment, NetworkConfig, link_rng
from swarmgnc.net.neighbours import NeighbourLink, _robot_of_key, _robot_of_token

zenoh = pytest.importorskip("zenoh")
from swarmgnc.net.loopback import locator, open_peer  # noqa: E402

SRC = str(Path(__file__).resolve().parents[1] / "src")
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def _wait(cond, timeout: float, step: float = 0.002) -> bool:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(step)
    return True


@pytest.fixture
def two_peers():
    a = open_peer()
    b = open_peer([locator(a)])
    yield a, b
    b.close()
    a.close()


def _linked(a, b, network_b=None, **kw):
    la, lb = NeighbourLink(a, "d1"), NeighbourLink(b, "d2", network=network_b, **kw)
    # d2 declared its subscriber before its token, so once d1 sees d2 the route to d2 is up
    assert _wait(lambda: "d2" in la.present and "d1" in lb.present, 5.0), "the peers did not see each other"
    return la, lb


# ---- the link on a perfect network --------------------------------------------------------------------------
def test_states_cross_in_ned_with_presence_ages_and_counts(two_peers):
    a, b = two_peers
    la, lb = _linked(a, b)
    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    p, v, w = rng.normal(size=3) * 10, rng.normal(size=3), rng.normal(size=3)
    for k in range(1, 21):
        la.publish(k * 20_000_000, p + k, v, q, w)
        lb.publish(k * 20_000_000, -p, -v, LEVEL, -w)
        time.sleep(0.002)
    assert _wait(lambda: lb.received == 20 and la.received == 20, 5.0)
    s = lb.states()["d1"]
    assert s.t_ns == 20 * 20_000_000 and s.sequence_number == 20
    np.testing.assert_allclose(s.position, p + 20, atol=1e-12)
    np.testing.assert_allclose(s.velocity, v, atol=1e-12)
    np.testing.assert_allclose(s.attitude * np.sign(s.attitude @ q), q, atol=1e-12)
    np.testing.assert_allclose(s.rates, w, atol=1e-12)
    np.testing.assert_allclose(la.states()["d2"].position, -p, atol=1e-12)
    assert set(lb.states()) == {"d1"}  # its own samples are not neighbours
    assert abs(time.time_ns() - s.source_time_ns) < 5 * 10**9
    assert 0 <= lb.ages()["d1"] < 2.0
    time.sleep(0.05)
    assert lb.states(max_age=0.02) == {} and set(lb.states(max_age=10.0)) == {"d1"}
    assert (lb.malformed, lb.stale, lb.lost) == (0, 0, 0)
    la.close()
    assert _wait(lambda: "d1" not in lb.present, 10.0), "d1's token going was not seen"
    assert lb.states() == {} and lb.gone_at("d1") is not None
    lb.close()


def test_a_restarted_robot_rejoins_with_its_sequence_starting_again(two_peers):
    a, b = two_peers
    la, lb = _linked(a, b)
    for k in range(5):
        la.publish(k, [1, 0, 0], [0, 0, 0], LEVEL, [0, 0, 0])
    assert _wait(lambda: lb.received == 5, 5.0)
    la.close()
    assert _wait(lambda: "d1" not in lb.present, 10.0) and lb.states() == {}
    c = open_peer([locator(a)])  # the restarted process: a new session, a new GID
    try:
        again = NeighbourLink(c, "d1")
        assert _wait(lambda: "d1" in lb.present, 5.0)
        again.publish(99, [2, 0, 0], [0, 0, 0], LEVEL, [0, 0, 0])
        assert _wait(lambda: "d1" in lb.states(), 5.0)
        s = lb.states()["d1"]
        assert (s.sequence_number, s.t_ns, lb.stale) == (1, 99, 0)
        np.testing.assert_allclose(s.position, [2, 0, 0])
        again.close()
    finally:
        c.close()
    lb.close()


def test_malformed_samples_are_counted_and_never_reach_the_table(two_peers):
    a, b = two_peers
    la, lb = _linked(a, b)
    key = la._pub.key.replace("/d1/", "/d7/")
    good_att = Attachment(1, time.time_ns(), bytes(16)).encode()
    odo = rm.odometry_msg(10**9, "map", "d7/base_link", [1, 2, 3], [0, 0, 0], LEVEL, [0, 0, 0])
    odo.pose.pose.orientation.w = 3.0  # not a unit quaternion
    odo_nan = rm.odometry_msg(10**9, "map", "d7/base_link", [1, 2, 3], [0, 0, 0], LEVEL, [0, 0, 0])
    odo_nan.twist.twist.linear.x = float("nan")
    a.put(key, b"\x00\x01\x00\x00garbage", attachment=good_att)
    a.put(key, rm.encode(odo), attachment=good_att)
    a.put(key, rm.encode(odo_nan), attachment=good_att)
    a.put(key, rm.encode(rm.odometry_msg(10**9, "map", "d7/base_link", [1, 2, 3], [0, 0, 0], LEVEL, [0, 0, 0])),
          attachment=b"short")
    la.publish(10**9, [4, 5, 6], [0, 0, 0], LEVEL, [0, 0, 0])  # on the same link, so it arrives last
    assert _wait(lambda: lb.received == 1, 5.0)
    assert lb.malformed == 4 and set(lb.states()) == {"d1"}
    la.close()
    lb.close()


def test_a_killed_robot_process_is_reported_gone_within_the_bound(two_peers):
    """A robot process killed with SIGKILL: its TCP links close, the peer drops its tokens at once."""
    a, b = two_peers
    seen = []
    watcher = NeighbourLink(a, "d1", on_presence=lambda r, alive: seen.append((r, alive, time.monotonic())))
    proc = _robot_process(locator(a), "d5")
    try:
        assert _wait(lambda: "d5" in watcher.present and "d5" in watcher.states(), 30.0), proc_output(proc)
        t_kill = time.monotonic()
        proc.kill()
        assert _wait(lambda: "d5" not in watcher.present, 3.0), "the killed robot was not reported gone"
        gone = [t for r, alive, t in seen if r == "d5" and not alive][0] - t_kill
        print(f"killed robot gone after {gone * 1e3:.1f} ms")
        assert gone < 1.0 and "d5" not in watcher.states()
    finally:
        proc.kill()
        proc.wait(10)
        watcher.close()


def test_a_frozen_robot_is_reported_gone_when_its_lease_runs_out():
    """SIGSTOP keeps the sockets open but silent (a robot out of radio range): the lease (1 s here) ends it."""
    a = open_peer(lease_ms=1000)
    watcher = NeighbourLink(a, "d1")
    proc = _robot_process(locator(a), "d6", lease_ms=1000)
    try:
        assert _wait(lambda: "d6" in watcher.states(), 30.0), proc_output(proc)
        t_stop = time.monotonic()
        proc.send_signal(signal.SIGSTOP)
        assert _wait(lambda: "d6" not in watcher.present, 4.0), "the frozen robot was not reported gone"
        gone = time.monotonic() - t_stop
        print(f"frozen robot gone after {gone * 1e3:.0f} ms")
        assert 0.5 < gone < 2.5, gone  # not before the lease could have run out, nor long after
    finally:
        proc.kill()
        proc.wait(10)
        watcher.close()
        a.close()


_ROBOT = """
import sys, time
import numpy as np
from swarmgnc.net.loopback import open_peer
from swarmgnc.net.neighbours import NeighbourLink
session = open_peer([sys.argv[1]], lease_ms=int(sys.argv[3]) or None)
link = NeighbourLink(session, sys.argv[2])
q = np.array([1.0, 0.0, 0.0, 0.0])
for k in range(1500):  # at most 30 s
    link.publish(k * 20_000_000, [0.0, 0.0, -1.0], [0.0, 0.0, 0.0], q, [0.0, 0.0, 0.0])
    time.sleep(0.02)
"""


def _robot_process(loc: str, robot_id: str, lease_ms: int = 0):
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-c", _ROBOT, loc, robot_id, str(lease_ms)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def proc_output(proc) -> str:
    if proc.poll() is None:
        return "the robot process did not appear"
    return proc.stdout.read().decode(errors="replace")[-2000:]


# ---- impairments: configuration ----------------------------------------------------------------------------
def test_network_config_defaults_and_per_topic_overrides():
    cfg = NetworkConfig.from_dict({"latency_ms": 100, "jitter_ms": 20, "loss": 0.1, "seed": 4,
                                   "topics": {"odometry": {"loss": 0.3}, "/d2/odometry": {"latency_ms": 300}}})
    assert cfg.seed == 4
    assert cfg.for_topic("/d1/odometry") == Impairment(100, 20, 0.3)
    assert cfg.for_topic("/d2/odometry") == Impairment(300, 20, 0.1)  # full name wins, fields from the default
    assert cfg.for_topic("/d1/health") == Impairment(100, 20, 0.1)
    assert NetworkConfig.from_dict(None).for_topic("/d1/odometry").is_none


@pytest.mark.parametrize("raw, message", [
    ({"loss": 1.5}, "probability"),
    ({"latency_ms": -1}, "finite number ≥ 0"),
    ({"jitter_ms": float("nan")}, "finite number ≥ 0"),
    ({"latency": 100}, "unknown key"),
    ({"seed": -2}, "seed"),
    ({"topics": {"odometry": {"los": 0.1}}}, "unknown key"),
    ({"topics": ["odometry"]}, "mapping of topic"),
    ("lossy", "must be a mapping"),
])
def test_bad_network_config_is_a_one_line_error(raw, message):
    with pytest.raises(UserError, match=message):
        NetworkConfig.from_dict(raw)


def test_the_same_seed_drops_the_same_samples_and_links_are_independent():
    imp = Impairment(50, 10, 0.25)

    def fates(seed, topic="/d1/odometry", receiver="d2"):
        q = DelayQueue(imp, link_rng(seed, topic, receiver))
        kept = [n for n in range(2000) if q.push(n, 0.0)]
        return kept, q.pop_due(1.0)

    kept, out = fates(7)
    assert (kept, out) == fates(7)
    assert kept != fates(8)[0] and kept != fates(7, receiver="d3")[0] and kept != fates(7, "/d4/odometry")[0]
    assert abs(1 - len(kept) / 2000 - 0.25) < 0.04
    assert sorted(out) == kept  # all delivered by t = 1 s, jitter reorders some
    assert out != kept


def test_the_delay_queue_holds_each_sample_for_latency_plus_jitter():
    q = DelayQueue(Impairment(100, 20, 0.0), np.random.default_rng(0))
    for n in range(1000):
        q.push(n, n * 1e-3)
    assert q.pop_due(0.0799) == []
    delays = {}
    for k in range(80, 1200):
        for n in q.pop_due(k * 1e-3):
            delays[n] = k * 1e-3 - n * 1e-3
    d = np.array([delays[n] for n in range(1000)])
    assert 0.079 < d.min() and d.max() < 0.1205
    assert abs(np.median(d) - 0.100) < 0.003 and abs(d.std() - 0.020 / np.sqrt(3)) < 0.0015


# ---- impairments: live, through Zenoh -----------------------------------------------------------------------
def _poller(link, stop):
    while not stop.is_set():
        link.poll()
        time.sleep(0.0005)


def test_live_latency_and_loss_match_the_configuration(two_peers):
    a, b = two_peers
    latencies = []
    cfg = NetworkConfig.from_dict({"latency_ms": 100, "jitter_ms": 20, "loss": 0.1, "seed": 11})
    seqs = []

    def on_delivery(s):
        latencies.append((time.time_ns() - s.source_time_ns) * 1e-6)
        seqs.append(s.sequence_number)

    la, lb = _linked(a, b, cfg, on_delivery=on_delivery)
    stop = threading.Event()
    poller = threading.Thread(target=_poller, args=(lb, stop))
    poller.start()
    n = 500
    try:
        for k in range(n):
            la.publish(k * 2_000_000, [k, 0, 0], [0, 0, 0], LEVEL, [0, 0, 0])
            time.sleep(0.002)
        assert _wait(lambda: lb.received == n and len(latencies) == n - lb.lost, 10.0)  # the last one due ~120 ms after
    finally:
        stop.set()
        poller.join()
    lat = np.array(latencies)
    loss = lb.lost / n
    print(f"median {np.median(lat):.1f} ms, min {lat.min():.1f}, max {lat.max():.1f}, std {lat.std():.2f}, loss {loss:.3f}")
    assert abs(np.median(lat) - 100) < 5
    assert lat.min() > 79.5 and np.percentile(lat, 95) < 122 and lat.max() < 140  # + scheduling delays
    assert abs(lat.std() - 20 / np.sqrt(3)) < 2.5
    assert abs(loss - 0.1) < 0.045
    # jitter reorders samples 2 ms apart: the older ones are counted stale, the table keeps the newest
    assert lb.stale > 0 and lb.states()["d1"].sequence_number == max(seqs)
    la.close()
    lb.close()


def test_live_drops_are_the_seeds_and_differ_with_another_seed():
    def dropped(seed):
        a = open_peer()
        b = open_peer([locator(a)])
        got = []
        try:
            cfg = NetworkConfig.from_dict({"loss": 0.3, "seed": seed})
            la, lb = _linked(a, b, cfg, on_delivery=lambda s: got.append(s.sequence_number))
            # in bursts of ten, each waited for: the publisher drops on congestion (rmw_zenoh's default for
            # keep-last topics), and a burst of 200 on a loaded machine lost some before the impairment saw them
            for k in range(200):
                la.publish(k, [0, 0, 0], [0, 0, 0], LEVEL, [0, 0, 0])
                if k % 10 == 9:
                    assert _wait(lambda: lb.received == k + 1, 5.0), f"{lb.received} of {k + 1} arrived"
            lb.poll()
            la.close()
            lb.close()
        finally:
            b.close()
            a.close()
        return sorted(set(range(1, 201)) - set(got))

    q = DelayQueue(Impairment(loss=0.3), link_rng(5, "/d1/odometry", "d2"))
    expected = [n for n in range(1, 201) if not q.push(n, 0.0)]
    first = dropped(5)
    assert first == expected == dropped(5)
    assert dropped(6) != first


def test_a_bad_robot_id_is_refused_before_anything_is_declared(two_peers):
    with pytest.raises(UserError, match="one ROS name chunk"):
        NeighbourLink(two_peers[0], "d 1")


def test_token_parsing_takes_only_odometry_publishers():
    tok = ("@ros2_lv/0/1f2e/0/1/MP/%/%d3/onboard/%d3%odometry/nav_msgs::msg::dds_::Odometry_/RIHS01_"
           + "0" * 64 + "/::,10:,:,:,,")
    assert _robot_of_token(tok) == "d3"
    assert _robot_of_token(tok.replace("/MP/", "/MS/")) is None
    assert _robot_of_token(tok.replace("%d3%odometry", "%d3%a%odometry")) is None
    assert _robot_of_token(tok.replace("%d3%odometry", "%d3%imu")) is None


def test_data_keys_name_the_robot_and_the_simulator_speaks_for_a_lost_one(two_peers):
    from swarmgnc.net.failover import FailoverOdometry

    h = "nav_msgs::msg::dds_::Odometry_/RIHS01_" + "0" * 64
    assert _robot_of_key(f"0/d3/odometry/{h}") == "d3" and _robot_of_key(f"0/sim/d3/odometry/{h}") == "d3"
    assert _robot_of_key(f"0/d3/imu/{h}") is None and _robot_of_key(f"0/sim/d3/imu/{h}") is None
    a, b = two_peers
    lb = NeighbourLink(b, "d2")
    sim = FailoverOdometry(a, "d3")  # what net.failover publishes for d3 once its process is gone
    time.sleep(0.3)  # (no token of d3's own to wait for: the route is up once b's subscriber is declared)
    est = np.concatenate([[1.0, 2.0, -3.0], [0.5, 0.0, 0.0], LEVEL, [0.0, 0.0, 0.1]])
    sim.publish(2.5, est)
    sim.publish(2.6, np.full(13, np.nan))  # no estimate yet: nothing sent
    assert _wait(lambda: "d3" in lb.states(), 5.0), "the simulator's odometry for d3 was not heard"
    s = lb.states()["d3"]
    assert s.t_ns == 2_500_000_000 and lb.received == 1 and lb.malformed == 0
    np.testing.assert_allclose(s.position, est[0:3], atol=1e-12)
    np.testing.assert_allclose(s.velocity, est[3:6], atol=1e-12)
    lb.close()


def test_network_benchmark_delivers_every_state_of_a_small_team():
    """benchmarks/network.py with 3 robot processes for 1 s: its JSON, and each robot got the others' states."""
    import json

    bench = Path(__file__).resolve().parents[1] / "benchmarks" / "network.py"
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, str(bench), "--robots", "3", "--seconds", "1", "--json"],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    payload = json.loads(proc.stdout)
    (row,) = payload["results"]
    assert payload["machine"]["usable_cores"] >= 1
    assert row["n_robots"] == 3 and row["all_seen"] and row["malformed"] == 0
    assert row["offered_per_s"] == 300 and 0.9 < row["delivery_ratio"] < 1.1
    assert 0 < row["p50_ms"] <= row["p99_ms"] < 1000


def test_a_neighbour_is_carried_forward_at_its_velocity_up_to_the_horizon():
    import numpy as np

    from swarmgnc.net.neighbours import NeighbourState

    s = NeighbourState("d2", 10_000_000_000, np.array([1.0, 2.0, -3.0]), np.array([2.0, -1.0, 0.5]),
                       np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), 7, 0, 0.0)
    assert np.allclose(s.position_at(10.25, 1.0), [1.5, 1.75, -2.875])  # 0.25 s old: 0.25 s at its velocity
    assert np.allclose(s.position_at(13.0, 1.0), [3.0, 1.0, -2.5])  # 3 s old: carried 1 s, no further
    assert np.allclose(s.position_at(9.0, 1.0), [1.0, 2.0, -3.0])  # stamped after t (clocks apart): as sent
    assert np.allclose(s.position, [1.0, 2.0, -3.0])  # the state itself is unchanged

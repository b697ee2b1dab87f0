"""The networked simulator's processes (net/processes.py, net/lockstep.py): `swarmgnc launch` in lockstep writes
the metrics.json of `swarmgnc run`; bad messages are dropped and counted; a missing process is a clear error."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.net import lockstep as ls

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("NUMBA_NUM_THREADS", "1")
    return env


def _cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "swarmgnc.cli", *args], env=_env(), capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module", autouse=True)
def compiled_split_kernels():
    """The split's kernels compiled once, here, into the kernel cache the processes read: on a cold cache the
    five processes of a launch would otherwise each compile the same kernels at once (minutes on two cores)."""
    from swarmgnc.mission.schema import load_scenario
    from swarmgnc.sim.engine import MissionEngine
    from swarmgnc.sim.split import SplitTeam

    sc = load_scenario("paper-indoor-gnc")
    sc = sc.model_copy(update={"run": sc.run.model_copy(update={"duration_s": 0.1})})
    MissionEngine(sc, team_class=SplitTeam).run()


def test_launch_in_lockstep_writes_the_metrics_of_run(tmp_path):
    # a mocap ground robot and two mocap quadrotors, 3 s: 1,500 control periods of each drone over Zenoh
    run = _cli("run", "paper-indoor-gnc", "--duration", "3", "--quiet", "--out", str(tmp_path / "run"))
    assert (tmp_path / "run" / "metrics.json").exists(), run.stderr  # (a mission cut short: status 4)
    t0 = time.perf_counter()
    launch = _cli("launch", "paper-indoor-gnc", "--duration", "3", "--quiet", "--out", str(tmp_path / "launch"))
    assert launch.returncode == run.returncode, launch.stderr  # the mission's verdict (4: cut short)
    assert time.perf_counter() - t0 < 300
    a = json.loads((tmp_path / "run" / "metrics.json").read_text())
    b = json.loads((tmp_path / "launch" / "metrics.json").read_text())
    assert a == b
    assert a["mission"]["simulated_s"] == pytest.approx(3.0)
    for name in ("summary.md", "report.html", "log.mcap"):
        assert (tmp_path / "launch" / name).stat().st_size > 0


def test_a_missing_process_is_a_one_line_error_not_a_hang():
    t0 = time.perf_counter()
    got = _cli("sim", "serve", "paper-indoor-gnc", "--start-timeout", "2", timeout=300)
    assert got.returncode == 2
    assert "not started after 2 s: coordinator, ugv, tracker, traveller" in got.stderr
    assert len(got.stderr.strip().splitlines()) == 1
    assert time.perf_counter() - t0 < 120


class _Sample:
    def __init__(self, key, payload):
        self.key_expr, self.payload = key, payload


class _Session:
    """A stand-in for a Zenoh session: keeps the subscriber callbacks."""

    def __init__(self):
        self.subs = {}

    def declare_subscriber(self, key, cb):
        self.subs[key] = cb

        class Sub:
            def undeclare(self):
                pass

        return Sub()


def test_inbox_drops_and_counts_malformed_and_out_of_step_messages():
    session = _Session()
    inbox = ls.Inbox(session, ["0/sim/d1/records"], stop="0/coordinator/stop")
    put = session.subs["0/sim/d1/records"]
    good = ls.encode(7, [1.0, 2.0, 3.0])
    for raw in (b"", b"\x00" * 15, good[:-8], good[:20], ls.encode(7, [1.0, 2.0]), ls.encode(6, [1.0, 2.0, 3.0]),
                b"\xff" * 40, good):
        put(_Sample("0/sim/d1/records", raw))
    values = inbox.get("0/sim/d1/records", 7, timeout=1.0, width=3)
    np.testing.assert_array_equal(values, [1.0, 2.0, 3.0])
    assert inbox.malformed == 6 and inbox.out_of_step == 1
    with pytest.raises(UserError, match="no message from the simulator for step 8 in 0.3 s"):
        inbox.get("0/sim/d1/records", 8, timeout=0.3, who="the simulator")
    session.subs["0/coordinator/stop"](_Sample("0/coordinator/stop", ls.encode(8, [])))
    with pytest.raises(ls.Stopped):
        inbox.get("0/sim/d1/records", 8, timeout=5.0)


def test_latest_takes_the_newest_message_without_waiting_and_sees_the_stop():
    session = _Session()
    inbox = ls.Inbox(session, ["0/d1/swarmgnc/reply", "0/sim/d1/records"], stop="0/coordinator/stop")
    put = session.subs["0/d1/swarmgnc/reply"]
    assert inbox.latest("0/d1/swarmgnc/reply", 2) is None
    t0 = time.perf_counter()
    for step in (2, 4, 6):
        put(_Sample("0/d1/swarmgnc/reply", ls.encode(step, [step, -step])))
    put(_Sample("0/d1/swarmgnc/reply", ls.encode(8, [1.0])))  # the wrong width: dropped, counted
    session.subs["0/sim/d1/records"](_Sample("0/sim/d1/records", ls.encode(6, [0.0])))
    step, values = inbox.latest("0/d1/swarmgnc/reply", 2)
    assert step == 6 and list(values) == [6.0, -6.0] and inbox.malformed == 1
    assert inbox.latest("0/d1/swarmgnc/reply", 2) is None
    assert time.perf_counter() - t0 < 0.1
    np.testing.assert_array_equal(inbox.get("0/sim/d1/records", 6, timeout=0.1), [0.0])  # others' are kept
    session.subs["0/coordinator/stop"](_Sample("0/coordinator/stop", ls.encode(8, [])))
    with pytest.raises(ls.Stopped):
        inbox.latest("0/d1/swarmgnc/reply")


def test_a_killed_robot_process_is_noticed_at_once(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        hub = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    me = [sys.executable, "-m", "swarmgnc.cli"]
    common = ["--duration", "60", "--timeout", "60"]
    cmds = {"sim": [*me, "sim", "serve", "paper-indoor-gnc", "--listen", hub, *common]}
    for rid in ("ugv", "tracker", "traveller"):
        cmds[rid] = [*me, "robot", rid, "--scenario", "paper-indoor-gnc", "--connect", hub, *common]
    cmds["coordinator"] = [*me, "coordinator", "paper-indoor-gnc", "--out", str(tmp_path / "run"), "--connect", hub,
                           "--quiet", *common]
    procs = {}
    try:
        for name, cmd in cmds.items():
            procs[name] = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if name == "sim":
                time.sleep(0.3)
        deadline = time.monotonic() + 240
        while not (tmp_path / "run" / "log.mcap").exists():  # the coordinator is at its first guidance tick
            assert time.monotonic() < deadline and procs["coordinator"].poll() is None
            time.sleep(0.2)
        time.sleep(3.0)  # the run going (a 60 s mission: far from its end)
        assert all(p.poll() is None for p in procs.values())
        procs["tracker"].kill()
        t0 = time.monotonic()
        # the 60 s message timeout never comes into it: the robot's ready token went with its process
        assert procs["sim"].wait(timeout=30) == 2 and procs["coordinator"].wait(timeout=30) == 2
        assert time.monotonic() - t0 < 5.0
        for name in ("sim", "coordinator"):
            err = procs[name].stderr.read()
            assert "tracker left the run (its process ended or was killed)" in err, err
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
            p.wait()

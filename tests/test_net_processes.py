"""The networked simulator's processes (net/processes.py, net/lockstep.py): `swarmgnc launch` in lockstep writes
the metrics.json of `swarmgnc run`; bad messages are dropped and counted; a missing process is a clear error."""

import json
import time
from pathlib import Path

import numpy as np
import pytest

from helpers_net import cli, env
from swarmgnc.core.errors import UserError
from swarmgnc.net import lockstep as ls

_env, _cli = env, cli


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
    logs = sorted(p.name for p in (tmp_path / "launch" / "logs").iterdir())  # each process's stderr, kept with the run
    assert logs == ["coordinator.log", "robot-tracker.log", "robot-traveller.log", "robot-ugv.log", "sim.log"]


def test_launch_through_a_tls_router_writes_the_metrics_of_run(tmp_path):
    # every process a client of a mutual-TLS router with the scenario's access control: the lockstep exchange,
    # the readiness tokens and the ROS topics all pass its rules, and nothing changes a number
    d = tmp_path / "certs"
    assert _cli("certs", "init", "--dir", str(d)).returncode == 0
    for name in ("router", "sim", "coordinator", "ugv", "tracker", "traveller"):
        assert _cli("certs", "issue", name, "--dir", str(d)).returncode == 0
    run = _cli("run", "paper-indoor-gnc", "--duration", "1", "--quiet", "--out", str(tmp_path / "run"))
    launch = _cli("launch", "paper-indoor-gnc", "--duration", "1", "--out", str(tmp_path / "launch"),
                  "--tls", str(d))
    assert launch.returncode == run.returncode, launch.stderr
    assert "through a TLS router" in launch.stdout
    a = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert a == json.loads((tmp_path / "launch" / "metrics.json").read_text())
    (d / "tracker.pem").unlink()  # a robot without its certificate: refused before anything starts
    got = _cli("launch", "paper-indoor-gnc", "--duration", "1", "--out", str(tmp_path / "no"), "--tls", str(d))
    assert got.returncode == 2
    assert got.stderr.strip().splitlines() == [f"swarmgnc: error: no certificate for 'tracker' in {d} "
                                               f"(run `swarmgnc certs issue tracker --dir {d}`)"]


def _children(pid: int) -> list[int]:
    kids = []
    for status in Path("/proc").glob("[0-9]*/status"):
        try:
            fields = dict(line.split(":\t", 1) for line in status.read_text().splitlines() if ":\t" in line)
        except OSError:  # gone meanwhile
            continue
        if fields.get("PPid", "").strip() == str(pid) and not fields.get("State", "").startswith("Z"):
            kids.append(int(status.parent.name))
    return kids


def test_a_terminated_launch_stops_its_processes(tmp_path):
    import shutil
    import signal
    import subprocess
    import sys

    launch = subprocess.Popen([sys.executable, "-m", "swarmgnc.cli", "launch", "paper-indoor-gnc", "--duration", "60",
                               "--quiet", "--out", str(tmp_path / "launch")], env=_env(), stderr=subprocess.PIPE,
                              text=True)
    try:
        deadline = time.monotonic() + 120
        while len(_children(launch.pid)) < 5 and time.monotonic() < deadline:  # the sim, 3 robots, the coordinator
            time.sleep(0.2)
        kids = _children(launch.pid)
        assert len(kids) == 5
        launch.send_signal(signal.SIGTERM)
        status = launch.wait(timeout=30)
        said = launch.stderr.read()
        assert status == 130 and "interrupted" in said
        logs = Path(said.split("every process's log is in ", 1)[1].split()[0])  # kept, and said where
        assert (logs / "sim.log").exists()
        shutil.rmtree(logs)
        assert [k for k in kids if Path(f"/proc/{k}").exists()] == []  # stopped and reaped, none left orphaned
    finally:
        if launch.poll() is None:
            launch.kill()
            launch.wait()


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


class _Token:
    def __init__(self, key, kind):
        self.key_expr, self.kind = key, kind


class _Session:
    """A stand-in for a Zenoh session: keeps the subscriber callbacks."""

    def __init__(self):
        self.subs = {}
        self.liveliness_subs = {}

    def liveliness(self):
        session = self

        class Liveliness:
            def declare_subscriber(self, key, cb):
                session.liveliness_subs[key] = cb
                return session.declare_subscriber("@liveliness/" + key, cb)

        return Liveliness()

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


def test_a_tolerated_process_leaving_raises_lost_once_and_its_message_still_counts():
    session = _Session()
    inbox = ls.Inbox(session, ["0/d1/swarmgnc/reply", "0/d2/swarmgnc/reply"], tolerate=["d1", "d2"],
                     alias={"0/sim/d2/estimate": "0/d2/swarmgnc/reply"})
    tokens = session.liveliness_subs["0/*/swarmgnc/ready"]
    session.subs["0/d1/swarmgnc/reply"](_Sample("0/d1/swarmgnc/reply", ls.encode(4, [1.0])))
    tokens(_Token("0/d1/swarmgnc/ready", "SampleKind.DELETE"))
    # what d1 sent before it went is there; then its leaving, once, to whoever waits with lost=True
    np.testing.assert_array_equal(inbox.get("0/d1/swarmgnc/reply", 4, timeout=1.0, lost=True), [1.0])
    with pytest.raises(ls.Lost) as err:
        inbox.get("0/d2/swarmgnc/reply", 4, timeout=1.0, lost=True)
    assert err.value.who == "d1" and "d1" in inbox.gone_at
    # a message on an alias is filed under the key it stands for; a token back is noted
    session.subs["0/sim/d2/estimate"](_Sample("0/sim/d2/estimate", ls.encode(4, [2.0])))
    np.testing.assert_array_equal(inbox.get("0/d2/swarmgnc/reply", 4, timeout=1.0, lost=True), [2.0])
    tokens(_Token("0/d1/swarmgnc/ready", "SampleKind.PUT"))
    with pytest.raises(UserError):
        inbox.get("0/d2/swarmgnc/reply", 5, timeout=0.2, lost=True)
    assert inbox.back == ["d1"]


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

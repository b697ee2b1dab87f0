"""A robot's process SIGKILLed mid-mission under lockstep processes (issue 12's Must-show): how long until the
simulator notices (wall time from the signal to its ready token's DELETE), what its body did, who got its work,
the coverage. Slow: whole missions.

    NUMBA_NUM_THREADS=1 PYTHONPATH=src python benchmarks/failover_kill.py [SCENARIO] [--robot ID] [--at S] [--json]
        [--realtime [--latency-ms L] [--loss X]] [--freeze S | --restart S]

Starts the simulator, the robots and the coordinator itself (as `swarmgnc launch` does), follows the simulated
time on the simulator's plant messages, and SIGKILLs robot ``--robot`` (default: the second) once the simulated
time reaches ``--at`` (default: half-way through its share, the time of its middle photo in a run without the
fault, flown first in this process; for a robot without photos, half the run). ``--realtime``: every process paced
to the wall clock (net.realtime), the neighbour-state links impaired by ``--latency-ms`` / ``--loss``.
``--freeze S``: the process is stopped (SIGSTOP) instead, and continued S wall seconds later. ``--restart S``:
a new ``swarmgnc robot`` process for it is started S wall seconds after the kill (it rejoins: net.failover).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _last_line(path: Path) -> str:
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()] if path.exists() else []
    return lines[-1][:200] if lines else ""


def main(argv=None) -> int:
    sys.path.insert(0, SRC)
    from swarmgnc.mission.schema import load_scenario
    from swarmgnc.net.failover import PlantClock

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper-survey-3")
    ap.add_argument("--robot", default=None)
    ap.add_argument("--at", type=float, default=None, help="simulated s at which to kill it")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--freeze", type=float, default=None, metavar="S",
                    help="SIGSTOP the robot instead of killing it, and SIGCONT it S wall seconds later")
    ap.add_argument("--restart", type=float, default=None, metavar="S",
                    help="start the killed robot's process again S wall seconds after the kill")
    ap.add_argument("--timeout-after", type=float, default=150.0, metavar="S",
                    help="with --freeze: wall seconds to wait for the woken process to end after the run")
    ap.add_argument("--realtime", action="store_true", help="pace every process to the wall clock")
    ap.add_argument("--latency-ms", type=float, default=0.0, help="real time: neighbour-state latency")
    ap.add_argument("--loss", type=float, default=0.0, help="real time: neighbour-state loss")
    args = ap.parse_args(argv)
    sc = load_scenario(args.scenario)
    ids = [r.id for r in sc.robots]
    victim = args.robot or ids[min(1, len(ids) - 1)]
    me = [sys.executable, "-m", "swarmgnc.cli"]
    out = Path(tempfile.mkdtemp(prefix="failover-kill-"))
    base_s = None
    if args.at is None:  # half-way through its share as `swarmgnc run` flies it
        from swarmgnc.sim.engine import MissionEngine

        t0 = time.perf_counter()
        engine = MissionEngine(sc)
        record = engine.run()
        base_s = engine.end_t
        shots = sorted(p.t for p in record.photos if p.robot_id == victim)
        args.at = round(shots[len(shots) // 2], 2) if shots else round(0.5 * base_s, 1)
        run_wall = time.perf_counter() - t0
    hub = f"tcp/127.0.0.1:{_port()}"
    common = ["--timeout", "120", *(["--realtime"] if args.realtime else [])]
    links = ["--latency-ms", str(args.latency_ms), "--loss", str(args.loss)] if args.realtime else []
    cmds = {"sim": [*me, "sim", "serve", args.scenario, "--listen", hub, *common]}
    for rid in ids:
        cmds[rid] = [*me, "robot", rid, "--scenario", args.scenario, "--connect", hub, *common, *links]
    cmds["coordinator"] = [*me, "coordinator", args.scenario, "--out", str(out / "launch"), "--connect", hub,
                           "--quiet", *common]
    procs, logs = {}, {}
    t_start = time.perf_counter()
    try:
        for name, cmd in cmds.items():
            logs[name] = open(out / f"{name}.log", "w")
            procs[name] = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=logs[name])
            if name == "sim":
                time.sleep(0.3)
        clock = PlantClock(hub, sc.run.physics_hz)
        while clock.t < args.at:
            if procs["coordinator"].poll() is not None:
                raise SystemExit(f"the coordinator ended before {args.at} s: {(out / 'coordinator.log').read_text()}")
            time.sleep(0.005)
        t_kill = time.time()
        if args.freeze is None:
            procs[victim].send_signal(signal.SIGKILL)
            if args.restart is not None:
                time.sleep(args.restart)
                logs["again"] = open(out / f"{victim}-again.log", "w")
                procs["again"] = subprocess.Popen(cmds[victim], env=_env(), stdout=subprocess.DEVNULL,
                                                  stderr=logs["again"])
        else:  # frozen, not dead: its sockets stay open until Zenoh's lease runs out, then it is woken
            procs[victim].send_signal(signal.SIGSTOP)
            threading.Timer(args.freeze, procs[victim].send_signal, (signal.SIGCONT,)).start()
        killed_at_sim = clock.t
        status = procs["coordinator"].wait()
        clock.close()
        for name, p in procs.items():
            if name != victim:
                p.wait(timeout=60)
        if args.freeze is not None:  # woken: does it end by itself?
            try:
                procs[victim].wait(timeout=max(args.timeout_after, 0.1))
            except subprocess.TimeoutExpired:
                pass
        victim_exit = procs[victim].poll()  # (None: still running at the end, killed now)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
            p.wait()
        for f in logs.values():
            f.close()
    wall = time.perf_counter() - t_start
    m = json.loads((out / "launch" / "metrics.json").read_text())
    lost = m.get("robots_lost", {}).get(victim, {})
    result = {
        "scenario": args.scenario, "realtime": args.realtime, "latency_ms": args.latency_ms, "loss": args.loss,
        "robot": victim, "frozen_for_s": args.freeze, "restarted_after_s": args.restart,
        "rejoined_t": lost.get("rejoined_t"), "again_exit": procs["again"].poll() if "again" in procs else None,
        "robot_exit": victim_exit, "robot_said": _last_line(out / f"{victim}.log"), "killed_at_sim_s": round(killed_at_sim, 3),
        "detected_after_s": round(lost["detected_unix_s"] - t_kill, 4) if "detected_unix_s" in lost else None,
        "takeover_t": lost.get("takeover_t"), "mission_reacted_t": lost.get("t"),
        "reassigned": lost.get("reassigned"), "failsafe_phase": lost.get("failsafe_phase"),
        "failsafe_done": lost.get("failsafe_done"), "crashed": lost.get("crashed"),
        "end_height_m": lost.get("end_height_m"), "coverage_fraction": m["mission"].get("coverage_fraction"),
        "collisions": m["outcome"]["collisions"], "crashes": m["outcome"]["crashes"],
        "completed": m["mission"]["completed"], "coordinator_status": status, "simulated_s": m["mission"]["simulated_s"],
        "launch_wall_s": round(wall, 1), "run_simulated_s": base_s,
        "run_wall_s": round(run_wall, 1) if base_s is not None else None, "out": str(out),
    }
    if args.realtime:  # the simulator's real-time counts (net.realtime.report)
        from swarmgnc.net.realtime import STATS_PREFIX, worst_held

        for line in (out / "sim.log").read_text().splitlines():
            if line.startswith(STATS_PREFIX):
                st = json.loads(line[len(STATS_PREFIX):])
                result.update(achieved_speed=round(st["achieved_speed"], 3), late_periods=st["late"],
                              held_max_frac=round(worst_held(st, skip=(victim,)), 3))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for k, v in result.items():
            print(f"{k:20s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Neighbour-state traffic between robot processes on loopback: messages/s, p50/p99 latency, CPU per process.

    python benchmarks/network.py [--robots 1,10,50] [--seconds 8] [--rate 50] [--topology peer|router] [--json]

Each robot is its own OS process with a ``swarmgnc.net.neighbours.NeighbourLink`` on a Zenoh session: it
publishes its nav_msgs/Odometry at ``--rate`` Hz and receives every other robot's (decoded, checked, into
its neighbour table). ``peer``: every process a peer that connects to this script's peer session and, by
gossip, to the others (a full mesh); ``router``: every process a client of a router session in this script.
All on 127.0.0.1, multicast scouting off, ports picked by the OS.

The robots start, wait until each sees all the others' liveliness tokens, then start publishing together;
after a one-second warm-up each counts, over ``--seconds``, the states it received, their latency (its
wall clock at delivery minus the attachment's source time: one machine, one clock) and its process CPU
time (all its threads, Zenoh's included); this script's own CPU over the window is the hub session's
(the router's forwarding, or the rendezvous peer). Offered load: N·(N−1)·rate states/s to deliver. CPU is
in % of one core; "µs CPU/msg" is the robots' CPU (publishing included) per state received; "sent/s" the
states the robots published (less than N·rate when they are starved); "ratio" received / offered.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

WARMUP_S = 1.0
TAIL_S = 0.5  # publishing goes on after the window, so that every robot's window is full


# ---- one robot process ----------------------------------------------------------------------------------
def robot(args) -> int:
    import numpy as np

    from swarmgnc.net.loopback import open_peer
    from swarmgnc.net.neighbours import NeighbourLink

    session = open_peer([args.connect], mode="client" if args.topology == "router" else "peer")
    window = [0, 0]  # wall ns
    latencies_us = []

    def on_delivery(s):
        t = time.time_ns()
        if window[0] <= t < window[1]:
            latencies_us.append((t - s.source_time_ns) // 1000)

    link = NeighbourLink(session, args.robot, on_delivery=on_delivery)
    others = args.n - 1
    deadline = time.monotonic() + 120.0
    while len(link.present) < others and time.monotonic() < deadline:
        time.sleep(0.01)
    print(f"ready {len(link.present)}", flush=True)
    t0_ns = int(sys.stdin.readline().split()[1])  # "go <wall ns>": the common start
    window[:] = [t0_ns + int(WARMUP_S * 1e9), t0_ns + int((WARMUP_S + args.seconds) * 1e9)]
    end_ns = window[1] + int(TAIL_S * 1e9)
    time.sleep(max(0.0, (t0_ns - time.time_ns()) * 1e-9))
    rng = np.random.default_rng(int(args.robot[1:]))
    p, v = rng.normal(size=3) * 10, rng.normal(size=3)
    q, w = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    period_ns = int(1e9 / args.rate)
    published = late = k = 0
    snaps = []  # (wall ns, CPU s, received, published) at the window's start and end
    t_next = time.time_ns()
    while (now := time.time_ns()) < end_ns:
        if len(snaps) < 2 and now >= window[len(snaps)]:
            snaps.append((now, time.process_time(), link.received, published))
        link.publish(k * period_ns, p + k * 0.02 * v, v, q, w)
        link.poll()
        published += 1
        k += 1
        t_next += period_ns
        if t_next < time.time_ns() - period_ns:  # starved: do not burst to catch up
            late += 1
            t_next = time.time_ns()
        time.sleep(max(0.0, (t_next - time.time_ns()) * 1e-9))
    while len(snaps) < 2:  # a process starved past the window's end
        snaps.append((time.time_ns(), time.process_time(), link.received, published))
    wall, cpu, received, published_in = (b - a for a, b in zip(*snaps))
    out = {"robot": args.robot, "window_s": max(wall * 1e-9, 1e-3), "received": received, "published": published_in,
           "cpu_s": cpu, "late": late, "malformed": link.malformed, "seen": len(link.present),
           "latencies_us": latencies_us}
    Path(args.out).write_text(json.dumps(out))
    link.close()
    session.close()
    return 0


# ---- the benchmark ---------------------------------------------------------------------------------------
def _percentile(values, q):
    import numpy as np

    return float(np.percentile(values, q)) if len(values) else None


def run_team(n: int, seconds: float, rate: float, topology: str) -> dict:
    from swarmgnc.net.loopback import locator, open_peer

    hub = open_peer(mode="router" if topology == "router" else "peer")
    procs = []
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(Path(__file__).resolve().parents[1] / "src"),
                                                                    os.environ.get("PYTHONPATH")])))
    with tempfile.TemporaryDirectory(prefix="swarmgnc-netbench-") as tmp:
        try:
            loc = locator(hub)
            t_start = time.perf_counter()
            for i in range(n):
                procs.append(subprocess.Popen(
                    [sys.executable, __file__, "--robot", f"r{i}", "--n", str(n), "--connect", loc, "--seconds",
                     str(seconds), "--rate", str(rate), "--topology", topology, "--out", f"{tmp}/r{i}.json"],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, text=True))
            seen = [int(p.stdout.readline().split()[1]) for p in procs]
            setup_s = time.perf_counter() - t_start
            go = time.time_ns() + int(0.2e9)
            for p in procs:
                p.stdin.write(f"go {go}\n")
                p.stdin.flush()
            # this process only runs the hub session: its CPU over the window is the hub's
            time.sleep(max(0.0, (go - time.time_ns()) * 1e-9 + WARMUP_S))
            c0, t0 = time.process_time(), time.perf_counter()
            time.sleep(seconds)
            hub_cpu = (time.process_time() - c0) / (time.perf_counter() - t0)
            deadline = time.monotonic() + WARMUP_S + TAIL_S + 60.0
            for p in procs:
                try:
                    p.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:  # hung, e.g. in closing its session: its figures are written
                    p.kill()
            files = [Path(f"{tmp}/r{i}.json") for i in range(n)]
            rows = [json.loads(f.read_text()) for f in files if f.exists()]
            if not rows:
                raise RuntimeError(f"no robot process of the {n} reported")
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
            hub.close()
    lat = [x for r in rows for x in r["latencies_us"]]
    received = sum(r["received"] / r["window_s"] for r in rows)
    cpu = [r["cpu_s"] / r["window_s"] for r in rows]
    return {"n": n, "setup_s": setup_s, "all_seen": min(seen) == n - 1,
            "offered_per_s": n * (n - 1) * rate, "received_per_s": received,
            "published_per_s": sum(r["published"] / r["window_s"] for r in rows),
            "p50_ms": None if not lat else _percentile(lat, 50) / 1e3,
            "p99_ms": None if not lat else _percentile(lat, 99) / 1e3,
            "cpu_per_robot_median": statistics.median(cpu), "cpu_per_robot_max": max(cpu), "cpu_hub": hub_cpu,
            "cpu_us_per_received": (sum(cpu) / received * 1e6) if received else None,
            "late_publishes": sum(r["late"] for r in rows), "malformed": sum(r["malformed"] for r in rows),
            "reported": len(rows)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--robots", default="1,10,50", help="team sizes, comma-separated (default 1,10,50)")
    ap.add_argument("--seconds", type=float, default=8.0, help="measured window per team (default 8)")
    ap.add_argument("--rate", type=float, default=50.0, help="Odometry rate per robot, Hz (default 50)")
    ap.add_argument("--topology", default="peer", choices=("peer", "router"))
    ap.add_argument("--json", action="store_true", help='print {"machine": ..., "results": [...]}')
    ap.add_argument("--robot", help=argparse.SUPPRESS)  # a robot process started by this script
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.robot:
        return robot(args)
    try:
        sizes = [int(x) for x in args.robots.split(",")]
    except ValueError:
        ap.error(f"--robots must be integers separated by commas, got {args.robots!r}")
    if any(n < 1 for n in sizes) or args.seconds <= 0 or args.rate <= 0:
        ap.error("--robots must be ≥ 1, --seconds and --rate > 0")
    from common import dumps, machine_info, result

    machine = machine_info()
    cores = machine["usable_cores"]
    rows = []
    if not args.json:
        print(f"{args.topology} topology, Odometry at {args.rate:g} Hz per robot, {args.seconds:g} s window, "
              f"all processes on {cores} cores (load {machine['load_average_1_5_15min']})")
        print(f"{'robots':>6} {'offered/s':>10} {'sent/s':>7} {'received/s':>10} {'ratio':>6} {'p50 ms':>7} {'p99 ms':>8} "
              f"{'CPU/robot':>9} {'max':>6} {'hub':>6} {'µs CPU/msg':>10} {'start s':>7}")
    for n in sizes:
        r = run_team(n, args.seconds, args.rate, args.topology)
        ratio = r["received_per_s"] / r["offered_per_s"] if r["offered_per_s"] else None
        # of what was actually sent: a starved robot publishes less than its rate
        sent = r["published_per_s"] * (n - 1)
        r["delivered_of_sent"] = r["received_per_s"] / sent if sent else None
        setup = (f"{n} robot processes, {args.topology}, Odometry {args.rate:g} Hz each, window {args.seconds:g} s, "
                 f"loopback, {cores} cores shared by all")
        rows.append(result(f"network_states_{n}", r["received_per_s"], "states received/s", n, setup,
                           delivery_ratio=ratio, **r))
        if not args.json:
            fmt = lambda x, f: "—" if x is None else format(x, f)  # noqa: E731
            print(f"{n:>6} {r['offered_per_s']:>10,.0f} {r['published_per_s']:>7,.0f} {r['received_per_s']:>10,.0f} "
                  f"{fmt(ratio, '.3f'):>6} "
                  f"{fmt(r['p50_ms'], '.2f'):>7} {fmt(r['p99_ms'], '.2f'):>8} {r['cpu_per_robot_median']:>8.1%} "
                  f"{r['cpu_per_robot_max']:>6.1%} {r['cpu_hub']:>6.1%} {fmt(r['cpu_us_per_received'], '.0f'):>10} {r['setup_s']:>7.1f}"
                  + ("" if r["all_seen"] else "  (not every robot saw all the others before the start)")
                  + ("" if r["reported"] == n else f"  (only {r['reported']} robots reported)"),
                  flush=True)
    if args.json:
        print(dumps({"machine": machine, "results": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

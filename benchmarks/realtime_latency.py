"""`swarmgnc launch --realtime` against the neighbour links' latency (issue 12's Must-show): each scenario in real
time with latency L and loss X on every robot's neighbour states — collisions, crashes, completed, the smallest
separation, the completion time — and whether the simulator kept up, the held commands, the processes' CPU. Slow:
whole missions at the wall clock, one at a time.

    NUMBA_NUM_THREADS=1 PYTHONPATH=src python benchmarks/realtime_latency.py [--latencies 0,100,200,500]
        [--loss 0.1] [--jitter 0] [--speed 1] [--duration S] [--json FILE] [NAME ...]

Run it with a warm kernel cache (one lockstep `swarmgnc launch` of the scenario first). Real time is not
deterministic (the wall clock, the scheduler): the same command twice gives other numbers; the links' draws are
seeded (--network-seed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _launch(name: str, out: Path, extra: list[str]) -> tuple[int, float, str]:
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    got = subprocess.run([sys.executable, "-m", "swarmgnc.cli", "launch", name, "--realtime", "--quiet", "--out",
                          str(out), *extra], env=env, capture_output=True, text=True)
    lines = got.stderr.strip().splitlines()
    return got.returncode, time.perf_counter() - t0, " | ".join(lines[-2:])


def row_of(name: str, latency: float, loss: float, rc: int, wall: float, err: str, out: Path) -> dict:
    row = {"scenario": name, "latency_ms": latency, "loss": loss, "status": rc, "wall_s": round(wall, 1)}
    if not (out / "metrics.json").exists():
        return {**row, "error": err}
    m = json.loads((out / "metrics.json").read_text())
    o, mi = m["outcome"], m["mission"]
    row.update(completed=o["completed"], collisions=o["collisions"], obstacle_collisions=o["obstacle_collisions"],
               crashes=o["crashes"], min_separation_m=mi["min_separation_m"],
               min_obstacle_clearance_m=mi["min_obstacle_clearance_m"], mission_time_s=mi["mission_time_s"],
               simulated_s=mi["simulated_s"], repulsion_active_s=mi["repulsion_active_s"])
    rt_path = out / "realtime.json"
    if rt_path.exists():
        from swarmgnc.net.realtime import worst_held

        procs = json.loads(rt_path.read_text())["processes"]
        sim = procs.get("sim", {})
        robots = {k: v for k, v in procs.items() if k.startswith("robot ")}
        periods = max(sim.get("periods", 0), 1)
        row.update(kept_up=sim.get("kept_up"), late=sim.get("late"), lag_max_s=sim.get("lag_s", {}).get("max"),
                   slipped_s=sim.get("slipped_s"),
                   achieved_speed=sim.get("achieved_speed"),
                   held_max_frac=worst_held(sim) if sim.get("held") else None,
                   sim_cpu=sim.get("cpu_share"), coordinator_cpu=procs.get("coordinator", {}).get("cpu_share"),
                   robot_cpu_max=max((r["cpu_share"] for r in robots.values()), default=None),
                   neighbour_age_p50_s=max((r["neighbour_age_s"]["p50"] or 0 for r in robots.values()), default=None),
                   lost=sum(r["lost"] for r in robots.values()), received=sum(r["received"] for r in robots.values()),
                   periods=periods)
    return row


def _fmt(v, spec):
    return "—" if v is None else format(v, spec)


def main(argv=None) -> int:
    sys.path.insert(0, SRC)
    from swarmgnc.mission.schema import shipped_scenarios

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="scenarios (default: every shipped one)")
    ap.add_argument("--latencies", default="0,100,200,500", help="ms, comma-separated (default 0,100,200,500)")
    ap.add_argument("--loss", type=float, default=0.1, help="loss on each neighbour-state link (default 0.1)")
    ap.add_argument("--jitter", type=float, default=0.0, help="± jitter, ms (default 0)")
    ap.add_argument("--speed", type=float, default=1.0, help="simulated s per wall s (default 1)")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    ap.add_argument("--network-seed", type=int, default=0)
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the rows to FILE (after each run)")
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep each run folder in DIR (default: a temp dir)")
    args = ap.parse_args(argv)
    names = args.names or sorted(shipped_scenarios())
    latencies = [float(x) for x in args.latencies.split(",")]
    rows = []
    print("| scenario | latency ms | loss | completed | collisions | crashes | min separation m | completion s | "
          "kept up (late, worst lag s, slipped s) | speed | held max | neighbour age p50 s | CPU sim / robot max / coord | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = args.keep or tmp
        for name in names:
            for lat in latencies:
                out = Path(tmp) / f"{name}-{lat:g}"
                extra = ["--latency-ms", str(lat), "--loss", str(args.loss), "--jitter-ms", str(args.jitter),
                         "--speed", str(args.speed), "--network-seed", str(args.network_seed)]
                if args.duration is not None:
                    extra += ["--duration", str(args.duration)]
                rc, wall, err = _launch(name, out, extra)
                r = row_of(name, lat, args.loss, rc, wall, err, out)
                rows.append(r)
                if "error" in r:
                    print(f"| {name} | {lat:g} | {args.loss:g} | error (status {rc}): {r['error']} |", flush=True)
                else:
                    print(f"| {name} | {lat:g} | {args.loss:g} | {r['completed']} | {r['collisions']} | {r['crashes']} | "
                          f"{_fmt(r['min_separation_m'], '.2f')} | {_fmt(r['mission_time_s'], '.1f')} | "
                          f"{r.get('kept_up')} ({r.get('late')}, {_fmt(r.get('lag_max_s'), '.3f')}, "
                          f"{_fmt(r.get('slipped_s'), '.1f')}) | "
                          f"{_fmt(r.get('achieved_speed'), '.3f')} | {_fmt(r.get('held_max_frac'), '.2f')} | "
                          f"{_fmt(r.get('neighbour_age_p50_s'), '.2f')} | {_fmt(r.get('sim_cpu'), '.2f')} / "
                          f"{_fmt(r.get('robot_cpu_max'), '.2f')} / {_fmt(r.get('coordinator_cpu'), '.2f')} | "
                          f"{r['wall_s']:.0f} |", flush=True)
                if args.json:
                    Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0 if all(r.get("collisions") == 0 and r.get("crashes") == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

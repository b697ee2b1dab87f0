"""Closed-loop speed of one ground robot: indoor differential drive with wheel lag and seeded slip,
mocap state source, 1 kHz physics, controller at 100 Hz, logging at 100 Hz, on the rounded 4 m square at
3 m/s (the ugv-compare setup).

    python benchmarks/ground_loop.py [--seconds 60] [--repeats 5] [--controller bs|kanayama|pid] [--json]

Prints the median physics steps per second over the repeats (after a warm-up run that compiles the kernels)
and the real-time factor (simulated seconds per wall-clock second). Single thread. The reference is
sampled once per run (vectorised) inside ``run``, so its cost is timed too.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time


def build(controller: str, seed: int = 0):
    from swarmgnc.guidance.ground_reference import GroundReference, SpeedProfile, rounded_square
    from swarmgnc.sim.ground_loop import GroundRobotSim
    from swarmgnc.vehicles.ground_robot import indoor_diffdrive

    robot = indoor_diffdrive(slip_fraction=0.03, slip_sigma=0.02)
    ref = GroundReference(rounded_square(4.0, 0.5), SpeedProfile(3.0, ramp_s=1.0))
    return GroundRobotSim(robot, controller, ref, state_source="mocap", seed=seed)


def measure(seconds: float, repeats: int, controller: str) -> dict:
    build(controller).run(1.0)  # compile / load the cache
    rates = []
    for r in range(repeats):
        sim = build(controller, seed=r)
        t0 = time.perf_counter()
        sim.run(seconds)
        wall = time.perf_counter() - t0
        rates.append(sim.step_index / wall)
    steps_per_s = statistics.median(rates)
    return {
        "name": f"ground_loop_{controller}",
        "value": steps_per_s,
        "unit": "physics steps/s",
        "real_time_factor": steps_per_s / 1000.0,
        "n_robots": 1,
        "setup": f"{controller.upper()} + mocap source, 1 kHz diff-drive with lag and slip, 100 Hz control, "
                 f"{seconds:g} s runs, median of {repeats}",
        "runs": rates,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--controller", default="bs", choices=["bs", "kanayama", "pid"])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    res = measure(args.seconds, args.repeats, args.controller)
    machine = {"python": platform.python_version(), "cpu": platform.processor() or platform.machine(),
               "cores": os.cpu_count()}
    if args.json:
        print(json.dumps({"machine": machine, "results": [res]}, indent=2))
    else:
        print(f"{res['setup']}")
        print(f"  {res['value']:,.0f} physics steps/s  (real-time factor {res['real_time_factor']:.0f}×)")


if __name__ == "__main__":
    main()

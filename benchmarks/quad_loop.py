"""Closed-loop speed of one quadrotor: backstepping + mocap state source, 1 kHz RK4 with rotor and body
drag and Gauss–Markov gusts, controller at 500 Hz, logging at 100 Hz, on a 1.5 m circle at 3 m/s.

    python benchmarks/quad_loop.py [--seconds 60] [--repeats 5] [--controller bs|pid] [--json]

Prints the median physics steps per second over the repeats (after a warm-up run that compiles the kernels)
and the real-time factor (simulated seconds per wall-clock second). Single thread.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time


def build(controller: str, seed: int = 0):
    from swarmgnc.guidance.paths import Circle
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
    from swarmgnc.vehicles.wind import WindParams

    wind = WindParams(mean=(1.0, 0.5, 0.0), gust_model="gauss_markov", gust_sigma=(0.5, 0.5, 0.2))
    cfg = QuadSimConfig(controller=controller, path=Circle(center=(0, 0, -1.2), radius=1.5), speed=3.0,
                        state_source="mocap", wind=wind, seed=seed)
    return QuadSim(cfg)


def measure(seconds: float, repeats: int, controller: str) -> dict:
    build(controller).run(1.0)  # compile / load the cache
    rates = []
    for r in range(repeats):
        sim = build(controller, seed=r)
        t0 = time.perf_counter()
        sim.run(seconds)
        wall = time.perf_counter() - t0
        rates.append(sim.step / wall)
    steps_per_s = statistics.median(rates)
    return {
        "name": f"quad_loop_{controller}",
        "value": steps_per_s,
        "unit": "physics steps/s",
        "real_time_factor": steps_per_s / 1000.0,
        "n_robots": 1,
        "setup": f"{controller.upper()} + mocap source, 1 kHz RK4, drag, gusts, 500 Hz control, {seconds:g} s "
                 f"flights, median of {repeats}",
        "runs": rates,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--controller", default="bs", choices=["bs", "pid"])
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

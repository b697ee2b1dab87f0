"""A fleet of ground robots advanced by the mission engine's call: µs of CPU per guidance period
(``GroundFleet.apply`` + ``advance``, 20 physics steps at 1 kHz, controller at 100 Hz) for N differential drives
3 m apart on references moving at 0.5 m/s, backstepping, state source mocap or estimated.

    python benchmarks/ground_fleet.py [--n 50] [--source estimated|mocap|truth] [--calls 400] [--repeats 5]

Prints the median over the repeats (after one call that compiles or loads the kernel) and the fastest. One thread
(set NUMBA_NUM_THREADS=1 to compare trees side by side).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--source", default="estimated", choices=("estimated", "mocap", "truth"))
    ap.add_argument("--calls", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    from swarmgnc.comms.messages import References
    from swarmgnc.sim.agents import _Hold
    from swarmgnc.sim.fleet import GroundFleet
    from swarmgnc.sim.ground_loop import GroundRobotSim
    from swarmgnc.vehicles.ground_robot import preset

    n = args.n
    robot = preset("indoor_diffdrive")
    sims = [GroundRobotSim(robot, "bs", reference=_Hold(3.0 * i, 0.0, 0.0), pose0=(3.0 * i, 0.0, 0.0), control_hz=100,
                           guidance_hz=50, log_hz=100, state_source=args.source, seed=1, name=f"g{i}") for i in range(n)]
    fleet = GroundFleet(sims, heights=[0.0] * n, poses=[(3.0 * i, 0.0, 0.0) for i in range(n)])
    ids = tuple(f"g{i}" for i in range(n))

    def refs(k):
        pos = np.array([[3.0 * i + 0.01 * k, 0.3 * np.sin(0.01 * k), 0.0] for i in range(n)])
        return References(ids, 0.0, pos, np.tile([0.5, 0.2, 0.0], (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)),
                          np.full(n, 0.4), np.full(n, 0.1))

    batches = [refs(k) for k in range(50)]
    rows = np.arange(n)
    fleet.advance()
    out = []
    for _ in range(args.repeats):
        t0 = time.process_time()
        for c in range(args.calls):
            fleet.apply(rows, batches[c % 50])
            fleet.advance()
        out.append((time.process_time() - t0) / args.calls * 1e6)
    print(f"N = {n}, {args.source}: median {statistics.median(out):.1f} µs of CPU per guidance period "
          f"(fastest {min(out):.1f}); runs {[round(x, 1) for x in out]}")


if __name__ == "__main__":
    main()

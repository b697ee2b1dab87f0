"""Time per drone-step of the quadrotor fleet kernel against the fleet size: ``quad_fleet_advance`` called as
``QuadFleet.advance`` calls it (its entry point, ``sim.fleet.FleetCall``) on the whole fleet ("serial") and on two
threads ("2 threads": the caller and a helper taking the fleet's chunks in turn), on the sky grid's drones (aero, BS, mocap source, trajectory mode, no wind)
at a fixed number of physics steps per call.

    NUMBA_NUM_THREADS=1 python benchmarks/fleet_kernel.py [--n 10,100,300,1000,3000] [--steps 20] [--repeats 7]

The kernels are timed alternately, ``--repeats`` samples each, every sample the same flight from the same state;
prints the wall time (median and min) and the process CPU time (median; two threads add their CPU) per drone-step,
and the bytes of fleet arrays per drone. This is how the cost of reference counting in the serial
loop was found (docs/dev/kernels.md, "Borrowed arrays"): the cost was flat in N, and the prange kernel on one
thread was faster than the serial one until the serial loop borrowed its arrays (the prange kernel is gone: numba's
prange cannot hand its gufunc a tuple of parts).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def sky_fleet(n: int):
    from swarmgnc.sim.fleet import QuadFleet
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
    from swarmgnc.vehicles.quadrotor import QuadrotorParams, hover_state

    p = QuadrotorParams.preset("aero")
    cols = max(1, int(np.ceil(np.sqrt(n))))
    return QuadFleet([QuadSim(QuadSimConfig(path=None, state_source="mocap", seed=0, name=f"d{i}",
                                            initial_state=hover_state((5.0 * (i // cols), 5.0 * (i % cols), -10.0),
                                                                      0.0, p)))
                      for i in range(n)])


def main(argv=None) -> int:
    from swarmgnc.core.parts import leaves
    from swarmgnc.sim.fleet import FleetCall
    from swarmgnc.sim.quad_loop import quad_fleet_advance

    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--n", default="10,100,300,1000,3000", help="fleet sizes, comma-separated")
    ap.add_argument("--steps", type=int, default=20, help="physics steps per kernel call (20 = one guidance period)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--drone-steps", type=float, default=1e6, help="drone-steps per timed sample")
    args = ap.parse_args(argv)
    for n in (int(v) for v in args.n.split(",")):
        fleet = sky_fleet(n)  # one fleet for both (two would evict each other from the cache between samples)
        fleet.steps_per_period = args.steps
        fleet.advance()  # compiles (or loads) the kernel
        per_robot = (fleet.robot, fleet._logs, fleet._log_rows)
        scalars = (args.steps, 0, fleet.dt)
        kernels = {"serial": FleetCall(quad_fleet_advance, per_robot, scalars, n, 1),  # as QuadFleet.advance calls it
                   "2 threads": FleetCall(quad_fleet_advance, per_robot, scalars, n, 2)}
        calls = max(2, int(args.drone_steps // (args.steps * n)))
        # every sample flies the same flight from the same state: drones left to drift would reach the ground
        # within tens of seconds, and a crashed drone's step costs a fraction of a flying one's
        arrays = list({id(a): a for a in leaves(fleet.robot)}.values())
        start = [a.copy() for a in arrays]
        cpu = {name: [] for name in kernels}
        wall = {name: [] for name in kernels}
        for rep in range(args.repeats):
            for name, kernel in kernels.items():
                for a, a0 in zip(arrays, start):
                    a[...] = a0
                fleet.block["a_cmd"][:] = 0.2 * np.sin(np.arange(n) + rep)[:, None]  # keep the drones moving
                step = args.steps
                c0, t0 = time.process_time(), time.perf_counter()
                for _ in range(calls):
                    kernel(args.steps, step, fleet.dt)
                    step += args.steps
                per = 1e9 / (calls * args.steps * n)
                wall[name].append((time.perf_counter() - t0) * per)
                cpu[name].append((time.process_time() - c0) * per)
        per_drone = sum(a.nbytes for a in {id(a): a for a in leaves(fleet.robot)}.values()) / n
        cells = "  ".join(f"{name}: wall median {statistics.median(wall[name]):6.1f} (min {min(wall[name]):6.1f}), "
                          f"CPU median {statistics.median(cpu[name]):6.1f}" for name in kernels)
        print(f"N = {n:5d}  {per_drone:6.0f} B per drone  ns per drone-step: {cells}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""What a second thread gains on the quadrotor fleet call inside a mission: one engine run of the bench's
1,000-drone sky grid in which ``QuadFleet.advance`` alternates tick by tick between one thread and two, so both
see the same machine (a shared machine's load drifts between runs); prints the median wall ms per call of each.

    NUMBA_NUM_THREADS=2 python benchmarks/fleet_threads.py [--seconds 4] [--n 1000]

Also runs on trees from before ``sim.fleet.FleetCall`` (648d3f2: a prange kernel chosen by ``QuadFleet.threads``),
for side-by-side runs (docs/dev/kernels.md, "Speed against 648d3f2").
"""

from __future__ import annotations

import argparse
import statistics
import time


def main(argv=None) -> int:
    import swarmgnc.sim.fleet as F
    from swarmgnc.experiments.benchmarks import mixed_team_scenario, sky_grid_scenario
    from swarmgnc.mission.schema import parse_scenario
    from swarmgnc.sim.engine import ALL_PAIRS_UP_TO, MissionEngine

    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--n", type=int, default=1000)
    args = ap.parse_args(argv)
    for warm in (mixed_team_scenario(2, 0.2), sky_grid_scenario(ALL_PAIRS_UP_TO + 2, 0.2)):
        MissionEngine(parse_scenario(warm), threads=2).run()
    chunked = hasattr(F, "FleetCall")
    times = {1: [], 2: []}
    advance = F.QuadFleet.advance

    def alternating(fleet):
        threads = 1 + (len(times[1]) + len(times[2])) % 2
        if chunked:
            if not hasattr(fleet, "_by_threads"):
                fleet.compile()
                one = F.FleetCall(F.quad_fleet_advance, (fleet.robot, fleet._logs, fleet._log_rows),
                                  fleet._scalars(), fleet.n, 1)
                fleet._by_threads = {1: one, 2: fleet._kernel}
            fleet._kernel = fleet._by_threads[threads]
        else:
            fleet.threads = threads
        t0 = time.perf_counter()
        advance(fleet)
        times[threads].append(time.perf_counter() - t0)

    F.QuadFleet.advance = alternating
    MissionEngine(parse_scenario(sky_grid_scenario(args.n, args.seconds)), threads=2).run()
    one, two = (statistics.median(times[k]) * 1e3 for k in (1, 2))
    print(f"{'FleetCall chunks' if chunked else 'prange'}: {args.n} drones, fleet call {one:.2f} ms on one thread, "
          f"{two:.2f} ms on two (speed-up {one / two:.2f}; {len(times[2])} calls each)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

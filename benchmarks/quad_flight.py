"""The flight behind ``swarmgnc bench``'s ``quad_full_loop_physics_steps`` row, timed as the bench times it but
over many flights: a new ``QuadSim`` (Hummingbird, backstepping, the richest state source, the 1 m circle, log at
100 Hz) per flight, ``_fly_swarmgnc(sim, 10.0)`` timed (the run and its log; building the sim is not).

    NUMBA_NUM_THREADS=1 python benchmarks/quad_flight.py [--flights 40] [--seconds 10]

Prints physics steps per second from the median wall time and the median process CPU time. The bench's row
takes the median of 3 flights of ~5 ms: on a loaded machine that scatters by tens of per cent, this does not.
A new sim's first call is in the timing (docs/dev/kernels.md, "Speed against 648d3f2").
"""

from __future__ import annotations

import argparse


def main(argv=None) -> int:
    from swarmgnc.experiments.benchmarks import _fly_swarmgnc, _quad_config, best_quad_source, time_repeats
    from swarmgnc.sim.quad_loop import QuadSim

    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--flights", type=int, default=40)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args(argv)
    source, _ = best_quad_source()
    timing = time_repeats(lambda: QuadSim(_quad_config(source)), lambda sim: _fly_swarmgnc(sim, args.seconds),
                          repeats=args.flights)  # after one untimed flight that compiles (or loads) the kernels
    steps = timing.outputs[0]["steps"]
    print(f"{source} source, {args.flights} flights of {args.seconds:g} s: {steps / timing.median_wall:,.0f} physics "
          f"steps/s (median wall), {steps / timing.median_cpu:,.0f} (median CPU)")
    return 0

if __name__ == "__main__":
    raise SystemExit(main())

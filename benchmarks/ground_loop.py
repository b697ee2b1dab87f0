"""Closed-loop speed of one ground robot: indoor differential drive with wheel lag and seeded slip,
1 kHz physics, controller at 100 Hz, logging at 100 Hz, on the rounded 4 m square at 3 m/s (the
ugv-compare setup); state source mocap (default), truth, or estimated (IMU, magnetometer, GNSS and
wheel encoders through the odometry fusion).

    python benchmarks/ground_loop.py [--seconds 60] [--repeats 5] [--controller bs|kanayama|pid]
                                     [--source mocap|truth|estimated] [--json]

Prints the median physics steps per second over the repeats (after a warm-up run that compiles the kernels)
and the real-time factor (simulated seconds per wall-clock second). Single thread. The reference is
sampled once per run (vectorised) inside ``run``, so its cost is timed too.
"""

from __future__ import annotations

import argparse
from functools import partial

from common import loop_main

SOURCES = ("mocap", "truth", "estimated")


def build(controller: str, seed: int = 0, source: str = "mocap"):
    from swarmgnc.guidance.ground_reference import GroundReference, SpeedProfile, rounded_square
    from swarmgnc.sim.ground_loop import GroundRobotSim
    from swarmgnc.vehicles.ground_robot import indoor_diffdrive

    robot = indoor_diffdrive(slip_fraction=0.03, slip_sigma=0.02)
    ref = GroundReference(rounded_square(4.0, 0.5), SpeedProfile(3.0, ramp_s=1.0))
    return GroundRobotSim(robot, controller, ref, state_source=source, seed=seed)


def main(argv=None) -> int:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--source", default="mocap", choices=SOURCES)
    args, rest = pre.parse_known_args(argv)
    name = "ground_loop" if args.source == "mocap" else f"ground_loop_{args.source}"
    return loop_main(__doc__, name, partial(build, source=args.source), lambda sim: sim.step_index,
                     ("bs", "kanayama", "pid"),
                     "{controller} + " + args.source + " source, 1 kHz diff-drive with lag and slip, 100 Hz "
                     "control, {seconds:g} s runs, median of {repeats}", argv=rest)


if __name__ == "__main__":
    raise SystemExit(main())

"""Closed-loop speed of one ground robot: indoor differential drive with wheel lag and seeded slip,
mocap state source, 1 kHz physics, controller at 100 Hz, logging at 100 Hz, on the rounded 4 m square at
3 m/s (the ugv-compare setup).

    python benchmarks/ground_loop.py [--seconds 60] [--repeats 5] [--controller bs|kanayama|pid] [--json]

Prints the median physics steps per second over the repeats (after a warm-up run that compiles the kernels)
and the real-time factor (simulated seconds per wall-clock second). Single thread. The reference is
sampled once per run (vectorised) inside ``run``, so its cost is timed too.
"""

from __future__ import annotations

from common import loop_main


def build(controller: str, seed: int = 0):
    from swarmgnc.guidance.ground_reference import GroundReference, SpeedProfile, rounded_square
    from swarmgnc.sim.ground_loop import GroundRobotSim
    from swarmgnc.vehicles.ground_robot import indoor_diffdrive

    robot = indoor_diffdrive(slip_fraction=0.03, slip_sigma=0.02)
    ref = GroundReference(rounded_square(4.0, 0.5), SpeedProfile(3.0, ramp_s=1.0))
    return GroundRobotSim(robot, controller, ref, state_source="mocap", seed=seed)


if __name__ == "__main__":
    raise SystemExit(loop_main(__doc__, "ground_loop", build, lambda sim: sim.step_index, ("bs", "kanayama", "pid"),
                               "{controller} + mocap source, 1 kHz diff-drive with lag and slip, 100 Hz control, "
                               "{seconds:g} s runs, median of {repeats}"))

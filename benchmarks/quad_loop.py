"""Closed-loop speed of one quadrotor: backstepping + mocap state source, 1 kHz RK4 with rotor and body
drag and Gauss–Markov gusts, controller at 500 Hz, logging at 100 Hz, on a 1.5 m circle at 3 m/s.

    python benchmarks/quad_loop.py [--seconds 60] [--repeats 5] [--controller bs|pid] [--json]

Prints the median physics steps per second over the repeats (after a warm-up run that compiles the kernels)
and the real-time factor (simulated seconds per wall-clock second). Single thread.
"""

from __future__ import annotations

from common import loop_main


def build(controller: str, seed: int = 0):
    from swarmgnc.guidance.paths import Circle
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
    from swarmgnc.vehicles.wind import WindParams

    wind = WindParams(mean=(1.0, 0.5, 0.0), gust_model="gauss_markov", gust_sigma=(0.5, 0.5, 0.2))
    cfg = QuadSimConfig(controller=controller, path=Circle(center=(0, 0, -1.2), radius=1.5), speed=3.0,
                        state_source="mocap", wind=wind, seed=seed)
    return QuadSim(cfg)


if __name__ == "__main__":
    raise SystemExit(loop_main(__doc__, "quad_loop", build, lambda sim: sim.step, ("bs", "pid"),
                               "{controller} + mocap source, 1 kHz RK4, drag, gusts, 500 Hz control, {seconds:g} s "
                               "flights, median of {repeats}"))

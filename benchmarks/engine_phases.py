"""Where an engine tick's time goes, for the bench's team (the 1,000-drone sky grid by default): the whole run,
the fleets' compiled advance, the potential field's step, the safety layer and the altitude layers, each timed
by wrapping the method (a few µs per call). For comparing two trees side by side (docs/dev/kernels.md).

    NUMBA_NUM_THREADS=T PYTHONPATH=src python benchmarks/engine_phases.py [--n 1000] [--duration 10]
        [--threads T] [--repeats 3]

Run it in each tree (its own PYTHONPATH and NUMBA_CACHE_DIR), alternated; a warm-up team runs first.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def main(argv=None) -> int:
    from swarmgnc.experiments.benchmarks import team_scenario
    from swarmgnc.guidance import potential_field as pf
    from swarmgnc.mission.schema import parse_scenario
    from swarmgnc.sim import fleet, safety_layer
    from swarmgnc.sim.engine import MissionEngine

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    spent: dict[str, list[float]] = {}

    def timed(cls, name, label):
        inner = getattr(cls, name)

        def wrapper(self, *a, **k):
            t0 = time.perf_counter()
            try:
                return inner(self, *a, **k)
            finally:
                spent.setdefault(label, []).append(time.perf_counter() - t0)

        setattr(cls, name, wrapper)

    for cls, name, label in ((fleet.QuadFleet, "advance", "quad fleet advance"),
                             (pf.PotentialFieldGuidance, "step", "potential field step"),
                             (safety_layer.SafetyLayer, "__call__", "safety layer"),
                             (safety_layer.AltitudeLayers, "apply", "altitude layers")):
        timed(cls, name, label)
    MissionEngine(parse_scenario(team_scenario(20, 0.2)), threads=args.threads).run()
    for rep in range(args.repeats):
        spent.clear()
        engine = MissionEngine(parse_scenario(team_scenario(args.n, args.duration)), threads=args.threads)
        c0, t0 = time.process_time(), time.perf_counter()
        engine.run()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        parts = "  ".join(f"{k} {sum(v):.2f} s" + (f" ({1e3 * statistics.median(v):.2f} ms/call)" if k.startswith("quad")
                                                    else "") for k, v in spent.items())
        print(f"run {rep + 1}: wall {wall:.2f} s, CPU {cpu:.2f} s  {parts}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

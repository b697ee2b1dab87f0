"""Cost of the safety layer in ``swarmgnc bench``'s scaling teams: the 1,000-drone sky grid and the 100-robot
mixed team, each with the layer on and off (``safety: {enabled: false}``), one JSON line per run.

    NUMBA_NUM_THREADS=1 python benchmarks/safety_cost.py [--team sky_grid|mixed] [--n N] [--seconds S]
        [--repeats R] [--off] [--threads T]

Run it with PYTHONPATH=<other checkout>/src to time another commit (a commit without the layer ignores
``--off``). Medians over ``--repeats`` runs after a warm-up; the engine is built outside the timed part, as
in ``swarmgnc.experiments.benchmarks.run_team``.
"""

import argparse
import hashlib
import json
import statistics
import time

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--team", default="sky_grid", choices=("sky_grid", "mixed"))
    ap.add_argument("--n", type=int, default=None, help="robots (default 1000 sky grid, 100 mixed)")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--off", action="store_true", help="safety: {enabled: false}")
    a = ap.parse_args()
    from swarmgnc.experiments import benchmarks as b
    from swarmgnc.mission.schema import parse_scenario
    from swarmgnc.sim.engine import MissionEngine

    n = a.n or (1000 if a.team == "sky_grid" else 100)
    layer = hasattr(parse_scenario(b.team_scenario(2, 0.1, "mixed")), "safety")

    def scenario(k, seconds, team):
        data = b.team_scenario(k, seconds, team)
        if a.off and layer:
            data["safety"] = {"enabled": False}
        return data

    for warm in (scenario(2, 0.2, "mixed"), scenario(20, 0.2, "sky_grid")):
        MissionEngine(parse_scenario(warm), threads=a.threads).run()
    data = parse_scenario(scenario(n, a.seconds, a.team))
    walls, cpus, out = [], [], None
    for _ in range(a.repeats):
        engine = MissionEngine(data, threads=a.threads)
        t0, c0 = time.perf_counter(), time.process_time()
        engine.run()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        out = engine
    wall = statistics.median(walls)
    print(json.dumps({"team": a.team, "n": n, "layer": "n/a" if not layer else ("off" if a.off else "on"),
                      "threads": a.threads, "sim_s": out.end_t, "walls": [round(w, 3) for w in walls],
                      "median_wall_s": round(wall, 3), "real_time_factor": round(out.end_t / wall, 3),
                      "median_cpu_s": round(statistics.median(cpus), 3),
                      "real_time_factor_cpu": round(out.end_t / statistics.median(cpus), 3),
                      "collisions": int(out.collisions),
                      # the final true positions, to tell whether two versions flew the same flight
                      "digest": hashlib.sha1(np.ascontiguousarray(out.team.truth()[0]).tobytes()).hexdigest()[:12]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

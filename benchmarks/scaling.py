"""Robot-steps per second, real-time factor and peak memory of the mission engine against the number of
robots: N = 1, 10, 100 (half drones, half ground robots) and 1,000 drones in a sky grid flying crossing
paths with mutual potential-field avoidance; the log-log slope of the cost from 100 to 1,000 robots, the
collisions of the largest team and a log-log figure (runs/bench/scaling.png).

    python benchmarks/scaling.py [--quick] [--json] [--out DIR]

Same as ``swarmgnc bench --only scaling``; see ``swarmgnc.experiments.benchmarks.bench_scaling``.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main("scaling", __doc__))

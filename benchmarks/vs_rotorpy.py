"""swarmgnc and RotorPy side by side on the same flight: a 1 m radius circle at 0.2 Hz for 10 s with the
Hummingbird's parameters. RotorPy: its default Environment (100 Hz, its IMU and mocap) with SE3Control;
swarmgnc: its default full loop (1 kHz RK4 with drag, backstepping, the richest state source available).
Prints both real-time factors, their ratio, and both tracking RMSEs.

    pip install rotorpy        # or: pip install -e ".[bench]"
    python benchmarks/vs_rotorpy.py [--quick] [--json]

Same as ``swarmgnc bench --only vs_rotorpy``; see ``swarmgnc.experiments.benchmarks.bench_vs_rotorpy``.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main("vs_rotorpy", __doc__))

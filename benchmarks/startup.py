"""Start-up costs: ``import swarmgnc``, and ``swarmgnc run paper-indoor-gnc --quiet`` with a cold numba cache
(a fresh NUMBA_CACHE_DIR, every kernel compiled) and with a warm one.

    python benchmarks/startup.py [--quick] [--json]

Same as ``swarmgnc bench --only startup``; see ``swarmgnc.experiments.benchmarks.bench_startup``.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main("startup", __doc__))

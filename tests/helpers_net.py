"""What the tests of the networked processes share: the environment of a subprocess (this tree's sources first)
and a `swarmgnc` command run to its end."""

import os
import subprocess
import sys
from pathlib import Path

SRC = str(Path(__file__).resolve().parents[1] / "src")


def env() -> dict:
    out = dict(os.environ)
    out["PYTHONPATH"] = SRC + os.pathsep + out.get("PYTHONPATH", "")
    out.setdefault("NUMBA_NUM_THREADS", "1")
    return out


def cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "swarmgnc.cli", *args], env=env(), capture_output=True,
                          text=True, timeout=timeout)

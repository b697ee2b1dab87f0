"""`swarmgnc launch` (lockstep processes over Zenoh) against `swarmgnc run` (one process), scenario by scenario:
metrics.json equal or not, and the wall time of each (issue 12's Must-show). Slow: whole missions.

    NUMBA_NUM_THREADS=1 PYTHONPATH=src python benchmarks/launch_vs_run.py [--duration S] [--json] [NAME ...]

Run it with a warm kernel cache (one `swarmgnc run` of each kind of robot first): the processes of a launch
each load their kernels, and a cold cache compiles in each of them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _cli(*args) -> tuple[int, float, str]:
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    got = subprocess.run([sys.executable, "-m", "swarmgnc.cli", *args], env=env, capture_output=True, text=True)
    lines = got.stderr.strip().splitlines()
    return got.returncode, time.perf_counter() - t0, lines[-1] if lines else ""


def compare(names, extra, root: Path, progress: bool = True) -> list[dict]:
    """Run each scenario (a shipped name or a file) with `swarmgnc run` and `swarmgnc launch` into folders under
    ``root``; a row per scenario: metrics.json equal or not, wall times, launch's status and last error line."""
    rows = []
    for name in names:
        label = Path(name).stem
        out_r, out_l = root / f"{label}-run", root / f"{label}-launch"
        rc_r, wall_r, err_r = _cli("run", name, "--quiet", "--out", str(out_r), *extra)
        rc_l, wall_l, err_l = _cli("launch", name, "--quiet", "--out", str(out_l), *extra)
        equal = None
        if (out_r / "metrics.json").exists() and (out_l / "metrics.json").exists():
            equal = json.loads((out_r / "metrics.json").read_text()) == json.loads((out_l / "metrics.json").read_text())
        m = json.loads((out_r / "metrics.json").read_text())["mission"] if (out_r / "metrics.json").exists() else {}
        simulated = m.get("simulated_s")
        rows.append({"scenario": label, "simulated_s": None if simulated is None else round(simulated, 2), "run_wall_s": round(wall_r, 1),
                     "launch_wall_s": round(wall_l, 1), "run_status": rc_r, "launch_status": rc_l,
                     "metrics_equal": equal, "error": err_l if rc_l not in (0, 3, 4) else ""})
        if progress:
            r = rows[-1]
            print(f"{label:24} simulated {r['simulated_s']} s  run {r['run_wall_s']:7.1f} s (exit {rc_r})  launch "
                  f"{r['launch_wall_s']:7.1f} s (exit {rc_l})  equal {r['metrics_equal']}  {r['error']}", flush=True)
    return rows


def main(argv=None) -> int:
    sys.path.insert(0, SRC)
    from swarmgnc.mission.schema import shipped_scenarios

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="scenarios, names or files (default: every shipped one)")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    names = args.names or sorted(shipped_scenarios())
    extra = [] if args.duration is None else ["--duration", str(args.duration)]
    with tempfile.TemporaryDirectory() as tmp:
        rows = compare(names, extra, Path(tmp), progress=not args.json)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0 if all(r["metrics_equal"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

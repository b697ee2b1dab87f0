"""Command-to-ACK latency and telemetry rates of `swarmgnc run --mavlink`, measured from the MAVSDK side.

    PYTHONPATH=src NUMBA_NUM_THREADS=1 python benchmarks/mavlink_sim.py [--runs 3] [--speed 1]

Each run starts `swarmgnc run --mavlink` on one drone waiting on the ground (tests/test_mavlink_sim.py's
scenario) and flies tests/mavsdk_sim_client.py's survey against it (telemetry, parameters, a lawn-mower
mission, offboard, return to launch), then prints per run and as medians: the wall time MAVSDK's `arm()`,
`takeoff()` and `return_to_launch()` took (the command's COMMAND_LONG out and its COMMAND_ACK back, through
mavsdk_server), and the position and attitude update rates MAVSDK saw (per simulated second). Needs mavsdk.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from test_mavlink_sim import LiveRun, mavsdk_client, result, scenario  # noqa: E402

KEYS = ("arm_s", "takeoff_s", "rtl_s", "position_hz", "attitude_hz")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--speed", type=float, default=1.0)
    a = ap.parse_args()
    rows = []
    for k in range(a.runs):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            run = LiveRun(tmp, scenario(tmp, [(0.0, 0.0)]), 1, a.speed)
            try:
                out = result(mavsdk_client(run.remote, a.speed, "survey"), timeout=600.0)
            finally:
                run.stop()
        rows.append({key: out[key] for key in KEYS})
        print(json.dumps({"run": k, **rows[-1]}), flush=True)
    med = {key: statistics.median(r[key] for r in rows) for key in KEYS}
    print("median over %d runs at --speed %g: arm %.1f ms, takeoff %.1f ms, return_to_launch %.1f ms; "
          "position %.1f Hz, attitude %.1f Hz" % (a.runs, a.speed, 1e3 * med["arm_s"], 1e3 * med["takeoff_s"],
                                                   1e3 * med["rtl_s"], med["position_hz"], med["attitude_hz"]))


if __name__ == "__main__":
    main()

"""Shared pieces of the experiments: the paper's tracking metrics and the run folder's files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from swarmgnc.core.argtypes import nonnegative_int
from swarmgnc.core.paths import prepare_out_dir  # noqa: F401 - the experiments' output folders
from swarmgnc.core.serialize import json_safe
from swarmgnc.io.tables import markdown_table  # noqa: F401 - the experiments' tables


def tracking_metrics(pos, vel, pos_ref, vel_ref) -> dict:
    """The paper's tracking metrics (MATH_SPEC §10): MSE of the error to the time-synchronised reference.

    ``pos``, ``vel``, ``pos_ref``, ``vel_ref`` are (N, 2) or (N, 3) arrays over the scored samples.
    Returns ``mse_xy``, ``mse_vxy`` (m², m²/s²) and, for 3-D input, ``mse_z``, ``mse_vz``; plus the RMSE
    (square roots) of each.
    """
    pos, vel, pos_ref, vel_ref = (np.asarray(a, dtype=float) for a in (pos, vel, pos_ref, vel_ref))
    ep = pos - pos_ref
    ev = vel - vel_ref
    out = {
        "mse_xy": float(np.mean(np.sum(ep[:, :2] ** 2, axis=1))),
        "mse_vxy": float(np.mean(np.sum(ev[:, :2] ** 2, axis=1))),
    }
    if pos.shape[1] > 2:
        out["mse_z"] = float(np.mean(ep[:, 2] ** 2))
        out["mse_vz"] = float(np.mean(ev[:, 2] ** 2))
    for key in list(out):
        out["r" + key] = math.sqrt(out[key])
    return out


def write_metrics(out_dir: Path, payload: dict) -> Path:
    path = Path(out_dir) / "metrics.json"
    path.write_text(json.dumps(json_safe(payload), indent=2) + "\n")
    return path


def add_quadrotor_options(p) -> None:
    """The options every quadrotor experiment takes: preset, state source, seed, quiet."""
    p.add_argument("--preset", default="aero", help="quadrotor preset (default: %(default)s)")
    p.add_argument("--state-source", default="mocap", choices=["truth", "mocap", "estimated"],
                   help="what the controllers see (default: %(default)s)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")

"""Shared pieces of the experiments: the paper's tracking metrics and the run folder's files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from swarmgnc.core.serialize import json_safe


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


def prepare_out_dir(out: str | Path) -> Path:
    path = Path(out)
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_metrics(out_dir: Path, payload: dict) -> Path:
    path = Path(out_dir) / "metrics.json"
    path.write_text(json.dumps(json_safe(payload), indent=2) + "\n")
    return path


def markdown_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """A markdown table; ``columns`` are (key, header, format) with format like '.4f' or '' for str."""
    head = "| " + " | ".join(h for _, h, _ in columns) + " |"
    rule = "|" + "|".join("---" for _ in columns) + "|"
    lines = [head, rule]
    for row in rows:
        cells = []
        for key, _, fmt in columns:
            v = row.get(key)
            if v is None or (isinstance(v, float) and not math.isfinite(v)):
                cells.append("–")
            elif fmt:
                cells.append(format(v, fmt))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)

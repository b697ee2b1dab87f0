"""Output folders: made before anything is computed, so that a bad ``--out`` fails at once, in one line."""

from __future__ import annotations

from pathlib import Path

from swarmgnc.core.errors import UserError


def prepare_out_dir(out: str | Path, option: str = "--out") -> Path:
    """Create the output folder ``out`` (and its parents) or raise ``UserError`` naming it and the reason."""
    if str(out).strip() == "":
        raise UserError(f"{option}: empty folder name")
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot create the folder ({exc.strerror or exc})") from None
    return path

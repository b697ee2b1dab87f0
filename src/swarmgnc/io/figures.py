"""Figure helpers shared by experiments and missions (matplotlib, headless).

Top views put East on the horizontal axis and North on the vertical one, as a map reads.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

CONTROLLER_STYLE = {
    "bs": dict(color="tab:blue", label="backstepping"),
    "bs_no_estimator": dict(color="tab:cyan", label="backstepping, no estimator"),
    "pid": dict(color="tab:red", label="PID"),
    "pid_no_aff": dict(color="tab:orange", label="PID without accel. feed-forward"),
    "se3": dict(color="tab:purple", label="geometric SE(3)"),
    "kanayama": dict(color="tab:green", label="Kanayama"),
}


def new_figure(ncols=1, nrows=1, size=(5.0, 5.0)):
    fig, axes = plt.subplots(nrows, ncols, figsize=(size[0] * ncols, size[1] * nrows), squeeze=False)
    return fig, axes


def top_view(ax, north, east, **style):
    """Plot a track on a map-like top view (East →, North ↑)."""
    ax.plot(east, north, **style)
    ax.set_xlabel("East (m)")
    ax.set_ylabel("North (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)


def save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

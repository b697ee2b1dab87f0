"""PNG figures of a mission run (a ``RunRecord``): top view, states against time, separation against time.

Top views put East on the horizontal axis and North on the vertical one with equal scales, as a map
reads; altitude is plotted up (-z of NED). Large teams (hundreds of robots) stay readable and fast: paths
are drawn as one ``LineCollection`` of thin lines, long tracks are decimated, and there is no legend
beyond ``LEGEND_MAX_ROBOTS`` robots.

Obstacle outlines: circles and boxes are centred on the obstacle's position; a polygon's vertices are
world (north, east) at the obstacle's first sample and move with its centre.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Patch, Polygon, Rectangle  # noqa: E402

from swarmgnc.mission.record import ObstacleTrack, RunRecord  # noqa: E402

LEGEND_MAX_ROBOTS = 12
MAX_POINTS_SMALL_TEAM = 4000  # per track, before decimation
MAX_POINTS_LARGE_TEAM = 600
OBSTACLE_COLOUR = "tab:red"
PHOTO_COLOUR = "tab:purple"
SURVEY_COLOUR = "tab:green"
DPI = 110

FIGURE_NAMES = ("top_view.png", "states.png", "separation.png")

# Margins in inches, fixed instead of ``tight_layout``: tight_layout lays every tick label out once more
# before the real draw (a sixth of a run's CPU time went to figures). Sized for tick labels of up to six
# characters ("−12500") and the suptitle; gaps between panels hold the right column's tick labels and a
# panel title.
MARGIN_LEFT_IN = 0.85
MARGIN_RIGHT_IN = 0.2
MARGIN_BOTTOM_IN = 0.6
MARGIN_TOP_IN = 0.5
GAP_COLUMNS_IN = 0.85
GAP_ROWS_IN = 0.25
GAP_ROWS_TITLED_IN = 0.4


def robot_colours(ids) -> dict:
    """A colour per robot id: tab10 / tab20 for small teams, a continuous colour map for large ones."""
    ids = list(ids)
    n = len(ids)
    if n <= 10:
        cmap = plt.get_cmap("tab10")
        return {rid: cmap(i) for i, rid in enumerate(ids)}
    if n <= 20:
        cmap = plt.get_cmap("tab20")
        return {rid: cmap(i) for i, rid in enumerate(ids)}
    cmap = plt.get_cmap("turbo")
    return {rid: cmap(0.05 + 0.9 * i / max(n - 1, 1)) for i, rid in enumerate(ids)}


def _stride(n_samples: int, n_robots: int) -> int:
    limit = MAX_POINTS_SMALL_TEAM if n_robots <= LEGEND_MAX_ROBOTS else MAX_POINTS_LARGE_TEAM
    return max(1, int(np.ceil(n_samples / limit)))


def _decimate(a: np.ndarray, stride: int) -> np.ndarray:
    """Every ``stride``-th row, always keeping the last one (so a path ends where the robot did)."""
    if stride <= 1 or len(a) <= 2:
        return a
    idx = np.arange(0, len(a), stride)
    if idx[-1] != len(a) - 1:
        idx = np.append(idx, len(a) - 1)
    return a[idx]


def _line_width(n_robots: int) -> float:
    return 1.4 if n_robots <= LEGEND_MAX_ROBOTS else (0.8 if n_robots <= 100 else 0.4)


def _obstacle_patch(ob: ObstacleTrack, k: int, **style):
    """The outline of obstacle ``ob`` at its sample ``k`` in (east, north) axes."""
    n, e = float(ob.p[k, 0]), float(ob.p[k, 1])
    if ob.shape == "circle":
        return Circle((e, n), float(ob.size["radius"]), **style)
    if ob.shape == "box":
        hn, he = (float(v) for v in ob.size["half_extents"][:2])  # (hx, hy) = (north, east) half sizes
        return Rectangle((e - he, n - hn), 2 * he, 2 * hn, **style)
    vertices = np.asarray(ob.size["vertices"], dtype=float) + (ob.p[k, :2] - ob.p[0, :2])
    return Polygon(vertices[:, ::-1], closed=True, **style)


def _is_moving(ob: ObstacleTrack) -> bool:
    return len(ob.p) > 1 and float(np.max(np.ptp(ob.p[:, :2], axis=0))) > 1e-3


def plot_top_view(record: RunRecord):
    """Top view (East →, North ↑): robot paths, planned routes (dashed), obstacles, survey areas, photos."""
    ids = list(record.robots)
    colours = robot_colours(ids)
    n_robots = len(ids)
    lw = _line_width(n_robots)
    fig, ax = plt.subplots(figsize=(8.0, 7.0))
    handles = []

    for area in record.survey_areas:
        a = np.asarray(area, dtype=float)
        ax.add_patch(Polygon(a[:, ::-1], closed=True, facecolor=SURVEY_COLOUR, alpha=0.12,
                             edgecolor=SURVEY_COLOUR, lw=1.2))
    if record.survey_areas:
        handles.append(Patch(facecolor=SURVEY_COLOUR, alpha=0.3, edgecolor=SURVEY_COLOUR, label="survey area"))

    if record.photos:
        footprints = [np.asarray(ph.footprint, dtype=float)[:, ::-1] for ph in record.photos]
        ax.add_collection(PolyCollection(footprints, facecolors=PHOTO_COLOUR, edgecolors=PHOTO_COLOUR,
                                         alpha=0.08 if len(footprints) > 50 else 0.12, linewidths=0.5))
        pts = np.array([ph.position[:2] for ph in record.photos], dtype=float)
        ax.scatter(pts[:, 1], pts[:, 0], s=10 if len(pts) < 200 else 3, marker="x", color=PHOTO_COLOUR,
                   linewidths=0.8, zorder=4)
        handles.append(Line2D([], [], color=PHOTO_COLOUR, marker="x", ls="none",
                              label=f"photo ({len(pts)}) and footprint"))

    for rid, route in record.planned_routes.items():
        r = np.asarray(route, dtype=float)
        if r.ndim == 2 and len(r):
            ax.plot(r[:, 1], r[:, 0], ls="--", lw=max(0.6 * lw, 0.3), color=colours.get(rid, "0.4"), alpha=0.8)
    if record.planned_routes:
        handles.append(Line2D([], [], color="0.3", ls="--", label="planned route"))

    for ob in record.obstacles:
        ax.add_patch(_obstacle_patch(ob, 0, facecolor=OBSTACLE_COLOUR, alpha=0.3, edgecolor=OBSTACLE_COLOUR,
                                     lw=1.0))
        if _is_moving(ob):
            ax.plot(ob.p[:, 1], ob.p[:, 0], ls=":", lw=1.0, color=OBSTACLE_COLOUR)
            ax.add_patch(_obstacle_patch(ob, len(ob.p) - 1, fill=False, edgecolor=OBSTACLE_COLOUR, lw=0.8,
                                         ls="--"))
    if record.obstacles:
        handles.append(Patch(facecolor=OBSTACLE_COLOUR, alpha=0.3, label="obstacle (at start; dotted: path)"))

    segments, seg_colours = [], []
    for rid in ids:
        tr = record.robots[rid]
        if len(tr.p) == 0:
            continue
        en = _decimate(tr.p[:, [1, 0]], _stride(len(tr.p), n_robots))
        segments.append(en)
        seg_colours.append(colours[rid])
    if segments:
        ax.add_collection(LineCollection(segments, colors=seg_colours, linewidths=lw, zorder=3))
        starts = np.array([s[0] for s in segments])
        ends = np.array([s[-1] for s in segments])
        size = 25 if n_robots <= LEGEND_MAX_ROBOTS else 4
        ax.scatter(starts[:, 0], starts[:, 1], s=size, marker="o", facecolors="none", edgecolors=seg_colours,
                   zorder=5)
        ax.scatter(ends[:, 0], ends[:, 1], s=size, marker="s", color=seg_colours, zorder=5)
    if n_robots <= LEGEND_MAX_ROBOTS:
        handles = [Line2D([], [], color=colours[rid], lw=lw, label=f"{rid} ({record.robots[rid].kind})")
                   for rid in ids] + handles
        handles.append(Line2D([], [], color="0.3", marker="o", mfc="none", ls="none", label="start"))
        handles.append(Line2D([], [], color="0.3", marker="s", ls="none", label="end"))
        ax.legend(handles=handles, loc="best", fontsize=7, framealpha=0.8)
    else:
        ax.set_title(f"{n_robots} robots (o start, ■ end)", fontsize=9)

    ax.autoscale_view()
    ax.set_xlabel("East (m)")
    ax.set_ylabel("North (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    fig.suptitle(f"{record.scenario}: top view")
    _set_margins(fig)
    return fig


def _time_lines(ax, series, colours, lw, ls="-", alpha=1.0):
    """Draw (t, y) series (dict id → (t, y)) as one LineCollection and rescale the axes."""
    segs, cols = [], []
    for rid, (t, y) in series.items():
        if len(t):
            segs.append(np.column_stack([t, y]))
            cols.append(colours[rid])
    if segs:
        ax.add_collection(LineCollection(segs, colors=cols, linewidths=lw, linestyles=ls, alpha=alpha))
        ax.autoscale_view()


def plot_states(record: RunRecord):
    """Positions (left) and velocities (right) against time, per robot: North, East, Altitude (up).

    Dashed: the reference the robot tracked (teams up to ``LEGEND_MAX_ROBOTS`` robots).
    """
    ids = list(record.robots)
    colours = robot_colours(ids)
    n_robots = len(ids)
    lw = _line_width(n_robots)
    fig, axes = plt.subplots(3, 2, figsize=(11.0, 7.5), sharex=True, squeeze=False)
    # altitude is up: the sign flips NED's z
    rows = (("North", 0, 1.0), ("East", 1, 1.0), ("Altitude (up)", 2, -1.0))
    for col, (label, unit, actual, ref) in enumerate((("position", "m", "p", "p_ref"),
                                                     ("velocity", "m/s", "v", "v_ref"))):
        for row, (axis_name, j, sign) in enumerate(rows):
            ax = axes[row, col]
            true_series, ref_series = {}, {}
            for rid in ids:
                tr = record.robots[rid]
                stride = _stride(len(tr.t), n_robots)
                t = _decimate(tr.t, stride)
                true_series[rid] = (t, sign * _decimate(getattr(tr, actual)[:, j], stride))
                if n_robots <= LEGEND_MAX_ROBOTS:
                    ref_series[rid] = (t, sign * _decimate(getattr(tr, ref)[:, j], stride))
            _time_lines(ax, ref_series, colours, max(0.7 * lw, 0.3), ls="--", alpha=0.7)
            _time_lines(ax, true_series, colours, lw)
            ax.set_ylabel(f"{axis_name} {label} ({unit})", fontsize=8)
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    if n_robots <= LEGEND_MAX_ROBOTS:
        handles = [Line2D([], [], color=colours[rid], lw=lw, label=rid) for rid in ids]
        handles.append(Line2D([], [], color="0.3", ls="--", label="reference"))
        axes[0, 1].legend(handles=handles, fontsize=7, loc="best", framealpha=0.8)
    fig.suptitle(f"{record.scenario}: positions and velocities (NED, altitude up)")
    _set_margins(fig, gap_columns_in=GAP_COLUMNS_IN, gap_rows_in=GAP_ROWS_IN)
    return fig


def repulsion_mask(record: RunRecord, t: np.ndarray) -> np.ndarray:
    """True where any robot had potential-field repulsion active, on the time grid ``t`` (s).

    Each robot's flag is held from one of its samples to the next (zero-order hold).
    """
    mask = np.zeros(len(t), dtype=bool)
    for tr in record.robots.values():
        if len(tr.t) == 0 or len(tr.repulsion) == 0 or not np.any(tr.repulsion):
            continue
        k = np.clip(np.searchsorted(tr.t, t, side="right") - 1, 0, len(tr.t) - 1)
        mask |= np.asarray(tr.repulsion, dtype=bool)[k] & (t >= tr.t[0]) & (t <= tr.t[-1])
    return mask


def plot_separation(record: RunRecord):
    """Clearance of the closest pair of bodies against time (distance minus the sum of their radii, m).

    The line at 0 is where the two bodies touch (distance = sum of radii); shaded: repulsion active on
    at least one robot; crosses: collision events. When the clearance spans a wide range, a lower panel
    zooms on the last few metres.
    """
    t = np.asarray(record.separation_t, dtype=float)
    d = np.asarray(record.min_separation, dtype=float)
    d_min = float(np.nanmin(d)) if len(d) else 0.0
    d_max = float(np.nanmax(d)) if len(d) else 0.0
    zoom_top = max(3.0, 2.0 * max(d_min, 0.0) + 0.5)
    zoom = d_max > 1.5 * zoom_top  # a zoom panel only when the full range hides the close approaches
    fig, axes = plt.subplots(2 if zoom else 1, 1, figsize=(9.0, 6.0 if zoom else 3.8), sharex=True,
                             squeeze=False)
    axes = axes[:, 0]
    rep = repulsion_mask(record, t)
    collisions = [e.t for e in record.events if "collision" in e.kind.lower()]
    for k, ax in enumerate(axes):
        ax.plot(t, d, color="tab:blue", lw=1.2, label="closest pair clearance")
        ax.axhline(0.0, color="tab:red", lw=1.0, ls="--", label="contact: distance = sum of radii")
        if np.any(rep):
            ax.fill_between(t, 0, 1, where=rep, step="post", color="tab:orange", alpha=0.2,
                            transform=ax.get_xaxis_transform(), label="repulsion active")
        if collisions:
            ax.plot(collisions, np.interp(collisions, t, d) if len(t) else np.zeros(len(collisions)), "x",
                    color="tab:red", ms=8, mew=2, label=f"collision ({len(collisions)})")
        ax.grid(True, alpha=0.3)
        ax.set_ylabel("clearance (m)")
        if k == 1:
            ax.set_ylim(min(-0.3, d_min - 0.1), zoom_top)
            ax.set_title("zoom on the closest approaches", fontsize=8)
    axes[0].legend(fontsize=7, loc="best", framealpha=0.8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{record.scenario}: minimum separation (min {d_min:.3f} m)" if len(d)
                 else f"{record.scenario}: minimum separation (no data)")
    _set_margins(fig, gap_rows_in=GAP_ROWS_TITLED_IN)
    return fig


def _set_margins(fig, gap_columns_in: float = 0.0, gap_rows_in: float = 0.0) -> None:
    """Place the axes grid with the fixed margins above (inches) and these gaps between panels."""
    width, height = fig.get_size_inches()
    gs = fig.axes[0].get_subplotspec().get_gridspec()
    rows, cols = gs.get_geometry()
    left, right = MARGIN_LEFT_IN / width, 1.0 - MARGIN_RIGHT_IN / width
    bottom, top = MARGIN_BOTTOM_IN / height, 1.0 - MARGIN_TOP_IN / height
    # matplotlib gives gaps as fractions of the mean panel size
    panel_w = ((right - left) * width - (cols - 1) * gap_columns_in) / cols
    panel_h = ((top - bottom) * height - (rows - 1) * gap_rows_in) / rows
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top, wspace=gap_columns_in / panel_w,
                        hspace=gap_rows_in / panel_h)


def _save(fig, path: Path, dpi: int) -> Path:
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def write_figures(record: RunRecord, out_dir, dpi: int = DPI) -> list[Path]:
    """Write top_view.png, states.png and (when the record has separation data) separation.png into
    ``out_dir``; return the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = [_save(plot_top_view(record), out / "top_view.png", dpi)]
    if record.robots:
        written.append(_save(plot_states(record), out / "states.png", dpi))
    if len(record.separation_t) and len(record.min_separation):
        written.append(_save(plot_separation(record), out / "separation.png", dpi))
    return written

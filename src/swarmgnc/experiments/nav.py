"""Navigation in the loop: a quadrotor flight and a ground-robot drive on estimated state, with a GNSS
dropout in the middle (MATH_SPEC §7–9; issue "Navigation").

Both vehicles fly / drive on the output of their filters (IMU + magnetometer + GNSS + barometer for the
quadrotor, IMU + magnetometer + GNSS + wheel encoders for the ground robot), never on the truth. The
estimates are scored against the truth in three phases — before, during and after the dropout: attitude
(quadrotor: the full rotation angle; ground robot: heading), horizontal and vertical position, velocity.

Setup (every element an option): the Aero-class quadrotor with backstepping on a 10 m circle at 10 m height and
3 m/s; the outdoor car with backstepping on a 40 m rounded square at 3 m/s; 70 s; GNSS lost from 30 s to 40 s.
The first 10 s (alignment and start) are not scored.
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.argtypes import nonnegative_int, positive_float
from swarmgnc.experiments.common import markdown_table, prepare_out_dir, write_metrics

NAME = "nav"
PHASES = ("before", "dropout", "after")


def add_arguments(p):
    p.add_argument("--out", default="runs/nav", help="output folder (default: %(default)s)")
    p.add_argument("--duration", type=positive_float, default=70.0, help="simulated seconds (default: %(default)s)")
    p.add_argument("--dropout-start", type=positive_float, default=30.0,
                   help="GNSS lost from this time, in s (default: %(default)s)")
    p.add_argument("--dropout-length", type=positive_float, default=10.0,
                   help="GNSS dropout length in s (default: %(default)s)")
    p.add_argument("--speed", type=positive_float, default=3.0, help="both vehicles' speed in m/s (default: %(default)s)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


def _phase_masks(t, t0, t1, t_score=10.0):
    return {"before": (t >= t_score) & (t < t0), "dropout": (t >= t0) & (t < t1), "after": t >= t1}


def _stats(prefix, err, masks):
    out = {}
    for phase, m in masks.items():
        e = err[m]
        e = e[np.isfinite(e)]
        out[(phase, f"{prefix}_rmse")] = float(np.sqrt(np.mean(e ** 2))) if len(e) else None
        out[(phase, f"{prefix}_max")] = float(np.max(np.abs(e))) if len(e) else None
    return out


def fly_quadrotor(duration, t0, t1, speed, seed):
    from swarmgnc.core.rotations import quat_angle_between
    from swarmgnc.guidance.paths import Circle
    from swarmgnc.sensors.gnss import GnssParams
    from swarmgnc.sim.estimated_state import QuadEstimatorConfig
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig

    nav = QuadEstimatorConfig(gnss=GnssParams(dropout_windows=[(t0, t1)]))
    cfg = QuadSimConfig(controller="bs", path=Circle(center=(0.0, 0.0, -10.0), radius=10.0), speed=speed,
                        state_source="estimated", navigation=nav, seed=seed, name="quad")
    log = QuadSim(cfg).run(duration)
    att = np.degrees([quat_angle_between(a, b) for a, b in zip(log.q, log.q_est)])
    dp = log.p_est - log.p
    errors = {"attitude_deg": att, "position_h_m": np.linalg.norm(dp[:, :2], axis=1), "position_v_m": dp[:, 2],
              "velocity_mps": np.linalg.norm(log.v_est - log.v, axis=1)}
    return log.t, errors, log.degraded, (log.p, log.p_est)


def drive_ground_robot(duration, t0, t1, speed, seed):
    from swarmgnc.core.rotations import wrap_angle
    from swarmgnc.guidance.ground_reference import GroundReference, SpeedProfile, rounded_square
    from swarmgnc.sensors.gnss import GnssParams
    from swarmgnc.sim.estimated_state import GroundEstimatorConfig
    from swarmgnc.sim.ground_loop import GroundRobotSim
    from swarmgnc.vehicles import ground_robot

    robot = ground_robot.preset("outdoor_car")
    nav = GroundEstimatorConfig(gnss=GnssParams(dropout_windows=[(t0, t1)]), wheel_radius_m=robot.wheel_radius_m,
                                track_m=robot.track_m)
    ref = GroundReference(rounded_square(40.0, 5.0), SpeedProfile(speed, 2.0))
    log = GroundRobotSim(robot, "bs", ref, state_source="estimated", navigation=nav, seed=seed, name="ugv").run(duration)
    heading = np.degrees(np.abs([wrap_angle(a - b) for a, b in zip(log["psi_est"], log["psi"])]))
    errors = {"attitude_deg": heading, "position_h_m": np.hypot(log["x_est"] - log["x"], log["y_est"] - log["y"]),
              "velocity_mps": np.abs(log["v_est"] - log["v"])}
    p = np.column_stack([log["x"], log["y"]])
    p_est = np.column_stack([log["x_est"], log["y_est"]])
    return log["t"], errors, log["degraded"] > 0, (p, p_est)


def run(out, duration=70.0, dropout_start=30.0, dropout_length=10.0, speed=3.0, seed=0, quiet=False):
    from swarmgnc.core.errors import UserError

    t0, t1 = dropout_start, dropout_start + dropout_length
    if t1 >= duration or t0 <= 10.0:
        raise UserError("--dropout-start: the dropout must start after 10 s and end before --duration")
    out_dir = prepare_out_dir(out)
    rows, series = [], {}
    for vehicle, fn in (("quadrotor", fly_quadrotor), ("ground", drive_ground_robot)):
        t, errors, degraded, tracks = fn(duration, t0, t1, speed, seed)
        masks = _phase_masks(t, t0, t1)
        stats = {}
        for key, err in errors.items():
            stats.update(_stats(key, err, masks))
        for phase in PHASES:
            row = {"vehicle": vehicle, "phase": phase, "controller": "bs", "speed_mps": speed}
            row.update({k: v for (ph, k), v in stats.items() if ph == phase})
            rows.append(row)
        k_end = int(np.searchsorted(t, t1)) - 1
        rows[-2]["drift_at_dropout_end_m"] = float(errors["position_h_m"][k_end])
        flagged = degraded[(t >= t0 + 1.0) & (t < t1)]
        rows[-2]["degraded_flag_fraction"] = float(np.mean(flagged)) if len(flagged) else None
        series[vehicle] = (t, errors, tracks)
    payload = {"experiment": NAME, "setup": dict(duration_s=duration, dropout_s=[t0, t1], speed_mps=speed, seed=seed),
               "rows": rows}
    write_metrics(out_dir, payload)
    cols = [("vehicle", "vehicle", ""), ("phase", "phase", ""), ("attitude_deg_rmse", "attitude RMSE (°)", ".2f"),
            ("attitude_deg_max", "max (°)", ".2f"), ("position_h_m_rmse", "horiz. RMSE (m)", ".2f"),
            ("position_h_m_max", "max (m)", ".2f"), ("position_v_m_rmse", "vert. RMSE (m)", ".2f"),
            ("velocity_mps_rmse", "velocity RMSE (m/s)", ".3f"), ("velocity_mps_max", "max (m/s)", ".3f"),
            ("drift_at_dropout_end_m", "drift at dropout end (m)", ".2f")]
    summary = (f"# Navigation in the loop, with a GNSS dropout\n\nBoth vehicles fly/drive on their filters' "
               f"estimates; errors against the truth. GNSS lost from {t0:g} s to {t1:g} s; the first 10 s are not "
               f"scored. Quadrotor: attitude = full rotation angle; ground robot: heading. The position error "
               f"includes the GNSS's own slowly varying error (u-blox-class: 0.4 m horizontal, 0.8 m vertical).\n\n"
               + markdown_table(rows, cols) + "\n")
    (out_dir / "summary.md").write_text(summary)
    plot(out_dir / "nav.png", series, t0, t1)
    if not quiet:
        print(summary)
        print(f"wrote {out_dir / 'metrics.json'}, {out_dir / 'summary.md'}, {out_dir / 'nav.png'}")
    return payload


def plot(path, series, t0, t1):
    from swarmgnc.io.figures import new_figure, save, top_view

    fig, axes = new_figure(ncols=4, nrows=2, size=(4.2, 3.2))
    labels = {"attitude_deg": "attitude / heading error (°)", "position_h_m": "horizontal position error (m)",
              "velocity_mps": "velocity error (m/s)"}
    for r, (vehicle, (t, errors, tracks)) in enumerate(series.items()):
        shown = t >= 1.0  # the estimate is not defined before navigation has initialised
        for c, key in enumerate(labels):
            ax = axes[r][c]
            ax.plot(t[shown], np.abs(errors[key][shown]), lw=0.8)
            ax.axvspan(t0, t1, color="tab:red", alpha=0.15, label="GNSS dropout")
            ax.set_xlabel("time (s)")
            ax.set_ylabel(labels[key])
            ax.set_title(vehicle, fontsize=9)
            ax.grid(True, alpha=0.3)
        ax = axes[r][3]
        p, p_est = tracks
        top_view(ax, p[shown, 0], p[shown, 1], color="k", lw=1, label="truth")
        top_view(ax, p_est[shown, 0], p_est[shown, 1], color="tab:blue", lw=0.8, ls="--", label="estimate")
        ax.legend(fontsize=7)
        ax.set_title(f"{vehicle}: track", fontsize=9)
    axes[0][0].legend(fontsize=7)
    return save(fig, path)


def run_cli(args) -> int:
    run(args.out, duration=args.duration, dropout_start=args.dropout_start, dropout_length=args.dropout_length,
        speed=args.speed, seed=args.seed, quiet=args.quiet)
    return 0

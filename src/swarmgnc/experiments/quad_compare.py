"""The paper's Table 2: quadrotor PID vs backstepping on a circle at 1, 3 and 4 m/s (MATH_SPEC §10.1).

Setup (the paper gives only the speeds; the rest is MATH_SPEC §10.1's assumption, every element an option):
an Aero-class quadrotor on a circle of radius 1.5 m at 1.2 m height, indoor motion capture (120 Hz, 1 mm,
0.2°, 10 ms latency) with rotor and body drag; start in hover on the circle, ramp the speed over 2 s, fly
``laps`` laps and score every lap after the first against the time-synchronised reference p_d(γ(t)).
The PID flies with velocity and acceleration feed-forward (``pid``) and, as a second baseline, without the
acceleration feed-forward (``pid_no_aff``).
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.argtypes import positive_float, positive_float_list, positive_int
from swarmgnc.experiments.common import (
    add_quadrotor_options, markdown_table, prepare_out_dir, tracking_metrics, write_metrics)

NAME = "quad-compare"

# MATH_SPEC §10.1 (the paper's Table 2)
PAPER = {
    ("pid", 1.0): dict(mse_xy=0.1074, mse_vxy=0.1889, mse_z=0.0707, mse_vz=0.0544),
    ("bs", 1.0): dict(mse_xy=0.0996, mse_vxy=0.1189, mse_z=0.0247, mse_vz=0.0415),
    ("pid", 3.0): dict(mse_xy=0.3712, mse_vxy=0.4503, mse_z=0.0475, mse_vz=0.0865),
    ("bs", 3.0): dict(mse_xy=0.1021, mse_vxy=0.0839, mse_z=0.0295, mse_vz=0.0824),
    ("pid", 4.0): dict(mse_xy=0.4900, mse_vxy=1.1752, mse_z=0.0754, mse_vz=0.0944),
    ("bs", 4.0): dict(mse_xy=0.1160, mse_vxy=0.4881, mse_z=0.0444, mse_vz=0.0997),
}
CONTROLLERS = ("bs", "pid", "pid_no_aff")
METRICS = ("mse_xy", "mse_vxy", "mse_z", "mse_vz")


def add_arguments(p):
    p.add_argument("--out", default="runs/quad-compare", help="output folder (default: %(default)s)")
    p.add_argument("--speeds", type=positive_float_list, default=[1.0, 3.0, 4.0],
                   help="comma-separated speeds in m/s (default: 1,3,4)")
    p.add_argument("--radius", type=positive_float, default=1.5, help="circle radius in m (default: %(default)s)")
    p.add_argument("--height", type=positive_float, default=1.2, help="flight height in m (default: %(default)s)")
    p.add_argument("--laps", type=positive_int, default=3,
                   help="laps flown; all but the first are scored (default: %(default)s, minimum 2)")
    add_quadrotor_options(p)


def run_one(controller: str, speed: float, radius: float, height: float, laps: int, preset: str,
            state_source: str, seed: int):
    """Fly one configuration; returns (metrics dict, log)."""
    from swarmgnc.guidance.paths import Circle
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig

    path = Circle(center=(0.0, 0.0, -height), radius=radius)
    ramp = 2.0
    lap_len = 2 * math.pi * radius
    align = 3.0 if state_source == "estimated" else 0.0  # navigation aligns before the flight starts
    duration = align + ramp + laps * lap_len / speed + 0.5
    cfg = QuadSimConfig(
        preset=preset, controller="pid" if controller.startswith("pid") else "bs",
        pid_acceleration_ff=(controller != "pid_no_aff"), path=path, speed=speed, speed_ramp_s=ramp,
        state_source=state_source, seed=seed)
    sim = QuadSim(cfg)
    log = sim.run(duration)
    gamma = log.gamma
    scored = (gamma >= lap_len) & (gamma <= laps * lap_len)
    if scored.sum() < 10:
        raise RuntimeError("too few scored samples: increase --laps")
    m = tracking_metrics(log.p[scored], log.v[scored], log.p_ref[scored], log.v_ref[scored])
    m["max_error_xy_m"] = float(np.max(np.linalg.norm((log.p - log.p_ref)[scored, :2], axis=1)))
    m["saturated_fraction"] = float(np.mean(log.saturated[scored]))
    m["max_tilt_deg"] = float(np.degrees(np.max(log.tilt[scored])))
    m["finite"] = bool(np.all(np.isfinite(log.p)))
    # how far the state the controller flew on was from the truth (0 for the truth source)
    m["nav_rmse_m"] = float(np.sqrt(np.mean(np.sum((log.p_est - log.p)[scored] ** 2, axis=1))))
    # the tracking error as the vehicle's own navigation sees it: what the controller can act on
    nav = tracking_metrics(log.p_est[scored], log.v_est[scored], log.p_ref[scored], log.v_ref[scored])
    m["nav_frame_mse_xy"] = nav["mse_xy"]
    m["nav_frame_mse_vxy"] = nav["mse_vxy"]
    return m, log


def run(out, speeds=(1.0, 3.0, 4.0), radius=1.5, height=1.2, laps=3, preset="aero", state_source="mocap",
        seed=0, quiet=False):
    from swarmgnc.core.errors import UserError

    if laps < 2:
        raise UserError("--laps: needs at least 2 (the first lap is not scored)")
    out_dir = prepare_out_dir(out)
    rows, logs = [], {}
    for speed in speeds:
        for ctrl in CONTROLLERS:
            m, log = run_one(ctrl, speed, radius, height, laps, preset, state_source, seed)
            row = {"controller": ctrl, "speed_mps": speed, **m}
            for key, val in PAPER.get((ctrl, speed), {}).items():
                row["paper_" + key] = val
            rows.append(row)
            logs[(ctrl, speed)] = log
            if not quiet:
                print(f"  {ctrl:>10} {speed:4.1f} m/s  MSE_xy {m['mse_xy']:.4f}  MSE_vxy {m['mse_vxy']:.4f}  "
                      f"MSE_z {m['mse_z']:.4f}  MSE_vz {m['mse_vz']:.4f}")
    payload = {"experiment": NAME, "setup": dict(radius_m=radius, height_m=height, laps=laps, preset=preset,
                                                  state_source=state_source, seed=seed), "rows": rows}
    write_metrics(out_dir, payload)
    summary = summary_markdown(rows, radius, height, laps, preset, state_source)
    (out_dir / "summary.md").write_text(summary)
    plot_paths(out_dir / "paths.png", logs, speeds)
    if not quiet:
        print()
        print(summary)
        print(f"wrote {out_dir / 'metrics.json'}, {out_dir / 'summary.md'}, {out_dir / 'paths.png'}")
    return payload


def summary_markdown(rows, radius, height, laps, preset, state_source) -> str:
    cols = [("controller", "controller", ""), ("speed_mps", "speed (m/s)", ".1f")]
    for key in METRICS:
        cols += [(key, "MSE_" + key[4:], ".4f"), ("paper_" + key, "paper", ".4f")]
    cols += [("rmse_xy", "RMSE_xy (m)", ".3f"), ("nav_rmse_m", "nav. error (m)", ".3f"),
             ("nav_frame_mse_xy", "MSE_xy nav. frame", ".4f"), ("nav_frame_mse_vxy", "MSE_vxy nav. frame", ".4f"),
             ("saturated_fraction", "saturated", ".3f"), ("max_tilt_deg", "max tilt (°)", ".1f")]
    return (f"# Quadrotor PID vs backstepping on a circle (the paper's Table 2)\n\n"
            f"Circle radius {radius} m at {height} m height, {laps} laps (all but the first scored), preset "
            f"`{preset}`, state source `{state_source}`. MSE in m² and m²/s² against the time-synchronised "
            f"reference (MATH_SPEC §10). `pid` uses velocity and acceleration feed-forward, `pid_no_aff` only "
            f"velocity feed-forward. 'saturated' is the fraction of scored samples with any rotor-allocation "
            f"saturation flag raised; 'nav. error' the RMS distance between the position the controller flew on "
            f"and the truth (with `estimated`, GNSS's slowly varying error — including its vertical offset at "
            f"the first fix — is part of every MSE against the truth, for both controllers alike); 'nav. frame' the "
            f"MSE of the onboard estimate against the reference, the error the controller sees and acts on.\n\n" + markdown_table(rows, cols) + "\n")


def plot_paths(path, logs, speeds):
    from swarmgnc.io.figures import CONTROLLER_STYLE, new_figure, save, top_view

    fig, axes = new_figure(ncols=len(speeds))
    for ax, speed in zip(axes[0], speeds):
        ref = logs[("bs", speed)]
        top_view(ax, ref.p_ref[:, 0], ref.p_ref[:, 1], color="k", lw=1, ls="--", label="reference")
        for ctrl in CONTROLLERS:
            log = logs[(ctrl, speed)]
            top_view(ax, log.p[:, 0], log.p[:, 1], lw=1, **CONTROLLER_STYLE[ctrl])
        ax.set_title(f"{speed:g} m/s")
        ax.legend(fontsize=7, loc="upper right")
    return save(fig, path)


def run_cli(args) -> int:
    run(args.out, speeds=args.speeds, radius=args.radius, height=args.height, laps=args.laps,
        preset=args.preset, state_source=args.state_source, seed=args.seed, quiet=args.quiet)
    return 0

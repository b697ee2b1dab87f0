"""E2 — the paper's Table 3: ground robot PID vs backstepping (and Kanayama) on a square (MATH_SPEC §10.2).

Setup (the paper gives only the speeds; the rest is MATH_SPEC §10.2's implied setup): the
``indoor_diffdrive`` robot on a square of side 4 m with corners rounded to 0.5 m (lines and arcs, so
ω_d = v/r_c in the corners), centred at the origin, clockwise, starting at rest on the middle of the
west edge; the reference speed blends from 0 to v over 1 s and the robot runs ``laps`` laps. Realism:
motion capture (120 Hz, 1 mm / 0.2°, 10 ms latency) as the state source, wheel lag 0.05 s, and wheel
slip (3 % mean, 2 % Gauss–Markov noise). Metrics (MATH_SPEC §10): MSE_xy and MSE_vxy of the truth
against the time-synchronised reference, over the laps after the first; also the cross-track RMSE to the
closest path point.
"""

from __future__ import annotations

import time

import numpy as np

from swarmgnc.core.argtypes import nonnegative_int, positive_float, positive_float_list, positive_int
from swarmgnc.control.ugv_kanayama import MODE_KANAYAMA
from swarmgnc.core.errors import UserError
from swarmgnc.experiments.common import markdown_table, prepare_out_dir, tracking_metrics, write_metrics
from swarmgnc.guidance.ground_reference import GroundReference, SpeedProfile, reference_velocity, rounded_square
from swarmgnc.sim.ground_loop import GroundRobotSim
from swarmgnc.vehicles.ground_robot import indoor_diffdrive

NAME = "ugv-compare"
CONTROLLERS = ("bs", "kanayama", "pid")

# Table 3 of the paper (MATH_SPEC §10.2); no Kanayama column there
PAPER = {
    ("pid", 1.0): (0.0764, 0.1796), ("bs", 1.0): (0.0198, 0.0845),
    ("pid", 3.0): (0.2614, 0.7109), ("bs", 3.0): (0.1106, 0.3108),
    ("pid", 4.0): (0.4312, 1.2450), ("bs", 4.0): (0.1995, 0.6754),
}

RAMP_S = 1.0
SLIP_FRACTION = 0.03
SLIP_SIGMA = 0.02


def run_case(controller: str, speed: float, side: float = 4.0, corner_radius: float = 0.5, laps: int = 3,
             seed: int = 0, state_source: str = "mocap") -> tuple[dict, dict]:
    """One (controller, speed) run; returns (metrics row, log)."""
    path = rounded_square(side, corner_radius)
    robot = indoor_diffdrive(slip_fraction=SLIP_FRACTION, slip_sigma=SLIP_SIGMA)
    if speed > robot.v_max_mps:
        raise UserError(f"speeds: {speed} m/s is above the robot's v_max {robot.v_max_mps} m/s")
    ref = GroundReference(path, SpeedProfile(speed, ramp_s=RAMP_S))
    sim = GroundRobotSim(robot, controller, ref, state_source=state_source, seed=seed)
    lap_s = path.length / speed
    log = sim.run(RAMP_S + laps * lap_s)
    scored = log["t"] >= RAMP_S + lap_s  # the laps after the first
    refs = np.column_stack([log[k] for k in ("x_d", "y_d", "psi_d", "v_d", "omega_d")])[scored]
    pos = np.column_stack([log["x"], log["y"]])[scored]
    vel = np.column_stack([log["vx"], log["vy"]])[scored]
    met = tracking_metrics(pos, vel, refs[:, :2], reference_velocity(refs))
    cross = path.distance(pos)
    modes = log["mode"][scored]
    paper = PAPER.get((controller, float(speed)), (None, None))
    row = {
        "controller": controller,
        "speed_mps": float(speed),
        "mse_xy": met["mse_xy"],
        "mse_vxy": met["mse_vxy"],
        "rmse_xy": met["rmse_xy"],
        "rmse_vxy": met["rmse_vxy"],
        "paper_mse_xy": paper[0],
        "paper_mse_vxy": paper[1],
        "cross_track_rmse": float(np.sqrt(np.mean(cross**2))),
        "cross_track_max": float(np.max(cross)),
        "fallback_fraction": float(np.mean(modes == MODE_KANAYAMA)) if controller == "bs" else None,
        "n_samples": int(np.count_nonzero(scored)),
    }
    return row, log


def run(speeds=(1.0, 3.0, 4.0), side: float = 4.0, corner_radius: float = 0.5, laps: int = 3, seed: int = 0,
        out_dir=None) -> dict:
    """Run every controller at every speed; write summary.md, metrics.json and the top view if out_dir."""
    if laps < 2:
        raise UserError("laps: need at least 2 (the first lap is not scored)")
    out = prepare_out_dir(out_dir) if out_dir is not None else None  # a bad folder fails before the runs
    rows, logs = [], {}
    for speed in speeds:
        for controller in CONTROLLERS:
            row, log = run_case(controller, speed, side, corner_radius, laps, seed)
            rows.append(row)
            logs[(controller, speed)] = log
    checks = []
    for speed in speeds:
        by = {r["controller"]: r for r in rows if r["speed_mps"] == float(speed)}
        checks.append({"speed_mps": float(speed),
                       "bs_better_xy": by["bs"]["mse_xy"] < by["pid"]["mse_xy"],
                       "bs_better_vxy": by["bs"]["mse_vxy"] < by["pid"]["mse_vxy"]})
    payload = {
        "experiment": NAME,
        "setup": {"robot": "indoor_diffdrive", "side_m": side, "corner_radius_m": corner_radius, "laps": laps,
                  "scored": "laps after the first", "ramp_s": RAMP_S, "state_source": "mocap",
                  "slip_fraction": SLIP_FRACTION, "slip_sigma": SLIP_SIGMA, "seed": seed,
                  "physics_hz": 1000, "control_hz": 100},
        "rows": rows,
        "checks": checks,
        "reproduced": all(c["bs_better_xy"] and c["bs_better_vxy"] for c in checks),
    }
    if out is not None:
        write_metrics(out, payload)
        (out / "summary.md").write_text(summary_markdown(payload))
        plot_top_view(out / "top_view.png", logs, speeds, side, corner_radius)
    return payload


COLUMNS = [("controller", "controller", ""), ("speed_mps", "v (m/s)", ".0f"), ("mse_xy", "MSE_xy (m²)", ".4f"),
           ("paper_mse_xy", "paper", ".4f"), ("mse_vxy", "MSE_vxy (m²/s²)", ".4f"),
           ("paper_mse_vxy", "paper", ".4f"), ("cross_track_rmse", "cross-track RMSE (m)", ".4f")]


def summary_markdown(payload: dict) -> str:
    s = payload["setup"]
    lines = [
        "# ugv-compare — ground robot PID vs backstepping (paper Table 3)", "",
        f"Square {s['side_m']} m with {s['corner_radius_m']} m corners, {s['laps']} laps (first not scored), "
        f"mocap state, wheel slip {s['slip_fraction']:.0%} ± {s['slip_sigma']:.0%}, seed {s['seed']}.", "",
        markdown_table(payload["rows"], COLUMNS), "",
        "BS < PID in both metrics at every speed: " + ("yes" if payload["reproduced"] else "NO"), "",
        "The BS law is derived in swarmgnc's MATH_SPEC (§4.3), with the same structure as the paper's; "
        "the paper's robot, square size and PID tuning are not known, so magnitudes differ.", "",
    ]
    return "\n".join(lines)


def plot_top_view(path, logs, speeds, side, corner_radius) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    square = rounded_square(side, corner_radius)
    s = np.linspace(0.0, square.length, 800)
    px, py, _, _ = square.sample(s)
    fig, axes = plt.subplots(1, len(speeds), figsize=(4.2 * len(speeds), 4.4), squeeze=False)
    colours = {"bs": "tab:blue", "kanayama": "tab:green", "pid": "tab:red"}
    for ax, speed in zip(axes[0], speeds):
        ax.plot(py, px, color="k", lw=2.5, alpha=0.3, label="reference")
        for controller in CONTROLLERS:
            log = logs[(controller, speed)]
            ax.plot(log["y"], log["x"], color=colours[controller], lw=1.0, label=controller.upper())
        ax.set_aspect("equal")
        ax.set_title(f"{speed:g} m/s")
        ax.set_xlabel("East (m)")
        ax.set_ylabel("North (m)")
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(loc="center", fontsize=8)
    fig.suptitle("Ground robot on the rounded square (top view)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="out/ugv-compare", help="output folder (default: out/ugv-compare)")
    parser.add_argument("--speeds", type=positive_float_list, default=[1.0, 3.0, 4.0],
                        help="comma-separated reference speeds in m/s (default: 1,3,4)")
    parser.add_argument("--side", type=positive_float, default=4.0, help="square side in m (default: 4)")
    parser.add_argument("--corner-radius", type=positive_float, default=0.5,
                        help="corner radius in m (default: 0.5)")
    parser.add_argument("--laps", type=positive_int, default=3, help="laps, the first not scored (default: 3)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default: 0)")


def run_cli(args) -> int:
    t0 = time.perf_counter()
    payload = run(tuple(args.speeds), args.side, args.corner_radius, args.laps, args.seed, args.out)
    print(markdown_table(payload["rows"], COLUMNS))
    verdict = "yes" if payload["reproduced"] else "NO"
    print(f"BS < PID in MSE_xy and MSE_vxy at every speed: {verdict}")
    print(f"wrote {args.out}/summary.md, metrics.json, top_view.png ({time.perf_counter() - t0:.1f} s)")
    return 0

"""The fan experiment (MATH_SPEC §10.3, the paper's Fig. 9): a quadrotor flies a square through a fan jet.

The paper: a fan at (0, −1.5) m "directed toward the y axis"; largest deviation from the route PID 42.4 cm,
backstepping 5 cm. It gives neither the square, the speed, the height nor the fan's strength, so here (every
element an option): a C⁴-smoothed square of side 2.6 m centred at the origin (its western edge at
y = −1.3 m, 0.2 m downstream of the fan exit), a slow inspection pass at 0.5 m/s, 1.2 m height, and a large
drum fan blowing along +y (east) with the jet of MATH_SPEC §1.3 (exit diameter 1.0 m, half-width 0.5 m). The
fan's exit speed W0 is CALIBRATED by bisection so that the PID's largest deviation is 0.42 m; backstepping with
and without the disturbance estimator then flies through the same jet. Deviation = largest horizontal
distance to the closest point of the route over the scored lap.

The estimator gain k_d sets the estimator's natural frequency √(k_d/(m k1)) (linearising §3.5 with
ė2 ≈ −k1 k2 e2 + d̃/(m k1)). The default here, k_d = 20 N/(m·s), puts it at ≈ 2.8 rad/s, next to the
position loop, so that a disturbance met for a second or two is learnt while it acts; MATH_SPEC's default
k_d = 1 (0.6 rad/s) only learns slowly varying wind. The result depends on the jet's size and the speed
(a narrow jet crossed fast is an impulse no estimator can learn): see ``--fan-diameter`` and ``--speed``.
"""

from __future__ import annotations

import numpy as np

from swarmgnc.core.argtypes import positive_float, positive_int
from swarmgnc.experiments.common import add_quadrotor_options, markdown_table, prepare_out_dir, write_metrics

NAME = "fan"
PAPER_MAX_DEV = {"pid": 0.424, "bs": 0.05}
CONTROLLERS = ("pid", "bs_no_estimator", "bs")


def add_arguments(p):
    p.add_argument("--out", default="runs/fan", help="output folder (default: %(default)s)")
    p.add_argument("--side", type=positive_float, default=2.6, help="square side in m (default: %(default)s)")
    p.add_argument("--speed", type=positive_float, default=0.5, help="speed in m/s (default: %(default)s)")
    p.add_argument("--height", type=positive_float, default=1.2, help="flight height in m (default: %(default)s)")
    p.add_argument("--laps", type=positive_int, default=2, help="laps; the last one is scored (default: %(default)s)")
    p.add_argument("--target-deviation", type=positive_float, default=0.42,
                   help="PID deviation the fan strength is calibrated to, in m (default: %(default)s)")
    p.add_argument("--fan-speed", type=positive_float, default=None,
                   help="use this fan exit speed in m/s instead of calibrating")
    p.add_argument("--fan-diameter", type=positive_float, default=1.0,
                   help="fan exit diameter D0 in m; the jet half-width at the exit is half of it (default: %(default)s)")
    p.add_argument("--kd", type=positive_float, default=20.0,
                   help="backstepping disturbance-estimator gain k_d in N/(m·s) (default: %(default)s)")
    add_quadrotor_options(p)


class _Route:
    """Closest-point distances to a path, from a dense polyline of it."""

    def __init__(self, path, n=4000):
        from scipy.spatial import cKDTree

        g0, g1 = path.gamma_range
        gs = np.linspace(g0, g1, n, endpoint=False)
        self.points = np.array([path.jet(g)[0, :2] for g in gs])
        self.tree = cKDTree(self.points)

    def distance(self, xy):
        d, _ = self.tree.query(xy)
        return d


def fly(controller, fan_speed, side, speed, height, laps, preset, state_source, seed, fan_diameter=1.0, kd=20.0):
    from swarmgnc.control.backstepping import BacksteppingGains
    from swarmgnc.guidance.paths import SmoothSquare
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
    from swarmgnc.vehicles.wind import Fan, WindParams

    path = SmoothSquare(side=side, center=(0.0, 0.0), z=-height)
    wind = WindParams(fans=[Fan(position=(0.0, -1.5, -height), direction=(0.0, 1.0, 0.0), speed=fan_speed,
                                diameter=fan_diameter, width=0.5 * fan_diameter)])
    cfg = QuadSimConfig(preset=preset, controller="pid" if controller == "pid" else "bs",
                        bs_gains=BacksteppingGains(k_d=kd), bs_estimator=(controller == "bs"), path=path, speed=speed, speed_ramp_s=2.0,
                        state_source=state_source, wind=wind, seed=seed)
    lap = path.length
    duration = 2.0 + laps * lap / speed + 0.5
    log = QuadSim(cfg).run(duration)
    scored = (log.gamma - log.gamma[0] >= (laps - 1) * lap) & (log.gamma - log.gamma[0] <= laps * lap)
    return log, scored, path


def max_deviation(log, scored, route):
    return float(np.max(route.distance(log.p[scored, :2])))


def calibrate(target, side, speed, height, laps, preset, state_source, seed, quiet, fan_diameter):
    """Bisection on the fan exit speed so that the PID's largest deviation equals ``target``."""
    route = None
    lo, hi = 0.0, 4.0
    # grow the bracket until the PID deviates more than the target
    for _ in range(8):
        log, scored, path = fly("pid", hi, side, speed, height, laps, preset, state_source, seed, fan_diameter)
        route = route or _Route(path)
        if max_deviation(log, scored, route) > target:
            break
        lo, hi = hi, 2 * hi
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        log, scored, _ = fly("pid", mid, side, speed, height, laps, preset, state_source, seed, fan_diameter)
        dev = max_deviation(log, scored, route)
        if not quiet:
            print(f"  calibrating: fan {mid:6.3f} m/s → PID deviation {dev:.3f} m")
        if abs(dev - target) < 0.003:
            return mid
        if dev > target:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def run(out, side=2.6, speed=0.5, height=1.2, laps=2, target_deviation=0.42, fan_speed=None, fan_diameter=1.0,
        kd=20.0, preset="aero", state_source="mocap", seed=0, quiet=False):
    out_dir = prepare_out_dir(out)
    if fan_speed is None:
        fan_speed = calibrate(target_deviation, side, speed, height, laps, preset, state_source, seed, quiet,
                              fan_diameter)
    rows, logs = [], {}
    route = None
    for ctrl in CONTROLLERS:
        log, scored, path = fly(ctrl, fan_speed, side, speed, height, laps, preset, state_source, seed,
                                fan_diameter, kd)
        route = route or _Route(path)
        dev = max_deviation(log, scored, route)
        row = {"controller": ctrl, "speed_mps": speed, "fan_speed_mps": fan_speed, "max_deviation_m": dev,
               "rms_deviation_m": float(np.sqrt(np.mean(route.distance(log.p[scored, :2]) ** 2)))}
        if ctrl in PAPER_MAX_DEV:
            row["paper_max_deviation_m"] = PAPER_MAX_DEV[ctrl]
        rows.append(row)
        logs[ctrl] = (log, scored)
    payload = {"experiment": NAME, "setup": dict(side_m=side, speed_mps=speed, height_m=height, laps=laps,
                                                  fan_position=[0.0, -1.5], fan_direction=[0.0, 1.0],
                                                  fan_speed_mps=fan_speed, fan_diameter_m=fan_diameter,
                                                  kd=kd, preset=preset,
                                                  state_source=state_source, seed=seed), "rows": rows}
    write_metrics(out_dir, payload)
    cols = [("controller", "controller", ""), ("max_deviation_m", "max deviation (m)", ".3f"),
            ("paper_max_deviation_m", "paper (m)", ".3f"), ("rms_deviation_m", "RMS deviation (m)", ".3f")]
    summary = (f"# Fan disturbance (the paper's Fig. 9)\n\nSquare of side {side} m at {height} m, {speed} m/s, fan at "
               f"(0, −1.5) m blowing along +y, exit diameter {fan_diameter} m, exit speed {fan_speed:.3f} m/s "
               f"(calibrated so that the PID deviates {target_deviation} m). Backstepping estimator gain "
               f"k_d = {kd} N/(m·s). Deviation = horizontal distance to the closest point of the route over the "
               f"last lap.\n\n" + markdown_table(rows, cols) + "\n")
    (out_dir / "summary.md").write_text(summary)
    plot(out_dir / "fan.png", logs, route, side)
    if not quiet:
        print(summary)
        print(f"wrote {out_dir / 'metrics.json'}, {out_dir / 'summary.md'}, {out_dir / 'fan.png'}")
    return payload


def plot(path, logs, route, side):
    from matplotlib.patches import FancyArrow

    from swarmgnc.io.figures import CONTROLLER_STYLE, new_figure, save, top_view

    fig, axes = new_figure(ncols=2, size=(5.5, 5.0))
    ax = axes[0][0]
    top_view(ax, route.points[:, 0], route.points[:, 1], color="k", ls="--", lw=1, label="route")
    for ctrl, (log, scored) in logs.items():
        top_view(ax, log.p[scored, 0], log.p[scored, 1], lw=1.2, **CONTROLLER_STYLE[ctrl])
    ax.add_patch(FancyArrow(-1.5, 0.0, 0.6, 0.0, width=0.08, color="grey"))
    ax.annotate("fan", (-1.5, 0.0), textcoords="offset points", xytext=(-10, 8), fontsize=8)
    ax.set_title("Top view, scored lap")
    ax.legend(fontsize=7, loc="upper right")
    ax2 = axes[0][1]
    for ctrl, (log, scored) in logs.items():
        ax2.plot(log.t[scored], route.distance(log.p[scored, :2]), lw=1, **CONTROLLER_STYLE[ctrl])
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("distance to route (m)")
    ax2.grid(True, alpha=0.3)
    ax2.set_title("Deviation")
    return save(fig, path)


def run_cli(args) -> int:
    run(args.out, side=args.side, speed=args.speed, height=args.height, laps=args.laps,
        target_deviation=args.target_deviation, fan_speed=args.fan_speed, fan_diameter=args.fan_diameter,
        kd=args.kd, preset=args.preset,
        state_source=args.state_source, seed=args.seed, quiet=args.quiet)
    return 0

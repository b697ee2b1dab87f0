"""The paper's Table 2: quadrotor PID vs backstepping on a circle at 1, 3 and 4 m/s (MATH_SPEC §10.1), with the
geometric SE(3) controller (Lee, Leok & McClamroch, CDC 2010; control/geometric.py) as a third.

Setup (the paper gives only the speeds; the rest is MATH_SPEC §10.1's assumption, every element an option):
an Aero-class quadrotor on a circle of radius 1.5 m at 1.2 m height, indoor motion capture (120 Hz, 1 mm,
0.2°, 10 ms latency) with rotor and body drag; start in hover on the circle, ramp the speed over 2 s, fly
``laps`` laps and score every lap after the first against the time-synchronised reference p_d(γ(t)).
The PID flies with velocity and acceleration feed-forward (``pid``) and, as a second baseline, without the
acceleration feed-forward (``pid_no_aff``). The SE(3) controller (``se3``) flies with its default gains and the
preset's rotor drag fed forward, as the backstepping does; it has no integral action.

With ``seeds > 1`` every controller flies every speed with seeds ``seed … seed + seeds − 1`` and the
experiment reports the seed means and, per speed, the paired difference baseline − BS (same seed, so the
same sensor noise: the random streams are per robot and sensor, not per controller) with its 95 % paired-t
confidence interval and how often BS wins. With the ``estimated`` source the truth error splits exactly as

    MSE(truth − ref) = MSE(truth − est.) + MSE(est. − ref) + 2 ⟨(truth − est.)·(est. − ref)⟩,

the navigation error, the error in the navigation frame (what the controller acts on) and the cross term,
which is negative when a controller does not follow part of the estimate's wander (its low-pass).

The ``estimated`` source is an outdoor setup: it flies the same circle at ``OUTDOOR_HEIGHT_M`` (5 m) unless a
height is given. A drone started in the air seeds its height from the first GNSS fix (vertical error ~0.9 m,
over 1 m on some seeds), and 1.2 m over a real ground is then a crash, not a data point: the horizontal figures
do not depend on the height. Every run records ``crashed`` (1 if it hit the ground). A crashed run is not a
tracking result: its metrics are NaN, it is kept out of the seed means (``n_seeds`` counts the scored runs,
``n_crashed`` the others) and its seed out of the pairs at that speed, and the summary lists the crashes.
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.argtypes import positive_float, positive_float_list, positive_int
from swarmgnc.core.errors import UserError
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
CONTROLLERS = ("bs", "pid", "pid_no_aff", "se3")
BASELINES = ("pid", "pid_no_aff", "se3")  # compared with "bs", seed by seed
REQUIRED = ("bs", "pid")  # the paper's comparison: every run flies these two
METRICS = ("mse_xy", "mse_vxy", "mse_z", "mse_vz")
# the paired comparisons: (row key, frame, metric) — against the truth and in the navigation frame
COMPARED = (("mse_xy", "truth", "MSE_xy"), ("mse_vxy", "truth", "MSE_vxy"),
            ("nav_frame_mse_xy", "nav. frame", "MSE_xy"), ("nav_frame_mse_vxy", "nav. frame", "MSE_vxy"))
CONFIDENCE = 0.95
# a significant difference smaller than this fraction of the baseline's MSE is called small in the summary
SMALL_FRACTION = 0.05
INDOOR_HEIGHT_M = 1.2  # MATH_SPEC §10.1 (motion capture, truth)
OUTDOOR_HEIGHT_M = 5.0  # the estimated source: several times the navigation's vertical error above the ground


def controllers_flown(names) -> tuple:
    """``names`` (--controllers) checked and put in CONTROLLERS' order; a one-line error for an unknown name or
    a list without BS and PID."""
    names = [n.strip() for n in (names.split(",") if isinstance(names, str) else names)]
    unknown = [n for n in names if n not in CONTROLLERS]
    if unknown:
        raise UserError(f"--controllers: unknown {', '.join(map(repr, unknown))} "
                        f"(choose from {', '.join(CONTROLLERS)})")
    missing = [n for n in REQUIRED if n not in names]
    if missing:
        raise UserError(f"--controllers: needs {' and '.join(REQUIRED)} (every baseline is compared with BS, and "
                        f"the claims are BS against PID); missing {', '.join(missing)}")
    return tuple(c for c in CONTROLLERS if c in names)


def flight_height(height, state_source: str) -> float:
    """The height flown: ``height`` if given, else 1.2 m indoors (truth, mocap) and 5 m on GNSS (estimated)."""
    if height is not None:
        return float(height)
    return OUTDOOR_HEIGHT_M if state_source == "estimated" else INDOOR_HEIGHT_M


def add_arguments(p):
    p.add_argument("--out", default="runs/quad-compare", help="output folder (default: %(default)s)")
    p.add_argument("--speeds", type=positive_float_list, default=[1.0, 3.0, 4.0],
                   help="comma-separated speeds in m/s (default: 1,3,4)")
    p.add_argument("--radius", type=positive_float, default=1.5, help="circle radius in m (default: %(default)s)")
    p.add_argument("--height", type=positive_float, default=None,
                   help=f"flight height in m (default: {INDOOR_HEIGHT_M:g}; {OUTDOOR_HEIGHT_M:g} with "
                        f"--state-source estimated, whose height comes from GNSS)")
    p.add_argument("--controllers", default=",".join(CONTROLLERS),
                   help="comma-separated controllers flown, bs and pid always among them (default: %(default)s)")
    p.add_argument("--laps", type=positive_int, default=3,
                   help="laps flown; all but the first are scored (default: %(default)s, minimum 2)")
    add_quadrotor_options(p)
    p.add_argument("--seeds", type=positive_int, default=1,
                   help="fly seeds SEED..SEED+N-1 and report seed means, paired differences with their 95%% "
                        "confidence interval and win counts (default: %(default)s, one run per configuration)")
    p.add_argument("--jobs", type=positive_int, default=1,
                   help="worker processes for --seeds (results do not depend on it; default: %(default)s)")


def run_one(controller: str, speed: float, radius: float, height: float, laps: int, preset: str,
            state_source: str, seed: int):
    """Fly one configuration; returns (metrics dict, log)."""
    from swarmgnc.guidance.paths import Circle
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig

    path = Circle(center=(0.0, 0.0, -height), radius=radius)
    ramp = 2.0
    lap_len = 2 * math.pi * radius
    cfg = QuadSimConfig(
        preset=preset, controller="pid" if controller.startswith("pid") else controller,
        pid_acceleration_ff=(controller != "pid_no_aff"), path=path, speed=speed, speed_ramp_s=ramp,
        state_source=state_source, seed=seed)
    align = cfg.navigation_align_s if state_source == "estimated" else 0.0  # navigation aligns before the flight
    duration = align + ramp + laps * lap_len / speed + 0.5
    sim = QuadSim(cfg)
    log = sim.run(duration)
    if sim.crashed:
        return crashed_metrics(sim, log), log
    gamma = log.gamma
    scored = (gamma >= lap_len) & (gamma <= laps * lap_len)
    if scored.sum() < 10:
        raise UserError(f"--speeds: {speed:g} m/s on a {radius:g} m circle leaves {int(scored.sum())} scored samples "
                        f"(at least 10); lower the speed or raise --radius or --laps")
    m = tracking_metrics(log.p[scored], log.v[scored], log.p_ref[scored], log.v_ref[scored])
    m["max_error_xy_m"] = float(np.max(np.linalg.norm((log.p - log.p_ref)[scored, :2], axis=1)))
    m["saturated_fraction"] = float(np.mean(log.saturated[scored]))
    m["max_tilt_deg"] = float(np.degrees(np.max(log.tilt[scored])))
    m["finite"] = bool(np.all(np.isfinite(log.p)))
    m["crashed"] = 0.0
    m["crash_time_s"] = math.nan
    # how far the state the controller flew on was from the truth (0 for the truth source)
    m["nav_rmse_m"] = float(np.sqrt(np.mean(np.sum((log.p_est - log.p)[scored] ** 2, axis=1))))
    # the tracking error as the vehicle's own navigation sees it: what the controller can act on
    nav = tracking_metrics(log.p_est[scored], log.v_est[scored], log.p_ref[scored], log.v_ref[scored])
    m["nav_frame_mse_xy"] = nav["mse_xy"]
    m["nav_frame_mse_vxy"] = nav["mse_vxy"]
    # mse_xy = nav_error_mse_xy + nav_frame_mse_xy + cross_term_xy exactly (the module docstring)
    nav_error = (log.p - log.p_est)[scored, :2]
    nav_frame_error = (log.p_est - log.p_ref)[scored, :2]
    m["nav_error_mse_xy"] = float(np.mean(np.sum(nav_error ** 2, axis=1)))
    m["cross_term_xy"] = float(2.0 * np.mean(np.sum(nav_error * nav_frame_error, axis=1)))
    return m, log


# what a run reports; a crashed run has them all NaN but ``crashed`` and ``crash_time_s``
RUN_KEYS = ("mse_xy", "mse_vxy", "mse_z", "mse_vz", "rmse_xy", "rmse_vxy", "rmse_z", "rmse_vz", "max_error_xy_m",
            "saturated_fraction", "max_tilt_deg", "finite", "crashed", "crash_time_s", "nav_rmse_m",
            "nav_frame_mse_xy", "nav_frame_mse_vxy", "nav_error_mse_xy", "cross_term_xy")


def crashed_metrics(sim, log) -> dict:
    """The metrics of a run that hit the ground: not scored (NaN), with when it crashed."""
    m = {key: math.nan for key in RUN_KEYS}
    m["finite"] = bool(np.all(np.isfinite(log.p)))
    m["crashed"] = 1.0
    m["crash_time_s"] = float(sim.status()["crash_time"])
    return m


def is_crashed(run: dict) -> bool:
    return run.get("crashed", 0.0) > 0.0


def run_seed(seed: int, speeds, radius, height, laps, preset, state_source, keep_logs=False,
             controllers=CONTROLLERS):
    """Every controller at every speed with one seed: (rows, logs keyed by (controller, speed) or None).

    A module-level function so that a process pool can run it; a run depends only on its arguments."""
    rows, logs = [], {}
    for speed in speeds:
        for ctrl in controllers:
            m, log = run_one(ctrl, speed, radius, height, laps, preset, state_source, seed)
            rows.append({"controller": ctrl, "speed_mps": speed, "seed": seed, **m})
            if keep_logs:
                logs[(ctrl, speed)] = log
    return rows, (logs if keep_logs else None)


def paired_difference(x, y, confidence: float = CONFIDENCE) -> dict:
    """Statistics of the paired differences x − y (same seed in each pair): mean, its paired-t confidence
    interval, the two-sided p-value of "no difference", and ``n_positive`` (pairs with x > y)."""
    from scipy import stats

    d = np.asarray(x, dtype=float) - np.asarray(y, dtype=float)
    n = d.size
    mean = float(np.mean(d)) if n else math.nan
    out = dict(n=n, mean=mean, ci_low=math.nan, ci_high=math.nan, p_value=math.nan,
               n_positive=int(np.sum(d > 0)), n_negative=int(np.sum(d < 0)))
    if n >= 2:
        sem = float(np.std(d, ddof=1)) / math.sqrt(n)
        half = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1)) * sem
        out.update(ci_low=mean - half, ci_high=mean + half)
        out["p_value"] = float(2.0 * stats.t.sf(abs(mean) / sem, n - 1)) if sem > 0 else float(mean == 0.0)
    return out


def verdict(diff: dict) -> str:
    """'bs' when the CI of baseline − BS lies above 0, 'baseline' when below, 'tie' when it holds 0; 'n/a'
    without an interval (fewer than two pairs)."""
    if not math.isfinite(diff["ci_low"]):
        return "n/a"
    if diff["ci_low"] > 0:
        return "bs"
    if diff["ci_high"] < 0:
        return "baseline"
    return "tie"


def seed_means(runs: list[dict], speeds) -> list[dict]:
    """One row per (controller, speed) with the mean over seeds of every numeric metric."""
    rows = []
    for speed in speeds:
        for ctrl in CONTROLLERS:
            every = [r for r in runs if r["controller"] == ctrl and r["speed_mps"] == speed]
            if not every:  # a controller not flown
                continue
            mine = [r for r in every if not is_crashed(r)]  # a wreck is not a tracking result
            row = {"controller": ctrl, "speed_mps": speed, "n_seeds": len(mine), "n_crashed": len(every) - len(mine)}
            for key, val in every[0].items():
                if key in ("controller", "speed_mps", "seed", "crashed", "crash_time_s"):
                    continue
                if isinstance(val, bool):
                    row[key] = all(r[key] for r in mine)
                else:
                    row[key] = float(np.mean([r[key] for r in mine])) if mine else math.nan
            rows.append(row)
    return rows


def paired_comparisons(runs: list[dict], speeds) -> list[dict]:
    """Per speed, baseline and compared metric: baseline − BS over the seeds, paired by seed."""
    by_key = {(r["controller"], r["speed_mps"], r["seed"]): r for r in runs}
    all_seeds = sorted({r["seed"] for r in runs})
    out = []
    for speed in speeds:
        for base in BASELINES:
            if not any(r["controller"] == base for r in runs):  # a controller not flown
                continue
            # a pair needs both runs scored: a seed on which either crashed is left out at this speed
            seeds = [s for s in all_seeds if not is_crashed(by_key[("bs", speed, s)])
                     and not is_crashed(by_key[(base, speed, s)])]
            for key, frame, metric in COMPARED:
                bs_vals = [by_key[("bs", speed, s)][key] for s in seeds]
                base_vals = [by_key[(base, speed, s)][key] for s in seeds]
                diff = paired_difference(base_vals, bs_vals)
                base_mean = float(np.mean(base_vals)) if seeds else math.nan
                out.append(dict(speed_mps=speed, baseline=base, frame=frame, metric=metric, key=key,
                                bs_mean=float(np.mean(bs_vals)) if seeds else math.nan, baseline_mean=base_mean,
                                diff_mean=diff["mean"], ci_low=diff["ci_low"], ci_high=diff["ci_high"],
                                p_value=diff["p_value"], bs_wins=diff["n_positive"], n_seeds=diff["n"],
                                n_left_out=len(all_seeds) - len(seeds),
                                relative_diff=diff["mean"] / base_mean if seeds else math.nan,
                                verdict=verdict(diff)))
    return out


def _speeds_text(speeds) -> str:
    names = [f"{s:g}" for s in speeds]
    return (", ".join(names[:-1]) + " and " + names[-1] if len(names) > 1 else names[0]) + " m/s"


def claims(comparisons: list[dict], means: list[dict], state_source: str) -> list[str]:
    """What the seeds support, in sentences: BS vs PID against the truth and in the navigation frame per
    speed (significant when the 95 % CI of PID − BS excludes 0), and where the truth error comes from."""
    pick = {(c["speed_mps"], c["frame"], c["metric"]): c for c in comparisons if c["baseline"] == "pid"}
    mean = {(r["controller"], r["speed_mps"]): r for r in means}
    speeds = sorted({c["speed_mps"] for c in comparisons})
    ns = sorted({pick[(s, "truth", "MSE_xy")]["n_seeds"] for s in speeds})
    n_text = f"{ns[0]}" if len(ns) == 1 else f"{ns[0]}–{ns[-1]}"  # crashed seeds are left out of the pairs
    out = []
    for frame in ("truth", "nav. frame"):
        groups = {"bs": [], "baseline": [], "tie": [], "n/a": []}
        for s in speeds:
            groups[pick[(s, frame, "MSE_xy")]["verdict"]].append(s)
        where = "against the truth" if frame == "truth" else "in the navigation frame (estimate vs reference)"
        parts = []
        if groups["bs"]:
            small = [s for s in groups["bs"] if pick[(s, frame, "MSE_xy")]["relative_diff"] < SMALL_FRACTION]
            note = "".join(f", at {s:g} m/s by only {100 * pick[(s, frame, 'MSE_xy')]['relative_diff']:.1f} % of "
                           f"PID's MSE" for s in small)
            parts.append(f"BS ahead at {_speeds_text(groups['bs'])} (CI excludes 0{note})")
        if groups["baseline"]:
            parts.append(f"PID ahead at {_speeds_text(groups['baseline'])} (CI excludes 0)")
        if groups["tie"]:
            parts.append(f"no significant difference at {_speeds_text(groups['tie'])}")
        if groups["n/a"]:
            parts.append(f"too few scored pairs at {_speeds_text(groups['n/a'])}")
        out.append(f"MSE_xy {where}, {n_text} seeds: " + "; ".join(parts) + ".")
    for s in speeds:
        c = pick[(s, "truth", "MSE_xy")]
        b, p = mean[("bs", s)], mean[("pid", s)]
        n = c["n_seeds"]
        if c["verdict"] == "n/a":
            out.append(f"{s:g} m/s vs truth: {n} scored pair(s), no interval.")
            continue
        size = "small, " if c["verdict"] != "tie" and abs(c["relative_diff"]) < SMALL_FRACTION else ""
        text = (f"{s:g} m/s vs truth: PID − BS = {c['diff_mean']:+.4f} m² [{c['ci_low']:+.4f}, {c['ci_high']:+.4f}] "
                f"({size}{100 * c['relative_diff']:+.1f} % of PID's {c['baseline_mean']:.4f} m²), BS better in "
                f"{c['bs_wins']}/{n} seeds.")
        if state_source == "estimated" and b["nav_frame_mse_xy"] > 0 and p["nav_frame_mse_xy"] > 0:
            nav_gap = p["nav_frame_mse_xy"] - b["nav_frame_mse_xy"]
            cross_gap = p["cross_term_xy"] - b["cross_term_xy"]
            text += (f" The navigation error, common to both ({b['nav_error_mse_xy']:.4f} m², "
                     f"{100 * b['nav_error_mse_xy'] / b['mse_xy']:.0f} % of BS's truth MSE), is "
                     f"{b['nav_error_mse_xy'] / b['nav_frame_mse_xy']:.0f}× BS's and "
                     f"{p['nav_error_mse_xy'] / p['nav_frame_mse_xy']:.1f}× PID's own tracking error (nav. frame "
                     f"{b['nav_frame_mse_xy']:.4f} vs {p['nav_frame_mse_xy']:.4f} m²); cross terms BS "
                     f"{b['cross_term_xy']:+.4f}, PID {p['cross_term_xy']:+.4f} m²")
            if nav_gap > 0 and cross_gap < 0:
                text += (f": PID's more negative cross term (it follows less of the estimate's wander) gives back "
                         f"{100 * -cross_gap / nav_gap:.0f} % of its larger nav-frame error.")
            else:
                text += "."
        out.append(text)
    return out


def run(out, speeds=(1.0, 3.0, 4.0), radius=1.5, height=None, laps=3, preset="aero", state_source="mocap",
        seed=0, quiet=False, seeds=1, jobs=1, controllers=CONTROLLERS):
    height = flight_height(height, state_source)
    controllers = controllers_flown(controllers)
    if laps < 2:
        raise UserError("--laps: needs at least 2 (the first lap is not scored)")
    if seeds > 1:
        return run_seeds(out, speeds, radius, height, laps, preset, state_source, seed, seeds, jobs, quiet,
                         controllers)
    out_dir = prepare_out_dir(out)
    rows, logs = [], {}
    for speed in speeds:
        for ctrl in controllers:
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


def _pool_init():
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle


def run_seeds(out, speeds, radius, height, laps, preset, state_source, first_seed, n_seeds, jobs, quiet,
              controllers=CONTROLLERS):
    """``run`` over seeds first_seed … first_seed + n_seeds − 1: seed means, paired comparisons, claims."""
    from functools import partial

    out_dir = prepare_out_dir(out)
    seed_list = list(range(first_seed, first_seed + n_seeds))
    task = partial(run_seed, speeds=list(speeds), radius=radius, height=height, laps=laps, preset=preset,
                   state_source=state_source, controllers=controllers)
    # the first seed here, with its logs for the path figure; the others in order (pool.map keeps it)
    runs, logs = task(seed_list[0], keep_logs=True)
    rest = seed_list[1:]
    if jobs > 1 and len(rest) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn: fresh interpreters, never a fork of a process holding compiled kernels
        with ProcessPoolExecutor(max_workers=min(jobs, len(rest)), mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_pool_init) as pool:
            results = list(pool.map(task, rest))
    else:
        results = [task(s) for s in rest]
    for seed_rows, _ in results:
        runs.extend(seed_rows)
    if not quiet:
        print(f"  flew {len(runs)} runs ({n_seeds} seeds × {len(speeds)} speeds × {len(controllers)} controllers)")
        if crash_line(runs):
            print("  " + crash_line(runs))

    rows = seed_means(runs, speeds)
    for row in rows:
        for key, val in PAPER.get((row["controller"], row["speed_mps"]), {}).items():
            row["paper_" + key] = val
    comparisons = paired_comparisons(runs, speeds)
    sentences = claims(comparisons, rows, state_source)
    payload = {"experiment": NAME,
               "setup": dict(radius_m=radius, height_m=height, laps=laps, preset=preset, state_source=state_source,
                             seeds=seed_list, confidence=CONFIDENCE),
               "rows": rows, "comparisons": comparisons, "claims": sentences, "runs": runs,
               "crashed_runs": [dict(controller=r["controller"], speed_mps=r["speed_mps"], seed=r["seed"],
                                     crash_time_s=r["crash_time_s"]) for r in runs if is_crashed(r)]}
    write_metrics(out_dir, payload)
    summary = seeds_summary_markdown(rows, comparisons, sentences, radius, height, laps, preset, state_source,
                                     seed_list, runs=runs)
    (out_dir / "summary.md").write_text(summary)
    plot_paths(out_dir / "paths.png", logs, speeds)
    plot_paired(out_dir / "paired.png", runs, comparisons, speeds)
    if not quiet:
        print()
        print(summary)
        print(f"wrote {out_dir / 'metrics.json'}, {out_dir / 'summary.md'}, {out_dir / 'paths.png'}, "
              f"{out_dir / 'paired.png'}")
    return payload


def _table_columns(extra=()):
    cols = [("controller", "controller", ""), ("speed_mps", "speed (m/s)", ".1f")]
    for key in METRICS:
        cols += [(key, "MSE_" + key[4:], ".4f"), ("paper_" + key, "paper", ".4f")]
    cols += [("rmse_xy", "RMSE_xy (m)", ".3f"), ("nav_rmse_m", "nav. error (m)", ".3f"),
             ("nav_frame_mse_xy", "MSE_xy nav. frame", ".4f"), ("nav_frame_mse_vxy", "MSE_vxy nav. frame", ".4f"),
             *extra, ("saturated_fraction", "saturated", ".3f"), ("max_tilt_deg", "max tilt (°)", ".1f")]
    return cols


def _setup_text(radius, height, laps, preset, state_source) -> str:
    return (f"Circle radius {radius} m at {height} m height, {laps} laps (all but the first scored), preset "
            f"`{preset}`, state source `{state_source}`. MSE in m² and m²/s² against the time-synchronised "
            f"reference (MATH_SPEC §10). `pid` uses velocity and acceleration feed-forward, `pid_no_aff` only "
            f"velocity feed-forward, `se3` is the geometric controller of Lee et al. (CDC 2010). 'saturated' is "
            f"the fraction of scored samples with any rotor-allocation saturation flag raised; 'nav. error' the RMS "
            f"distance between the position the controller flew on and the truth (with `estimated`, GNSS's slowly "
            f"varying error — including its vertical offset at the first fix — is part of every MSE against the "
            f"truth, for every controller alike); 'nav. frame' the MSE of the onboard estimate against the "
            f"reference, the error the controller sees and acts on.")


def crash_line(runs) -> str:
    """One line: how many runs crashed, which (controller, speed, seed, when), and that they are not scored;
    '' if none did."""
    crashed = [r for r in runs if is_crashed(r)]
    if not crashed:
        return ""
    which = ", ".join(f"{r['controller']} {r['speed_mps']:g} m/s" + (f" seed {r['seed']}" if "seed" in r else "")
                      + (f" at {r['crash_time_s']:.1f} s" if math.isfinite(r.get("crash_time_s", math.nan)) else "")
                      for r in crashed)
    seeds = sorted({r["seed"] for r in crashed if "seed" in r})
    seed_text = f" on seed{'s' if len(seeds) > 1 else ''} {', '.join(str(s) for s in seeds)}" if seeds else ""
    return (f"{len(crashed)} of {len(runs)} runs crashed into the ground{seed_text} ({which}); they are not "
            f"scored: kept out of the means, and their seeds out of the pairs at that speed.")


def _crash_text(runs) -> str:
    line = crash_line(runs)
    return f"**Crashes.** {line}\n\n" if line else ""


def summary_markdown(rows, radius, height, laps, preset, state_source) -> str:
    return (f"# Quadrotor PID, backstepping and SE(3) on a circle (the paper's Table 2)\n\n"
            + _crash_text(rows)
            + _setup_text(radius, height, laps, preset, state_source) + "\n\n"
            + markdown_table(rows, _table_columns()) + "\n")


def seeds_summary_markdown(rows, comparisons, sentences, radius, height, laps, preset, state_source,
                           seed_list, runs=()) -> str:
    extra = (("nav_error_mse_xy", "MSE_xy nav. error", ".4f"), ("cross_term_xy", "cross term", "+.4f"),
             ("n_seeds", "scored seeds", "d"), ("n_crashed", "crashed", "d"))
    comp_cols = [("speed_mps", "speed (m/s)", ".1f"), ("baseline", "baseline", ""), ("frame", "frame", ""),
                 ("metric", "metric", ""), ("bs_mean", "BS", ".4f"), ("baseline_mean", "baseline", ".4f"),
                 ("diff_mean", "baseline − BS", "+.4f"), ("ci_low", "95 % CI low", "+.4f"),
                 ("ci_high", "95 % CI high", "+.4f"), ("bs_wins", "BS wins", "d"), ("n_seeds", "of", "d"),
                 ("verdict", "verdict", "")]
    return (f"# Quadrotor PID, backstepping and SE(3) on a circle (the paper's Table 2), {len(seed_list)} seeds\n\n"
            + _crash_text(runs)
            + _setup_text(radius, height, laps, preset, state_source)
            + f" Seeds {seed_list[0]}–{seed_list[-1]}; every number below is a mean over them. 'MSE_xy nav. error' "
              f"is the estimate's own error against the truth and 'cross term' 2⟨(truth − estimate)·(estimate − "
              f"reference)⟩, so MSE_xy = nav. error + nav. frame + cross term.\n\n"
            + markdown_table(rows, _table_columns(extra)) + "\n\n"
            + "## Paired by seed: baseline − BS\n\n"
              "Same seed, same sensor noise for every controller. The CI is the paired-t 95 % interval of the mean "
              "difference; verdict `bs` when it lies above 0, `baseline` when below, `tie` when it holds 0.\n\n"
            + markdown_table(comparisons, comp_cols) + "\n\n"
            + "## What the seeds support\n\n" + "".join(f"- {s}\n" for s in sentences))


def plot_paths(path, logs, speeds):
    from swarmgnc.io.figures import CONTROLLER_STYLE, new_figure, save, top_view

    fig, axes = new_figure(ncols=len(speeds))
    for ax, speed in zip(axes[0], speeds):
        ref = logs[("bs", speed)]
        top_view(ax, ref.p_ref[:, 0], ref.p_ref[:, 1], color="k", lw=1, ls="--", label="reference")
        for ctrl in (c for c in CONTROLLERS if (c, speed) in logs):  # those flown
            log = logs[(ctrl, speed)]
            top_view(ax, log.p[:, 0], log.p[:, 1], lw=1, **CONTROLLER_STYLE[ctrl])
        ax.set_title(f"{speed:g} m/s")
        ax.legend(fontsize=7, loc="upper right")
    return save(fig, path)


def plot_paired(path, runs, comparisons, speeds):
    """Per speed: PID − BS of MSE_xy for every seed (dots) and its mean with the 95 % CI, vs truth and in the
    navigation frame."""
    from swarmgnc.io.figures import new_figure, save

    by_key = {(r["controller"], r["speed_mps"], r["seed"]): r for r in runs}
    seeds = sorted({r["seed"] for r in runs})
    pick = {(c["speed_mps"], c["key"]): c for c in comparisons if c["baseline"] == "pid"}
    fig, axes = new_figure(ncols=len(speeds), size=(3.6, 4.0))
    for ax, speed in zip(axes[0], speeds):
        for x, key in ((0, "mse_xy"), (1, "nav_frame_mse_xy")):
            diffs = [by_key[("pid", speed, s)][key] - by_key[("bs", speed, s)][key] for s in seeds]
            ax.plot(np.full(len(diffs), x) + np.linspace(-0.15, 0.15, len(diffs)), diffs, ".", color="0.6", ms=4)
            c = pick[(speed, key)]
            if not math.isfinite(c["ci_low"]):
                continue
            bar = [[c["diff_mean"] - c["ci_low"]], [c["ci_high"] - c["diff_mean"]]]
            ax.errorbar([x + 0.3], [c["diff_mean"]], yerr=bar, fmt="o", color="k", capsize=4)
        ax.axhline(0.0, color="tab:red", lw=0.8)
        ax.set_xticks([0, 1], ["vs truth", "nav. frame"])
        ax.set_xlim(-0.5, 1.6)
        ax.set_ylabel("MSE_xy, PID − BS (m²)")
        ax.set_title(f"{speed:g} m/s ({len(seeds)} seeds; mean, 95 % CI)", fontsize=9)
    return save(fig, path)


def run_cli(args) -> int:
    run(args.out, speeds=args.speeds, radius=args.radius, height=args.height, laps=args.laps,
        preset=args.preset, state_source=args.state_source, seed=args.seed, quiet=args.quiet,
        seeds=args.seeds, jobs=args.jobs, controllers=args.controllers)
    return 0

"""The benchmark suite behind ``swarmgnc bench`` (issue #6): speed figures of the whole system.

Three benchmarks, each a function that returns a list of result rows:

* ``bench_vs_rotorpy``: the same flight in swarmgnc and in RotorPy, side by side in one process — a 1 m
  radius circle at 0.2 Hz for 10 s with the Hummingbird's parameters. Real-time factors, their ratio, and
  the tracking RMSE of each (3-D position error to its own reference, and distance to the circle).
* ``bench_scaling``: robot-steps per second and real-time factor of the mission engine against the number
  of robots (a mixed team of drones and ground robots up to 100; 1,000 drones in a sky grid flying crossing
  paths with mutual potential-field avoidance), with peak memory, collisions, the log-log slope of the cost
  from 100 to 1,000 robots and a figure. Each team runs in its own Python process, so that its peak memory
  is its own.
* ``bench_startup``: ``import swarmgnc`` time, and the wall time of ``swarmgnc run paper-indoor-gnc`` with a
  cold numba cache (a fresh ``NUMBA_CACHE_DIR``) and with a warm one.

Every timed figure is the median over repeated runs after a warm-up run. Wall time is what the figures use;
the process CPU time is reported beside it, because on a shared machine the wall time also counts the
time other processes held the core. A result row is ``{"name", "value", "unit", "n_robots", "setup"}``,
plus ``"peer", "peer_value", "ratio"`` for side-by-side figures, plus free extra keys.
"""

from __future__ import annotations

import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

BENCHMARKS = ("vs_rotorpy", "scaling", "startup")
# run only when named (``--only safety``): the safety battery is a mission battery, not a speed figure
EXTRA_BENCHMARKS = ("safety",)


# ================================================================================================ common
def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    """The facts a figure depends on: CPU, cores this process may use, load, versions."""
    import numba

    import swarmgnc

    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count()
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    try:
        with open("/proc/meminfo") as f:
            mem_gb = round(int(f.readline().split()[1]) / 2**20, 1)
    except (OSError, ValueError, IndexError):
        mem_gb = None
    return {
        "cpu": _cpu_model(),
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "load_average_1_5_15min": load,
        "memory_gb": mem_gb,
        "os": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "swarmgnc": swarmgnc.__version__,
        "numba_disable_jit": os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"),
    }


@dataclass
class Timing:
    """Wall and process-CPU seconds of each timed repeat (the warm-up is not in them)."""

    wall: list = field(default_factory=list)
    cpu: list = field(default_factory=list)
    outputs: list = field(default_factory=list)

    @property
    def median_wall(self) -> float:
        return statistics.median(self.wall)

    @property
    def median_cpu(self) -> float:
        return statistics.median(self.cpu)


def time_repeats(make, run, repeats: int, warmup: int = 1) -> Timing:
    """Call ``run(make())`` ``warmup`` times untimed (compiles, loads caches), then ``repeats`` times timed.

    Only ``run`` is timed; ``make`` builds a fresh object for each repeat. ``run``'s return values are kept
    in ``outputs`` (one per timed repeat)."""
    if repeats < 1:
        raise ValueError("repeats must be >= 1")
    for _ in range(warmup):
        run(make())
    timing = Timing()
    for _ in range(repeats):
        obj = make()
        c0, t0 = time.process_time(), time.perf_counter()
        out = run(obj)
        timing.wall.append(time.perf_counter() - t0)
        timing.cpu.append(time.process_time() - c0)
        timing.outputs.append(out)
    return timing


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB). On Linux its own address space's high-water mark
    (VmHWM): ru_maxrss also counts the parent's resident size at the fork that started this process, so every
    team run from the bench process reported the bench's own ~540 MB."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1024.0 if sys.platform != "darwin" else peak / 2**20  # KiB on Linux, bytes on macOS


def result(name: str, value, unit: str, n_robots: int, setup: str, **extra) -> dict:
    """One result row of the JSON output."""
    row = {"name": name, "value": value, "unit": unit, "n_robots": int(n_robots), "setup": setup}
    row.update(extra)
    return row


def side_by_side(name: str, value, peer_value, unit: str, n_robots: int, setup: str, peer: str,
                 **extra) -> dict:
    """A result row compared with a peer; ``ratio`` = value / peer_value (None if either is missing)."""
    ratio = value / peer_value if (value is not None and peer_value) else None
    return result(name, value, unit, n_robots, setup, peer=peer, peer_value=peer_value, ratio=ratio, **extra)


def json_safe(value):
    """numpy scalars to Python, NaN/inf to None (JSON has neither)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def dumps(payload: dict) -> str:
    return json.dumps(json_safe(payload), indent=2)


def _fmt(value, unit: str = "") -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        if abs(value) >= 1000:
            text = f"{value:,.0f}"
        elif abs(value) >= 10:
            text = f"{value:.1f}"
        else:
            text = f"{value:.3g}"
    else:
        text = str(value)
    return f"{text} {unit}".rstrip()


def format_result(row: dict) -> str:
    """A result as text: the figure, the peer's and the ratio if any, then the setup."""
    line = f"{row['name']}: {_fmt(row['value'], row['unit'])}  (N = {row['n_robots']})"
    if "peer" in row:
        line += f"  | {row['peer']}: {_fmt(row['peer_value'], row['unit'])}"
        line += f"  | ratio {_fmt(row['ratio'])}"
    return line + f"\n    {row['setup']}"


def format_machine(machine: dict) -> str:
    return (f"machine: {machine['cpu']}, {machine['usable_cores']} usable of {machine['logical_cores']} cores, "
            f"load {machine['load_average_1_5_15min']}, {machine['memory_gb']} GB, Python {machine['python']}, "
            f"numba {machine['numba']}, swarmgnc {machine['swarmgnc']}")


def _python_env(**extra) -> dict:
    env = dict(os.environ)
    env.update({k: str(v) for k, v in extra.items()})
    return env


def _run_child(args: list[str], env: dict | None = None, cwd: str | None = None, timeout: float = 1800.0,
               ok_codes: tuple = (0,)):
    """Run a child process; return (wall s, child CPU s, stdout). Raises RuntimeError if its exit status is not
    one of ``ok_codes``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode not in ok_codes:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        raise RuntimeError(f"{' '.join(args[:4])} … failed ({proc.returncode}): " + " | ".join(tail))
    return wall, cpu, proc.stdout


# ============================================================================================ vs_rotorpy
CIRCLE_RADIUS_M = 1.0
CIRCLE_HZ = 0.2
FLIGHT_S = 10.0
ALTITUDE_M = 1.0


def rotorpy_version() -> str | None:
    """The installed RotorPy's version, or None if it cannot be imported."""
    try:
        import rotorpy  # noqa: F401
    except Exception:  # noqa: BLE001 - any import failure means "not available"
        return None
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rotorpy")
    except PackageNotFoundError:
        return "unknown version"


def _circle_errors(p, p_ref, up: float) -> tuple[float, float]:
    """(tracking RMSE to the time reference, RMSE of the distance to the circle), both in metres.

    ``up`` is +1 for z-up positions (RotorPy) and −1 for NED (swarmgnc): the circle lies at altitude
    ALTITUDE_M about the origin."""
    e = np.linalg.norm(p - p_ref, axis=1)
    rho = np.hypot(p[:, 0], p[:, 1])
    dz = up * p[:, 2] - ALTITUDE_M
    return float(np.sqrt(np.mean(e**2))), float(np.sqrt(np.mean((rho - CIRCLE_RADIUS_M) ** 2 + dz**2)))


def _make_rotorpy_env():
    """RotorPy's default Environment (100 Hz, its default IMU and mocap, no wind) with the Hummingbird,
    its SE3 controller and its circular trajectory, the vehicle starting on the reference (position and
    velocity of the trajectory at t = 0, rotors at hover): no start-up transient counts against it."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    traj = ThreeDCircularTraj(center=np.array([0.0, 0.0, ALTITUDE_M]),
                              radius=np.array([CIRCLE_RADIUS_M, CIRCLE_RADIUS_M, 0.0]),
                              freq=np.array([CIRCLE_HZ, CIRCLE_HZ, 0.0]))
    start = traj.update(0.0)
    hover = math.sqrt(quad_params["mass"] * 9.81 / (4.0 * quad_params["k_eta"]))
    x0 = {"x": np.array(start["x"], float), "v": np.array(start["x_dot"], float),
          "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3), "wind": np.zeros(3),
          "rotor_speeds": np.full(4, hover)}
    return Environment(vehicle=Multirotor(quad_params, initial_state=x0), controller=SE3Control(quad_params),
                       trajectory=traj, sim_rate=100)


def _fly_rotorpy(env, duration: float) -> dict:
    res = env.run(t_final=duration)  # its defaults: controller on the true state, IMU and mocap sampled
    rmse, path_rmse = _circle_errors(np.asarray(res["state"]["x"]), np.asarray(res["flat"]["x"]), up=1.0)
    return {"steps": len(res["time"]) - 1, "rmse": rmse, "path_rmse": path_rmse}


def _quad_config(source: str, seed: int = 0):
    from swarmgnc.guidance.paths import Circle
    from swarmgnc.sim.quad_loop import QuadSimConfig

    speed = 2.0 * math.pi * CIRCLE_RADIUS_M * CIRCLE_HZ
    return QuadSimConfig(preset="hummingbird", controller="bs", state_source=source, seed=seed,
                         path=Circle(center=(0.0, 0.0, -ALTITUDE_M), radius=CIRCLE_RADIUS_M), speed=speed)


def best_quad_source() -> tuple[str, str]:
    """The richest quadrotor state source this build has: ``estimated`` if QuadSim accepts it, else
    ``mocap``. Returns (source, a note for the setup text)."""
    from swarmgnc.core.errors import UserError
    from swarmgnc.sim.quad_loop import SOURCES, QuadSim

    if "estimated" in SOURCES:
        try:
            QuadSim(_quad_config("estimated"))
            return "estimated", "estimated state (IMU, magnetometer, GNSS, barometer, both complementary filters)"
        except UserError:
            pass
    return "mocap", ("mocap state source (mocap + accelerometer CF, noisy gyro): the 'estimated' source "
                     "(IMU, magnetometer, GNSS, barometer, both CFs) is not wired into QuadSim yet")


def _fly_swarmgnc(sim, duration: float) -> dict:
    log = sim.run(duration)
    rmse, path_rmse = _circle_errors(log.p, log.p_ref, up=-1.0)
    flown = float(np.sum(np.linalg.norm(np.diff(log.p, axis=0), axis=1)))
    return {"steps": sim.step, "rmse": rmse, "path_rmse": path_rmse, "distance_flown_m": flown}


def bench_vs_rotorpy(quick: bool = False, repeats: int | None = None, duration: float | None = None) -> list[dict]:
    """swarmgnc against RotorPy on the same circle.

    The speed figures use swarmgnc's full loop with its richest state source. RotorPy's default feeds its
    controller the true state, so the tracking RMSE is given for each swarmgnc source: ``truth`` is the
    like-for-like comparison; ``mocap`` and ``estimated`` (GNSS-grade navigation) show what the onboard
    estimate costs in accuracy. Rows: real-time factor (with the ratio), physics steps per second, and one
    tracking-RMSE row per source (with the distance-to-circle RMSE beside it)."""
    from swarmgnc.sim.quad_loop import QuadSim

    duration = duration or (2.0 if quick else FLIGHT_S)
    repeats = repeats or (1 if quick else 5)
    best, best_note = best_quad_source()
    sources = ["truth", "mocap"] + (["estimated"] if best == "estimated" else [])
    ours = {}
    for source in sources:  # ours is cheap: at least 3 repeats; every repeat is the same seed and flight
        ours[source] = time_repeats(lambda src=source: QuadSim(_quad_config(src)),
                                    lambda sim: _fly_swarmgnc(sim, duration), repeats=max(repeats, 3))
    full = ours[best]
    our_rtf = duration / full.median_wall
    our_steps = full.outputs[0]["steps"] / full.median_wall

    version = rotorpy_version()
    peer = f"RotorPy {version}" if version else "RotorPy (not installed here: pip install rotorpy)"
    peer_rtf = peer_steps = peer_cpu = None
    r = {"rmse": None, "path_rmse": None}
    if version:
        theirs = time_repeats(_make_rotorpy_env, lambda env: _fly_rotorpy(env, duration), repeats=repeats)
        r = theirs.outputs[0]
        peer_rtf = duration / theirs.median_wall
        peer_steps = r["steps"] / theirs.median_wall
        peer_cpu = theirs.median_cpu

    flight = (f"{CIRCLE_RADIUS_M:g} m radius circle at {CIRCLE_HZ:g} Hz ({2 * math.pi * CIRCLE_RADIUS_M * CIRCLE_HZ:.3f}"
              f" m/s), {duration:g} s flight, Hummingbird parameters, no wind; median of {len(full.wall)} (swarmgnc) "
              f"and {repeats} (RotorPy) runs after a warm-up, one process, one thread")
    ours_setup = (f"swarmgnc: QuadSim hummingbird preset, backstepping at 500 Hz (default gains), 1 kHz RK4 with "
                  f"rotor and body drag, {best_note}, log at 100 Hz; starts at rest on the circle, default 2 s "
                  f"speed ramp")
    peer_setup = ("RotorPy: default Environment at 100 Hz (its IMU and mocap sampled every step, controller on "
                  "the true state: its default), SE3Control, ThreeDCircularTraj, scipy RK45 per step; starts on "
                  "its reference (position and velocity), so no start-up transient counts against it")
    flown = {src: t.outputs[0]["distance_flown_m"] for src, t in ours.items()}
    if flown[best] < 0.5 * flown["truth"]:  # a speed figure is only worth something if the flight happened
        ours_setup = (f"WARNING: with the {best} source the drone flew {flown[best]:.2f} m against "
                      f"{flown['truth']:.2f} m on the true state; " + ours_setup)
    rows = [
        side_by_side("vs_rotorpy_real_time_factor", our_rtf, peer_rtf, "x real time", 1,
                     f"{flight}. {ours_setup}. {peer_setup}.", peer, state_source=best, distance_flown_m=flown,
                     wall_s=full.median_wall, peer_wall_s=(duration / peer_rtf if peer_rtf else None),
                     cpu_s=full.median_cpu, peer_cpu_s=peer_cpu,
                     real_time_factor_by_source={s: duration / t.median_wall for s, t in ours.items()}),
        side_by_side("quad_full_loop_physics_steps", our_steps, peer_steps, "physics steps/s", 1,
                     f"physics steps per second of the flight above (swarmgnc at 1 kHz, RotorPy at 100 Hz), one "
                     f"core. {ours_setup}.", peer, state_source=best),
    ]
    why = {"truth": "controller on the true state, like RotorPy's default: the like-for-like comparison",
           "mocap": "controller on the mocap state source (1 mm, 0.2°, 120 Hz, 10 ms latency)",
           "estimated": "controller on the estimated state (GNSS-grade position: metre-level by design)"}
    for source in sources:
        o = ours[source].outputs[0]
        rows.append(side_by_side(
            f"vs_rotorpy_tracking_rmse_{source}", o["rmse"], r["rmse"], "m", 1,
            f"swarmgnc {why[source]}; 3-D position error to each simulator's own time reference over the whole "
            f"flight at 100 Hz (swarmgnc: p_d(γ(t)); RotorPy: its flat output, controller on the true state). "
            f"circle_rmse: distance to the circle itself (radial and height), independent of the timing. "
            f"{flight}.", peer, state_source=source, circle_rmse=o["path_rmse"], peer_circle_rmse=r["path_rmse"]))
    return rows


# ============================================================================================== scaling
SCALING_N = (1, 10, 100, 1000)
SCALING_N_QUICK = (1, 4, 10, 40)
MIXED_UP_TO = 100  # teams up to this size are half drones, half ground robots; larger ones the sky grid
NLOGN_SLOPE_100_1000 = 1.0 + math.log10(math.log(1000) / math.log(100))  # log-log slope of N log N there


def mixed_team_scenario(n: int, duration: float) -> dict:
    """``n`` robots, half quadrotors and half ground robots (a single robot is a quadrotor), each looping a
    3 m square in its own 6 m cell of a grid; drones 2 m up. Guidance (potential fields) runs over all."""
    n_drones = max(1, n // 2) if n > 0 else 0
    cols = max(1, math.ceil(math.sqrt(n)))
    robots, tasks = [], []
    for k in range(n):
        north, east = 6.0 * (k // cols), 6.0 * (k % cols)
        drone = k < n_drones
        rid = f"{'d' if drone else 'g'}{k}"
        z = -2.0 if drone else 0.0
        square = [[north + 3.0, east, z], [north + 3.0, east + 3.0, z], [north, east + 3.0, z], [north, east, z]]
        if drone:
            robots.append({"id": rid, "kind": "quadrotor", "preset": "aero", "initial": {"position": [north, east, z]},
                           "controller": "bs", "state_source": "mocap"})
            tasks.append({"type": "waypoints", "robot": rid, "speed": 1.0, "loop": True, "laps": 100,
                          "waypoints": square})
        else:
            robots.append({"id": rid, "kind": "ground", "preset": "indoor_diffdrive",
                           "initial": {"position": [north, east, 0.0]}, "controller": "bs", "state_source": "mocap"})
            tasks.append({"type": "waypoints", "robot": rid, "speed": 0.4, "loop": True, "laps": 100,
                          "corner_radius_m": 0.5, "waypoints": square})
    return {"name": f"bench-mixed-{n}", "seed": 0, "robots": robots, "tasks": tasks,
            "run": {"duration_s": duration, "physics_hz": 1000, "guidance_hz": 50, "log_hz": 10,
                    "stop_when_done": False}}


SKY_SPACING_M = 5.0
SKY_TRAVEL_M = 10.0
SKY_SPEED = 2.0
# Repulsion sized for 2 m/s outdoors: MATH_SPEC §6's indoor defaults (η = 0.2 m³/s², ρ0 = 1 m) start
# avoiding too late at this speed (in the 100-drone grid: 6 contacts); η = 1, ρ0 = 2.5 m give none.
SKY_GUIDANCE = {"eta": 1.0, "rho_0": 2.5}


def sky_grid_scenario(n: int, duration: float) -> dict:
    """``n`` quadrotors on a square grid 10 m up (5 m apart): the even rows fly 10 m north, the odd rows
    10 m east, at 2 m/s. A north-flier in row i and the east-flier one row north and one column west of it
    head for the same crossing point, which both reach at the same moment (after one spacing of travel):
    every drone meets crossing traffic at right angles, all at once, which mutual potential-field
    avoidance has to resolve."""
    cols = max(1, math.ceil(math.sqrt(n)))
    robots, tasks = [], []
    for k in range(n):
        i, j = k // cols, k % cols
        north, east, z = SKY_SPACING_M * i, SKY_SPACING_M * j, -10.0
        rid = f"d{k}"
        goal = [north + SKY_TRAVEL_M, east, z] if i % 2 == 0 else [north, east + SKY_TRAVEL_M, z]
        robots.append({"id": rid, "kind": "quadrotor", "preset": "aero", "initial": {"position": [north, east, z]},
                       "controller": "bs", "state_source": "mocap", "guidance": dict(SKY_GUIDANCE)})
        tasks.append({"type": "goto", "robot": rid, "position": goal, "speed": SKY_SPEED})
    return {"name": f"bench-sky-grid-{n}", "seed": 0, "robots": robots, "tasks": tasks,
            "run": {"duration_s": duration, "physics_hz": 1000, "guidance_hz": 50, "log_hz": 10,
                    "stop_when_done": False}}


def team_scenario(n: int, duration: float, team: str | None = None) -> dict:
    """The benchmark team of ``n`` robots: ``team`` "mixed" or "sky_grid" (default: mixed up to 100 robots)."""
    team = team or ("mixed" if n <= MIXED_UP_TO else "sky_grid")
    return mixed_team_scenario(n, duration) if team == "mixed" else sky_grid_scenario(n, duration)


def run_team(n: int, duration: float, repeats: int, threads: int = 1, team: str | None = None) -> dict:
    """Time the mission engine on the team of ``n`` robots (in this process; ``threads`` for the fleets' fast
    loops): warm-up on a 2-robot mixed team and an 18-drone sky grid, then ``repeats`` full runs. The engine
    is built outside the timed part."""
    from swarmgnc.mission.schema import parse_scenario
    from swarmgnc.sim.engine import ALL_PAIRS_UP_TO, MissionEngine

    t0 = time.perf_counter()
    # both kinds, and a team large enough for the spatial neighbour search: its kernel compiles on first use,
    # and on a cold cache that took ~5 s inside the timed run of the first team past ALL_PAIRS_UP_TO
    for warm in (mixed_team_scenario(2, 0.2), sky_grid_scenario(ALL_PAIRS_UP_TO + 2, 0.2)):
        MissionEngine(parse_scenario(warm), threads=threads).run()
    warm_s = time.perf_counter() - t0
    data = team_scenario(n, duration, team)
    builds = []

    def make():
        b0 = time.perf_counter()
        engine = MissionEngine(parse_scenario(data), threads=threads)
        builds.append(time.perf_counter() - b0)
        return engine

    def run(engine):
        engine.run()
        return {"sim_s": engine.end_t, "collisions": engine.collisions,
                "obstacle_collisions": engine.obstacle_collisions,
                "min_clearance_m": float(np.min(engine.min_clear_robot)) if n > 1 else None}

    timing = time_repeats(make, run, repeats=repeats, warmup=0)
    out = timing.outputs[0]
    physics_hz = data["run"]["physics_hz"]
    wall = timing.median_wall
    return {"n": n, "threads": threads, "team": "mixed" if data["name"].startswith("bench-mixed") else "sky_grid",
            "sim_s": out["sim_s"],
            "wall_s": wall, "cpu_s": timing.median_cpu, "walls": timing.wall, "build_s": statistics.median(builds),
            "warmup_s": warm_s, "real_time_factor": out["sim_s"] / wall,
            "robot_steps_per_s": n * out["sim_s"] * physics_hz / wall,
            "cost_per_sim_s": wall / out["sim_s"],
            "collisions": max(o["collisions"] for o in timing.outputs),
            "min_clearance_m": out["min_clearance_m"], "peak_rss_mb": peak_rss_mb(), "repeats": repeats}


def log_log_slope(n, cost) -> float:
    """Least-squares slope of log(cost) against log(n)."""
    return float(np.polyfit(np.log(np.asarray(n, float)), np.log(np.asarray(cost, float)), 1)[0])


def scaling_figure(cases: list[dict], path: Path, like: list[dict] | None = None) -> Path:
    """Log-log figure: robot-steps per second and real-time factor against N, and the cost per simulated
    second. ``like``: the teams the slope is taken over (the sky grid at N/10 and N, like for like); the N and
    N log N guides go through the first of them (else through the 100-robot point)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([c["n"] for c in cases], float)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    a1.loglog(n, [c["robot_steps_per_s"] for c in cases], "o-", label="robot-steps / s")
    a1.loglog(n, [c["real_time_factor"] for c in cases], "s-", label="real-time factor")
    a1.axhline(1.0, color="grey", lw=0.8, ls=":")
    a1.set_xlabel("robots N")
    a1.set_title("throughput (1 kHz physics)")
    a1.legend()
    a1.grid(True, which="both", alpha=0.3)
    cost = np.array([c["cost_per_sim_s"] for c in cases])
    a2.loglog(n, cost, "o-", label="wall s per simulated s")
    if like:
        n_ref = np.array([c["n"] for c in like], float)
        c_ref = np.array([c["cost_per_sim_s"] for c in like])
        team = like[-1]["team"].replace("_", " ")
        a2.loglog(n_ref, c_ref, "D-", color="tab:green", label=f"{team} teams (the slope's)")
    else:
        ref = n >= min(100, n.max())
        n_ref, c_ref = n[ref], cost[ref]
    if len(n_ref) >= 1:
        grid = np.geomspace(n_ref[0], max(n.max(), n_ref.max()), 20)
        a2.loglog(grid, c_ref[0] * grid / n_ref[0], "--", color="grey", label="∝ N")
        a2.loglog(grid, c_ref[0] * grid * np.log(grid) / (n_ref[0] * math.log(n_ref[0]) if n_ref[0] > 1 else 1.0),
                  ":", color="tab:red", label="∝ N log N")
    a2.set_xlabel("robots N")
    a2.set_title("cost")
    a2.legend()
    a2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _scaling_plan(quick: bool):
    """(N, simulated seconds, repeats) per team."""
    if quick:
        return [(n, 1.0, 1) for n in SCALING_N_QUICK]
    # the 1,000-drone flight lasts until every crossing is over (10 m at 2 m/s, crossings after ~3 s)
    return [(1, 20.0, 3), (10, 20.0, 3), (100, 10.0, 3), (1000, 10.0, 3)]


def bench_scaling(quick: bool = False, out_dir: Path | None = None, plan=None) -> list[dict]:
    """Each team in its own child process (its own peak memory); one row per N, then the slope row."""
    plan = plan or _scaling_plan(quick)

    def time_team(n, duration, repeats, threads, team=None):
        # one core means one: numba's thread pool is limited to the threads asked for
        _, _, stdout = _run_child([sys.executable, "-m", "swarmgnc.experiments.benchmarks", "team", str(n),
                                   str(duration), str(repeats), str(threads)] + ([team] if team else []),
                                  env=_python_env(NUMBA_NUM_THREADS=threads))
        return json.loads(stdout.strip().splitlines()[-1])

    cases = [time_team(n, duration, repeats, 1) for n, duration, repeats in plan]
    cores = os.cpu_count() or 1
    parallel = [time_team(*plan[-1], cores)] if cores > 1 and not quick else []
    # the slope compares like with like: the sky grid at a tenth of the largest team too (the mixed teams are
    # half ground robots, whose steps cost a third of a drone's)
    largest = cases[-1]
    like = []
    if largest["team"] == "sky_grid" and largest["n"] >= 100:
        like = [time_team(largest["n"] // 10, *plan[-1][1:], 1, "sky_grid")]
    rows = []
    for c in cases + like + parallel:
        team = ("half BS quadrotors (aero, mocap source, 500 Hz control) and half BS diff-drive ground robots "
                "(mocap, 100 Hz control), each looping a 3 m square in its own cell" if c["team"] == "mixed" else
                f"quadrotors (aero, BS, mocap source) in a {SKY_SPACING_M:g} m sky grid flying crossing paths "
                f"({SKY_TRAVEL_M:g} m north or east by alternate rows at {SKY_SPEED:g} m/s, every drone meeting "
                f"crossing traffic at right angles; repulsion η = {SKY_GUIDANCE['eta']:g} m³/s², "
                f"ρ0 = {SKY_GUIDANCE['rho_0']:g} m)")
        threads = c.get("threads", 1)
        suffix = (f"_threads{threads}" if threads > 1 else "") + ("_sky_grid" if any(c is x for x in like) else "")
        rows.append(result(
            f"scaling_robot_steps_N{c['n']}" + suffix, c["robot_steps_per_s"],
            "robot-steps/s", c["n"],
            f"MissionEngine, {team}; potential-field guidance with mutual avoidance at 50 Hz, 1 kHz physics, "
            f"record at 10 Hz, {c['sim_s']:g} s simulated, median of {c['repeats']} after a warm-up, one process, "
            + (f"fast loops on {threads} threads " if threads > 1 else "one core ") +
            f"(engine build {c['build_s']:.2f} s not timed)",
            real_time_factor=c["real_time_factor"], wall_s=c["wall_s"], cpu_s=c["cpu_s"],
            peak_rss_mb=c["peak_rss_mb"], collisions=c["collisions"], min_clearance_m=c["min_clearance_m"],
            build_s=c["build_s"]))
    big = like + [largest] if like else [c for c in cases if c["n"] >= min(100, max(x["n"] for x in cases) / 10)]
    if len(big) >= 2:
        slope = log_log_slope([c["n"] for c in big], [c["cost_per_sim_s"] for c in big])
        slope_cpu = log_log_slope([c["n"] for c in big], [c["cpu_s"] / c["sim_s"] for c in big])
        rows.append(result("scaling_cost_slope", slope, "d log(cost) / d log(N)", big[-1]["n"],
                           f"least-squares slope of log(wall s per simulated s) against log(N) over N = "
                           f"{', '.join(str(c['n']) for c in big)} ({' and '.join(sorted({c['team'] for c in big}))} "
                           f"teams; 1 = linear; N log N from 100 to 1,000 is "
                           f"{NLOGN_SLOPE_100_1000:.2f}); slope_cpu: the same with process CPU time",
                           slope_cpu=slope_cpu, nlogn_slope=NLOGN_SLOPE_100_1000))
    largest = cases[-1]
    rows.append(result("scaling_collisions_largest", largest["collisions"], "collisions", largest["n"],
                       f"robot–robot contacts (centres closer than the sum of radii) in the N = {largest['n']} run; "
                       f"smallest clearance {_fmt(largest['min_clearance_m'], 'm')}"))
    if out_dir is not None:
        fig = scaling_figure(cases, Path(out_dir) / "scaling.png", like=like + [largest] if like else None)
        for row in rows:
            row["figure"] = str(fig)
    return rows


# ============================================================================================== startup
_IMPORT_SNIPPET = ("import time; t0 = time.perf_counter(); import {module}; "
                   "print(time.perf_counter() - t0)")


def _import_seconds(module: str, repeats: int, env=None) -> list[float]:
    out = []
    for _ in range(repeats):
        _, _, stdout = _run_child([sys.executable, "-c", _IMPORT_SNIPPET.format(module=module)], env=env)
        out.append(float(stdout.strip().splitlines()[-1]))
    return out


def _short_indoor_scenario(folder: Path, duration: float) -> Path:
    """paper-indoor-gnc with a shorter run, as a file (quick mode: start-up costs, not the mission)."""
    import yaml

    from swarmgnc.mission.schema import resolve

    data = yaml.safe_load(resolve("paper-indoor-gnc").read_text())
    data["run"]["duration_s"] = duration
    path = folder / "paper-indoor-gnc-short.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _cli_run(scenario: str, folder: Path, env: dict) -> tuple[float, float]:
    """Wall and CPU seconds of ``swarmgnc run SCENARIO --quiet`` in a child process (in an empty folder, so
    that no file there shadows a shipped scenario's name)."""
    out = folder / f"run-{time.monotonic_ns()}"
    # a shortened mission ends "not completed" (exit 4): only its time counts here
    wall, cpu, _ = _run_child([sys.executable, "-m", "swarmgnc.cli", "run", scenario, "--quiet", "--out", str(out)],
                              env=env, cwd=str(folder), ok_codes=(0, 4))
    return wall, cpu


def bench_startup(quick: bool = False) -> list[dict]:
    """Import times, then ``swarmgnc run paper-indoor-gnc --quiet`` with a warm and (full mode) a cold numba
    cache. Quick mode runs the scenario shortened to 5 s and skips the cold cache (a full compile)."""
    repeats = 3 if quick else 5
    rows = []
    imp = _import_seconds("swarmgnc", repeats)
    rows.append(result("startup_import_swarmgnc", statistics.median(imp), "s", 0,
                       f"`import swarmgnc` in a fresh interpreter, median of {repeats}", runs=imp))
    imp_all = _import_seconds("swarmgnc.sim.engine", repeats)
    rows.append(result("startup_import_engine", statistics.median(imp_all), "s", 0,
                       f"`import swarmgnc.sim.engine` (the whole stack with numba, kernels not yet loaded) in a "
                       f"fresh interpreter, median of {repeats}", runs=imp_all))
    with tempfile.TemporaryDirectory(prefix="swarmgnc-bench-") as tmp:
        folder = Path(tmp)
        scenario = str(_short_indoor_scenario(folder, 5.0)) if quick else "paper-indoor-gnc"
        what = "paper-indoor-gnc shortened to 5 s" if quick else "paper-indoor-gnc (75 s mission, 3 robots)"
        env = _python_env()
        _cli_run(scenario, folder, env)  # warm-up: fills the default cache if it is not yet
        warm = [_cli_run(scenario, folder, env) for _ in range(1 if quick else 3)]
        rows.append(result("startup_run_warm_cache", statistics.median(w for w, _ in warm), "s wall", 3,
                           f"`swarmgnc run {what} --quiet` in a child process with the numba cache warm: import, "
                           f"build, mission, metrics, figures, report and MCAP log; median of {len(warm)} "
                           f"(CPU {statistics.median(c for _, c in warm):.2f} s)",
                           cpu_s=statistics.median(c for _, c in warm), runs=[w for w, _ in warm]))
        if quick:
            rows.append(result("startup_run_cold_cache", None, "s wall", 3,
                               "skipped with --quick (a cold cache recompiles every kernel)"))
        else:
            cache = folder / "numba-cache"
            cache.mkdir()
            env_cold = _python_env(NUMBA_CACHE_DIR=cache)
            wall, cpu = _cli_run(scenario, folder, env_cold)
            rows.append(result("startup_run_cold_cache", wall, "s wall", 3,
                               f"`swarmgnc run {what} --quiet` with an empty NUMBA_CACHE_DIR (every kernel "
                               f"compiled), one run (CPU {cpu:.1f} s)", cpu_s=cpu))
    return rows


# ============================================================================================== runner
def bench_safety(quick: bool = False, out_dir: Path | None = None, runs: int | None = None, jobs: int = 1,
                 printer=print, seed0: int = 0, families=None) -> list[dict]:
    """The safety battery and its ORCA peer (``experiments.safety_battery``); tables to runs/bench-safety.
    ``seed0``: each family's first seed; ``families``: a subset of the families (default all)."""
    from swarmgnc.experiments import safety_battery as sb

    return sb.bench_safety(quick=quick, runs=runs, jobs=jobs, out_dir=out_dir, printer=printer, seed0=seed0,
                           families=sb.FAMILIES if families is None else tuple(families))[0]


RUNNERS = {"vs_rotorpy": bench_vs_rotorpy, "scaling": bench_scaling, "startup": bench_startup,
           "safety": bench_safety}


def run_benchmarks(names=None, quick: bool = False, out_dir: Path | None = None, on_result=None) -> dict:
    """Run the named benchmarks (default: all) and return ``{"machine": {...}, "results": [...]}``.

    ``on_result(row)`` is called as each result arrives (the CLI prints them as they come). A benchmark that
    fails gives one row with ``value`` None and the error in ``setup``; the others still run."""
    names = list(names or BENCHMARKS)
    machine = machine_info()
    rows = []
    for name in names:
        if name not in RUNNERS:
            raise ValueError(f"unknown benchmark {name!r} (known: {', '.join(BENCHMARKS + EXTRA_BENCHMARKS)})")
        try:
            new = RUNNERS[name](quick=quick, out_dir=out_dir) if name == "scaling" else RUNNERS[name](quick=quick)
        except Exception as exc:  # noqa: BLE001 - report, keep going with the other benchmarks
            new = [result(name, None, "", 0, f"failed: {type(exc).__name__}: {exc}")]
        for row in new:
            rows.append(row)
            if on_result is not None:
                on_result(row)
    return {"machine": machine, "results": rows}


def _team_main(argv: list[str]) -> int:
    n, duration, repeats = int(argv[0]), float(argv[1]), int(argv[2])
    threads = int(argv[3]) if len(argv) > 3 else 1
    team = argv[4] if len(argv) > 4 else None
    print(json.dumps(json_safe(run_team(n, duration, repeats, threads, team))))
    return 0


if __name__ == "__main__":  # child process of bench_scaling: python -m swarmgnc.experiments.benchmarks team N S R [THREADS [TEAM]]
    if len(sys.argv) >= 2 and sys.argv[1] == "team":
        raise SystemExit(_team_main(sys.argv[2:]))
    raise SystemExit("usage: python -m swarmgnc.experiments.benchmarks team N SECONDS REPEATS [THREADS [mixed|sky_grid]]")

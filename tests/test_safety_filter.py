"""The CBF-QP safety filter (guidance.safety_filter) in closed loop: double integrators whose acceleration
follows the command with a 0.1 s first-order lag, integrated at 500 Hz, the filter at 20 Hz."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.guidance.potential_field import Obstacles, PolygonObstacle
from swarmgnc.guidance.safety_filter import (GROUND_LANDING, GROUND_NONE, STATUS_FALLBACK, STATUS_KEPT,
                                             SafetyFilter, SafetyOutput, SafetyParams)

A_XY, A_UP, A_DN, V_XY, V_UP, V_DN = 4.0, 4.0, 4.0, 3.0, 2.0, 2.0
R = 0.25


def drones(n, params=None, radius=R, planar=None, dt=0.05):
    planar = [False] * n if planar is None else planar
    return SafetyFilter(params or SafetyParams(), [radius] * n, planar, A_XY, A_UP, A_DN, V_XY, V_UP, V_DN, dt)


def pd(p, v, goal, vmax=V_XY, amax=A_XY, planar=None):
    """The nominal command: a capped PD toward the goal (a velocity set-point toward it, capped)."""
    vd = 1.0 * (goal - p)
    s = np.linalg.norm(vd, axis=1, keepdims=True)
    vd = np.where(s > vmax, vd * vmax / np.maximum(s, 1e-12), vd)
    u = 2.0 * (vd - v)
    s = np.linalg.norm(u, axis=1, keepdims=True)
    u = np.where(s > amax, u * amax / np.maximum(s, 1e-12), u)
    if planar is not None:
        u[np.asarray(planar), 2] = 0.0
    return u


def simulate(sf, p0, T, unom, *, v0=None, obstacles=None, lag=0.1, hz=500, ghz=20, ground_mode=None,
             reach=None, reach_tol=0.2, on_step=None):
    """Closed loop. ``unom(p, v, t)`` gives the nominal command, ``obstacles`` an Obstacles or a function of t.
    Returns the smallest surface gap between robots, the time each reached ``reach`` and the statuses."""
    n = len(p0)
    p = np.array(p0, dtype=float)
    v = np.zeros_like(p) if v0 is None else np.array(v0, dtype=float)
    a = np.zeros_like(p)
    u = np.zeros_like(p)
    dt = 1.0 / hz
    every = hz // ghz
    iu = np.triu_indices(n, 1)
    rsum = (sf.radii[:, None] + sf.radii[None])[iu]
    min_gap = math.inf
    t_reach = np.full(n, np.nan)
    statuses = []
    for k in range(int(round(T * hz))):
        t = k * dt
        if k % every == 0:
            obs = obstacles(t) if callable(obstacles) else obstacles
            out = sf.filter(p, v, unom(p, v, t), obstacles=obs, ground_mode=ground_mode)
            assert np.all(np.isfinite(out.u))
            u = out.u
            statuses.append(out.status.copy())
        a += (u - a) * (dt / lag)
        v += a * dt
        p += v * dt
        if on_step is not None:
            on_step(t + dt, p, v)
        if n > 1:
            min_gap = min(min_gap, float(np.min(np.linalg.norm(p[:, None] - p[None], axis=2)[iu] - rsum)))
        if reach is not None:
            done = np.linalg.norm(reach - p, axis=1) < reach_tol
            t_reach[np.isnan(t_reach) & done] = t + dt
    return min_gap, t_reach, np.array(statuses), p, v


def antipodal(n, radius):
    ang = 2 * np.pi * np.arange(n) / n
    p0 = np.column_stack([radius * np.cos(ang), radius * np.sin(ang), np.full(n, -5.0)])
    goal = p0.copy()
    goal[:, :2] *= -1
    return p0, goal


# ---------------------------------------------------------------------------------------------------- pairs

def test_head_on_pair_never_touches_and_the_field_alone_would():
    p0 = np.array([[-6.0, 0.0, -5.0], [6.0, 0.0, -5.0]])
    goal = p0[::-1].copy()
    sf = drones(2, SafetyParams(right_hand_deg=0.0))
    gap, _, st, p, _ = simulate(sf, p0, 8.0, lambda p, v, t: pd(p, v, goal))
    assert gap >= 0.0                       # never closer than r_i + r_j
    assert gap < 0.3                        # ... and the filter did bring them close (it acted)
    assert np.any(st > STATUS_KEPT)
    # the nominal alone collides (exactly symmetric head-on)
    off = drones(2, SafetyParams(enabled=False))
    gap_off, *_ = simulate(off, p0, 8.0, lambda p, v, t: pd(p, v, goal))
    assert gap_off < -0.4


def test_the_right_hand_rule_lets_a_head_on_pair_pass():
    p0 = np.array([[-6.0, 0.0, -5.0], [6.0, 0.0, -5.0]])
    goal = p0[::-1].copy()
    gap, t_reach, st, _, _ = simulate(drones(2), p0, 20.0, lambda p, v, t: pd(p, v, goal), reach=goal)
    assert gap >= 0.0
    assert np.all(t_reach < 12.0)


@pytest.mark.parametrize("n, radius, t_max", [(8, 6.0, 15.0), (16, 6.0, 20.0), (32, 7.6, 30.0)])
def test_antipodal_swap(n, radius, t_max):
    p0, goal = antipodal(n, radius)
    sf = drones(n)
    gap, t_reach, st, _, _ = simulate(sf, p0, t_max, lambda p, v, t: pd(p, v, goal), reach=goal)
    assert np.all(np.isfinite(t_reach)), f"{np.sum(np.isnan(t_reach))} of {n} did not reach their goals"
    assert gap >= 0.0, f"contact: gap {gap:.3f} m"
    assert np.mean(st >= 2) < 0.05          # relaxations are rare


# ---------------------------------------------------------------------------------------------------- obstacles

def _box_clearance(p, box: PolygonObstacle):
    closest, inside = box.closest_points(p)
    d = np.linalg.norm(p - closest, axis=1)
    return np.where(inside, -d, d)


def test_fast_drone_toward_a_wall_stops_short():
    wall = PolygonObstacle.box((5.0, 0.0), (0.4, 8.0))          # a wall across the path, infinite height
    obs = Obstacles(polygons=(wall,))
    goal = np.array([[10.0, 0.0, -5.0]])
    sf = drones(1)
    clear = []
    gap, _, st, p, v = simulate(sf, [[-2.0, 0.0, -5.0]], 8.0, lambda p, v, t: pd(p, v, goal), v0=[[3.0, 0, 0]],
                                obstacles=obs, on_step=lambda t, p, v: clear.append(_box_clearance(p, wall)[0]))
    assert min(clear) >= R                                       # no contact
    assert min(clear) < R + 0.5                                  # it went close: the filter, not luck
    assert np.linalg.norm(v) < 0.2                               # held at the wall
    # without the filter it goes through
    clear_off = []
    simulate(drones(1, SafetyParams(enabled=False)), [[-2.0, 0.0, -5.0]], 8.0, lambda p, v, t: pd(p, v, goal),
             v0=[[3.0, 0, 0]], obstacles=obs, on_step=lambda t, p, v: clear_off.append(_box_clearance(p, wall)[0]))
    assert min(clear_off) < 0.0


def test_moving_cylinder_crossing_the_path():
    radius_o = 0.5

    def cyl(t):
        # a pillar sweeping across the drone's path at 2 m/s, timed to meet it
        return Obstacles.cylinders([[5.0, -5.8 + 2.0 * t]], [radius_o], velocities_xy=[[0.0, 2.0]])

    goal = np.array([[12.0, 0.0, -5.0]])
    clear = []

    def record(t, p, v):
        c = np.array([5.0, -5.8 + 2.0 * t])
        clear.append(np.linalg.norm(p[0, :2] - c) - radius_o - R)

    simulate(drones(1), [[-2.0, 0.0, -5.0]], 10.0, lambda p, v, t: pd(p, v, goal), obstacles=cyl, on_step=record)
    assert min(clear) >= 0.0
    clear.clear()
    simulate(drones(1, SafetyParams(enabled=False)), [[-2.0, 0.0, -5.0]], 10.0, lambda p, v, t: pd(p, v, goal),
             obstacles=cyl, on_step=record)
    assert min(clear) < 0.0                                      # the encounter is a collision unfiltered


def test_l_shaped_polygon_inner_corner():
    # an L open toward -x/-y; the drone aims into the inner corner and beyond
    ell = PolygonObstacle(np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [3.0, 4.0], [3.0, 1.0], [0.0, 1.0]]))
    obs = Obstacles(polygons=(ell,))
    goal = np.array([[4.5, 0.5, -5.0]])
    clear = []
    simulate(drones(1), [[0.5, 3.5, -5.0]], 10.0, lambda p, v, t: pd(p, v, goal + np.array([[2.0, 2.0, 0.0]])),
             obstacles=obs, on_step=lambda t, p, v: clear.append(_box_clearance(p, ell)[0]))
    assert min(clear) >= R
    assert min(clear) < R + 0.3


# ---------------------------------------------------------------------------------------------------- ground

def _heights(record):
    return np.array(record)


def test_drone_commanded_down_at_full_speed_stops_above_clearance():
    hs = []
    sf = drones(1)
    simulate(sf, [[0.0, 0.0, -6.0]], 8.0, lambda p, v, t: np.array([[0.0, 0.0, A_DN]]), v0=[[0.0, 0.0, V_DN]],
             on_step=lambda t, p, v: hs.append(-p[0, 2]))
    hs = np.array(hs)
    clearance = SafetyParams().ground_clearance_m
    assert hs.min() >= clearance - 0.02
    assert hs[-1] < clearance + 0.1                              # it came down to the clearance and held


def test_landing_mode_touches_down_slowly():
    speeds = []

    def record(t, p, v):
        if p[0, 2] >= 0.0 and not speeds:
            speeds.append(v[0, 2])

    sf = drones(1)
    simulate(sf, [[0.0, 0.0, -6.0]], 15.0, lambda p, v, t: np.array([[0.0, 0.0, A_DN]]), v0=[[0.0, 0.0, V_DN]],
             ground_mode=np.array([GROUND_LANDING], np.int8), on_step=record)
    assert speeds, "never touched down"
    assert 0.0 < speeds[0] < SafetyParams().touchdown_speed + 0.2


def test_no_ground_row_when_on_the_ground_mode():
    sf = drones(1)
    out = sf.filter(np.array([[0.0, 0.0, -0.1]]), np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]),
                    ground_mode=np.array([GROUND_NONE], np.int8))
    assert out.status[0] == STATUS_KEPT and out.u[0, 2] == 1.0
    out = sf.filter(np.array([[0.0, 0.0, -0.1]]), np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))
    assert out.u[0, 2] < 0.0                                     # below the clearance in flight: climb


# ---------------------------------------------------------------------------------------------------- properties

def test_u_nom_kept_when_nothing_is_near():
    sf = drones(3)
    p = np.array([[0.0, 0.0, -5.0], [40.0, 0.0, -5.0], [0.0, 40.0, -5.0]])
    v = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]])
    u = np.array([[1.0, 0.5, -0.5], [-1.0, 0.2, 0.3], [0.3, 0.3, 0.3]])
    out = sf.filter(p, v, u)
    assert np.array_equal(out.u, u)
    assert np.all(out.status == STATUS_KEPT)
    assert isinstance(out, SafetyOutput) and out.counts["modified"] == 0


def test_u_within_the_input_limits_and_finite_on_random_crowds():
    rng = np.random.default_rng(5)
    n = 60
    planar = rng.random(n) < 0.3
    sf = drones(n, planar=list(planar))
    wall = PolygonObstacle.box((0.0, 0.0), (1.0, 6.0))
    obs = Obstacles.cylinders([[3.0, 3.0]], [0.5], velocities_xy=[[1.0, 0.0]]) + Obstacles(polygons=(wall,))
    for trial in range(30):
        p = rng.uniform(-6, 6, (n, 3))
        p[:, 2] = np.where(planar, 0.0, rng.uniform(-4, -0.1, n))
        v = rng.normal(0, 2.0, (n, 3))
        v[planar, 2] = 0.0
        u = rng.normal(0, 6.0, (n, 3))
        if trial % 5 == 0:
            p[1] = p[0]                          # coincident robots
            v[1] = v[0]
        out = sf.filter(p, v, u, obstacles=obs, ground_mode=rng.integers(0, 3, n).astype(np.int8))
        assert np.all(np.isfinite(out.u)) and np.all(np.isfinite(out.slack))
        assert np.all(np.hypot(out.u[:, 0], out.u[:, 1]) <= A_XY + 1e-9)
        assert np.all(out.u[:, 2] <= A_DN + 1e-9) and np.all(out.u[:, 2] >= -A_UP - 1e-9)
        assert np.all(out.u[planar, 2] == 0.0)


def test_degenerate_input_gives_no_nan():
    sf = drones(3)
    p = np.zeros((3, 3))
    out = sf.filter(p, np.zeros((3, 3)), np.zeros((3, 3)))
    assert np.all(np.isfinite(out.u)) and np.all(np.isfinite(out.min_h))
    p = np.array([[0.0, 0.0, -2.0], [0.0, 0.0, -2.0], [np.nan, 0.0, -2.0]])
    u = np.array([[1.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]])
    out = sf.filter(p, np.zeros((3, 3)), u)
    assert np.all(np.isfinite(out.u))
    assert out.status[2] == STATUS_FALLBACK or np.array_equal(out.u[2], [0.0, 0.0, 0.0])


def test_unresponsive_robot_is_a_static_obstacle():
    p0 = np.array([[-5.0, 0.0, -5.0], [0.0, 0.0, -5.0]])
    goal = np.array([[5.0, 0.0, -5.0], [0.0, 0.0, -5.0]])
    sf = drones(2, SafetyParams(right_hand_deg=0.0))
    resp = np.array([True, False])
    p = p0.copy()
    v = np.array([[3.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    a = np.zeros((2, 3))
    dt = 1 / 500
    gaps = []
    for k in range(3000):
        if k % 25 == 0:
            un = pd(p, v, goal)
            un[1] = [0.0, 0.0, 0.0]
            out = sf.filter(p, v, un, responsive=resp)
            assert np.array_equal(out.u[1], un[1]) and out.status[1] == STATUS_KEPT
        a += (out.u - a) * (dt / 0.1)
        a[1] = 0.0
        v += a * dt
        p += v * dt
        gaps.append(np.linalg.norm(p[0] - p[1]) - 2 * R)
    assert min(gaps) >= 0.0


def test_ground_robots_head_on_and_a_drone_over_them():
    planar = [True, True, False]
    sf = drones(3, SafetyParams(right_hand_deg=0.0), planar=planar)
    p0 = np.array([[-5.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 0.0, -0.9]])
    goal = np.array([[5.0, 0.0, 0.0], [-5.0, 0.0, 0.0], [0.0, 0.0, -0.9]])
    gap, _, st, p, _ = simulate(sf, p0, 8.0, lambda p, v, t: pd(p, v, goal, planar=planar))
    assert gap >= 0.0
    assert np.all(p[:2, 2] == 0.0)                               # the ground robots stayed planar


def test_params_are_validated():
    for bad in (dict(gamma=0.0), dict(eta_alpha=1.5), dict(max_neighbours=-1), dict(downwash_kz=0.5),
                dict(tau_lag_s=float("nan")), dict(right_hand_deg=95.0), dict(id_share=0.3), dict(enabled="yes")):
        with pytest.raises(UserError):
            SafetyParams(**bad)
    with pytest.raises(UserError):
        drones(2).filter(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(UserError):
        SafetyFilter(SafetyParams(), [0.2], [False], -1.0, 1, 1, 1, 1, 1, 0.05)


def test_a_symmetric_swap_deadlocks_without_the_breakers_and_passes_with_them():
    p0, goal = antipodal(8, 6.0)
    off = drones(8, SafetyParams(right_hand_deg=0.0, vertical_yield=0.0))
    gap, t_reach, *_ = simulate(off, p0, 15.0, lambda p, v, t: pd(p, v, goal), reach=goal)
    assert gap >= 0.0
    assert np.all(np.isnan(t_reach))          # all stuck at the centre: the QP projects u_nom to zero
    gap, t_reach, *_ = simulate(drones(8), p0, 15.0, lambda p, v, t: pd(p, v, goal), reach=goal)
    assert gap >= 0.0 and np.all(t_reach < 12.0)


def test_downwash_keeps_drones_kz_times_apart_vertically():
    kz = 3.0
    sf = drones(2, SafetyParams(downwash_kz=kz, right_hand_deg=0.0))
    p0 = np.array([[0.0, 0.0, -8.0], [0.0, 0.0, -3.0]])
    goal = np.array([[0.0, 0.0, -3.0], [0.0, 0.0, -3.0]])      # the top drone descends onto the lower one
    dz = []
    simulate(sf, p0, 10.0, lambda p, v, t: pd(p, v, goal, vmax=V_DN),
             on_step=lambda t, p, v: dz.append(p[1, 2] - p[0, 2]))
    assert min(dz) >= kz * 2 * R
    assert min(dz) < kz * 2 * R + 0.4


def test_a_low_drone_crossing_a_ground_robot():
    planar = [True, False]
    sf = drones(2, SafetyParams(right_hand_deg=0.0), planar=planar)
    p0 = np.array([[0.0, -6.0, 0.0], [-6.0, 0.0, -0.4]])
    goal = np.array([[0.0, 6.0, 0.0], [6.0, 0.0, -0.4]])
    gap, _, st, p, _ = simulate(sf, p0, 10.0, lambda p, v, t: pd(p, v, goal, planar=planar),
                                ground_mode=np.array([0, 2], np.int8))
    assert gap >= 0.0
    assert p[0, 2] == 0.0
    off = drones(2, SafetyParams(enabled=False), planar=planar)
    gap_off, *_ = simulate(off, p0, 10.0, lambda p, v, t: pd(p, v, goal, planar=planar))
    assert gap_off < 0.0


def test_disabled_filter_is_the_identity():
    rng = np.random.default_rng(9)
    sf = drones(10, SafetyParams(enabled=False))
    p = rng.uniform(-1, 1, (10, 3))
    u = rng.normal(0, 9, (10, 3))
    out = sf.filter(p, rng.normal(size=(10, 3)), u)
    assert np.array_equal(out.u, u) and np.all(out.status == STATUS_KEPT)


def test_a_hovering_formation_is_left_alone():
    rng = np.random.default_rng(4)
    g = np.arange(4) * 1.2
    p = np.array([[x, y, -5.0] for x in g for y in g])
    n = len(p)
    sf = drones(n)
    for _ in range(20):
        v = rng.normal(0, 0.05, (n, 3))
        u = rng.normal(0, 0.15, (n, 3))
        out = sf.filter(p + rng.normal(0, 0.02, (n, 3)), v, u)
        assert np.all(out.status == STATUS_KEPT)
        assert np.array_equal(out.u, u)


def test_speed_rows_hold_the_speed_limits():
    speeds = []
    sf = drones(1)
    simulate(sf, [[0.0, 0.0, -50.0]], 6.0, lambda p, v, t: np.array([[A_XY * 0.9, 0.0, -A_UP * 0.9]]),
             on_step=lambda t, p, v: speeds.append((math.hypot(v[0, 0], v[0, 1]), -v[0, 2])))
    s = np.array(speeds)
    assert s[:, 0].max() <= V_XY * 1.01 and s[-1, 0] > V_XY * 0.9
    assert s[:, 1].max() <= V_UP * 1.01 and s[-1, 1] > V_UP * 0.9


def test_plain_python_kernel_matches_the_compiled_one():
    """The per-tick kernel as plain Python (NUMBA_DISABLE_JIT=1 semantics) gives the same commands."""
    import swarmgnc.guidance.safety_filter as sfm

    rng = np.random.default_rng(0)
    n = 60                                            # above the brute-force size: the grid path
    planar = [i % 3 == 0 for i in range(n)]
    sf = drones(n, planar=planar)
    p = rng.uniform(-5, 5, (n, 3))
    p[::3, 2] = 0.0
    v = rng.normal(size=(n, 3))
    v[::3, 2] = 0.0
    u = 3.0 * rng.normal(size=(n, 3))
    obs = Obstacles.cylinders([[1.0, 1.0]], [0.5]) + Obstacles(polygons=(PolygonObstacle.box((3, 3), (1, 2)),))
    ref = sf.filter(p, v, u, obstacles=obs)
    kernel = sfm._filter_kernel
    try:
        sfm._filter_kernel = getattr(kernel, "py_func", kernel)
        plain = sf.filter(p, v, u, obstacles=obs)
    finally:
        sfm._filter_kernel = kernel
    assert np.array_equal(plain.status, ref.status)
    assert np.allclose(plain.u, ref.u, atol=1e-9)
    assert len(set(ref.status.tolist())) >= 3          # the instance exercises several stages

"""Potential-field guidance: MATH_SPEC §11 test 8 (Ge–Cui conditions, force = −∇U), attraction,
saturation and leash, avoidance in closed loop, local-minimum escape, spatial index vs brute force."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.guidance.potential_field import (
    PARAMS,
    Obstacles,
    PolygonObstacle,
    PotentialFieldGuidance,
    PotentialFieldParams,
    RobotStates,
    Targets,
    ge_cui_potential,
    repulsion,
)

# Ge–Cui exactly as printed: every remedy that reshapes the force switched off
RAW = PotentialFieldParams(v_eps=0.0, taper_fraction=0.0, rho_static=0.0, eta_static=0.0)


def _rows(params, k):
    return np.tile(params.to_array(), (k, 1))


def _single(d, ev, r_sum=0.6, params=RAW, horizontal=None):
    force, active, emergency, barrier, clearance = repulsion(
        np.atleast_2d(np.asarray(d, float)), np.atleast_2d(np.asarray(ev, float)), np.array([r_sum]),
        _rows(params, 1), None if horizontal is None else np.array([horizontal]))
    return force[0], bool(active[0]), bool(emergency[0]), bool(barrier[0]), float(clearance[0])


# ---------------------------------------------------------------------------------------- §6.2 conditions

def test_no_force_beyond_influence_distance():
    # clearance 2.4 m, closing at 0.5 m/s: Δ = 2.4 − 0.0625 ≥ ρ_0 = 1
    f, active, emergency, _, clearance = _single([3.0, 0, 0], [0.5, 0, 0])
    assert clearance == pytest.approx(2.4)
    assert not active and not emergency
    np.testing.assert_array_equal(f, 0.0)
    assert ge_cui_potential(np.array([[3.0, 0, 0]]), np.array([[0.5, 0, 0]]), 0.6, 0.2, 1.0, 2.0)[0] == 0.0


@pytest.mark.parametrize("ev", [[-0.5, 0.0, 0.0], [0.0, 0.7, 0.0], [0.0, 0.0, 0.0]])
def test_no_force_when_not_closing(ev):
    # clearance 0.5 m (well inside ρ_0) but receding or moving tangentially: v_RO ≤ 0
    f, active, emergency, _, _ = _single([1.1, 0, 0], ev)
    assert not active and not emergency
    np.testing.assert_array_equal(f, 0.0)
    assert ge_cui_potential(np.array([[1.1, 0, 0]]), np.array([ev]), 0.6, 0.2, 1.0, 2.0)[0] == 0.0


def test_force_inside_influence_matches_r1_r2():
    d = np.array([1.2, 0.3, -0.1])
    ev = np.array([0.6, -0.4, 0.1])
    f, active, emergency, _, _ = _single(d, ev)
    assert active and not emergency
    eta, rho_0, a_max = 0.2, 1.0, 2.0
    rho_c = np.linalg.norm(d)
    n = d / rho_c
    v_ro = ev @ n
    v_perp = ev - v_ro * n
    delta = rho_c - 0.6 - v_ro ** 2 / (2 * a_max)
    assert 0 < delta < rho_0 and v_ro > 0
    r1 = -eta / delta ** 2 * (1 + v_ro / a_max) * n
    r2 = eta * v_ro / (rho_c * a_max * delta ** 2) * v_perp
    np.testing.assert_allclose(f, r1 + r2, rtol=1e-12)
    assert f @ n < 0  # pushes the robot away from the obstacle
    assert (f - r1) @ v_perp > 0  # steers to the side the relative velocity already goes


def test_undefined_region_is_flagged_and_brakes():
    # clearance 0.2 m, closing at 1.5 m/s: ρ_m = 0.5625 > ρ_s, collision cannot be avoided at a_max
    params = PotentialFieldParams()
    d, ev = np.array([0.8, 0, 0]), np.array([1.5, 0.3, 0])
    f, active, emergency, _, _ = _single(d, ev, params=params)
    assert emergency and not active
    assert math.isnan(ge_cui_potential(d[None], ev[None], 0.6, 0.2, 1.0, 2.0)[0])
    assert f[0] <= -params.a_lim_xy + 1e-12  # brakes at least a_lim away from the obstacle
    assert f[1] > 0  # and slides to the side it is already moving to


def _numeric_force(p, v, potential, h=1e-6):
    grad = np.zeros(3)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        grad[k] += (potential(p + e, v) - potential(p - e, v)) / (2 * h)
        grad[k] += (potential(p, v + e) - potential(p, v - e)) / (2 * h)
    return -grad


def test_force_is_minus_gradient_of_potential_in_p_and_v():
    rng = np.random.default_rng(3)
    p_o, v_o, r_sum = np.array([0.4, -0.2, -1.0]), np.array([-0.3, 0.2, 0.0]), 0.6
    checked = 0
    while checked < 25:
        p = p_o + rng.uniform(-1.6, 1.6, 3)
        v = v_o + rng.uniform(-1.2, 1.2, 3)
        f, active, _, _, _ = _single(p_o - p, v - v_o, r_sum)
        if not active:
            continue

        def pot(pp, vv):
            return ge_cui_potential((p_o - pp)[None], (vv - v_o)[None], r_sum, 0.2, 1.0, 2.0)[0]

        np.testing.assert_allclose(f, _numeric_force(p, v, pot), rtol=2e-5, atol=1e-7)
        checked += 1


def test_vertical_cylinder_force_is_minus_gradient():
    # within its height the closest point of a cylinder slides with the robot's z: only xy counts
    p_o, r_sum = np.array([1.0, 0.5, 0.0]), 0.5
    flat = np.array([1.0, 1.0, 0.0])
    p, v = np.array([0.0, 0.0, -2.0]), np.array([0.5, 0.2, 0.4])
    f, active, _, _, _ = _single((p_o - p) * flat, v, r_sum, horizontal=True)
    assert active

    def pot(pp, vv):
        return ge_cui_potential(((p_o - pp) * flat)[None], vv[None], r_sum, 0.2, 1.0, 2.0)[0]

    np.testing.assert_allclose(f, _numeric_force(p, v, pot), rtol=2e-5, atol=1e-7)


def test_drone_pair_force_in_scaled_metric_is_minus_gradient():
    # two drones: the ellipsoidal metric scales vertical offsets by z_scale; force = −∇ of U in it
    params = PotentialFieldParams(v_eps=0.0, taper_fraction=0.0, rho_static=0.0, eta_static=0.0, z_scale=0.6)
    g = PotentialFieldGuidance(params, [False, False], [0.3, 0.3])
    p = np.array([[0.0, 0.0, -1.0], [0.9, 0.2, -2.0]])
    v = np.array([[0.6, 0.1, -0.5], [0.0, 0.0, 0.0]])
    out = g.step(RobotStates(p, v), Targets(p, v), None, 0.02)
    assert out.repulsion_active[0]
    s = np.array([1.0, 1.0, 0.6])

    def pot(pp, vv):
        return ge_cui_potential(((p[1] - pp) * s)[None], (vv * s)[None], 0.6, 0.2, 1.0, 2.0)[0]

    np.testing.assert_allclose(out.f_rep[0], _numeric_force(p[0], v[0], pot), rtol=2e-5, atol=1e-7)


def test_remedies_smooth_activation_taper_and_static_barrier():
    params = PotentialFieldParams()
    # smooth activation: at v_RO = v_eps/2 the force is smoothstep(0.5) = half of the raw force
    d, ev = np.array([1.3, 0, 0]), np.array([0.05, 0, 0])
    f_raw = _single(d, ev, params=RAW)[0]
    f_smooth = _single(d, ev, params=PotentialFieldParams(taper_fraction=0.0, rho_static=0.0))[0]
    np.testing.assert_allclose(f_smooth, 0.5 * f_raw, rtol=1e-12)
    # taper: the force fades continuously to zero as Δ → ρ_0 (the raw field jumps by η/ρ_0²)
    edge = [0.6 + 0.999 + 0.0625, 0, 0]  # Δ = ρ_0 − 0.001 at v_RO = 0.5 (ρ_m = 0.0625)
    near_edge = _single(edge, [0.5, 0, 0], params=PotentialFieldParams())[0]
    raw_edge = _single(edge, [0.5, 0, 0], params=RAW)[0]
    assert np.linalg.norm(raw_edge) > 0.2
    assert np.linalg.norm(near_edge) < 1e-3
    # static barrier: clearance 0.15 m, robot receding-free (v = 0) still pushed away
    f, active, emergency, barrier, _ = _single([0.75, 0, 0], [0, 0, 0], params=params)
    assert barrier and not active and not emergency
    expected = params.eta_static * (1 / 0.15 - 1 / params.rho_static) / 0.15 ** 2
    np.testing.assert_allclose(f, [-expected, 0, 0], rtol=1e-9)


# ---------------------------------------------------------------------------------------- §6.1, §6.3

def test_attraction_is_a_damped_oscillator():
    params = PotentialFieldParams(a_lim_xy=100, a_lim_z=100, v_lim_xy=100, v_lim_z=100, l_max=100)
    g = PotentialFieldGuidance(params, [False], [0.3])
    dt, t_end = 0.001, 6.0
    p, v = np.zeros((1, 3)), np.zeros((1, 3))
    target = Targets(np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 3)))
    xs = []
    for _ in range(int(t_end / dt)):
        out = g.step(RobotStates(p, v), target, None, dt)
        p, v = out.p_ref, out.v_ref  # a perfect tracker
        xs.append(p[0, 0])
    t = dt * np.arange(1, len(xs) + 1)
    wn, zeta = math.sqrt(2.0), 1.0 / math.sqrt(2.0)
    wd = wn * math.sqrt(1 - zeta ** 2)
    x_exact = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t))
    np.testing.assert_allclose(xs, x_exact, atol=2e-3)
    assert max(xs) - 1.0 == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)), abs=2e-3)


def test_acceleration_and_speed_limits():
    params = PotentialFieldParams(l_max=100.0)
    g = PotentialFieldGuidance(params, [False], [0.3])
    p, v = np.zeros((1, 3)), np.zeros((1, 3))
    target = Targets(np.array([[30.0, 40.0, -20.0]]), np.zeros((1, 3)))
    speeds = []
    for k in range(200):
        out = g.step(RobotStates(p, v), target, None, 0.02)
        if k == 0:
            # far away the force is huge; the command is clipped to the horizontal and vertical limits
            assert np.linalg.norm(out.f_tot[0, :2]) > 10 * params.a_lim_xy
            assert np.linalg.norm(out.a_cmd[0, :2]) == pytest.approx(params.a_lim_xy)
            assert out.a_cmd[0, 2] == pytest.approx(-params.a_lim_z)
            np.testing.assert_allclose(out.a_cmd[0, :2] / params.a_lim_xy, [0.6, 0.8])
        p, v = out.p_ref, out.v_ref
        speeds.append((np.linalg.norm(v[0, :2]), abs(v[0, 2])))
    speeds = np.array(speeds)
    assert speeds[:, 0].max() <= params.v_lim_xy + 1e-9
    assert speeds[:, 1].max() <= params.v_lim_z + 1e-9
    assert speeds[-1, 0] == pytest.approx(params.v_lim_xy)


def test_leash_keeps_reference_near_a_stuck_robot():
    params = PotentialFieldParams()
    g = PotentialFieldGuidance(params, [False], [0.3])
    p, v = np.zeros((1, 3)), np.array([[0.1, 0.0, 0.0]])
    target = Targets(np.array([[10.0, 0.0, 0.0]]), np.zeros((1, 3)))
    leashed = []
    for _ in range(100):
        out = g.step(RobotStates(p, v), target, None, 0.02)  # the robot never moves
        assert np.linalg.norm(out.p_ref[0] - p[0]) <= params.l_max + 1e-12
        leashed.append(out.leash[0])
        if out.leash[0]:
            np.testing.assert_array_equal(out.v_ref[0], v[0])
    assert any(leashed) and not all(leashed)


def test_ugv_outputs_and_heading_hold():
    g = PotentialFieldGuidance(PotentialFieldParams(), [True], [0.3])
    p, v = np.zeros((1, 3)), np.zeros((1, 3))
    # at rest on its target: speed below v_min, so the initial heading is held and ω_d = 0
    out = g.step(RobotStates(p, v, yaw=np.array([0.7])), Targets(p, v), None, 0.02)
    assert out.psi_d[0] == pytest.approx(0.7) and out.omega_d[0] == 0.0 and out.v_d[0] == 0.0
    # a target moving east, offset north and up: the ground robot stays on the ground plane
    tp = np.array([[1.0, 0.0, -3.0]])
    tv = np.array([[0.0, 0.5, 0.0]])
    for _ in range(60):
        out = g.step(RobotStates(p, v), Targets(tp, tv), None, 0.02)
        p, v = out.p_ref, out.v_ref
        tp = tp + tv * 0.02
        assert out.p_ref[0, 2] == 0.0 and out.v_ref[0, 2] == 0.0 and out.a_cmd[0, 2] == 0.0
    vx, vy = out.v_ref[0, :2]
    ax, ay = out.a_cmd[0, :2]
    assert out.v_d[0] == pytest.approx(math.hypot(vx, vy))
    assert out.psi_d[0] == pytest.approx(math.atan2(vy, vx))
    assert out.omega_d[0] == pytest.approx((vx * ay - vy * ax) / (vx * vx + vy * vy))
    assert abs(out.omega_d[0]) > 1e-3


def test_params_validation_names_the_field():
    with pytest.raises(UserError, match="^eta:"):
        PotentialFieldParams(eta=-1.0)
    with pytest.raises(UserError, match="^taper_fraction:"):
        PotentialFieldParams(taper_fraction=1.0)
    with pytest.raises(UserError, match="^rho_static:"):
        PotentialFieldParams(rho_static=2.0)
    with pytest.raises(UserError, match="^v_lim_xy:"):
        PotentialFieldParams(v_lim_xy=float("nan"))
    with pytest.raises(UserError, match="^radii:"):
        PotentialFieldGuidance(PotentialFieldParams(), [False], [-0.1])
    arr = PotentialFieldParams(eta=0.5).to_array()
    assert arr.shape == (PARAMS.size,) and arr[PARAMS.eta] == 0.5


# ---------------------------------------------------------------------------------------- closed loop

def _point_mass_run(guidance, p, v, p_tar, obstacles, t_end, dt=0.02):
    """Double integrators tracking the guidance's reference with a PD law plus feed-forward."""
    targets = Targets(p_tar, np.zeros_like(p_tar))
    sep, clear, flags = [], [], []
    for _ in range(int(t_end / dt)):
        out = guidance.step(RobotStates(p, v), targets, obstacles, dt)
        a = out.a_ref + 6.0 * (out.p_ref - p) + 5.0 * (out.v_ref - v)
        v = v + a * dt
        p = p + v * dt
        if len(p) > 1:
            sep.append(np.linalg.norm(p[0] - p[1]))
        clear.append(out.min_clearance.copy())
        flags.append((out.repulsion_active.copy(), out.emergency.copy(), out.escaping.copy()))
    return p, np.array(sep), np.array(clear), flags


def test_two_drones_head_on_do_not_collide_and_swap():
    g = PotentialFieldGuidance(PotentialFieldParams(), [False, False], [0.3, 0.3])
    start = np.array([[0.0, 0.0, -1.2], [5.0, 0.0, -1.2]])
    p, sep, _, flags = _point_mass_run(g, start.copy(), np.zeros((2, 3)), start[::-1].copy(), None, 25.0)
    assert sep.min() > 0.6  # sum of the radii
    assert any(f[0].any() for f in flags)  # the repulsion did act
    assert not any(f[1].any() for f in flags)  # and never needed emergency braking
    np.testing.assert_allclose(p, start[::-1], atol=0.05)


def test_local_minimum_is_escaped_with_the_vortex():
    # target straight behind a pole: attraction and repulsion cancel on the axis (a local minimum)
    pole = Obstacles.cylinders([[3.0, 0.0]], 0.4)
    start, goal = np.array([[0.0, 0.0, -1.0]]), np.array([[6.0, 0.0, -1.0]])
    escaping = PotentialFieldGuidance(PotentialFieldParams(), [False], [0.3])
    p, _, clear, flags = _point_mass_run(escaping, start.copy(), np.zeros((1, 3)), goal, pole, 30.0)
    assert any(f[2][0] for f in flags)  # the detector fired
    assert np.linalg.norm(p[0] - goal[0]) < 0.1
    assert clear[:, 0].min() > 0.0  # never touched the pole
    stuck = PotentialFieldGuidance(PotentialFieldParams(t_stuck=1e6), [False], [0.3])
    p_stuck, _, clear, _ = _point_mass_run(stuck, start.copy(), np.zeros((1, 3)), goal, pole, 30.0)
    assert p_stuck[0, 0] < 3.0 and abs(p_stuck[0, 1]) < 0.05  # without the remedy it stays in front
    assert clear[:, 0].min() > 0.0


def test_moving_obstacle_repels_a_hovering_robot():
    g = PotentialFieldGuidance(PotentialFieldParams(), [False], [0.3])
    p, v = np.zeros((1, 3)), np.zeros((1, 3))
    incoming = Obstacles.spheres([[1.5, 0.0, 0.0]], 0.3, velocities=[[-0.8, 0.0, 0.0]])
    out = g.step(RobotStates(p, v), Targets(p, v), incoming, 0.02)
    assert out.repulsion_active[0] and out.f_rep[0, 0] < -0.1  # robot still, obstacle closing
    leaving = Obstacles.spheres([[1.5, 0.0, 0.0]], 0.3, velocities=[[0.8, 0.0, 0.0]])
    g.reset()
    out = g.step(RobotStates(p, v), Targets(p, v), leaving, 0.02)
    assert not out.repulsion_active[0] and np.all(out.f_rep[0] == 0.0)


def test_box_obstacle_repels_along_its_normal_and_flags_inside():
    wall = PolygonObstacle.box([2.0, 0.0], [0.4, 6.0], z_top=-3.0, z_bottom=0.0)
    g = PotentialFieldGuidance(PotentialFieldParams(), [False, False], [0.3, 0.3])
    p = np.array([[0.9, 0.5, -1.0], [2.0, 2.5, -1.5]])  # the second one is inside the box
    v = np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    out = g.step(RobotStates(p, v), Targets(p, v), Obstacles(polygons=(wall,)), 0.02)
    assert out.min_clearance[0] == pytest.approx(0.6)
    assert out.repulsion_active[0] and not out.emergency[0]
    assert out.f_rep[0, 0] < 0 and abs(out.f_rep[0, 1]) < 1e-12
    assert out.emergency[1]
    assert out.f_rep[1, 0] > 0 or out.f_rep[1, 0] < 0  # pushed out through the nearest side


def test_spatial_index_matches_brute_force_on_200_robots():
    rng = np.random.default_rng(11)
    n = 200
    kinds = rng.uniform(size=n) < 0.3  # planar (ground robots)
    radii = rng.uniform(0.15, 0.4, n)
    side = 30.0
    p = np.column_stack([rng.uniform(0, side, n), rng.uniform(0, side, n), rng.uniform(-4, 0, n)])
    p[kinds, 2] = 0.0
    v = rng.normal(0, 0.5, (n, 3))
    obstacles = Obstacles.spheres(rng.uniform(0, side, (15, 3)) * (1, 1, -0.1), 0.3,
                                  velocities=rng.normal(0, 0.5, (15, 3)))
    obstacles = obstacles + Obstacles.cylinders(rng.uniform(0, side, (10, 2)), 0.25)
    box = PolygonObstacle.box([side / 2, side / 2], [3.0, 1.0], 0.3, z_top=-2.0)
    obstacles = obstacles + Obstacles(polygons=(box,))
    targets = Targets(p + rng.normal(0, 1, (n, 3)), np.zeros((n, 3)))
    params = [PotentialFieldParams(), PotentialFieldParams(rho_0=1.5, a_max=1.5, z_scale=0.5)]
    per_robot = [params[i % 2] for i in range(n)]
    exclude = [(0, 1), (5, 9)]
    outs = {}
    for search in ("kdtree", "brute"):
        g = PotentialFieldGuidance(per_robot, kinds, radii, exclude_pairs=exclude, neighbour_search=search)
        outs[search] = g.step(RobotStates(p, v), targets, obstacles, 0.02)
    tree, brute = outs["kdtree"], outs["brute"]
    assert tree.repulsion_active.sum() > 20  # a crowded case: many robots are being repelled
    assert tree.n_interactions < brute.n_interactions / 10  # far fewer pairs evaluated
    np.testing.assert_allclose(tree.f_rep, brute.f_rep, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(tree.repulsion_active, brute.repulsion_active)
    np.testing.assert_array_equal(tree.emergency, brute.emergency)
    # every body within the influence distance is found by the index (farther ones may be skipped)
    near = brute.min_clearance < 1.0
    assert near.sum() > 20
    np.testing.assert_allclose(tree.min_clearance[near], brute.min_clearance[near], rtol=1e-12)


def test_backstepping_drone_reference_is_the_fourth_order_model():
    from swarmgnc.guidance.reference_model import ReferenceModel

    g = PotentialFieldGuidance(PotentialFieldParams(), [False, False], [0.3, 0.3],
                               smooth_reference=[True, False], omega_f=8.0)
    p = np.array([[0.0, 0.0, -1.0], [0.0, 10.0, -1.0]])
    v = np.zeros((2, 3))
    goal = Targets(np.array([[2.0, -1.0, -1.5], [2.0, 11.0, -1.5]]), np.zeros((2, 3)))
    shadow = ReferenceModel(8.0, 1.0, p0=p[0])
    dt, prev = 0.02, None
    for _ in range(600):
        out = g.step(RobotStates(p, v), goal, None, dt)
        jet = shadow.step(out.a_cmd[0], dt)
        np.testing.assert_allclose(out.bs_jet[0], jet, atol=1e-12)  # the same model, same input
        np.testing.assert_allclose(out.p_ref[0], shadow.state[0], atol=1e-12)
        if prev is not None:  # the jet starts where the previous step's reference ended: no jumps
            np.testing.assert_allclose(out.bs_jet[0, 0], prev, atol=1e-12)
        prev = out.p_ref[0].copy()
        assert np.all(np.isnan(out.bs_jet[1]))
        p, v = out.p_ref, out.v_ref  # perfect trackers
    # the loop is closed on the model's state: it settles on the target without an offset
    np.testing.assert_allclose(p, goal.positions, atol=2e-3)
    assert np.max(np.abs(out.bs_jet[0, 1:])) < 1e-2
    with pytest.raises(UserError, match=r"^smooth_reference\[0\]:"):
        PotentialFieldGuidance(PotentialFieldParams(), [True], [0.3], smooth_reference=[True])

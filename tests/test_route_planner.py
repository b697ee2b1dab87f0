"""The global route planner (guidance.route_planner): shortest routes around inflated static obstacles."""

from collections import deque

import numpy as np
import pytest
import shapely

from swarmgnc.guidance.potential_field import PolygonObstacle
from swarmgnc.guidance.route_planner import NoRoute, RoutePlanner


def box(cx, cy, lx, ly, h=3.0, name="b"):
    return {"id": name, "shape": "box", "height": h, "size": {"half_extents": (lx / 2, ly / 2), "yaw_deg": 0.0},
            "centre": np.array([cx, cy, 0.0])}


def pillar(cx, cy, r, h=5.0, name="p"):
    return {"id": name, "shape": "circle", "height": h, "size": {"radius": r}, "centre": np.array([cx, cy, 0.0])}


def true_shapes(specs):
    out = []
    for s in specs:
        c = s["centre"]
        if s["shape"] == "circle":
            out.append(shapely.Point(c[0], c[1]).buffer(s["size"]["radius"], quad_segs=64))
        else:
            hx, hy = s["size"]["half_extents"]
            out.append(shapely.box(c[0] - hx, c[1] - hy, c[0] + hx, c[1] + hy))
    return shapely.unary_union(out)


def min_clearance(route, shape, step=0.02):
    """Smallest distance from the obstacles to points every ``step`` m along the route."""
    pts = []
    for a, b in zip(route[:-1], route[1:]):
        n = max(2, int(np.ceil(np.linalg.norm(b[:2] - a[:2]) / step)) + 1)
        pts.append(a[None, :2] + np.linspace(0, 1, n)[:, None] * (b[:2] - a[:2])[None])
    pts = np.concatenate(pts)
    return float(np.min(shapely.distance(shape, shapely.points(pts))))


def length(route):
    return float(np.sum(np.linalg.norm(np.diff(route[:, :2], axis=0), axis=1)))


# a wall across north = 10 with a 3 m gap centred at east = 0, and a pillar 5 m behind the gap
WALL_GAP = [box(10, -10.5, 0.4, 18, name="w1"), box(10, 10.5, 0.4, 18, name="w2"), pillar(15, 0, 0.5, name="p")]


def test_wall_gap_and_pillar_behind():
    planner = RoutePlanner(WALL_GAP)
    radius, clearance = 0.3, 0.2
    route = planner.plan([0, 0, 0], [25, 0, 0], radius, clearance, planar=True)
    assert np.allclose(route[0], [0, 0, 0]) and np.allclose(route[-1], [25, 0, 0])
    # through the gap: where the route crosses the wall line its east lies inside the free part of the gap
    k = np.searchsorted(route[:, 0], 10.0)
    a, b = route[k - 1], route[k]
    e_at_wall = a[1] + (10.0 - a[0]) / (b[0] - a[0]) * (b[1] - a[1])
    assert abs(e_at_wall) < 1.5 - (radius + clearance) + 1e-6
    shape = true_shapes(WALL_GAP)
    assert min_clearance(route, shape) >= radius + clearance - 0.01
    # around the pillar, not through it: the straight line is blocked, the detour is short
    assert planner.blocks([0, 0, 0], [25, 0, 0], radius, clearance, planar=True)
    assert 25.0 < length(route) < 25.5


def test_u_trap_route_goes_around():
    # a U open toward the start (south): the straight line to the goal ends in the U's bottom
    u = [box(10, -3, 8, 0.5, name="left"), box(10, 3, 8, 0.5, name="right"), box(14, 0, 0.5, 6.5, name="bottom")]
    planner = RoutePlanner(u)
    route = planner.plan([8, 0, 0], [20, 0, 0], 0.25, 0.25, planar=True)
    assert min_clearance(route, true_shapes(u)) >= 0.5 - 0.01
    # it leaves the U past one of the arms' ends (east beyond ±3.25 + 0.5)
    assert np.max(np.abs(route[:, 1])) > 3.25 + 0.5 - 1e-6
    straight_out = 2 * (4 - 0) + 12  # at least back out of the U and around
    assert length(route) > straight_out - 1


def _pillar_field(seed, side=40.0, density=0.05, r=0.3):
    rng = np.random.default_rng(seed)
    n = rng.poisson(density * side * side)
    xy = rng.uniform(0, side, (n, 2))
    # keep the start and goal corners clear
    keep = (np.hypot(*(xy - [1, 1]).T) > 2.0) & (np.hypot(*(xy - [side - 1, side - 1]).T) > 2.0)
    return [pillar(x, y, r, name=f"p{k}") for k, (x, y) in enumerate(xy[keep])]


def _grid_has_path(shape, inflate, start, goal, side, h=0.25):
    """BFS on a grid over [−2, side + 2]²: cells whose centre is farther than inflate from the obstacles."""
    xs = np.arange(-2, side + 2, h)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    free = shapely.distance(shape, shapely.points(X.ravel(), Y.ravel())).reshape(X.shape) > inflate
    s = tuple(np.round((np.asarray(start[:2]) + 2) / h).astype(int))
    g = tuple(np.round((np.asarray(goal[:2]) + 2) / h).astype(int))
    if not (free[s] and free[g]):
        return False
    seen = np.zeros_like(free)
    seen[s] = True
    q = deque([s])
    while q:
        i, j = q.popleft()
        if (i, j) == g:
            return True
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = i + di, j + dj
            if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                q.append((a, b))
    return False


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_pillar_field_from_seed(seed):
    side = 40.0
    specs = _pillar_field(seed, side)
    assert len(specs) > 50
    shape = true_shapes(specs)
    radius, clearance = 0.3, 0.2
    start, goal = np.array([1.0, 1.0, 0.0]), np.array([side - 1, side - 1, 0.0])
    assert _grid_has_path(shape, radius + clearance + 0.05, start, goal, side)  # the field has a free path
    route = RoutePlanner(specs).plan(start, goal, radius, clearance, planar=True)
    assert np.allclose(route[0], start) and np.allclose(route[-1], goal)
    assert min_clearance(route, shape) >= radius + clearance - 0.01
    straight = np.linalg.norm(goal - start)
    assert straight <= length(route) < 1.25 * straight


def test_start_inside_an_inflated_obstacle_is_moved_out():
    specs = [pillar(5, 0, 1.0)]
    planner = RoutePlanner(specs)
    start = np.array([5.0, 1.3, 0.0])  # 0.3 m outside the pillar, inside its 0.8 m inflation
    route = planner.plan(start, [5, 10, 0], 0.4, 0.4, planar=True)
    assert np.allclose(route[0], start)  # the robot's own position stays first
    assert any("start moved" in n for n in planner.last_notes)
    moved = route[1]
    d = shapely.distance(true_shapes(specs), shapely.Point(moved[:2]))
    assert 0.8 - 0.01 <= d <= 0.8 + 0.1
    assert min_clearance(route[1:], true_shapes(specs)) >= 0.8 - 0.01


def test_enclosed_goal_raises_no_route():
    # a closed square of walls (its merge is a polygon with a hole), one wall as a prism
    walls = [box(0, 5.5, 12, 1, name="n"), box(0, -5.5, 12, 1, name="s"), box(5.5, 0, 1, 12, name="e"),
             box(-5.5, 0, 1, 12, name="w")]
    east = PolygonObstacle(np.array([[-6.0, 5.0], [6.0, 5.0], [6.0, 6.0], [-6.0, 6.0]]), z_top=-3.0, z_bottom=0.0)
    planner = RoutePlanner(walls[1:] + [east])
    with pytest.raises(NoRoute) as err:
        planner.plan([20, 0, 0], [0, 0, 0], 0.3, 0.2, planar=True)
    assert "enclosed" in err.value.why
    assert np.allclose(err.value.where, [0, 0, 0])


def test_drone_overflies_low_obstacles_and_avoids_tall_ones():
    specs = [box(10, 0, 2, 20, h=2.0, name="low"), pillar(20, 0, 1.0, h=30.0, name="tall")]
    planner = RoutePlanner(specs)
    # at 10 m altitude (NED z = −10) the 2 m box is far below: straight over it; the 30 m pillar is avoided
    route = planner.plan([0, 0, -10], [15, 0, -10], 0.3, 0.5, planar=False)
    assert len(route) == 2
    route = planner.plan([0, 0, -10], [30, 0, -10], 0.3, 0.5, planar=False)
    assert len(route) > 2
    assert min_clearance(route, true_shapes(specs[1:])) >= 0.8 - 0.01
    assert np.allclose(route[:, 2], -10.0)
    # a ground robot on the same line goes around both
    ground = planner.plan([0, 0, 0], [15, 0, 0], 0.3, 0.5, planar=True)
    assert len(ground) > 2 and min_clearance(ground, true_shapes(specs)) >= 0.8 - 0.01
    # a drone just above the low box's top, within its inflation, must go around it too
    low = planner.plan([0, 0, -2.5], [15, 0, -2.5], 0.3, 0.5, planar=False)
    assert len(low) > 2


def test_free_world_and_cache():
    planner = RoutePlanner([])
    route = planner.plan([0, 0, -1], [3, 4, -2], 0.3, 0.2, planar=False)
    assert route.shape == (2, 3) and np.allclose(route[-1], [3, 4, -2])
    planner = RoutePlanner(WALL_GAP)
    g1 = planner.graph(0.5)
    assert planner.graph(0.5 + 1e-9) is g1 and planner.graph(0.6) is not g1

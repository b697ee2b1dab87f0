"""A global route around the known static obstacles: the shortest path in the horizontal plane around the
obstacles inflated by the robot's radius and a clearance (SAFETY_SPEC §5, "Global route").

The planner is a visibility graph. Each obstacle (a vertical cylinder, a box or a polygon prism, with its top
height) becomes a shapely polygon inflated by ``radius + clearance``; the inflated shapes are merged; the
nodes are their convex corners (the only places a shortest path can bend), the edges the segments between
nodes that are tangent at both ends and do not enter the merged shape (shapely prepared geometry, vectorised),
and the search is ``scipy.sparse.csgraph.dijkstra``. The graph of one inflated world is built once and cached
per (inflation, set of obstacles that matter at the altitude); a plan then adds the start and the goal.

Inflated round shapes are *circumscribed* polygons: every chord lies at least the inflation away from the
obstacle, so the route keeps its clearance exactly (a plain ``buffer`` + ``simplify`` would cut corners inward
by the chord sag).

Heights: a ground robot (``planar=True``) plans against every obstacle. A drone plans in 2-D at its flight
altitude against the obstacles whose top is above ``altitude − (radius + clearance)`` (it overflies the lower
ones), the altitude being the lower of its start and goal altitudes.

Frames: NED metres; obstacle tops are NED z (``z_top = −height`` for an obstacle standing on z = 0).
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit

_ERODE_M = 1e-4  # the edge test's tolerance: a segment may run along an inflated boundary
_PUSH_M = 1e-3  # a start or goal moved out of an inflated obstacle lands this far outside it


class NoRoute(Exception):
    """No free path: ``where`` (3,) NED is the point that cannot be reached or left, ``why`` says why."""

    def __init__(self, where, why: str):
        self.where = [float(x) for x in np.asarray(where, dtype=float).reshape(3)]
        self.why = why
        super().__init__(f"no route: {why} (at {', '.join(f'{x:.2f}' for x in self.where)})")


class _Graph:
    """The visibility graph of one inflated world: merged shape, nodes, base edges."""

    def __init__(self, shapes, inflate: float):
        import shapely
        from scipy.sparse import coo_matrix

        self.inflate = inflate
        polys = []
        for geom, kind in shapes:
            if kind == "circle":  # geom: (centre_xy, radius)
                (cx, cy), r = geom
                q = _quad_segs(r + inflate)
                polys.append(shapely.Point(cx, cy).buffer((r + inflate) / math.cos(math.pi / (4 * q)), quad_segs=q))
            else:  # a polygon: buffer its corners round, circumscribed
                q = _quad_segs(inflate)
                d = inflate / math.cos(math.pi / (4 * q)) if inflate > 0 else 0.0
                polys.append(geom.buffer(d, quad_segs=q) if d > 0 else geom)
        if polys:
            union = shapely.unary_union(polys)
            union = shapely.simplify(union, 0.0)  # drop collinear vertices of the merge
        else:
            union = shapely.Polygon()
        self.union = union
        self.blocked = union.buffer(-_ERODE_M) if not union.is_empty else union
        shapely.prepare(self.union)
        shapely.prepare(self.blocked)
        nodes, prev, nxt = [], [], []
        for poly in getattr(union, "geoms", [union]):
            if poly.is_empty:
                continue
            poly = shapely.orient_polygons(poly) if hasattr(shapely, "orient_polygons") else \
                shapely.geometry.polygon.orient(poly, 1.0)
            for ring in [poly.exterior, *poly.interiors]:
                xy = np.asarray(ring.coords)[:-1]
                if len(xy) < 3:
                    continue
                p, n = np.roll(xy, 1, axis=0), np.roll(xy, -1, axis=0)
                # material on the left of every ring: a left turn is a corner that juts into free space
                turn = (xy[:, 0] - p[:, 0]) * (n[:, 1] - xy[:, 1]) - (xy[:, 1] - p[:, 1]) * (n[:, 0] - xy[:, 0])
                keep = turn > 1e-12
                nodes.append(xy[keep])
                prev.append(p[keep])
                nxt.append(n[keep])
        self.xy = np.concatenate(nodes) if nodes else np.zeros((0, 2))
        self.prev = np.concatenate(prev) if prev else np.zeros((0, 2))
        self.next = np.concatenate(nxt) if nxt else np.zeros((0, 2))
        v = len(self.xy)
        # every ring edge of the merge (reflex corners included), bucketed on a grid for the crossing pre-test
        ea, eb = [], []
        for poly in getattr(union, "geoms", [union]):
            if poly.is_empty:
                continue
            for ring in [poly.exterior, *poly.interiors]:
                xy = np.asarray(ring.coords)
                ea.append(xy[:-1])
                eb.append(xy[1:])
        self.ea = np.ascontiguousarray(np.concatenate(ea)) if ea else np.zeros((0, 2))
        self.eb = np.ascontiguousarray(np.concatenate(eb)) if eb else np.zeros((0, 2))
        self._grid = _edge_grid(self.ea, self.eb)
        ii, jj = _tangent_pairs(self.xy, self.prev, self.next)
        ii, jj = _maybe_free(self.xy[ii], self.xy[jj], ii, jj, self.ea, self.eb, *self._grid)
        free = self.visible(self.xy[ii], self.xy[jj])
        ii, jj = ii[free], jj[free]
        w = np.hypot(*(self.xy[jj] - self.xy[ii]).T)
        self.edges = (ii, jj, w)
        self.n_candidates = int(len(free))
        self.matrix = coo_matrix((w, (ii, jj)), shape=(v, v))

    def visible(self, a, b) -> np.ndarray:
        """For segments a[k] -> b[k] (K, 2): True where the segment stays out of the inflated obstacles."""
        import shapely

        if len(a) == 0:
            return np.zeros(0, dtype=bool)
        if self.blocked.is_empty:
            return np.ones(len(a), dtype=bool)
        a, b = np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float)
        idx = np.arange(len(a))
        keep, _ = _maybe_free(a, b, idx, idx, self.ea, self.eb, *self._grid)
        out = np.zeros(len(a), dtype=bool)
        if len(keep) == 0:
            return out
        a, b = a[keep], b[keep]
        same = np.all(np.abs(a - b) < 1e-12, axis=1)
        b = np.where(same[:, None], b + 1e-9, b)
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        out[keep] = ~shapely.intersects(self.blocked, lines)
        return out

    def inside(self, xy) -> bool:
        import shapely

        return (not self.blocked.is_empty) and bool(shapely.intersects_xy(self.blocked, xy[0], xy[1]))

    def free_point(self, xy):
        """``xy`` if it is free, else the nearest point just outside the inflated obstacles (and how far)."""
        import shapely
        from shapely.ops import nearest_points

        if not self.inside(xy):
            return xy, 0.0
        pt = shapely.Point(xy)
        poly = next((g for g in getattr(self.union, "geoms", [self.union]) if g.covers(pt)), self.union)
        _, near = nearest_points(pt, poly.boundary)
        b = np.array([near.x, near.y])
        out = b - xy
        d = float(np.hypot(*out))
        if d < 1e-12:  # on the boundary already: push along the boundary's outward normal
            out = np.array([1.0, 0.0])
            d = 0.0
        u = out / max(np.hypot(*out), 1e-12)
        for push in (_PUSH_M, 10 * _PUSH_M, 0.1, 0.5):
            cand = b + push * u
            if not self.inside(cand) and not bool(shapely.intersects_xy(self.union, cand[0], cand[1])):
                return cand, d + push
        # the nearest boundary point leads into another obstacle: search rings of candidates
        for rad in np.linspace(0.1, 20.0, 200):
            ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
            cands = xy[None] + rad * np.stack([np.cos(ang), np.sin(ang)], axis=1)
            ok = ~shapely.intersects_xy(self.union, cands[:, 0], cands[:, 1])
            if np.any(ok):
                c = cands[np.flatnonzero(ok)[0]]
                return c, float(rad)
        return None, math.inf


def _quad_segs(r: float) -> int:
    """Segments per quarter circle so that a circumscribed polygon of radius r overshoots by <= ~5 cm."""
    if r <= 0:
        return 2
    for q in range(2, 9):
        if r * (1.0 / math.cos(math.pi / (4 * q)) - 1.0) <= 0.05:
            return q
    return 8


def _tangent(d, u, p, n):
    """True where the line through corner u along d keeps both ring neighbours p, n on one side (or on it)."""
    c1 = d[..., 0] * (p[..., 1] - u[..., 1]) - d[..., 1] * (p[..., 0] - u[..., 0])
    c2 = d[..., 0] * (n[..., 1] - u[..., 1]) - d[..., 1] * (n[..., 0] - u[..., 0])
    scale = 1e-9 * (np.abs(d[..., 0]) + np.abs(d[..., 1]) + 1.0)
    return c1 * c2 >= -scale * scale


def _tangent_pairs(xy, prev, nxt):
    """Node pairs i < j whose segment is tangent at both ends (the only edges a shortest path uses)."""
    v = len(xy)
    if v < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return _tangent_pairs_kernel(np.ascontiguousarray(xy), np.ascontiguousarray(prev), np.ascontiguousarray(nxt))


@njit
def _tangent_ok(dx, dy, ux, uy, px, py, nx, ny):
    c1 = dx * (py - uy) - dy * (px - ux)
    c2 = dx * (ny - uy) - dy * (nx - ux)
    tol = 1e-9 * (abs(dx) + abs(dy) + 1.0)
    return c1 * c2 >= -tol * tol


@njit
def _tangent_pairs_kernel(xy, prev, nxt):
    v = xy.shape[0]
    cap = 4 * v + 64
    ii = np.empty(cap, dtype=np.int64)
    jj = np.empty(cap, dtype=np.int64)
    m = 0
    for i in range(v):
        ux, uy = xy[i, 0], xy[i, 1]
        for j in range(i + 1, v):
            dx, dy = xy[j, 0] - ux, xy[j, 1] - uy
            if not _tangent_ok(dx, dy, ux, uy, prev[i, 0], prev[i, 1], nxt[i, 0], nxt[i, 1]):
                continue
            if not _tangent_ok(-dx, -dy, xy[j, 0], xy[j, 1], prev[j, 0], prev[j, 1], nxt[j, 0], nxt[j, 1]):
                continue
            if m == cap:
                cap *= 2
                ii2 = np.empty(cap, dtype=np.int64)
                jj2 = np.empty(cap, dtype=np.int64)
                ii2[:m] = ii[:m]
                jj2[:m] = jj[:m]
                ii, jj = ii2, jj2
            ii[m] = i
            jj[m] = j
            m += 1
    return ii[:m].copy(), jj[:m].copy()


def _edge_grid(ea, eb):
    """Bucket the edges a -> b on a square grid: (origin (2,), cell, shape (2,), cell start, edge ids)."""
    if len(ea) == 0:
        return np.zeros(2), 1.0, np.ones(2, dtype=np.int64), np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64)
    lo = np.minimum(ea.min(axis=0), eb.min(axis=0)) - 1.0
    hi = np.maximum(ea.max(axis=0), eb.max(axis=0)) + 1.0
    mean_len = float(np.mean(np.hypot(*(eb - ea).T)))
    cell = max(4.0 * mean_len, (hi - lo).max() / 256.0, 1e-3)
    shape = np.maximum(1, np.ceil((hi - lo) / cell)).astype(np.int64)
    start, ids = _bucket_kernel(ea, eb, lo, cell, shape)
    return lo, cell, shape, start, ids


@njit
def _bucket_kernel(ea, eb, lo, cell, shape):
    nx, ny = shape[0], shape[1]
    count = np.zeros(nx * ny + 1, dtype=np.int64)
    for pass_ in range(2):
        if pass_ == 1:
            start = np.zeros(nx * ny + 1, dtype=np.int64)
            for c in range(nx * ny):
                start[c + 1] = start[c] + count[c]
            ids = np.empty(start[nx * ny], dtype=np.int64)
            fill = start[:-1].copy()
        for e in range(ea.shape[0]):
            x0 = int((min(ea[e, 0], eb[e, 0]) - lo[0]) / cell)
            x1 = int((max(ea[e, 0], eb[e, 0]) - lo[0]) / cell)
            y0 = int((min(ea[e, 1], eb[e, 1]) - lo[1]) / cell)
            y1 = int((max(ea[e, 1], eb[e, 1]) - lo[1]) / cell)
            for cx in range(max(0, x0), min(nx - 1, x1) + 1):
                for cy in range(max(0, y0), min(ny - 1, y1) + 1):
                    c = cx * ny + cy
                    if pass_ == 0:
                        count[c] += 1
                    else:
                        ids[fill[c]] = e
                        fill[c] += 1
    return start, ids


@njit
def _crosses(ax, ay, bx, by, cx, cy, dx, dy):
    """Strict proper crossing of segments ab and cd (touching, sharing an end or collinear: False)."""
    ex, ey = bx - ax, by - ay
    fx, fy = dx - cx, dy - cy
    scale = 1e-9 * (abs(ex) + abs(ey)) * (abs(fx) + abs(fy)) + 1e-15
    o1 = ex * (cy - ay) - ey * (cx - ax)
    o2 = ex * (dy - ay) - ey * (dx - ax)
    o3 = fx * (ay - cy) - fy * (ax - cx)
    o4 = fx * (by - cy) - fy * (bx - cx)
    return ((o1 > scale and o2 < -scale) or (o1 < -scale and o2 > scale)) and \
        ((o3 > scale and o4 < -scale) or (o3 < -scale and o4 > scale))


@njit
def _maybe_free_kernel(a, b, ea, eb, lo, cell, shape, start, ids):
    """For each segment a[k] -> b[k]: False if it properly crosses an edge (then it surely enters the merged
    shape), True if it may be free (the exact test decides). Walks the grid cells the segment passes."""
    n = a.shape[0]
    out = np.ones(n, dtype=np.bool_)
    nx, ny = shape[0], shape[1]
    for k in range(n):
        ax, ay, bx, by = a[k, 0], a[k, 1], b[k, 0], b[k, 1]
        # the segment's parameter range inside the grid
        fx0, fy0 = (ax - lo[0]) / cell, (ay - lo[1]) / cell
        fx1, fy1 = (bx - lo[0]) / cell, (by - lo[1]) / cell
        t0, t1 = 0.0, 1.0
        ddx, ddy = fx1 - fx0, fy1 - fy0
        for (f, d, m) in ((fx0, ddx, nx), (fy0, ddy, ny)):
            if abs(d) < 1e-15:
                if f < 0.0 or f > m:
                    t0, t1 = 1.0, 0.0
            else:
                ta, tb = (0.0 - f) / d, (m - f) / d
                if ta > tb:
                    ta, tb = tb, ta
                t0, t1 = max(t0, ta), min(t1, tb)
        if t0 > t1:
            continue
        x, y = fx0 + t0 * ddx, fy0 + t0 * ddy
        cx, cy = min(max(int(x), 0), nx - 1), min(max(int(y), 0), ny - 1)
        ex_, ey_ = min(max(int(fx0 + t1 * ddx), 0), nx - 1), min(max(int(fy0 + t1 * ddy), 0), ny - 1)
        sx = 1 if ddx > 0 else -1
        sy = 1 if ddy > 0 else -1
        tdx = abs(1.0 / ddx) if abs(ddx) > 1e-15 else 1e30
        tdy = abs(1.0 / ddy) if abs(ddy) > 1e-15 else 1e30
        if abs(ddx) > 1e-15:
            tmx = t0 + ((cx + (1 if sx > 0 else 0)) - x) / ddx
        else:
            tmx = 1e30
        if abs(ddy) > 1e-15:
            tmy = t0 + ((cy + (1 if sy > 0 else 0)) - y) / ddy
        else:
            tmy = 1e30
        hit = False
        steps = 0
        while True:
            c = cx * ny + cy
            for q in range(start[c], start[c + 1]):
                e = ids[q]
                if _crosses(ax, ay, bx, by, ea[e, 0], ea[e, 1], eb[e, 0], eb[e, 1]):
                    hit = True
                    break
            if hit or (cx == ex_ and cy == ey_) or steps > nx + ny + 2:
                break
            if tmx < tmy:
                cx += sx
                tmx += tdx
            else:
                cy += sy
                tmy += tdy
            if cx < 0 or cy < 0 or cx >= nx or cy >= ny:
                break
            steps += 1
        out[k] = not hit
    return out


def _maybe_free(a, b, ii, jj, ea, eb, lo, cell, shape, start, ids):
    if len(a) == 0 or len(ea) == 0:
        return ii, jj
    ok = _maybe_free_kernel(np.ascontiguousarray(a), np.ascontiguousarray(b), ea, eb, lo, float(cell), shape,
                            start, ids)
    return ii[ok], jj[ok]


class RoutePlanner:
    """Shortest planar routes around the static obstacles of a world.

    ``static_obstacles``: a sequence of obstacle specs as ``World.obstacle_specs`` holds them (dicts with
    ``shape`` circle | box | polygon, ``size``, ``centre`` (3,), ``height`` [m, may be inf]), or of
    ``guidance.potential_field.PolygonObstacle`` prisms. ``ground_z`` is the NED z the heights stand on.
    """

    def __init__(self, static_obstacles=(), ground_z: float = 0.0):
        import shapely

        self._shapes = []  # ((geometry, kind), z_top NED)
        for ob in static_obstacles:
            if isinstance(ob, dict):
                h = float(ob.get("height", math.inf))
                z_top = ground_z - h if math.isfinite(h) else -math.inf
                c = np.asarray(ob["centre"], dtype=float)
                size = ob["size"]
                if ob["shape"] == "circle":
                    self._shapes.append((((float(c[0]), float(c[1])), float(size["radius"])), "circle", z_top))
                elif ob["shape"] == "box":
                    hx, hy = size["half_extents"]
                    yaw = math.radians(size.get("yaw_deg", 0.0))
                    corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
                    cs, sn = math.cos(yaw), math.sin(yaw)
                    xy = corners @ np.array([[cs, -sn], [sn, cs]]).T + c[:2]
                    self._shapes.append((shapely.Polygon(xy), "polygon", z_top))
                else:
                    self._shapes.append((shapely.Polygon(np.asarray(size["vertices"], dtype=float)), "polygon", z_top))
            elif hasattr(ob, "vertices") and hasattr(ob, "z_top"):
                self._shapes.append((shapely.Polygon(np.asarray(ob.vertices, dtype=float)), "polygon",
                                     float(ob.z_top)))
            else:
                raise UserError(f"RoutePlanner: unknown obstacle {ob!r}")
        self._cache = {}
        self.last_notes: list[str] = []  # what the last plan had to change (a start or goal moved out)

    @classmethod
    def from_world(cls, world) -> "RoutePlanner":
        """The planner of a ``mission.world.World``: its obstacles that do not move."""
        moving = getattr(world, "_moving", {})
        ground = getattr(getattr(world.scenario, "world", None), "ground_z_m", 0.0) or 0.0
        return cls([s for s in world.obstacle_specs if s["id"] not in moving], ground_z=float(ground))

    def __len__(self):
        return len(self._shapes)

    def graph(self, inflate: float, z_level: float | None = None) -> _Graph:
        """The (cached) graph of the obstacles inflated by ``inflate``, those whose top is above NED z
        ``z_level`` (None: all)."""
        if z_level is None:
            keep = tuple(range(len(self._shapes)))
        else:
            keep = tuple(k for k, (_, _, z_top) in enumerate(self._shapes) if z_top < z_level)
        key = (round(float(inflate), 6), keep)
        g = self._cache.get(key)
        if g is None:
            g = _Graph([(self._shapes[k][0], self._shapes[k][1]) for k in keep], float(inflate))
            if len(self._cache) > 32:
                self._cache.clear()
            self._cache[key] = g
        return g

    def blocks(self, a, b, radius: float, clearance: float, planar: bool) -> bool:
        """True if the straight leg a -> b (3,) enters an obstacle inflated by radius + clearance."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        g = self.graph(radius + clearance, self._z_level(a, b, radius + clearance, planar))
        return not bool(g.visible(a[None, :2], b[None, :2])[0])

    @staticmethod
    def _z_level(a, b, inflate, planar):
        if planar:
            return None
        # an obstacle matters if its top is above the lower of the two altitudes minus the inflation
        return max(a[2], b[2]) + inflate

    def plan(self, start, goal, radius: float, clearance: float, planar: bool) -> np.ndarray:
        """Waypoints (N, 3) from ``start`` to ``goal`` (NED) around the obstacles inflated by
        ``radius + clearance``: the start first, the goal last, z interpolated along the route. A start or
        goal inside an inflated obstacle is moved to the nearest free point (``last_notes`` says so; the
        original start stays the first point). Raises ``NoRoute`` when the goal cannot be reached."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        start, goal = np.asarray(start, dtype=float).reshape(3), np.asarray(goal, dtype=float).reshape(3)
        if not (np.all(np.isfinite(start)) and np.all(np.isfinite(goal))):
            raise UserError(f"plan: start and goal must be finite, got {start} and {goal}")
        inflate = float(radius) + float(clearance)
        if not inflate >= 0:
            raise UserError(f"plan: radius + clearance must be >= 0, got {inflate}")
        self.last_notes = []
        g = self.graph(inflate, self._z_level(start, goal, inflate, planar))
        s_xy, d_s = g.free_point(start[:2])
        if s_xy is None:
            raise NoRoute(start, "the start is deep inside an inflated obstacle, no free point near it")
        if d_s > 0:
            self.last_notes.append(f"start moved {d_s:.2f} m out of an inflated obstacle")
        g_xy, d_g = g.free_point(goal[:2])
        if g_xy is None:
            raise NoRoute(goal, "the goal is deep inside an inflated obstacle, no free point near it")
        if d_g > 0:
            self.last_notes.append(f"goal moved {d_g:.2f} m out of an inflated obstacle")
        if bool(g.visible(s_xy[None], g_xy[None])[0]):
            path = np.array([s_xy, g_xy])
        else:
            v = len(g.xy)
            S, G = v, v + 1
            ii, jj, w = g.edges
            extra_i, extra_j, extra_w = [], [], []
            for idx, p in ((S, s_xy), (G, g_xy)):
                d = g.xy - p[None]
                cand = np.flatnonzero(_tangent(-d, g.xy, g.prev, g.next))
                if len(cand):
                    ok = cand[g.visible(np.repeat(p[None], len(cand), axis=0), g.xy[cand])]
                    extra_i.append(np.full(len(ok), idx))
                    extra_j.append(ok)
                    extra_w.append(np.hypot(*(g.xy[ok] - p[None]).T))
            if extra_i:
                ei, ej, ew = np.concatenate(extra_i), np.concatenate(extra_j), np.concatenate(extra_w)
            else:
                ei = ej = np.zeros(0, dtype=np.int64)
                ew = np.zeros(0)
            m = coo_matrix((np.concatenate([w, ew]), (np.concatenate([ii, ei]), np.concatenate([jj, ej]))),
                           shape=(v + 2, v + 2)).tocsr()
            dist, pred = dijkstra(m, directed=False, indices=S, return_predecessors=True)
            if not np.isfinite(dist[G]):
                enclosed = not bool(np.any(ej[ei == G])) if len(ei) else True
                why = ("the goal is enclosed by obstacles" if enclosed else
                       "no free path between the start and the goal")
                raise NoRoute(goal, why)
            order = [G]
            while order[-1] != S:
                order.append(int(pred[order[-1]]))
            order.reverse()
            allxy = np.vstack([g.xy, s_xy[None], g_xy[None]])
            path = allxy[order]
        pts = path
        if d_s > 0:
            pts = np.vstack([start[:2][None], pts])
        seg = np.hypot(*np.diff(pts, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        frac = s / s[-1] if s[-1] > 0 else np.zeros_like(s)
        z = start[2] + frac * (goal[2] - start[2])
        return np.column_stack([pts, z])

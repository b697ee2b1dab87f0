"""The world of a scenario, converted once to local NED: origin, obstacles (static or moving along a
path), wind and fans, and the geodetic → NED conversion of every lat/lon field (pymap3d, about the origin).
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.guidance import potential_field as pf
from swarmgnc.mission.route import Route
from swarmgnc.vehicles.wind import Fan, WindParams


class World:
    def __init__(self, scenario):
        self.scenario = scenario
        w = scenario.world
        self.origin = w.origin
        self.ground_z = float(w.ground_z_m)  # NED z of the flat ground
        self.wind = WindParams(mean=w.wind.mean, gust_model=w.wind.gust_model, gust_sigma=w.wind.gust_sigma,
                               gust_scale=w.wind.gust_scale,
                               fans=[Fan(position=f.position, direction=f.direction, speed=f.speed, diameter=f.diameter,
                                         width=f.width) for f in w.wind.fans])
        self.obstacle_specs = []
        self._moving = {}
        for o in w.obstacles:
            spec = {"id": o.id, "shape": o.shape, "height": float(o.height)}
            if o.shape == "circle":
                spec["size"] = {"radius": float(o.radius)}
            elif o.shape == "box":
                spec["size"] = {"half_extents": (0.5 * o.size[0], 0.5 * o.size[1]), "yaw_deg": o.yaw_deg}
            else:
                verts = self.polygon(o.vertices, o.vertices_ll)
                try:  # checked here, at load time, not at the first step of a run
                    pf.PolygonObstacle(verts)
                except UserError as exc:
                    raise UserError(f"world.obstacles.{o.id}.{exc}") from None
                spec["size"] = {"vertices": [tuple(map(float, v)) for v in verts]}
            if o.path is not None:
                pts = self.points(o.path.waypoints, None, o.path.waypoints_ll)
                if o.path.mode == "back_and_forth":
                    pts = np.vstack([pts, pts[-2::-1]])
                route = Route(pts, closed=(o.path.mode == "loop"))
                self._moving[o.id] = (route, o.path.speed, o.path.start_s, o.path.mode)
                centre = route.points[0]
            elif o.shape == "polygon":
                centre = np.array([*np.mean(np.array(spec["size"]["vertices"]), axis=0), 0.0])
            else:
                centre = self.point(o.position, None) if o.position is not None else self.point(None, None, o.position_ll)
            spec["centre"] = np.asarray(centre, dtype=float)
            self.obstacle_specs.append(spec)

    # --- geodesy: done once, here; nothing downstream sees degrees
    def _ned(self, lat, lon, alt):
        import pymap3d

        o = self.origin
        if o is None:
            raise UserError("world.origin: needed to convert latitude/longitude")
        n, e, d = pymap3d.geodetic2ned(lat, lon, alt, o.lat_deg, o.lon_deg, o.alt_m)
        return np.array([n, e, d], dtype=float)

    def point(self, ned=None, lla=None, ll=None) -> np.ndarray | None:
        if ned is not None:
            return np.asarray(ned, dtype=float)
        if lla is not None:
            return self._ned(*lla)
        if ll is not None:
            p = self._ned(ll[0], ll[1], self.origin.alt_m)
            p[2] = 0.0
            return p
        return None

    def points(self, ned=None, lla=None, ll=None) -> np.ndarray:
        if ned is not None:
            return np.asarray(ned, dtype=float).reshape(-1, 3)
        if lla is not None:
            return np.array([self._ned(*p) for p in lla])
        return np.array([self.point(None, None, p) for p in ll])

    def polygon(self, ne=None, ll=None) -> np.ndarray:
        if ne is not None:
            return np.asarray(ne, dtype=float).reshape(-1, 2)
        return np.array([self.point(None, None, p)[:2] for p in ll])

    def initial_pose(self, spec):
        ini = spec.initial
        pos = self.point(ini.position, ini.position_lla, ini.position_ll)
        if spec.kind_info.planar:
            pos = pos.copy()
            pos[2] = self.ground_z
        return pos, math.radians(ini.yaw_deg)

    # --- obstacles over time
    def obstacle_position(self, spec, t):
        """Centre (3,) and velocity (3,) of an obstacle at time t."""
        mv = self._moving.get(spec["id"])
        if mv is None:
            return spec["centre"], np.zeros(3)
        route, speed, start, mode = mv
        s = max(0.0, t - start) * speed
        if mode == "loop" and route.length > 0:
            s = s % route.length
        moving = t >= start and (mode == "loop" or s < route.length)
        p, tangent = route.at(s)
        return p, (tangent * speed if moving else np.zeros(3))

    def obstacles_at(self, t):
        """The potential field's obstacles at time t, and each obstacle's centre (for the record)."""
        if not self._moving and getattr(self, "_last", None) is not None:
            return self._last  # nothing moves: the same obstacles every step
        centres, vels, radii, halfh = [], [], [], []
        polygons = []
        positions = {}
        for spec in self.obstacle_specs:
            p, v = self.obstacle_position(spec, t)
            positions[spec["id"]] = p
            h = spec["height"]
            z_top, z_bottom = (-h, 0.0) if math.isfinite(h) else (-math.inf, math.inf)
            if spec["shape"] == "circle":
                centres.append([p[0], p[1], 0.5 * (z_top + z_bottom) if math.isfinite(h) else 0.0])
                vels.append([v[0], v[1], 0.0])
                radii.append(spec["size"]["radius"])
                halfh.append(0.5 * h if math.isfinite(h) else math.inf)
            elif spec["shape"] == "box":
                hx, hy = spec["size"]["half_extents"]
                polygons.append(pf.PolygonObstacle.box(p[:2], (2 * hx, 2 * hy), math.radians(spec["size"]["yaw_deg"]),
                                                       z_top, z_bottom, velocity=v))
            else:
                verts = np.array(spec["size"]["vertices"]) + (p[:2] - spec["centre"][:2])
                polygons.append(pf.PolygonObstacle(verts, v, z_top, z_bottom))
        obs = pf.Obstacles(np.array(centres).reshape(-1, 3), np.array(vels).reshape(-1, 3), np.array(radii),
                           np.array(halfh), tuple(polygons))
        self._last = (obs, positions)
        return obs, positions

    def clearances(self, p, radii) -> np.ndarray:
        """Each robot's smallest clearance (m) to any obstacle at the last ``obstacles_at`` time."""
        obs, _ = self._last
        out = np.full(len(p), np.inf)
        for c, r, hh in zip(obs.positions, obs.radii, obs.half_heights):
            dz = np.maximum(np.abs(p[:, 2] - c[2]) - hh, 0.0) if math.isfinite(hh) else 0.0
            dxy = np.hypot(p[:, 0] - c[0], p[:, 1] - c[1]) - r
            d = np.where(dz > 0, np.hypot(np.maximum(dxy, 0.0), dz), dxy)
            out = np.minimum(out, d - radii)
        for poly in obs.polygons:
            closest, inside = poly.closest_points(p)
            d = np.linalg.norm(closest - p, axis=1)
            out = np.minimum(out, np.where(inside, -d, d) - radii)
        return out

"""Survey (area-coverage) planning for a team of drones with down-looking cameras.

A polygon — in local metres (north, east) or in latitude/longitude converted about an origin — is split
among k drones with straight cuts parallel to the survey lanes (so each drone gets whole lanes), in
equal areas or in proportion to each drone's speed. Each part is covered with a lawn-mower
(boustrophedon) pattern whose lane spacing and photo spacing come from the camera footprint at the
survey altitude and the side and forward overlaps. The visit order of each drone starts and ends above
its launch point. Coverage can be checked as the fraction of the polygon inside the union of the photo
footprints.

Frames and units: NED, metres; polygon coordinates are (north, east); headings in radians from north
toward east. The camera looks straight down with its image width (horizontal field of view) across the
lane and its image height (vertical field of view) along the lane. Geometry with shapely.

Typical use::

    spec = SurveySpec(altitude_m=60.0, camera=CameraSpec(hfov_deg=73.7, vfov_deg=53.1))
    plan = plan_survey(vertices_ne, launch_points_ned, spec)
    plan.drones[0].waypoints        # (N, 3) NED at z = −altitude, starting and ending above launch
    plan.drones[0].photo_points     # (P, 3) NED, in the order they are taken
    plan.coverage_fraction()        # 1.0 when every point of the polygon is photographed
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from swarmgnc.core.errors import UserError

SWEEP_METHODS = ("min_width", "longest_side")
SPLIT_METHODS = ("equal_area", "speed")


@dataclass(frozen=True)
class CameraSpec:
    """A down-looking camera: horizontal (across-lane) and vertical (along-lane) fields of view [deg].

    Defaults: a 3:2 sensor with an 84° diagonal field of view (a DJI Phantom 4 Pro-like camera),
    i.e. 73.7° × 53.1°. The paper does not give its camera; this is our choice.
    """

    hfov_deg: float = 73.7
    vfov_deg: float = 53.1

    def __post_init__(self):
        for name in ("hfov_deg", "vfov_deg"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0 < value < 180):
                raise UserError(f"camera.{name}: must be in (0, 180) degrees, got {value!r}")

    def footprint(self, altitude_m: float) -> tuple[float, float]:
        """Ground footprint (width across the lane, length along the lane) [m] at ``altitude_m``."""
        return (2.0 * altitude_m * math.tan(math.radians(self.hfov_deg) / 2.0),
                2.0 * altitude_m * math.tan(math.radians(self.vfov_deg) / 2.0))


@dataclass(frozen=True)
class SurveySpec:
    """How to survey: altitude above the launch plane [m], camera, overlaps in [0, 1), the lane
    direction (``lane_heading_deg`` from north toward east, or chosen by ``sweep``: ``"min_width"`` —
    lanes across the polygon's minimum width, fewest turns — or ``"longest_side"`` — lanes parallel to
    its longest side) and how to split the area (``"equal_area"`` or ``"speed"``: in proportion to each
    drone's speed, so that they finish together)."""

    altitude_m: float
    camera: CameraSpec = field(default_factory=CameraSpec)
    side_overlap: float = 0.2
    forward_overlap: float = 0.2
    lane_heading_deg: float | None = None
    sweep: str = "min_width"
    split: str = "equal_area"

    def __post_init__(self):
        if not (isinstance(self.altitude_m, (int, float)) and math.isfinite(self.altitude_m) and self.altitude_m > 0):
            raise UserError(f"altitude_m: must be a positive number of metres, got {self.altitude_m!r}")
        for name in ("side_overlap", "forward_overlap"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 <= value < 1):
                raise UserError(f"{name}: must be in [0, 1), got {value!r}")
        if self.lane_heading_deg is not None and not math.isfinite(self.lane_heading_deg):
            raise UserError(f"lane_heading_deg: must be finite, got {self.lane_heading_deg!r}")
        if self.sweep not in SWEEP_METHODS:
            raise UserError(f"sweep: expected one of {', '.join(SWEEP_METHODS)}, got {self.sweep!r}")
        if self.split not in SPLIT_METHODS:
            raise UserError(f"split: expected one of {', '.join(SPLIT_METHODS)}, got {self.split!r}")
        if not isinstance(self.camera, CameraSpec):
            raise UserError("camera: expected a CameraSpec")

    @property
    def footprint(self) -> tuple[float, float]:
        return self.camera.footprint(self.altitude_m)

    @property
    def lane_spacing(self) -> float:
        """Distance between neighbouring lanes [m]: footprint width × (1 − side overlap)."""
        return self.footprint[0] * (1.0 - self.side_overlap)

    @property
    def photo_spacing(self) -> float:
        """Distance between photos along a lane [m]: footprint length × (1 − forward overlap)."""
        return self.footprint[1] * (1.0 - self.forward_overlap)


@dataclass(frozen=True, eq=False)
class DroneSurvey:
    """One drone's share: its ``part`` of the polygon (north/east) and its ``area_m2``; ``waypoints``
    (N, 3) NED at z = −altitude, from above the launch point through the lanes and back;
    ``photo_points`` (P, 3) NED in the order they are taken, with their ground ``footprints``
    (shapely polygons, north/east); ``path_length_m`` along the waypoints (climb and descent not
    included); ``lanes`` the number of lanes flown."""

    drone: int
    part: object
    area_m2: float
    waypoints: np.ndarray
    photo_points: np.ndarray
    footprints: list
    path_length_m: float
    lanes: int

    def flight_time_s(self, speed_m_s: float) -> float:
        """Time to fly the waypoints at a constant speed (turns and accelerations not modelled)."""
        return self.path_length_m / speed_m_s


@dataclass(frozen=True, eq=False)
class SurveyPlan:
    """The plan for the team: the ``polygon`` (north/east), the lane ``heading`` [rad], the footprint
    and spacings [m], and one ``DroneSurvey`` per drone (in the order of the launch points given)."""

    polygon: Polygon
    heading: float
    footprint: tuple[float, float]
    lane_spacing: float
    photo_spacing: float
    drones: list

    @property
    def photos(self) -> int:
        return sum(len(d.photo_points) for d in self.drones)

    @property
    def footprints(self) -> list:
        return [f for d in self.drones for f in d.footprints]

    def coverage_fraction(self) -> float:
        return coverage_fraction(self.polygon, self.footprints)


# --------------------------------------------------------------------------------------------------
# Polygons

def survey_polygon(vertices, name: str = "polygon") -> Polygon:
    """A validated shapely polygon from (K, 2) (north, east) vertices [m]."""
    v = np.asarray(vertices, dtype=float) if len(vertices) else np.zeros((0, 2))
    if v.ndim != 2 or v.shape[1] != 2:
        raise UserError(f"{name}: expected a list of (north, east) pairs, got shape {v.shape}")
    if len(v) < 3:
        raise UserError(f"{name}: needs at least 3 vertices, got {len(v)}")
    if not np.all(np.isfinite(v)):
        raise UserError(f"{name}: contains NaN or infinite coordinates")
    poly = Polygon(v)
    if not poly.is_valid:
        raise UserError(f"{name}: the polygon is self-intersecting or otherwise invalid "
                        f"({shapely.is_valid_reason(poly)})")
    scale = max(float(np.ptp(v[:, 0])), float(np.ptp(v[:, 1])), 1e-300)
    if poly.area <= 1e-9 * scale * scale:
        raise UserError(f"{name}: the polygon is degenerate (zero area)")
    return poly


def geodetic_to_ned_polygon(lat_lon_deg, origin) -> np.ndarray:
    """(K, 2) latitude/longitude [deg] to (K, 2) north/east [m] about ``origin`` = (lat, lon, alt)
    [deg, deg, m] (on the origin's altitude; pymap3d's WGS-84 NED)."""
    import pymap3d

    ll = np.asarray(lat_lon_deg, dtype=float)
    if ll.ndim != 2 or ll.shape[1] != 2:
        raise UserError(f"polygon: expected a list of (lat, lon) pairs, got shape {ll.shape}")
    if np.any(np.abs(ll[:, 0]) > 90) or np.any(np.abs(ll[:, 1]) > 180):
        raise UserError("polygon: latitude must be within ±90° and longitude within ±180°")
    lat0, lon0, alt0 = (float(x) for x in origin)
    n, e, _ = pymap3d.geodetic2ned(ll[:, 0], ll[:, 1], np.full(len(ll), alt0), lat0, lon0, alt0)
    return np.column_stack([n, e])


def _rotate(xy: np.ndarray, angle: float) -> np.ndarray:
    """Rotate (K, 2) north/east points by ``angle`` [rad] from north toward east."""
    c, s = math.cos(angle), math.sin(angle)
    return xy @ np.array([[c, s], [-s, c]])


def _rotate_geom(geom, angle: float):
    c, s = math.cos(angle), math.sin(angle)
    return shapely.affinity.affine_transform(geom, [c, -s, s, c, 0.0, 0.0])


def lane_heading(polygon: Polygon, method: str = "min_width") -> float:
    """Lane direction [rad, from north toward east, in [0, π)].

    ``"min_width"``: lanes parallel to the convex-hull edge across which the polygon is narrowest
    (rotating calipers), which minimises the number of lanes and turns. ``"longest_side"``: lanes
    parallel to the polygon's longest side.
    """
    if method not in SWEEP_METHODS:
        raise UserError(f"sweep: expected one of {', '.join(SWEEP_METHODS)}, got {method!r}")
    ring = np.asarray(polygon.exterior.coords)[:-1] if method == "longest_side" else \
        np.asarray(polygon.convex_hull.exterior.coords)[:-1]
    edges = np.roll(ring, -1, axis=0) - ring
    lengths = np.linalg.norm(edges, axis=1)
    if method == "longest_side":
        e = edges[int(np.argmax(lengths))]
    else:
        hull = ring
        best, e = math.inf, edges[0]
        for edge, length in zip(edges, lengths):
            if length <= 0:
                continue
            normal = np.array([-edge[1], edge[0]]) / length
            width = float(np.ptp(hull @ normal))
            if width < best - 1e-9:
                best, e = width, edge
    return math.atan2(e[1], e[0]) % math.pi


def split_polygon(polygon: Polygon, weights, heading: float) -> list:
    """Split ``polygon`` into ``len(weights)`` parts of areas proportional to ``weights`` with straight
    cuts parallel to the lanes (direction ``heading``). Parts are returned in order across the lanes
    (increasing coordinate along the sweep direction, heading + 90°)."""
    w = np.asarray(weights, dtype=float).reshape(-1)
    if len(w) == 0 or np.any(~np.isfinite(w)) or np.any(w <= 0):
        raise UserError("weights: need at least one positive weight per drone")
    local = _rotate_geom(polygon, -heading)
    xmin, ymin, xmax, ymax = local.bounds
    pad = 1.0 + (xmax - xmin)
    total = local.area

    def below(y):
        return local.intersection(box(xmin - pad, ymin - 1.0, xmax + pad, y))

    cuts = [ymin]
    for frac in np.cumsum(w)[:-1] / w.sum():
        lo, hi = cuts[-1], ymax
        # the area below a cut grows monotonically with the cut: bisection to far below 1e-6 of the area
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if below(mid).area < frac * total:
                lo = mid
            else:
                hi = mid
            if hi - lo < 1e-9 * max(1.0, ymax - ymin):
                break
        cuts.append(0.5 * (lo + hi))
    cuts.append(ymax)
    parts = []
    for y0, y1 in zip(cuts[:-1], cuts[1:]):
        piece = local.intersection(box(xmin - pad, y0, xmax + pad, y1)) if len(w) > 1 else local
        parts.append(_rotate_geom(piece, heading))
    return parts


def coverage_fraction(polygon: Polygon, footprints) -> float:
    """Fraction of ``polygon``'s area inside the union of ``footprints`` (shapely polygons)."""
    if not footprints:
        return 0.0
    covered = shapely.union_all(list(footprints))
    return float(polygon.intersection(covered).area / polygon.area)


# --------------------------------------------------------------------------------------------------
# Lawn-mower pattern

def _evenly(lo: float, hi: float, size: float, spacing: float) -> np.ndarray:
    """Centres of footprints of ``size`` covering [lo, hi] with neighbours at most ``spacing`` apart."""
    extent = hi - lo
    if extent <= size:
        return np.array([0.5 * (lo + hi)])
    count = int(math.ceil((extent - size) / spacing - 1e-9)) + 1
    return np.linspace(lo + 0.5 * size, hi - 0.5 * size, count)


def _intervals(geom) -> list[tuple[float, float]]:
    """Sorted, merged x-intervals of the pieces of a geometry (in the lane frame)."""
    pieces = [g for g in getattr(geom, "geoms", [geom]) if not g.is_empty and g.area > 0]
    spans = sorted((g.bounds[0], g.bounds[2]) for g in pieces)
    merged = []
    for a, b in spans:
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], b))
        else:
            merged.append((a, b))
    return merged


def _lanes(part_local, width: float, length: float, lane_spacing: float, photo_spacing: float):
    """Lanes of one part in the lane frame (x along the lanes): a list of (y, photo x positions)."""
    if part_local.is_empty or part_local.area <= 0:
        return []
    xmin, ymin, xmax, ymax = part_local.bounds
    lanes = []
    for y in _evenly(ymin, ymax, width, lane_spacing):
        strip = part_local.intersection(box(xmin - 1.0, y - 0.5 * width, xmax + 1.0, y + 0.5 * width))
        xs = [x for a, b in _intervals(strip) for x in _evenly(a, b, length, photo_spacing)]
        if xs:
            lanes.append((float(y), np.array(sorted(xs))))
    return lanes


def _tour(lanes, launch_local):
    """Boustrophedon visit order from and back to the launch point: the shortest of the four choices
    (first lane at either end, first pass in either direction). Returns (lane, reversed) pairs."""
    best, best_order = math.inf, []
    for from_end, flip_first in itertools.product((False, True), repeat=2):
        idx = list(range(len(lanes)))[::-1] if from_end else list(range(len(lanes)))
        order = [(i, (k % 2 == 1) != flip_first) for k, i in enumerate(idx)]
        pts = [launch_local]
        for i, rev in order:
            y, xs = lanes[i]
            ends = [xs[0], xs[-1]][::-1] if rev else [xs[0], xs[-1]]
            pts += [np.array([ends[0], y]), np.array([ends[1], y])]
        pts.append(launch_local)
        length = float(np.sum(np.linalg.norm(np.diff(np.array(pts), axis=0), axis=1)))
        if length < best - 1e-9:
            best, best_order = length, order
    return best_order


def _plan_part(drone, part, heading, launch, spec: SurveySpec) -> DroneSurvey:
    width, length = spec.footprint
    z = -spec.altitude_m
    part_local = _rotate_geom(part, -heading)
    launch_local = _rotate(np.asarray(launch[:2], dtype=float)[None], -heading)[0]
    lanes = _lanes(part_local, width, length, spec.lane_spacing, spec.photo_spacing)
    route, photos = [launch_local], []
    for i, rev in _tour(lanes, launch_local):
        y, xs = lanes[i]
        xs = xs[::-1] if rev else xs
        photos += [(x, y) for x in xs]
        route.append(np.array([xs[0], y]))
        if len(xs) > 1:
            route.append(np.array([xs[-1], y]))
    route.append(launch_local)
    route_ne = _rotate(np.array(route), heading)
    waypoints = np.column_stack([route_ne, np.full(len(route_ne), z)])
    photos_local = np.array(photos).reshape(-1, 2)
    photo_ne = _rotate(photos_local, heading)
    photo_points = np.column_stack([photo_ne, np.full(len(photo_ne), z)])
    footprints = [_rotate_geom(box(x - 0.5 * length, y - 0.5 * width, x + 0.5 * length, y + 0.5 * width), heading)
                  for x, y in photos_local]
    path = float(np.sum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1))) if len(waypoints) > 1 else 0.0
    return DroneSurvey(drone=drone, part=part, area_m2=float(part.area), waypoints=waypoints,
                       photo_points=photo_points, footprints=footprints, path_length_m=path, lanes=len(lanes))


MAX_PHOTOS = 100_000


def plan_survey(vertices, launch_points, spec: SurveySpec, speeds=None) -> SurveyPlan:
    """Plan a survey of the polygon ``vertices`` ((K, 2) north/east [m]; see
    ``geodetic_to_ned_polygon`` for lat/lon) by the drones launched at ``launch_points`` ((k, 3) NED
    [m], or (k, 2) north/east).

    The polygon is split into k parts (``spec.split``; ``speeds`` (k,) [m/s] are required for
    ``"speed"``), one per drone: parts are laid out across the lanes and given to the drones in the
    order of their launch points along the same axis, so transits do not cross. Returns a
    ``SurveyPlan`` whose ``drones`` follow the order of ``launch_points``.
    """
    polygon = survey_polygon(vertices)
    photos = polygon.area / (spec.lane_spacing * spec.photo_spacing)
    if photos > MAX_PHOTOS:  # a lane plan this size would not fit in memory, nor a flight in a day
        width, length = spec.footprint
        raise UserError(f"altitude_m: {spec.altitude_m:g} m gives a {width:.3g} × {length:.3g} m photo footprint: "
                        f"the {polygon.area:.3g} m² area would need about {photos:.2g} photos (at most "
                        f"{MAX_PHOTOS:,}); fly higher or survey a smaller area")
    launch = np.asarray(launch_points, dtype=float)
    if launch.ndim == 1:
        launch = launch[None]
    if launch.ndim != 2 or launch.shape[1] not in (2, 3) or len(launch) == 0 or not np.all(np.isfinite(launch)):
        raise UserError(f"launch_points: expected one finite (north, east[, down]) point per drone, "
                        f"got shape {launch.shape}")
    k = len(launch)
    if spec.split == "speed":
        if speeds is None:
            raise UserError("speeds: required when split is 'speed'")
        weights = np.asarray(speeds, dtype=float).reshape(-1)
        if len(weights) != k or np.any(~np.isfinite(weights)) or np.any(weights <= 0):
            raise UserError(f"speeds: expected {k} positive speeds, one per drone")
    else:
        weights = np.ones(k)
    heading = math.radians(spec.lane_heading_deg) if spec.lane_heading_deg is not None else \
        lane_heading(polygon, spec.sweep)
    # drones sorted across the lanes take the parts in the same order (their weights follow them)
    across = _rotate(launch[:, :2], -heading)[:, 1]
    order = np.argsort(across, kind="stable")
    parts = split_polygon(polygon, weights[order], heading)
    drones = [None] * k
    for part, d in zip(parts, order):
        drones[d] = _plan_part(int(d), part, heading, launch[d], spec)
    return SurveyPlan(polygon=polygon, heading=heading, footprint=spec.footprint,
                      lane_spacing=spec.lane_spacing, photo_spacing=spec.photo_spacing, drones=drones)

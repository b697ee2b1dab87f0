"""Velocity-aware potential-field guidance for a team of robots (MATH_SPEC §6.1–6.4, §6.6).

Every robot is attracted to its target in position and velocity (§6.1, Ge & Cui's form with m = n = 2)
and repelled by every other robot and every obstacle, static or moving, with Ge & Cui's velocity-aware
repulsion and its activation conditions (§6.2). The total force drives a virtual reference point per
robot with acceleration and speed limits and a leash to the robot (§6.3); the outputs for each kind of
controller follow §6.4. The remedies of §6.6 that make the field usable in practice are on by
default: smooth activation in the closing speed, a taper near the influence distance, a static
(Khatib) barrier close to the body, norm saturation, an ellipsoidal metric between drones (downwash),
and local-minimum detection with a tangential "vortex" escape force. The force-to-reference mapping and
these remedies are derived in swarmgnc's MATH_SPEC (§6.3, §6.6), not the cited paper's exact law.

Frames and units: world NED (x north, y east, z down), SI. Forces are accelerations (m/s²) — with η in
m³/s² both attraction and repulsion are accelerations. Headings from north toward east (rad).

A step costs a few compiled calls over all robots: robot neighbours come from a hashed uniform grid
(``_grid_pairs``; a ``scipy.spatial.cKDTree`` for teams spread too wide for it, and for obstacles)
searched only within the distance where a repulsion can act, so the cost grows as N, not N².

Typical use::

    guidance = PotentialFieldGuidance(PotentialFieldParams(), planar=[False] * 3, radii=[0.3] * 3)
    out = guidance.step(RobotStates(p, v), Targets(p_tar, v_tar), Obstacles.spheres(...), dt=0.05)
    out.p_ref, out.v_ref, out.a_ref        # PID set-point and feed-forwards (§6.4)
    out.bs_jet                             # (N, 5, 3) jets of the §6.5 reference model, BS drones
    out.v_d, out.psi_d, out.omega_d        # ground-robot commands (§6.4)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np
from scipy.spatial import cKDTree

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import pack, params_layout
from swarmgnc.guidance.reference_model import ReferenceModel, reference_model_jet, reference_model_step


_FLOAT64 = np.dtype(np.float64)  # compared with dtypes: quicker than with the type np.float64



@dataclass(frozen=True)
class PotentialFieldParams:
    """Gains and limits of one robot's potential field. Defaults: MATH_SPEC §6.1–6.3 (indoor drones).

    Attraction (§6.1): ``f_A = 2 K_p δ_p + 2 K_v δ_v`` with ``K_p = diag(k_p_xy, k_p_xy, k_p_z)`` [s⁻²]
    and ``K_v = diag(k_v_xy, k_v_xy, k_v_z)`` [s⁻¹].
    Repulsion (§6.2): ``eta`` [m³/s²], influence distance ``rho_0`` [m], assumed braking deceleration
    ``a_max`` [m/s²].
    Reference (§6.3): acceleration limits ``a_lim_xy``/``a_lim_z`` [m/s²], speed limits
    ``v_lim_xy``/``v_lim_z`` [m/s], leash ``l_max`` [m].
    Remedies (§6.6): ``v_eps`` [m/s] of the smooth activation h(v_RO) (0 disables it);
    ``taper_fraction`` of rho_0 over which the force fades to 0 at Δ = rho_0 (0 disables it);
    static barrier within clearance ``rho_static`` [m] with gain ``eta_static`` [m³/s²] (0 disables);
    ``z_scale`` multiplies vertical offsets between two drones (ellipsoidal metric, < 1 widens the
    vertical safety distance); emergency push sideways ``emergency_side_gain`` (× a_lim along the
    relative velocity's normal part); local minimum when ‖f_tot‖ < ``f_stuck`` [m/s²] while
    ‖δ_p‖ > ``p_stuck`` [m] for more than ``t_stuck`` [s], then a vortex force of ``vortex_gain`` ×
    the repulsion, rotated +90° (``vortex_side`` = +1) or −90° (−1) about the down axis, for at most
    ``t_escape`` [s].
    Ground robots (§6.4): below ``v_min`` [m/s] the heading is held and ω_d = 0.
    ``repulsion_from_measured``: evaluate the repulsion at the robot's measured state (safer; §6.3 allows
    it) instead of at the virtual reference.
    """

    k_p_xy: float = 1.0
    k_p_z: float = 1.0
    k_v_xy: float = 1.0
    k_v_z: float = 1.0
    eta: float = 0.2
    rho_0: float = 1.0
    a_max: float = 2.0
    a_lim_xy: float = 3.0
    a_lim_z: float = 3.0
    v_lim_xy: float = 1.5
    v_lim_z: float = 1.0
    l_max: float = 1.0
    v_eps: float = 0.1
    taper_fraction: float = 0.2
    rho_static: float = 0.3
    eta_static: float = 0.2
    z_scale: float = 0.6
    emergency_side_gain: float = 0.5
    f_stuck: float = 0.05
    p_stuck: float = 0.3
    t_stuck: float = 1.0
    t_escape: float = 8.0
    vortex_gain: float = 1.0
    vortex_side: int = 1
    v_min: float = 0.05
    repulsion_from_measured: bool = True

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "repulsion_from_measured":
                if not isinstance(value, (bool, np.bool_)):
                    raise UserError(f"{f.name}: must be true or false, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise UserError(f"{f.name}: must be a number, got {value!r}")
            if not math.isfinite(float(value)):
                raise UserError(f"{f.name}: must be finite, got {value!r}")
        positive = ("k_p_xy", "k_p_z", "rho_0", "a_max", "a_lim_xy", "a_lim_z", "v_lim_xy", "v_lim_z",
                    "l_max", "t_stuck", "t_escape")
        for name in positive:
            if not getattr(self, name) > 0:
                raise UserError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        non_negative = ("k_v_xy", "k_v_z", "eta", "v_eps", "rho_static", "eta_static",
                        "emergency_side_gain", "f_stuck", "p_stuck", "vortex_gain", "v_min")
        for name in non_negative:
            if getattr(self, name) < 0:
                raise UserError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        if not 0 <= self.taper_fraction < 1:
            raise UserError(f"taper_fraction: must be in [0, 1), got {self.taper_fraction!r}")
        if not 0 < self.z_scale <= 1:
            raise UserError(f"z_scale: must be in (0, 1], got {self.z_scale!r}")
        if self.rho_static >= self.rho_0:
            raise UserError(f"rho_static: must be smaller than rho_0 ({self.rho_0}), got {self.rho_static!r}")
        if self.vortex_side not in (-1, 1):
            raise UserError(f"vortex_side: must be +1 or -1, got {self.vortex_side!r}")

    def to_array(self) -> np.ndarray:
        """The fields packed as ``PARAMS`` lays them out (float64, booleans as 0/1)."""
        return pack(PARAMS, self)


PARAMS = params_layout(PotentialFieldParams, "potential_field_params")
"""Column of each field in ``PotentialFieldParams.to_array()`` (one row per robot)."""


# --------------------------------------------------------------------------------------------------
# Inputs and outputs

def _as_points(name: str, a, n: int | None = None) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, 3)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise UserError(f"{name}: expected an (N, 3) array, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise UserError(f"{name}: expected {n} rows, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise UserError(f"{name}: contains NaN or infinite values")
    return arr


@dataclass(frozen=True, eq=False)
class RobotStates:
    """Measured (or true) state of every robot: positions, velocities (N, 3) NED [m, m/s], and optional
    headings (N,) [rad] used to initialise the ground robots' held heading."""

    positions: np.ndarray
    velocities: np.ndarray
    yaw: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Targets:
    """What each robot is attracted to: positions and velocities (N, 3) NED [m, m/s].
    A drone following a ground robot uses ``p_ugv + [0, 0, −h]`` and ``v_ugv`` (§6.1)."""

    positions: np.ndarray
    velocities: np.ndarray


@dataclass(frozen=True, eq=False)
class PolygonObstacle:
    """A vertical prism: a simple polygon in the horizontal plane (vertices (K, 2), north/east [m])
    between ``z_top`` and ``z_bottom`` (NED, so z_top < z_bottom; a 10 m tall building on the ground is
    z_top = −10, z_bottom = 0), translating with ``velocity`` (3,) [m/s]. The repulsion acts from its
    closest point, treated as a point obstacle for the step."""

    vertices: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    z_top: float = -math.inf
    z_bottom: float = math.inf

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
            raise UserError(f"vertices: expected at least 3 finite (north, east) pairs, got shape {v.shape}")
        if not self.z_top < self.z_bottom:
            raise UserError(f"z_top: must be above (smaller than) z_bottom, got {self.z_top} >= {self.z_bottom}")
        import shapely

        poly = shapely.Polygon(v)
        if not poly.is_valid or poly.area <= 0:
            raise UserError("vertices: the polygon is degenerate or self-intersecting")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "velocity", np.asarray(self.velocity, dtype=float).reshape(3))
        object.__setattr__(self, "_polygon", poly)

    @classmethod
    def box(cls, center_xy, size_xy, yaw: float = 0.0, z_top: float = -math.inf, z_bottom: float = math.inf,
            velocity=(0.0, 0.0, 0.0)) -> "PolygonObstacle":
        """A rectangle of ``size_xy`` (length along its heading, width) [m] centred at ``center_xy``,
        rotated by ``yaw`` [rad] from north toward east."""
        lx, ly = 0.5 * float(size_xy[0]), 0.5 * float(size_xy[1])
        corners = np.array([[lx, ly], [-lx, ly], [-lx, -ly], [lx, -ly]])
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s], [s, c]])
        return cls(corners @ rot.T + np.asarray(center_xy, dtype=float), np.asarray(velocity, float), z_top, z_bottom)

    def moved(self, dt: float) -> "PolygonObstacle":
        """The same prism after translating for ``dt`` seconds."""
        shift = self.velocity * dt
        return PolygonObstacle(self.vertices + shift[:2], self.velocity, self.z_top + shift[2],
                               self.z_bottom + shift[2])

    def closest_points(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest point of the prism to each of ``points`` (n, 3), and whether the point is inside."""
        import shapely

        xy = points[:, :2]
        a = self.vertices
        b = np.roll(a, -1, axis=0)
        ab = b - a
        # projection of every point on every edge, clamped to the segment
        t = np.einsum("nek,ek->ne", xy[:, None, :] - a[None], ab) / np.einsum("ek,ek->e", ab, ab)
        t = np.clip(t, 0.0, 1.0)
        foot = a[None] + t[..., None] * ab[None]
        d2 = np.sum((xy[:, None, :] - foot) ** 2, axis=2)
        edge_xy = foot[np.arange(len(xy)), np.argmin(d2, axis=1)]
        inside_xy = shapely.contains_xy(self._polygon, xy[:, 0], xy[:, 1])
        z = points[:, 2]
        inside_z = (z > self.z_top) & (z < self.z_bottom)
        closest = np.empty_like(points)
        inside = inside_xy & inside_z
        # inside the footprint but above or below: the closest point is on the top or bottom face
        closest[:, :2] = np.where(inside_xy[:, None], xy, edge_xy)
        closest[:, 2] = np.clip(z, self.z_top, self.z_bottom)
        if np.any(inside):
            # inside the body: nearest way out through a side, top or bottom
            side = np.sqrt(np.min(d2[inside], axis=1))
            up = z[inside] - self.z_top
            down = self.z_bottom - z[inside]
            c = np.column_stack([edge_xy[inside], z[inside]])
            use_up = (up < side) & (up <= down)
            use_down = (down < side) & (down < up)
            c[use_up] = np.column_stack([xy[inside][use_up], np.full(use_up.sum(), self.z_top)])
            c[use_down] = np.column_stack([xy[inside][use_down], np.full(use_down.sum(), self.z_bottom)])
            closest[inside] = c
        return closest, inside

    def bounding_circle(self) -> tuple[np.ndarray, float]:
        centre = 0.5 * (self.vertices.min(axis=0) + self.vertices.max(axis=0))
        return centre, float(np.max(np.linalg.norm(self.vertices - centre, axis=1)))


@dataclass(frozen=True, eq=False)
class Obstacles:
    """Obstacles for one guidance step, in NED [m, m/s].

    Round obstacles are vertical segments swept by a radius: centre ``positions`` (M, 3), ``velocities``
    (M, 3), ``radii`` (M,) and ``half_heights`` (M,) of the segment — 0 for a sphere, ``inf`` for an
    infinite vertical cylinder (a pole, a tree, a column), anything between for a capsule-like body.
    ``polygons`` are prisms (boxes, buildings, panel rows) handled through their closest point.
    """

    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    velocities: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    half_heights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    polygons: tuple = ()

    def __post_init__(self):
        p = _as_points("obstacles.positions", self.positions)
        m = p.shape[0]
        v = _as_points("obstacles.velocities", self.velocities, m)
        r = np.asarray(self.radii, dtype=float).reshape(-1)
        h = np.asarray(self.half_heights, dtype=float).reshape(-1)
        if r.shape[0] != m or h.shape[0] != m:
            raise UserError(f"obstacles.radii: expected {m} radii and half-heights")
        if np.any(~np.isfinite(r)) or np.any(r < 0):
            raise UserError("obstacles.radii: must be finite and >= 0")
        if np.any(np.isnan(h)) or np.any(h < 0):
            raise UserError("obstacles.half_heights: must be >= 0 (inf for an infinite cylinder)")
        for name, value in (("positions", p), ("velocities", v), ("radii", r), ("half_heights", h)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "polygons", tuple(self.polygons))

    @classmethod
    def spheres(cls, positions, radii, velocities=None) -> "Obstacles":
        p = np.asarray(positions, dtype=float).reshape(-1, 3)
        v = np.zeros_like(p) if velocities is None else velocities
        return cls(p, v, np.broadcast_to(np.asarray(radii, float), (len(p),)).copy(), np.zeros(len(p)))

    @classmethod
    def cylinders(cls, centers_xy, radii, velocities_xy=None, z_top=-math.inf, z_bottom=math.inf) -> "Obstacles":
        """Vertical cylinders between z_top and z_bottom (NED; infinite by default)."""
        c = np.asarray(centers_xy, dtype=float).reshape(-1, 2)
        n = len(c)
        if math.isinf(z_top) or math.isinf(z_bottom):
            z_mid, half = 0.0, math.inf
        else:
            z_mid, half = 0.5 * (z_top + z_bottom), 0.5 * (z_bottom - z_top)
        p = np.column_stack([c, np.full(n, z_mid)])
        v = np.zeros((n, 3))
        if velocities_xy is not None:
            v[:, :2] = np.asarray(velocities_xy, dtype=float).reshape(-1, 2)
        return cls(p, v, np.broadcast_to(np.asarray(radii, float), (n,)).copy(), np.full(n, half))

    @classmethod
    def none(cls) -> "Obstacles":
        return cls()

    def __add__(self, other: "Obstacles") -> "Obstacles":
        return Obstacles(np.vstack([self.positions, other.positions]),
                         np.vstack([self.velocities, other.velocities]),
                         np.concatenate([self.radii, other.radii]),
                         np.concatenate([self.half_heights, other.half_heights]),
                         self.polygons + other.polygons)


@dataclass(frozen=True, eq=False)
class GuidanceOutput:
    """One guidance step for N robots (NED, SI).

    Forces (N, 3) [m/s²]: ``f_att``, ``f_rep`` (repulsion, emergency and vortex terms), ``f_tot``.
    ``a_cmd`` (N, 3): the saturated acceleration of the virtual reference (after the speed limit).
    ``p_ref``, ``v_ref``, ``a_ref`` (N, 3): the reference after the step — the PID's set-point and
    feed-forwards (``a_ref = a_cmd``); for BS drones the reference model's state (``a_ref = a_r``).
    ``v_d`` [m/s], ``psi_d`` [rad], ``omega_d`` [rad/s] (N,): ground-robot commands (§6.4), also
    computed for drones (ignore them there).
    Flags (N,): ``repulsion_active`` (any repulsion, barrier or emergency term acting),
    ``emergency`` (Ge–Cui undefined region or overlap: collision not avoidable by braking at a_max),
    ``escaping`` (local-minimum escape active), ``leash`` (the reference was pulled back this step).
    ``min_clearance`` (N,) [m]: smallest clearance to any body within the search radius (inf if none;
    every body within the influence distance ρ_0 is always found).
    ``n_interactions``: robot–body pairs evaluated (for the cost).
    ``bs_jet`` (N, 5, 3): for backstepping drones the reference model's jet p_d … p⁗_d at the start of
    the step (§6.5, trajectory-tracking mode γ ≡ t), and ``bs_state`` (N, 4, 3) its state
    (p_r, v_r, a_r, j_r) at the start of the step, so that a fast loop can integrate
    ``reference_model_step`` with ``a_cmd`` held over the guidance period and land on ``p_ref``,
    ``v_ref``; NaN for the other robots.
    """

    f_att: np.ndarray
    f_rep: np.ndarray
    f_tot: np.ndarray
    a_cmd: np.ndarray
    p_ref: np.ndarray
    v_ref: np.ndarray
    a_ref: np.ndarray
    v_d: np.ndarray
    psi_d: np.ndarray
    omega_d: np.ndarray
    repulsion_active: np.ndarray
    emergency: np.ndarray
    escaping: np.ndarray
    leash: np.ndarray
    min_clearance: np.ndarray
    n_interactions: int
    bs_jet: np.ndarray
    bs_state: np.ndarray


# --------------------------------------------------------------------------------------------------
# The field itself

def smoothstep(x):
    """0 for x ≤ 0, 1 for x ≥ 1, 3x² − 2x³ between (C¹)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def attractive_force(p, v, p_tar, v_tar, prm):
    """§6.1: ``f_A = 2 K_p (p_tar − p) + 2 K_v (v_tar − v)`` for (N, 3) arrays and (N, PARAMS.size) params."""
    kp = np.column_stack([prm[:, PARAMS.k_p_xy], prm[:, PARAMS.k_p_xy], prm[:, PARAMS.k_p_z]])
    kv = np.column_stack([prm[:, PARAMS.k_v_xy], prm[:, PARAMS.k_v_xy], prm[:, PARAMS.k_v_z]])
    return 2.0 * kp * (p_tar - p) + 2.0 * kv * (v_tar - v)


def _closing_geometry(d, ev, r_sum):
    rho_c = np.linalg.norm(d, axis=1)
    safe = np.where(rho_c > 1e-12, rho_c, 1.0)
    n = d / safe[:, None]
    # coincident centres: no direction to push along; pick north so the emergency push is defined
    n[rho_c <= 1e-12] = (1.0, 0.0, 0.0)
    v_ro = np.sum(ev * n, axis=1)
    v_perp = ev - v_ro[:, None] * n
    rho_s = rho_c - r_sum
    return rho_c, n, v_ro, v_perp, rho_s


def ge_cui_potential(d, ev, r_sum, eta, rho_0, a_max):
    """U_rep of §6.2 (no remedies), vectorised over K interactions.

    ``d`` (K, 3): robot → obstacle vector p_o − p [m]; ``ev`` (K, 3): v − v_o [m/s]; ``r_sum`` (K,):
    r_robot + r_obs [m]; ``eta``, ``rho_0``, ``a_max``: scalars or (K,). Returns U (K,) [m²/s²], 0 where
    the conditions switch it off and NaN in the undefined region (v_RO > 0 and Δ ≤ 0).
    """
    rho_c, n, v_ro, v_perp, rho_s = _closing_geometry(d, ev, np.asarray(r_sum, float))
    delta = rho_s - np.where(v_ro > 0, v_ro ** 2 / (2.0 * a_max), 0.0)
    u = np.zeros(len(d))
    active = (v_ro > 0) & (delta > 0) & (delta < rho_0)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(active, eta * (1.0 / delta - 1.0 / rho_0), u)
    return np.where((v_ro > 0) & (delta <= 0), np.nan, u)


def repulsion(d, ev, r_sum, prm, horizontal=None):
    """Velocity-aware repulsion of §6.2 with the remedies of §6.6, vectorised over K interactions.

    ``d`` (K, 3) robot → closest obstacle point [m]; ``ev`` (K, 3) = v_robot − v_obs [m/s]; ``r_sum`` (K,)
    [m]; ``prm`` (K, PARAMS.size) the repelled robot's parameters; ``horizontal`` (K,) bool: the obstacle is
    a vertical cylinder seen from within its height, so its closest point slides with the robot's z and
    only the horizontal part of v_⊥ steers (the exact gradient of U in that case).

    Returns ``force`` (K, 3) [m/s²], ``active`` (Ge–Cui force on), ``emergency`` (undefined region or
    overlap), ``barrier`` (static barrier on), ``clearance`` ρ_s [m].

    With ``v_eps = 0``, ``taper_fraction = 0`` and clearance above ``rho_static``, ``force`` is exactly
    ``−∇_p U_rep − ∇_v U_rep`` (r1 + r2 of §6.2).
    """
    k = len(d)
    eta, rho_0, a_max = prm[:, PARAMS.eta], prm[:, PARAMS.rho_0], prm[:, PARAMS.a_max]
    rho_c, n, v_ro, v_perp, rho_s = _closing_geometry(d, ev, r_sum)
    if horizontal is not None:
        v_perp = np.where(horizontal[:, None], v_perp * (1.0, 1.0, 0.0), v_perp)
    approaching = v_ro > 0
    rho_m = np.where(approaching, v_ro ** 2 / (2.0 * a_max), 0.0)
    delta = rho_s - rho_m
    emergency = (approaching & (delta <= 0)) | (rho_s <= 0)
    active = approaching & (delta > 0) & (delta < rho_0) & ~emergency
    force = np.zeros((k, 3))
    if np.any(active):
        i = active
        dl = delta[i]
        r1 = -(eta[i] / dl ** 2 * (1.0 + v_ro[i] / a_max[i]))[:, None] * n[i]
        r2 = (eta[i] * v_ro[i] / (rho_c[i] * a_max[i] * dl ** 2))[:, None] * v_perp[i]
        # §6.6: smooth activation in the closing speed and taper of the jump at Δ = ρ_0
        v_eps = prm[i, PARAMS.v_eps]
        h = np.where(v_eps > 0, smoothstep(v_ro[i] / np.where(v_eps > 0, v_eps, 1.0)), 1.0)
        width = prm[i, PARAMS.taper_fraction] * rho_0[i]
        taper = np.where(width > 0, smoothstep((rho_0[i] - dl) / np.where(width > 0, width, 1.0)), 1.0)
        force[i] = (h * taper)[:, None] * (r1 + r2)
    if np.any(emergency):
        # §6.2 undefined region: brake at a_lim away from the body, slide along the side already taken
        i = emergency
        vp = v_perp[i]
        vp_norm = np.linalg.norm(vp, axis=1)
        side = np.where(vp_norm[:, None] > 1e-9, vp / np.where(vp_norm > 1e-9, vp_norm, 1.0)[:, None], 0.0)
        force[i] = prm[i, PARAMS.a_lim_xy][:, None] * (-n[i] + prm[i, PARAMS.emergency_side_gain][:, None] * side)
    rho_st = prm[:, PARAMS.rho_static]
    barrier = (rho_s > 0) & (rho_s < rho_st) & (prm[:, PARAMS.eta_static] > 0)
    if np.any(barrier):
        # §6.6: Khatib barrier, independent of velocity, zero force at ρ_st
        i = barrier
        mag = prm[i, PARAMS.eta_static] * (1.0 / rho_s[i] - 1.0 / rho_st[i]) / rho_s[i] ** 2
        force[i] -= mag[:, None] * n[i]
    return force, active, emergency, barrier, rho_s


# --------------------------------------------------------------------------------------------------
# Compiled kernels of PotentialFieldGuidance.step: the same arithmetic as ``repulsion`` and the
# vectorised §6.3–6.4 update above, one interaction or one robot at a time, so a step of a small team
# costs one kernel call instead of a few hundred numpy calls on 3-element arrays.

@njit
def _smoothstep_scalar(x):
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


@njit
def _interaction(d0, d1, d2, e0, e1, e2, r_sum, prm, i, horizontal):
    """``repulsion`` for one interaction of robot ``i``: (f0, f1, f2, active, emergency, barrier, ρ_s)."""
    rho_c = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if rho_c > 1e-12:
        n0, n1, n2 = d0 / rho_c, d1 / rho_c, d2 / rho_c
    else:
        n0, n1, n2 = 1.0, 0.0, 0.0
    v_ro = e0 * n0 + e1 * n1 + e2 * n2
    p0, p1, p2 = e0 - v_ro * n0, e1 - v_ro * n1, e2 - v_ro * n2
    if horizontal:
        p2 = p2 * 0.0
    rho_s = rho_c - r_sum
    eta, rho_0, a_max = prm[i, PARAMS.eta], prm[i, PARAMS.rho_0], prm[i, PARAMS.a_max]
    approaching = v_ro > 0
    rho_m = v_ro ** 2 / (2.0 * a_max) if approaching else 0.0
    delta = rho_s - rho_m
    emergency = (approaching and delta <= 0) or rho_s <= 0
    active = approaching and delta > 0 and delta < rho_0 and not emergency
    f0 = f1 = f2 = 0.0
    if active:
        dl2 = delta ** 2
        c1 = -(eta / dl2 * (1.0 + v_ro / a_max))
        c2 = eta * v_ro / (rho_c * a_max * dl2)
        v_eps = prm[i, PARAMS.v_eps]
        h = _smoothstep_scalar(v_ro / v_eps) if v_eps > 0 else 1.0
        width = prm[i, PARAMS.taper_fraction] * rho_0
        taper = _smoothstep_scalar((rho_0 - delta) / width) if width > 0 else 1.0
        g = h * taper
        f0 = g * (c1 * n0 + c2 * p0)
        f1 = g * (c1 * n1 + c2 * p1)
        f2 = g * (c1 * n2 + c2 * p2)
    if emergency:
        vp_norm = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        if vp_norm > 1e-9:
            s0, s1, s2 = p0 / vp_norm, p1 / vp_norm, p2 / vp_norm
        else:
            s0 = s1 = s2 = 0.0
        a_lim, gain = prm[i, PARAMS.a_lim_xy], prm[i, PARAMS.emergency_side_gain]
        f0 = a_lim * (-n0 + gain * s0)
        f1 = a_lim * (-n1 + gain * s1)
        f2 = a_lim * (-n2 + gain * s2)
    rho_st = prm[i, PARAMS.rho_static]
    barrier = rho_s > 0 and rho_s < rho_st and prm[i, PARAMS.eta_static] > 0
    if barrier:
        mag = prm[i, PARAMS.eta_static] * (1.0 / rho_s - 1.0 / rho_st) / rho_s ** 2
        f0 -= mag * n0
        f1 -= mag * n1
        f2 -= mag * n2
    return f0, f1, f2, active, emergency, barrier, rho_s


@njit
def _add_interaction(i, f0, f1, f2, act, emer, barrier, rho_s, f_rep, active, emergency, min_clear):
    f_rep[i, 0] += f0
    f_rep[i, 1] += f1
    f_rep[i, 2] += f2
    if act or emer or barrier:
        active[i] = True
    if emer:
        emergency[i] = True
    if rho_s < min_clear[i]:
        min_clear[i] = rho_s


@njit
def _accumulate_repulsion(p, v, prm, radii, planar, param_group, pairs, obs_pairs, obs_p, obs_v, obs_r, obs_hh,
                          poly_rows, poly_d, poly_ev, poly_rsum, f_rep, active, emergency, min_clear):
    """Sum the repulsions on every robot in the order of ``_repulsion``: robot pairs (lo ← hi, then
    hi ← lo), round obstacles, prisms. ``p``, ``v``: where the repulsion is evaluated (N, 3);
    ``param_group`` (N,): robots with the same group have bit-identical rows of ``prm``."""
    f_rep[:] = 0.0
    active[:] = False
    emergency[:] = False
    min_clear[:] = np.inf
    n_pairs = pairs.shape[0]
    # hi ← lo of every pair, added after every lo ← hi (the order of the sums)
    back_force = np.empty((n_pairs, 3))
    back_clear = np.empty(n_pairs)
    back_flags = np.empty((n_pairs, 3), dtype=np.bool_)
    for k in range(n_pairs):
        i = pairs[k, 0]
        j = pairs[k, 1]
        # ellipsoidal metric between drones: z-scaled space, gradient mapped back (F = S F')
        s = prm[i, PARAMS.z_scale] if (not planar[i] and not planar[j]) else 1.0
        d0, d1, d2 = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1], (p[j, 2] - p[i, 2]) * s
        e0, e1, e2 = v[i, 0] - v[j, 0], v[i, 1] - v[j, 1], (v[i, 2] - v[j, 2]) * s
        r_sum = radii[i] + radii[j]
        f0, f1, f2, act, emer, bar, rho_s = _interaction(d0, d1, d2, e0, e1, e2, r_sum, prm, i, False)
        _add_interaction(i, f0, f1, f2 * s, act, emer, bar, rho_s, f_rep, active, emergency, min_clear)
        if param_group[i] == param_group[j] and math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) > 1e-12:
            # same parameters and a direction between the centres: every operation of the interaction
            # is odd in (d, ev) (ρ, v_RO, Δ and the flags even), so j's force is exactly −i's
            back_force[k, 0], back_force[k, 1], back_force[k, 2] = -f0, -f1, -(f2 * s)
        else:
            s = prm[j, PARAMS.z_scale] if (not planar[i] and not planar[j]) else 1.0
            f0, f1, f2, act, emer, bar, rho_s = _interaction(
                p[i, 0] - p[j, 0], p[i, 1] - p[j, 1], (p[i, 2] - p[j, 2]) * s,
                v[j, 0] - v[i, 0], v[j, 1] - v[i, 1], (v[j, 2] - v[i, 2]) * s,
                radii[j] + radii[i], prm, j, False)
            back_force[k, 0], back_force[k, 1], back_force[k, 2] = f0, f1, f2 * s
        back_clear[k] = rho_s
        back_flags[k, 0], back_flags[k, 1], back_flags[k, 2] = act, emer, bar
    for k in range(n_pairs):
        _add_interaction(pairs[k, 1], back_force[k, 0], back_force[k, 1], back_force[k, 2], back_flags[k, 0],
                         back_flags[k, 1], back_flags[k, 2], back_clear[k], f_rep, active, emergency, min_clear)
    for k in range(obs_pairs.shape[0]):
        i = obs_pairs[k, 0]
        j = obs_pairs[k, 1]
        hh = obs_hh[j]
        dz = p[i, 2] - obs_p[j, 2]
        within = abs(dz) < hh
        cz = obs_p[j, 2] + min(max(dz, -hh), hh)
        f0, f1, f2, act, emer, bar, rho_s = _interaction(
            obs_p[j, 0] - p[i, 0], obs_p[j, 1] - p[i, 1], cz - p[i, 2],
            v[i, 0] - obs_v[j, 0], v[i, 1] - obs_v[j, 1], v[i, 2] - obs_v[j, 2],
            radii[i] + obs_r[j], prm, i, within)
        _add_interaction(i, f0, f1, f2, act, emer, bar, rho_s, f_rep, active, emergency, min_clear)
    for k in range(poly_rows.shape[0]):
        i = poly_rows[k]
        f0, f1, f2, act, emer, bar, rho_s = _interaction(
            poly_d[k, 0], poly_d[k, 1], poly_d[k, 2], poly_ev[k, 0], poly_ev[k, 1], poly_ev[k, 2],
            poly_rsum[k], prm, i, False)
        _add_interaction(i, f0, f1, f2, act, emer, bar, rho_s, f_rep, active, emergency, min_clear)
    return 2 * pairs.shape[0] + obs_pairs.shape[0] + poly_rows.shape[0]


@njit
def _insertion_sort(a, count):
    """Sort ``a[:count]`` in place (a robot's few neighbours)."""
    for k in range(1, count):
        x = a[k]
        m = k - 1
        while m >= 0 and a[m] > x:
            a[m + 1] = a[m]
            m -= 1
        a[m + 1] = x


@njit
def _cell_bucket(x, y, z, mask):
    """Bucket of grid cell (x, y, z) in a hash table of ``mask + 1`` buckets (a power of two)."""
    return ((x * 73856093) ^ (y * 19349663) ^ (z * 83492791)) & mask


@njit
def hash_cells(cells, n):
    """Counting sort of n points by the hashed bucket of their integer cells (n, 3): bucket b holds
    members[first[b]:first[b + 1]]; returns (first, members, mask) with 2n or more buckets (a power of two)."""
    n_buckets = 1
    while n_buckets < 2 * n:
        n_buckets *= 2
    mask = n_buckets - 1
    bucket = np.empty(n, dtype=np.int64)
    first = np.zeros(n_buckets + 1, dtype=np.int64)
    for i in range(n):
        bucket[i] = _cell_bucket(cells[i, 0], cells[i, 1], cells[i, 2], mask)
        first[bucket[i] + 1] += 1
    for b in range(n_buckets):
        first[b + 1] += first[b]
    fill = first[:-1].copy()
    members = np.empty(n, dtype=np.int64)
    for i in range(n):
        members[fill[bucket[i]]] = i
        fill[bucket[i]] += 1
    return first, members, mask


@njit
def _grid_pairs(p, z_scale, speeds, reach_base, reach_a_max, radius_max, excluded_keys):
    """Robot pairs (i < j, sorted by i then j, excluded pairs dropped) within the larger of their two
    search radii in the drone-scaled metric (z multiplied by ``z_scale``): the pairs ``_tree_pairs``
    finds, from a uniform grid of cells as wide as the largest radius instead of a k-d tree. Only the
    occupied cells are stored, hashed into about 2N buckets, so the team may spread over any area.

    Returns ``(pairs, fits)``; ``fits`` is False (and ``pairs`` empty) when the team spreads over more
    than 2⁴⁰ cells along an axis, and the caller falls back to the tree.
    """
    n = p.shape[0]
    radius = np.empty(n)
    two_a_max = 2.0 * reach_a_max
    pad = 2.0 * radius_max
    r_max = 0.0
    for i in range(n):
        # the same operations, in the same order, as ``_reach(speeds) + 2 radius_max``
        t = 2.0 * speeds[i]
        radius[i] = reach_base + t * t / two_a_max + pad
        r_max = max(r_max, radius[i])
    scaled = np.empty((n, 3))
    low = np.full(3, np.inf)
    high = np.full(3, -np.inf)
    for i in range(n):
        for ax in range(3):
            x = p[i, ax] * z_scale if ax == 2 else p[i, ax]
            scaled[i, ax] = x
            low[ax] = min(low[ax], x)
            high[ax] = max(high[ax], x)
    # a little wider than r_max so that rounding never puts two points within r_max two cells apart
    cell = r_max * (1.0 + 1e-9) + 1e-300
    for ax in range(3):
        if not (high[ax] - low[ax]) / cell < 2.0 ** 40:
            return np.zeros((0, 2), dtype=np.int64), False
    cells = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for ax in range(3):
            cells[i, ax] = int((scaled[i, ax] - low[ax]) / cell)
    first, members, mask = hash_cells(cells, n)
    top_z = 0
    for i in range(n):
        top_z = max(top_z, cells[i, 2])
    out = np.empty((max(16, 4 * n), 2), dtype=np.int64)
    n_out = 0
    found = np.empty(n, dtype=np.int64)
    for i in range(n):
        count = 0
        for z in range(max(cells[i, 2] - 1, 0), min(cells[i, 2] + 1, top_z) + 1):
            for y in range(cells[i, 1] - 1, cells[i, 1] + 2):
                for x in range(cells[i, 0] - 1, cells[i, 0] + 2):
                    b = _cell_bucket(x, y, z, mask)
                    for m in range(first[b], first[b + 1]):
                        j = members[m]
                        # a bucket may also hold other cells: take each robot from its own cell only
                        if j <= i or cells[j, 0] != x or cells[j, 1] != y or cells[j, 2] != z:
                            continue
                        d0 = scaled[j, 0] - scaled[i, 0]
                        d1 = scaled[j, 1] - scaled[i, 1]
                        d2 = scaled[j, 2] - scaled[i, 2]
                        r = max(radius[i], radius[j])
                        if d0 * d0 + d1 * d1 + d2 * d2 <= r * r:
                            found[count] = j
                            count += 1
        _insertion_sort(found, count)
        for k in range(count):
            j = found[k]
            if excluded_keys.shape[0] > 0:
                key = i * n + j
                e = np.searchsorted(excluded_keys, key)
                if e < excluded_keys.shape[0] and excluded_keys[e] == key:
                    continue
            if n_out == out.shape[0]:
                bigger = np.empty((2 * out.shape[0], 2), dtype=np.int64)
                bigger[:n_out] = out[:n_out]
                out = bigger
            out[n_out, 0] = i
            out[n_out, 1] = j
            n_out += 1
    return out[:n_out].copy(), True


@njit
def _evaluation_state(p, v, p_ref, v_ref, prm, planar, p_src, v_src):
    """Measured velocities with the ground robots' vertical part removed (written into ``v``'s copy
    ``v_src`` rows where measured) and the state the repulsion is evaluated at (§6.3)."""
    for i in range(p.shape[0]):
        measured = prm[i, PARAMS.repulsion_from_measured] > 0.5
        for ax in range(3):
            if measured:
                p_src[i, ax] = p[i, ax]
                v_src[i, ax] = 0.0 if (ax == 2 and planar[i]) else v[i, ax]
            else:
                p_src[i, ax] = p_ref[i, ax]
                v_src[i, ax] = v_ref[i, ax]


@njit
def _finite(arr):
    """Whether a C-ordered float64 array holds finite numbers only: no element has its 11 exponent bits
    all set (inf or NaN). Integer ORs, without a branch per element, so the loop vectorises."""
    bits = arr.reshape(-1).view(np.int64)
    exponent = 0x7FF0000000000000
    non_finite = False
    for k in range(bits.shape[0]):
        non_finite |= (bits[k] & exponent) == exponent
    return not non_finite


@njit
def _all_finite(a, b, c, d):
    """Whether four (N, 3) arrays hold finite numbers only."""
    return _finite(a) and _finite(b) and _finite(c) and _finite(d)


@njit
def _nominal(p, v_meas, p_tar, v_tar_in, prm, planar, p_ref, v_ref, stuck_time, escape_time, escaping, f_rep,
             emergency, dt, vec_out, new_time):
    """The field's command for every robot's virtual reference (§6.1, §6.3 saturation and speed limit, §6.6):
    fills ``vec_out`` rows f_att, f_rep + vortex, f_tot, a_cmd and ``new_time`` rows stuck_time, escape_time;
    updates ``escaping`` in place. What the safety layer takes as its nominal command."""
    n = p.shape[0]
    f_att_o, f_rep_o, f_tot_o, a_cmd_o = vec_out[0], vec_out[1], vec_out[2], vec_out[3]
    v = np.empty(3)
    v_tar = np.empty(3)
    f_att = np.empty(3)
    vortex = np.zeros(3)
    a = np.empty(3)
    for i in range(n):
        flat = planar[i]
        for ax in range(3):
            v[ax] = v_meas[i, ax]
            v_tar[ax] = v_tar_in[i, ax]
        if flat:
            v[2] = 0.0
            v_tar[2] = 0.0
        # §6.1 attraction at the virtual reference
        kp_xy, kp_z = 2.0 * prm[i, PARAMS.k_p_xy], 2.0 * prm[i, PARAMS.k_p_z]
        kv_xy, kv_z = 2.0 * prm[i, PARAMS.k_v_xy], 2.0 * prm[i, PARAMS.k_v_z]
        f_att[0] = kp_xy * (p_tar[i, 0] - p_ref[i, 0]) + kv_xy * (v_tar[0] - v_ref[i, 0])
        f_att[1] = kp_xy * (p_tar[i, 1] - p_ref[i, 1]) + kv_xy * (v_tar[1] - v_ref[i, 1])
        f_att[2] = 0.0 if flat else kp_z * (p_tar[i, 2] - p_ref[i, 2]) + kv_z * (v_tar[2] - v_ref[i, 2])
        # §6.6 local minimum: vortex (repulsion turned 90° about the down axis) while escaping
        dp0, dp1, dp2 = p_tar[i, 0] - p_ref[i, 0], p_tar[i, 1] - p_ref[i, 1], p_tar[i, 2] - p_ref[i, 2]
        delta_p = math.sqrt(dp0 * dp0 + dp1 * dp1 + dp2 * dp2)
        side = prm[i, PARAMS.vortex_side] * prm[i, PARAMS.vortex_gain]
        if escaping[i]:
            vortex[0] = -side * f_rep[i, 1]
            vortex[1] = side * f_rep[i, 0]
        else:
            vortex[0] = 0.0
            vortex[1] = 0.0
        # in the undefined region braking comes first: drop the attraction
        for ax in range(3):
            f_att_o[i, ax] = f_att[ax]
            f_rep_o[i, ax] = f_rep[i, ax] + vortex[ax]
            f_tot_o[i, ax] = f_rep[i, ax] if emergency[i] else f_att[ax] + f_rep[i, ax] + vortex[ax]
        if flat:
            f_tot_o[i, 2] = 0.0
        # §6.6 local-minimum detector: ‖f_att + f_rep‖ < f_stuck while far from the target for t_stuck
        s0, s1, s2 = f_att[0] + f_rep[i, 0], f_att[1] + f_rep[i, 1], f_att[2] + f_rep[i, 2]
        f_norm = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        stuck = f_norm < prm[i, PARAMS.f_stuck] and delta_p > prm[i, PARAMS.p_stuck]
        t_stuck = stuck_time[i] + dt if stuck else 0.0
        start = not escaping[i] and t_stuck > prm[i, PARAMS.t_stuck]
        esc = escaping[i] or start
        t_esc = escape_time[i] + dt if (esc and not start) else 0.0
        done = esc and (delta_p <= prm[i, PARAMS.p_stuck] or t_esc > prm[i, PARAMS.t_escape])
        escaping[i] = esc and not done
        if start or done:
            t_stuck = 0.0
        new_time[1, i] = t_stuck
        new_time[2, i] = t_esc
        # §6.3 saturation (horizontal and vertical limits), speed limit, integration, leash
        for ax in range(3):
            a[ax] = f_tot_o[i, ax]
        a_xy = math.sqrt(a[0] * a[0] + a[1] * a[1])
        g = min(1.0, prm[i, PARAMS.a_lim_xy] / max(a_xy, 1e-300))
        a[0] *= g
        a[1] *= g
        a_lim_z = prm[i, PARAMS.a_lim_z]
        a[2] = min(max(a[2], -a_lim_z), a_lim_z)
        vn0, vn1, vn2 = v_ref[i, 0] + a[0] * dt, v_ref[i, 1] + a[1] * dt, v_ref[i, 2] + a[2] * dt
        s_xy = math.sqrt(vn0 * vn0 + vn1 * vn1)
        v_lim_xy = prm[i, PARAMS.v_lim_xy]
        if s_xy > v_lim_xy:
            r = v_lim_xy / s_xy
            a[0] = (vn0 * r - v_ref[i, 0]) / dt
            a[1] = (vn1 * r - v_ref[i, 1]) / dt
        v_lim_z = prm[i, PARAMS.v_lim_z]
        if abs(vn2) > v_lim_z:
            a[2] = (np.sign(vn2) * v_lim_z - v_ref[i, 2]) / dt
        if flat:
            a[2] = 0.0
        for ax in range(3):
            a_cmd_o[i, ax] = a[ax]


@njit
def _integrate(p, v_meas, prm, planar, p_ref, v_ref, psi_hold, dt, bs_index, bs_states, omega_f, zeta_f, fresh,
               vec_out, scal_out, leash, new_ref, new_time, bs_jet, bs_state):
    """Every robot's virtual reference driven by ``vec_out``'s a_cmd row (the field's, or the safety layer's):
    §6.3 integration and leash, §6.4 BS reference model and ground-robot commands; fills the p_ref, v_ref, a_ref
    rows, ``scal_out``, ``leash``, ``new_ref``, ``new_time`` row psi_hold, ``bs_jet`` and ``bs_state``."""
    n = p.shape[0]
    bs_slot = np.full(n, -1)
    for b in range(bs_index.shape[0]):
        bs_slot[bs_index[b]] = b
    a_cmd_o = vec_out[3]
    p_ref_o, v_ref_o, a_ref_o = vec_out[4], vec_out[5], vec_out[6]
    v = np.empty(3)
    a = np.empty(3)
    v_r = np.empty(3)
    p_r = np.empty(3)
    a_r = np.empty(3)
    for i in range(n):
        flat = planar[i]
        for ax in range(3):
            v[ax] = v_meas[i, ax]
        if flat:
            v[2] = 0.0
        for ax in range(3):
            a[ax] = a_cmd_o[i, ax]
            a_r[ax] = a[ax]
            v_r[ax] = v_ref[i, ax] + a[ax] * dt
            p_r[ax] = p_ref[i, ax] + v_r[ax] * dt
        if flat:
            p_r[2] = p[i, 2]
            v_r[2] = 0.0
        # §6.4 BS drones: the reference is the §6.5 model driven by a_cmd (it replaces the integration)
        b = bs_slot[i]
        if b >= 0:
            st = bs_states[b]
            if fresh:
                for ax in range(3):
                    st[0, ax] = p_ref[i, ax]
                    st[1, ax] = v_ref[i, ax]
                    st[2, ax] = 0.0
                    st[3, ax] = 0.0
            for row in range(4):
                for ax in range(3):
                    bs_state[i, row, ax] = st[row, ax]
            reference_model_jet(st, a_cmd_o[i], omega_f, zeta_f, bs_jet[i])
            reference_model_step(st, a_cmd_o[i], omega_f, zeta_f, dt)
            for ax in range(3):
                p_r[ax] = st[0, ax]
                v_r[ax] = st[1, ax]
                a_r[ax] = st[2, ax]
        else:
            for ax in range(3):
                for row in range(5):
                    bs_jet[i, row, ax] = np.nan
                for row in range(4):
                    bs_state[i, row, ax] = np.nan
        g0, g1, g2 = p_r[0] - p[i, 0], p_r[1] - p[i, 1], p_r[2] - p[i, 2]
        gap_norm = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        l_max = prm[i, PARAMS.l_max]
        leash[i] = gap_norm > l_max
        if leash[i]:
            r = l_max / gap_norm
            p_r[0], p_r[1], p_r[2] = p[i, 0] + g0 * r, p[i, 1] + g1 * r, p[i, 2] + g2 * r
            # the robot's velocity, within the reference's speed limits: v_r = v alone feeds the tracking
            # controller's own overshoot back into the reference (a runaway to the vehicle's top speed)
            for ax in range(3):
                v_r[ax] = v[ax]
            s_r = math.sqrt(v_r[0] * v_r[0] + v_r[1] * v_r[1])
            if s_r > prm[i, PARAMS.v_lim_xy]:
                v_r[0] *= prm[i, PARAMS.v_lim_xy] / s_r
                v_r[1] *= prm[i, PARAMS.v_lim_xy] / s_r
            v_r[2] = min(max(v_r[2], -prm[i, PARAMS.v_lim_z]), prm[i, PARAMS.v_lim_z])
            if b >= 0:
                st = bs_states[b]
                for ax in range(3):
                    st[0, ax] = p_r[ax]
                    st[1, ax] = v_r[ax]
                    st[2, ax] = 0.0
                    st[3, ax] = 0.0
                    a_r[ax] = 0.0
        for ax in range(3):
            p_ref_o[i, ax] = p_r[ax]
            v_ref_o[i, ax] = v_r[ax]
            a_ref_o[i, ax] = a_r[ax]
            new_ref[0, i, ax] = p_r[ax]
            new_ref[1, i, ax] = v_r[ax]
        # §6.4 ground-robot commands, with the heading held at low speed
        speed_xy = math.hypot(v_r[0], v_r[1])
        scal_out[0, i] = speed_xy
        if speed_xy >= max(prm[i, PARAMS.v_min], 1e-9):
            psi = math.atan2(v_r[1], v_r[0])
            scal_out[2, i] = (v_r[0] * a[1] - v_r[1] * a[0]) / speed_xy ** 2
        else:
            psi = psi_hold[i]
            scal_out[2, i] = 0.0
        scal_out[1, i] = psi
        new_time[0, i] = psi


@njit
def _field_front(p, v, p_tar, v_tar, prm, planar, radii, param_group, p_src, v_src, pairs, obs_pairs, obs_p, obs_v,
                 obs_r, obs_hh, poly_rows, poly_d, poly_ev, poly_rsum, p_ref, v_ref, stuck_time, escape_time, escaping,
                 dt):
    """``_accumulate_repulsion`` then ``_nominal``, into new output arrays: ``vec_out`` (7, N, 3; the rows up
    to a_cmd filled), ``flags`` (4, N: repulsion_active, emergency, escaping, leash), ``min_clear`` (N,),
    ``new_time`` (3, N; stuck_time and escape_time filled) and the number of interactions."""
    n = p.shape[0]
    f_rep = np.empty((n, 3))
    flags = np.empty((4, n), dtype=np.bool_)
    min_clear = np.empty(n)
    n_inter = _accumulate_repulsion(p_src, v_src, prm, radii, planar, param_group, pairs, obs_pairs, obs_p, obs_v,
                                    obs_r, obs_hh, poly_rows, poly_d, poly_ev, poly_rsum, f_rep, flags[0], flags[1],
                                    min_clear)
    vec_out = np.empty((7, n, 3))
    new_time = np.empty((3, n))
    _nominal(p, v, p_tar, v_tar, prm, planar, p_ref, v_ref, stuck_time, escape_time, escaping, f_rep, flags[1], dt,
             vec_out, new_time)
    flags[2] = escaping
    return vec_out, flags, min_clear, new_time, n_inter


@njit
def _field_back(p, v, prm, planar, p_ref, v_ref, psi_hold, dt, bs_index, bs_states, omega_f, zeta_f, fresh, vec_out,
                flags, new_time):
    """``_integrate`` on the a_cmd row of ``vec_out``: returns ``scal_out`` (3, N), ``new_ref`` (2, N, 3),
    ``bs_jet`` and ``bs_state``; fills the rest of ``vec_out``, ``flags``' leash row and ``new_time``."""
    n = p.shape[0]
    scal_out = np.empty((3, n))
    new_ref = np.empty((2, n, 3))
    bs_jet = np.empty((n, 5, 3))
    bs_state = np.empty((n, 4, 3))
    _integrate(p, v, prm, planar, p_ref, v_ref, psi_hold, dt, bs_index, bs_states, omega_f, zeta_f, fresh, vec_out,
               scal_out, flags[3], new_ref, new_time, bs_jet, bs_state)
    return scal_out, new_ref, bs_jet, bs_state


def _new_output(fields: dict) -> GuidanceOutput:
    """A GuidanceOutput of ``fields`` without the frozen dataclass's one object.__setattr__ per field
    (a large part of a small team's step: docs/dev/kernels.md)."""
    out = object.__new__(GuidanceOutput)
    out.__dict__.update(fields)
    return out


class PotentialFieldGuidance:
    """Centralised potential-field guidance for N robots (MATH_SPEC §6).

    ``params``: one ``PotentialFieldParams`` for all robots or a sequence of N (e.g. drones and ground
    robots with different limits). ``planar`` (N,): True for a robot that moves on the ground plane (its kind's
    ``robot_kinds.RobotKind.planar``). ``radii`` (N,) [m]: body radii. ``exclude_pairs``: robot index pairs that
    must not repel each other (a drone tracking the ground robot below it). ``neighbour_search``: ``"kdtree"``
    (default: a spatial search, a grid for the robots and k-d trees for the obstacles) or ``"brute"`` (all
    pairs; for checks). ``smooth_reference`` (N,): True for a robot whose controller wants a smooth reference
    (``robot_kinds.Controller.smooth_reference``, e.g. backstepping); its virtual reference is then the
    fourth-order reference model of §6.5 (``omega_f`` [rad/s], ``zeta_f``) driven by ``a_cmd``, so the
    attraction closes the loop on the smooth reference the controller actually tracks. Default: none.

    Ground robots move in the horizontal plane: their vertical force, acceleration and speed are 0 and
    their reference keeps the robot's z.
    """

    def __init__(self, params, planar, radii, exclude_pairs=(), neighbour_search: str = "kdtree",
                 smooth_reference=None, omega_f: float = 8.0, zeta_f: float = 1.0):
        planar = np.asarray(planar).reshape(-1)
        if planar.dtype != bool:
            raise UserError(f"planar: expected one True/False per robot, got {planar.dtype} values")
        n = len(planar)
        radii = np.asarray(radii, dtype=float).reshape(-1)
        if radii.shape != (n,) or np.any(~np.isfinite(radii)) or np.any(radii < 0):
            raise UserError(f"radii: expected {n} finite radii >= 0")
        if isinstance(params, PotentialFieldParams):
            params = [params] * n
        params = list(params)
        if len(params) != n or not all(isinstance(p, PotentialFieldParams) for p in params):
            raise UserError(f"params: expected one PotentialFieldParams or {n} of them")
        if neighbour_search not in ("kdtree", "brute"):
            raise UserError(f"neighbour_search: expected 'kdtree' or 'brute', got {neighbour_search!r}")
        self.n = n
        self.radii = radii
        self.params = params
        self.prm = np.vstack([p.to_array() for p in params]) if n else np.zeros((0, PARAMS.size))
        self.neighbour_search = neighbour_search
        self.planar = planar
        self._excluded = set()
        for i, j in exclude_pairs:
            if not (0 <= i < n and 0 <= j < n) or i == j:
                raise UserError(f"exclude_pairs: ({i}, {j}) is not a pair of two robots out of {n}")
            self._excluded.add((min(i, j), max(i, j)))
        self._excluded_keys = np.array(sorted(a * n + b for a, b in self._excluded), dtype=np.int64)
        smooth = np.zeros(n, dtype=bool) if smooth_reference is None else np.asarray(smooth_reference).reshape(-1)
        if smooth.shape != (n,) or smooth.dtype != bool:
            raise UserError(f"smooth_reference: expected {n} True/False values")
        if np.any(smooth & planar):
            i = int(np.flatnonzero(smooth & planar)[0])
            raise UserError(f"smooth_reference[{i}]: a planar robot's reference is its own (§6.4), not the model's")
        self.smooth_reference = smooth
        self.bs_index = np.flatnonzero(smooth).astype(int)
        self._models = {int(i): ReferenceModel(omega_f, zeta_f) for i in self.bs_index}
        # the models' states live in one (n_bs, 4, 3) array the step kernel advances in place
        self._omega_f, self._zeta_f = float(omega_f), float(zeta_f)
        self._bs_states = np.zeros((len(self.bs_index), 4, 3))
        for b, i in enumerate(self.bs_index):
            model = self._models[int(i)]
            self._bs_states[b] = model.state
            model.state = self._bs_states[b]
        # what does not change between steps
        self._radii = np.ascontiguousarray(radii)
        self._planar = np.ascontiguousarray(self.planar)
        self._radius_max = float(radii.max()) if n else 0.0
        self._derive_from_params()
        self._brute_pairs = None
        if neighbour_search == "brute":
            self._brute_pairs = self._without_excluded(np.column_stack(np.triu_indices(n, 1)).astype(np.int64))
        self._brute_obstacle_pairs = {}
        self._no_pairs = np.zeros((0, 2), dtype=np.int64)
        self._no_rows = np.zeros(0, dtype=np.int64)
        self._no_vectors = np.zeros((0, 3))
        self._no_scalars = np.zeros(0)
        self.reset()

    def _derive_from_params(self) -> None:
        """What the step reads from the parameter rows: refreshed whenever a row changes."""
        n = self.n
        self._prm = np.ascontiguousarray(self.prm)
        # robots whose parameter rows are equal bit for bit share a group (their pair forces mirror)
        self._param_group = (np.unique(self._prm.view(np.int64), axis=0, return_inverse=True)[1].reshape(-1)
                             .astype(np.int64) if n else np.zeros(0, dtype=np.int64))
        self._reach_base = float(np.max(np.maximum(self.prm[:, PARAMS.rho_0], self.prm[:, PARAMS.rho_static]))) if n else 0.0
        self._reach_a_max = float(self.prm[:, PARAMS.a_max].min()) if n else 1.0
        self._s_min = float(self.prm[~self.planar, PARAMS.z_scale].min()) if np.any(~self.planar) else 1.0
        self._tree_scale = np.array([1.0, 1.0, self._s_min])

    def set_params(self, i: int, **values) -> None:
        """Change robot i's parameters between steps (a gain tuned in flight); validated as at construction
        (UserError). The limits a safety layer copied at its start (a_lim, v_lim) are not for changing here."""
        self.params[i] = replace(self.params[i], **values)
        self.prm[i] = self.params[i].to_array()
        self._derive_from_params()

    def reset(self) -> None:
        """Forget the virtual references; the next step starts them at the robots' states."""
        self.p_ref = None
        self.v_ref = None
        self.psi_hold = np.zeros(self.n)
        self.stuck_time = np.zeros(self.n)
        self.escape_time = np.zeros(self.n)
        self.escaping = np.zeros(self.n, dtype=bool)
        self._fresh = True

    # -- neighbours ------------------------------------------------------------------------------

    def _reach(self, speeds):
        """Per-body search radius in clearance [m]: beyond it no repulsion (Ge–Cui, emergency or
        barrier) can act on a pair in which this body is the faster one.

        A repulsion needs ρ_s < ρ_0 + v_RO²/(2 a_max), and v_RO ≤ ‖v_i‖ + ‖v_j‖ ≤ 2 max(‖v_i‖, ‖v_j‖),
        so querying around every body with its own speed finds every pair at least once.
        """
        return self._reach_base + (2.0 * speeds) ** 2 / (2.0 * self._reach_a_max)

    def _without_excluded(self, pairs):
        """Drop the excluded pairs from (lo, hi) index pairs."""
        if len(pairs) == 0 or len(self._excluded_keys) == 0:
            return pairs
        return pairs[~np.isin(pairs[:, 0] * self.n + pairs[:, 1], self._excluded_keys)]

    @staticmethod
    def _ball_pairs(tree_from, points, radii, tree_to_size):
        """(query index, tree index) pairs with the tree point within each query point's radius."""
        if len(points) == 0 or tree_to_size == 0:
            return np.zeros((0, 2), dtype=int)
        hits = tree_from.query_ball_point(points, radii)
        counts = np.fromiter((len(h) for h in hits), dtype=int, count=len(hits))
        if counts.sum() == 0:
            return np.zeros((0, 2), dtype=int)
        return np.column_stack([np.repeat(np.arange(len(points)), counts),
                                np.concatenate([np.asarray(h, dtype=int) for h in hits if h])])

    def _robot_pairs(self, p, speeds):
        """Unordered robot pairs (i < j, sorted by i then j, excluded pairs dropped) that may interact,
        in the drone-scaled metric: those within the larger of the two bodies' search radii."""
        if self.n < 2:
            return self._no_pairs
        if self.neighbour_search == "brute":
            return self._brute_pairs
        pairs, fits = _grid_pairs(p, self._s_min, speeds, self._reach_base, self._reach_a_max, self._radius_max,
                                  self._excluded_keys)
        return pairs if fits else self._tree_pairs(p, speeds)

    def _tree_pairs(self, p, speeds):
        """``_robot_pairs`` from a k-d tree: for teams spread too wide for the grid of ``_grid_pairs``."""
        n = self.n
        # build the tree with the smallest vertical scale: a superset of every pair's own metric
        scaled = p * self._tree_scale
        radius = self._reach(speeds) + 2.0 * self._radius_max
        # one fixed-radius search at the largest radius, then each pair against the larger of its two
        found = cKDTree(scaled).query_pairs(float(radius.max()), output_type="ndarray")
        if len(found) == 0:
            return self._no_pairs
        lo, hi = np.minimum(found[:, 0], found[:, 1]), np.maximum(found[:, 0], found[:, 1])
        diff = scaled[hi] - scaled[lo]
        d2 = diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1] + diff[:, 2] * diff[:, 2]
        r = np.maximum(radius[lo], radius[hi])
        keys = np.sort(lo[d2 <= r * r] * n + hi[d2 <= r * r])
        return self._without_excluded(np.column_stack([keys // n, keys % n]))

    def _obstacle_pairs(self, p, speeds, obstacles: Obstacles):
        """(robot, obstacle) index pairs whose horizontal distance may be within reach."""
        m = len(obstacles.radii)
        if m == 0 or self.n == 0:
            return self._no_pairs
        if self.neighbour_search == "brute":
            pairs = self._brute_obstacle_pairs.get(m)
            if pairs is None:
                i, j = np.meshgrid(np.arange(self.n), np.arange(m), indexing="ij")
                pairs = self._brute_obstacle_pairs[m] = np.column_stack([i.ravel(), j.ravel()]).astype(np.int64)
            return pairs
        # horizontal distance never exceeds the 3-D distance to the segment, so 2-D trees are a superset
        pad = self._radius_max + float(obstacles.radii.max())
        robots_xy, obstacles_xy = p[:, :2], obstacles.positions[:, :2]
        obs_speeds = np.linalg.norm(obstacles.velocities, axis=1)
        from_robots = self._ball_pairs(cKDTree(obstacles_xy), robots_xy, self._reach(speeds) + pad, m)
        from_obstacles = self._ball_pairs(cKDTree(robots_xy), obstacles_xy, self._reach(obs_speeds) + pad, self.n)
        keys = np.unique(np.concatenate([from_robots[:, 0] * m + from_robots[:, 1],
                                         from_obstacles[:, 1] * m + from_obstacles[:, 0]]))
        return np.column_stack([keys // m, keys % m]).astype(np.int64)

    def _polygon_interactions(self, p, v, speeds, polygons):
        """Rows, robot → closest point vectors, relative velocities and radius sums of every prism
        interaction (the prism treated as a point obstacle for this step)."""
        n = self.n
        rows, d_list, ev_list, rsum_list = [], [], [], []
        tree = cKDTree(p[:, :2]) if self.neighbour_search == "kdtree" else None
        for poly in polygons:
            centre, radius = poly.bounding_circle()
            if tree is not None:
                # the fastest robot and the prism's own speed bound the closing speed of every robot
                top = max(float(speeds.max()), float(np.linalg.norm(poly.velocity)))
                reach = float(self._reach(np.array([top]))[0])
                idx = np.asarray(tree.query_ball_point(centre, radius + reach + self._radius_max), dtype=int)
            else:
                idx = np.arange(n)
            if len(idx) == 0:
                continue
            closest, inside = poly.closest_points(p[idx])
            d = closest - p[idx]
            # inside the body the closest boundary point is the way out: the body lies opposite
            d[inside] *= -1.0
            r_sum = self.radii[idx].copy()
            rows.append(idx)
            d_list.append(d)
            ev_list.append(v[idx] - poly.velocity)
            # inside: force an overlap (negative clearance) so the emergency push applies
            rsum_list.append(np.where(inside, np.linalg.norm(d, axis=1) + r_sum + 1e-6, r_sum))
        if not rows:
            return self._no_rows, self._no_vectors, self._no_vectors, self._no_scalars
        return (np.concatenate(rows).astype(np.int64), np.ascontiguousarray(np.concatenate(d_list)),
                np.ascontiguousarray(np.concatenate(ev_list)), np.concatenate(rsum_list))

    # -- one step --------------------------------------------------------------------------------

    def hold_references(self, mask, p) -> None:
        """Put the virtual references of the robots in ``mask`` (N,) at rest at ``p`` (N, 3) (a landed or disarmed
        drone: its reference is its own pose, so that arming does not throw it at a far reference)."""
        if self.p_ref is None or not np.any(mask):
            return
        self.p_ref[mask] = p[mask]
        self.v_ref[mask] = 0.0
        rows = np.flatnonzero(mask[self.bs_index]) if len(self.bs_index) else np.zeros(0, dtype=np.int64)
        if len(rows):
            self._bs_states[rows] = 0.0
            self._bs_states[rows, 0] = p[self.bs_index[rows]]

    def filter_state(self):
        """(p, v) (N, 3) of what the command of the next step acts on: each robot's virtual reference, for a BS
        drone the state of its reference model (what the safety layer keeps apart). Valid inside ``step``."""
        p, v = self.p_ref.copy(), self.v_ref.copy()
        if len(self.bs_index) and not self._fresh:
            p[self.bs_index] = self._bs_states[:, 0]
            v[self.bs_index] = self._bs_states[:, 1]
        return p, v


    def _points(self, robots: RobotStates, targets: Targets):
        """The four (N, 3) input arrays, validated; arrays already float64, C-ordered and of the right
        shape are used as they are (one compiled finiteness check for all four)."""
        n = self.n
        arrays = (robots.positions, robots.velocities, targets.positions, targets.velocities)
        shape = (n, 3)
        for a in arrays:
            if type(a) is not np.ndarray or a.dtype != _FLOAT64 or a.shape != shape or not a.flags.c_contiguous:
                break
        else:
            if _all_finite(arrays[0], arrays[1], arrays[2], arrays[3]):
                return arrays
        names = ("robots.positions", "robots.velocities", "targets.positions", "targets.velocities")
        return tuple(np.ascontiguousarray(_as_points(name, a, n)) for name, a in zip(names, arrays))

    def step(self, robots: RobotStates, targets: Targets, obstacles: Obstacles | None, dt: float,
             safety=None) -> GuidanceOutput:
        """Advance every robot's virtual reference by ``dt`` [s] (§6.3) and return the outputs (§6.4).

        ``safety`` (optional): ``safety(guidance, p, v, a_nom) -> a`` replaces the field's command a_nom (N, 3)
        of the virtual references before they are integrated (the safety layer; ``filter_state`` gives the
        states the command acts on)."""
        if not (dt > 0 and math.isfinite(dt)):
            raise UserError(f"dt: must be a positive finite time step, got {dt!r}")
        dt = float(dt)
        n = self.n
        p, v, p_tar, v_tar = self._points(robots, targets)
        prm, planar = self._prm, self._planar

        if self.p_ref is None:
            v0 = v.copy()
            v0[planar, 2] = 0.0
            self.p_ref = p.copy()
            self.v_ref = v0
            if robots.yaw is not None:
                self.psi_hold = np.asarray(robots.yaw, dtype=float).reshape(n).copy()
            else:
                self.psi_hold = np.where(np.hypot(v0[:, 0], v0[:, 1]) > 0, np.arctan2(v0[:, 1], v0[:, 0]), 0.0)
        p_ref, v_ref = self.p_ref, self.v_ref

        # §6.2 repulsion from every body within reach, at the measured state or the reference
        p_src = np.empty((n, 3))
        v_src = np.empty((n, 3))
        _evaluation_state(p, v, p_ref, v_ref, prm, planar, p_src, v_src)
        has_round = obstacles is not None and len(obstacles.radii) > 0
        has_polygons = obstacles is not None and len(obstacles.polygons) > 0 and n > 0
        if self.neighbour_search == "kdtree" or has_polygons:
            speeds = np.sqrt(np.einsum("ij,ij->i", v_src, v_src))
        else:
            speeds = None  # brute force: every pair, no search radius needed
        pairs = self._robot_pairs(p_src, speeds)
        if has_round:
            obs_pairs = self._obstacle_pairs(p_src, speeds, obstacles)
            obs_arrays = (np.ascontiguousarray(obstacles.positions), np.ascontiguousarray(obstacles.velocities),
                          np.ascontiguousarray(obstacles.radii), np.ascontiguousarray(obstacles.half_heights))
        else:
            obs_pairs = self._no_pairs
            obs_arrays = (self._no_vectors, self._no_vectors, self._no_scalars, self._no_scalars)
        if has_polygons:
            poly = self._polygon_interactions(p_src, v_src, speeds, obstacles.polygons)
        else:
            poly = (self._no_rows, self._no_vectors, self._no_vectors, self._no_scalars)
        # §6.2 sums, then §6.1, §6.3 (the nominal command), the safety layer, §6.3 integration, §6.4, §6.6
        vec_out, flags, min_clear, new_time, n_inter = _field_front(
            p, v, p_tar, v_tar, prm, planar, self._radii, self._param_group, p_src, v_src, pairs, obs_pairs, *obs_arrays,
            *poly, p_ref, v_ref, self.stuck_time, self.escape_time, self.escaping, dt)
        if safety is not None:
            vec_out[3] = safety(self, p, v, vec_out[3].copy())
        scal_out, new_ref, bs_jet, bs_state = _field_back(
            p, v, prm, planar, p_ref, v_ref, self.psi_hold, dt, self.bs_index, self._bs_states, self._omega_f,
            self._zeta_f, self._fresh, vec_out, flags, new_time)
        self._fresh = False
        self.p_ref, self.v_ref = new_ref[0], new_ref[1]
        self.psi_hold, self.stuck_time, self.escape_time = new_time[0], new_time[1], new_time[2]

        return _new_output(dict(
            f_att=vec_out[0], f_rep=vec_out[1], f_tot=vec_out[2], a_cmd=vec_out[3], p_ref=vec_out[4],
            v_ref=vec_out[5], a_ref=vec_out[6], v_d=scal_out[0], psi_d=scal_out[1], omega_d=scal_out[2],
            repulsion_active=flags[0], emergency=flags[1], escaping=flags[2], leash=flags[3],
            min_clearance=min_clear, n_interactions=int(n_inter), bs_jet=bs_jet, bs_state=bs_state))

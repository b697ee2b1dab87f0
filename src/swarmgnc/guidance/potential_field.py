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

Everything is vectorised over all robots with numpy; neighbours come from a k-d tree
(``scipy.spatial.cKDTree``) searched only within the distance where a repulsion can act, so the cost
grows as N log N, not N².

Typical use::

    guidance = PotentialFieldGuidance(PotentialFieldParams(), kinds=[KIND_DRONE] * 3, radii=[0.3] * 3)
    out = guidance.step(RobotStates(p, v), Targets(p_tar, v_tar), Obstacles.spheres(...), dt=0.05)
    out.p_ref, out.v_ref, out.a_ref        # PID set-point and feed-forwards (§6.4)
    out.bs_jet                             # (N, 5, 3) jets of the §6.5 reference model, BS drones
    out.v_d, out.psi_d, out.omega_d        # ground-robot commands (§6.4)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from scipy.spatial import cKDTree

from swarmgnc.core.errors import UserError
from swarmgnc.guidance.reference_model import ReferenceModel

KIND_DRONE = 0
KIND_UGV = 1

CONTROLLERS = ("pid", "bs", "ugv")

# Column of each field in PotentialFieldParams.to_array() (one row per robot).
P_K_P_XY = 0
P_K_P_Z = 1
P_K_V_XY = 2
P_K_V_Z = 3
P_ETA = 4
P_RHO_0 = 5
P_A_MAX = 6
P_A_LIM_XY = 7
P_A_LIM_Z = 8
P_V_LIM_XY = 9
P_V_LIM_Z = 10
P_L_MAX = 11
P_V_EPS = 12
P_TAPER_FRACTION = 13
P_RHO_STATIC = 14
P_ETA_STATIC = 15
P_Z_SCALE = 16
P_EMERGENCY_SIDE_GAIN = 17
P_F_STUCK = 18
P_P_STUCK = 19
P_T_STUCK = 20
P_T_ESCAPE = 21
P_VORTEX_GAIN = 22
P_VORTEX_SIDE = 23
P_V_MIN = 24
P_REPULSION_FROM_MEASURED = 25
N_PARAMS = 26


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
        """The fields packed in the order of the ``P_*`` constants (float64, booleans as 0/1)."""
        out = np.empty(N_PARAMS)
        for i, f in enumerate(fields(self)):
            out[i] = float(getattr(self, f.name))
        return out


assert len(fields(PotentialFieldParams)) == N_PARAMS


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
    """§6.1: ``f_A = 2 K_p (p_tar − p) + 2 K_v (v_tar − v)`` for (N, 3) arrays and (N, N_PARAMS) params."""
    kp = np.column_stack([prm[:, P_K_P_XY], prm[:, P_K_P_XY], prm[:, P_K_P_Z]])
    kv = np.column_stack([prm[:, P_K_V_XY], prm[:, P_K_V_XY], prm[:, P_K_V_Z]])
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
    [m]; ``prm`` (K, N_PARAMS) the repelled robot's parameters; ``horizontal`` (K,) bool: the obstacle is
    a vertical cylinder seen from within its height, so its closest point slides with the robot's z and
    only the horizontal part of v_⊥ steers (the exact gradient of U in that case).

    Returns ``force`` (K, 3) [m/s²], ``active`` (Ge–Cui force on), ``emergency`` (undefined region or
    overlap), ``barrier`` (static barrier on), ``clearance`` ρ_s [m].

    With ``v_eps = 0``, ``taper_fraction = 0`` and clearance above ``rho_static``, ``force`` is exactly
    ``−∇_p U_rep − ∇_v U_rep`` (r1 + r2 of §6.2).
    """
    k = len(d)
    eta, rho_0, a_max = prm[:, P_ETA], prm[:, P_RHO_0], prm[:, P_A_MAX]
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
        v_eps = prm[i, P_V_EPS]
        h = np.where(v_eps > 0, smoothstep(v_ro[i] / np.where(v_eps > 0, v_eps, 1.0)), 1.0)
        width = prm[i, P_TAPER_FRACTION] * rho_0[i]
        taper = np.where(width > 0, smoothstep((rho_0[i] - dl) / np.where(width > 0, width, 1.0)), 1.0)
        force[i] = (h * taper)[:, None] * (r1 + r2)
    if np.any(emergency):
        # §6.2 undefined region: brake at a_lim away from the body, slide along the side already taken
        i = emergency
        vp = v_perp[i]
        vp_norm = np.linalg.norm(vp, axis=1)
        side = np.where(vp_norm[:, None] > 1e-9, vp / np.where(vp_norm > 1e-9, vp_norm, 1.0)[:, None], 0.0)
        force[i] = prm[i, P_A_LIM_XY][:, None] * (-n[i] + prm[i, P_EMERGENCY_SIDE_GAIN][:, None] * side)
    rho_st = prm[:, P_RHO_STATIC]
    barrier = (rho_s > 0) & (rho_s < rho_st) & (prm[:, P_ETA_STATIC] > 0)
    if np.any(barrier):
        # §6.6: Khatib barrier, independent of velocity, zero force at ρ_st
        i = barrier
        mag = prm[i, P_ETA_STATIC] * (1.0 / rho_s[i] - 1.0 / rho_st[i]) / rho_s[i] ** 2
        force[i] -= mag[:, None] * n[i]
    return force, active, emergency, barrier, rho_s


class PotentialFieldGuidance:
    """Centralised potential-field guidance for N robots (MATH_SPEC §6).

    ``params``: one ``PotentialFieldParams`` for all robots or a sequence of N (e.g. drones and ground
    robots with different limits). ``kinds`` (N,): ``KIND_DRONE`` or ``KIND_UGV``. ``radii`` (N,) [m]:
    body radii. ``exclude_pairs``: robot index pairs that must not repel each other (a drone tracking the
    ground robot below it). ``neighbour_search``: ``"kdtree"`` (default) or ``"brute"`` (all pairs; for
    checks). ``controllers`` (N,): ``"pid"``, ``"bs"`` (drones) or ``"ugv"`` (ground robots); default
    ``"pid"`` for drones and ``"ugv"`` for ground robots. For a ``"bs"`` drone the virtual reference is
    the fourth-order reference model of §6.5 (``omega_f`` [rad/s], ``zeta_f``) driven by ``a_cmd``, so
    the attraction closes the loop on the smooth reference the controller actually tracks.

    Ground robots move in the horizontal plane: their vertical force, acceleration and speed are 0 and
    their reference keeps the robot's z.
    """

    def __init__(self, params, kinds, radii, exclude_pairs=(), neighbour_search: str = "kdtree",
                 controllers=None, omega_f: float = 8.0, zeta_f: float = 1.0):
        kinds = np.asarray(kinds, dtype=int).reshape(-1)
        n = len(kinds)
        if np.any((kinds != KIND_DRONE) & (kinds != KIND_UGV)):
            raise UserError("kinds: each must be KIND_DRONE (0) or KIND_UGV (1)")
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
        self.kinds = kinds
        self.radii = radii
        self.params = params
        self.prm = np.vstack([p.to_array() for p in params]) if n else np.zeros((0, N_PARAMS))
        self.neighbour_search = neighbour_search
        self.is_ugv = kinds == KIND_UGV
        self._excluded = set()
        for i, j in exclude_pairs:
            if not (0 <= i < n and 0 <= j < n) or i == j:
                raise UserError(f"exclude_pairs: ({i}, {j}) is not a pair of two robots out of {n}")
            self._excluded.add((min(i, j), max(i, j)))
        self._excluded_keys = np.array(sorted(a * n + b for a, b in self._excluded), dtype=np.int64)
        if controllers is None:
            controllers = ["ugv" if k == KIND_UGV else "pid" for k in kinds]
        controllers = list(controllers)
        if len(controllers) != n:
            raise UserError(f"controllers: expected {n} entries, got {len(controllers)}")
        for i, (c, k) in enumerate(zip(controllers, kinds)):
            if c not in CONTROLLERS:
                raise UserError(f"controllers[{i}]: expected one of {', '.join(CONTROLLERS)}, got {c!r}")
            if (c == "ugv") != (k == KIND_UGV):
                raise UserError(f"controllers[{i}]: {c!r} does not fit a {'ground robot' if k else 'drone'}")
        self.controllers = controllers
        self.bs_index = np.array([i for i, c in enumerate(controllers) if c == "bs"], dtype=int)
        self._models = {int(i): ReferenceModel(omega_f, zeta_f) for i in self.bs_index}
        self.reset()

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
        prm = self.prm
        base = float(np.max(np.maximum(prm[:, P_RHO_0], prm[:, P_RHO_STATIC])))
        return base + (2.0 * speeds) ** 2 / (2.0 * float(prm[:, P_A_MAX].min()))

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
        """Unordered robot pairs (i < j) that may interact, in the drone-scaled metric."""
        n = self.n
        if n < 2:
            return np.zeros((0, 2), dtype=int)
        if self.neighbour_search == "brute":
            i, j = np.triu_indices(n, 1)
            return np.column_stack([i, j])
        # build the tree with the smallest vertical scale: a superset of every pair's own metric
        s_min = float(self.prm[~self.is_ugv, P_Z_SCALE].min()) if np.any(~self.is_ugv) else 1.0
        scaled = p * (1.0, 1.0, s_min)
        tree = cKDTree(scaled)
        found = self._ball_pairs(tree, scaled, self._reach(speeds) + 2.0 * float(self.radii.max()), n)
        lo, hi = np.minimum(found[:, 0], found[:, 1]), np.maximum(found[:, 0], found[:, 1])
        keys = np.unique(lo[lo != hi] * n + hi[lo != hi])
        return np.column_stack([keys // n, keys % n])

    def _obstacle_pairs(self, p, speeds, obstacles: Obstacles):
        """(robot, obstacle) index pairs whose horizontal distance may be within reach."""
        m = len(obstacles.radii)
        if m == 0 or self.n == 0:
            return np.zeros((0, 2), dtype=int)
        if self.neighbour_search == "brute":
            i, j = np.meshgrid(np.arange(self.n), np.arange(m), indexing="ij")
            return np.column_stack([i.ravel(), j.ravel()])
        # horizontal distance never exceeds the 3-D distance to the segment, so 2-D trees are a superset
        pad = float(self.radii.max()) + float(obstacles.radii.max())
        robots_xy, obstacles_xy = p[:, :2], obstacles.positions[:, :2]
        obs_speeds = np.linalg.norm(obstacles.velocities, axis=1)
        from_robots = self._ball_pairs(cKDTree(obstacles_xy), robots_xy, self._reach(speeds) + pad, m)
        from_obstacles = self._ball_pairs(cKDTree(robots_xy), obstacles_xy, self._reach(obs_speeds) + pad, self.n)
        keys = np.unique(np.concatenate([from_robots[:, 0] * m + from_robots[:, 1],
                                         from_obstacles[:, 1] * m + from_obstacles[:, 0]]))
        return np.column_stack([keys // m, keys % m])

    # -- one step --------------------------------------------------------------------------------

    def step(self, robots: RobotStates, targets: Targets, obstacles: Obstacles | None, dt: float) -> GuidanceOutput:
        """Advance every robot's virtual reference by ``dt`` [s] (§6.3) and return the outputs (§6.4)."""
        if not (dt > 0 and math.isfinite(dt)):
            raise UserError(f"dt: must be a positive finite time step, got {dt!r}")
        n = self.n
        p = _as_points("robots.positions", robots.positions, n)
        v = _as_points("robots.velocities", robots.velocities, n).copy()
        p_tar = _as_points("targets.positions", targets.positions, n)
        v_tar = _as_points("targets.velocities", targets.velocities, n).copy()
        obstacles = obstacles if obstacles is not None else Obstacles()
        prm = self.prm
        ugv = self.is_ugv
        v[ugv, 2] = 0.0
        v_tar[ugv, 2] = 0.0

        if self.p_ref is None:
            self.p_ref = p.copy()
            self.v_ref = v.copy()
            if robots.yaw is not None:
                self.psi_hold = np.asarray(robots.yaw, dtype=float).reshape(n).copy()
            else:
                self.psi_hold = np.where(np.hypot(v[:, 0], v[:, 1]) > 0, np.arctan2(v[:, 1], v[:, 0]), 0.0)
        p_r, v_r = self.p_ref, self.v_ref

        # §6.1 attraction at the virtual reference
        f_att = attractive_force(p_r, v_r, p_tar, v_tar, prm)
        f_att[ugv, 2] = 0.0

        # §6.2 repulsion from every body within reach
        measured = prm[:, P_REPULSION_FROM_MEASURED] > 0.5
        p_src = np.where(measured[:, None], p, p_r)
        v_src = np.where(measured[:, None], v, v_r)
        f_rep, flags = self._repulsion(p_src, v_src, obstacles)
        rep_active, emergency, min_clear, n_inter = flags

        # §6.6 local minimum: vortex (repulsion turned 90° about the down axis) while escaping
        delta_p = np.linalg.norm(p_tar - p_r, axis=1)
        side = prm[:, P_VORTEX_SIDE] * prm[:, P_VORTEX_GAIN]
        vortex = np.zeros((n, 3))
        vortex[:, 0] = -side * f_rep[:, 1]
        vortex[:, 1] = side * f_rep[:, 0]
        vortex[~self.escaping] = 0.0

        # in the undefined region braking comes first: drop the attraction
        f_tot = np.where(emergency[:, None], f_rep, f_att + f_rep + vortex)
        f_tot[ugv, 2] = 0.0
        self._update_escape(np.linalg.norm(f_att + f_rep, axis=1), delta_p, rep_active, dt)

        # §6.3 saturation (horizontal and vertical limits), speed limit, integration, leash
        a_cmd = f_tot.copy()
        a_xy = np.linalg.norm(a_cmd[:, :2], axis=1)
        a_cmd[:, :2] *= np.minimum(1.0, prm[:, P_A_LIM_XY] / np.maximum(a_xy, 1e-300))[:, None]
        a_cmd[:, 2] = np.clip(a_cmd[:, 2], -prm[:, P_A_LIM_Z], prm[:, P_A_LIM_Z])
        v_new = v_r + a_cmd * dt
        s_xy = np.linalg.norm(v_new[:, :2], axis=1)
        over = s_xy > prm[:, P_V_LIM_XY]
        if np.any(over):
            limited = v_new[over, :2] * (prm[over, P_V_LIM_XY] / s_xy[over])[:, None]
            a_cmd[over, :2] = (limited - v_r[over, :2]) / dt
        over_z = np.abs(v_new[:, 2]) > prm[:, P_V_LIM_Z]
        if np.any(over_z):
            a_cmd[over_z, 2] = (np.sign(v_new[over_z, 2]) * prm[over_z, P_V_LIM_Z] - v_r[over_z, 2]) / dt
        a_cmd[ugv, 2] = 0.0
        a_r = a_cmd.copy()
        v_r = v_r + a_cmd * dt
        p_r = p_r + v_r * dt
        p_r[ugv, 2] = p[ugv, 2]
        v_r[ugv, 2] = 0.0
        # §6.4 BS drones: the reference is the §6.5 model driven by a_cmd (it replaces the integration)
        bs_jet = np.full((n, 5, 3), np.nan)
        bs_state = np.full((n, 4, 3), np.nan)
        for i in self.bs_index:
            model = self._models[int(i)]
            if self._fresh:
                model.reset(self.p_ref[i], self.v_ref[i])
            bs_state[i] = model.state
            bs_jet[i] = model.step(a_cmd[i], dt)
            p_r[i], v_r[i], a_r[i] = model.state[0], model.state[1], model.state[2]
        self._fresh = False
        gap = p_r - p
        gap_norm = np.linalg.norm(gap, axis=1)
        leash = gap_norm > prm[:, P_L_MAX]
        if np.any(leash):
            p_r[leash] = p[leash] + gap[leash] * (prm[leash, P_L_MAX] / gap_norm[leash])[:, None]
            v_r[leash] = v[leash]
            for i in self.bs_index[leash[self.bs_index]]:
                self._models[int(i)].reset(p_r[i], v_r[i])
                a_r[i] = 0.0
        self.p_ref, self.v_ref = p_r, v_r

        # §6.4 ground-robot commands, with the heading held at low speed
        speed_xy = np.hypot(v_r[:, 0], v_r[:, 1])
        moving = speed_xy >= np.maximum(prm[:, P_V_MIN], 1e-9)
        psi = np.where(moving, np.arctan2(v_r[:, 1], v_r[:, 0]), self.psi_hold)
        omega = np.where(moving, (v_r[:, 0] * a_cmd[:, 1] - v_r[:, 1] * a_cmd[:, 0])
                         / np.where(moving, speed_xy ** 2, 1.0), 0.0)
        self.psi_hold = psi

        return GuidanceOutput(
            f_att=f_att, f_rep=f_rep + vortex, f_tot=f_tot, a_cmd=a_cmd, p_ref=p_r.copy(), v_ref=v_r.copy(),
            a_ref=a_r, v_d=speed_xy, psi_d=psi.copy(), omega_d=omega,
            repulsion_active=rep_active, emergency=emergency, escaping=self.escaping.copy(), leash=leash,
            min_clearance=min_clear, n_interactions=n_inter, bs_jet=bs_jet, bs_state=bs_state)

    def _update_escape(self, f_norm, delta_p, rep_active, dt):
        """Local-minimum detector of §6.6: ‖f_tot‖ < f_stuck while far from the target for t_stuck."""
        prm = self.prm
        stuck = (f_norm < prm[:, P_F_STUCK]) & (delta_p > prm[:, P_P_STUCK])
        self.stuck_time = np.where(stuck, self.stuck_time + dt, 0.0)
        start = ~self.escaping & (self.stuck_time > prm[:, P_T_STUCK])
        self.escaping |= start
        self.escape_time = np.where(self.escaping & ~start, self.escape_time + dt, 0.0)
        done = self.escaping & ((delta_p <= prm[:, P_P_STUCK]) | (self.escape_time > prm[:, P_T_ESCAPE]))
        self.escaping &= ~done
        self.stuck_time[start | done] = 0.0

    def _repulsion(self, p, v, obstacles: Obstacles):
        """Sum of the repulsions on each robot, and the per-robot flags."""
        n = self.n
        speeds = np.linalg.norm(v, axis=1)

        rows, d_list, ev_list, rsum_list, horiz_list, scale_list = [], [], [], [], [], []

        # robots against robots: both directions of every pair
        pairs = self._robot_pairs(p, speeds)
        if len(pairs) and len(self._excluded_keys):
            lo, hi = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
            pairs = pairs[~np.isin(lo * n + hi, self._excluded_keys)]
        if len(pairs):
            i = np.concatenate([pairs[:, 0], pairs[:, 1]])
            j = np.concatenate([pairs[:, 1], pairs[:, 0]])
            rows.append(i)
            d_list.append(p[j] - p[i])
            ev_list.append(v[i] - v[j])
            rsum_list.append(self.radii[i] + self.radii[j])
            horiz_list.append(np.zeros(len(i), dtype=bool))
            both_drones = ~self.is_ugv[i] & ~self.is_ugv[j]
            scale_list.append(np.where(both_drones, self.prm[i, P_Z_SCALE], 1.0))

        # round obstacles: closest point on each vertical segment
        op = self._obstacle_pairs(p, speeds, obstacles)
        if len(op):
            i, j = op[:, 0], op[:, 1]
            centre = obstacles.positions[j]
            hh = obstacles.half_heights[j]
            dz = p[i, 2] - centre[:, 2]
            within = np.abs(dz) < hh
            closest = centre.copy()
            closest[:, 2] += np.clip(dz, -hh, hh)
            rows.append(i)
            d_list.append(closest - p[i])
            ev_list.append(v[i] - obstacles.velocities[j])
            rsum_list.append(self.radii[i] + obstacles.radii[j])
            horiz_list.append(within)
            scale_list.append(np.ones(len(i)))

        # prisms: closest point, treated as a point obstacle for this step
        if obstacles.polygons and n:
            tree = cKDTree(p[:, :2]) if self.neighbour_search == "kdtree" else None
            for poly in obstacles.polygons:
                centre, radius = poly.bounding_circle()
                if tree is not None:
                    # the fastest robot and the prism's own speed bound the closing speed of every robot
                    top = max(float(speeds.max()), float(np.linalg.norm(poly.velocity)))
                    reach = float(self._reach(np.array([top]))[0])
                    idx = np.asarray(tree.query_ball_point(centre, radius + reach + float(self.radii.max())),
                                     dtype=int)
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
                horiz_list.append(np.zeros(len(idx), dtype=bool))
                scale_list.append(np.ones(len(idx)))

        f_rep = np.zeros((n, 3))
        active = np.zeros(n, dtype=bool)
        emergency = np.zeros(n, dtype=bool)
        min_clear = np.full(n, np.inf)
        if not rows:
            return f_rep, (active, emergency, min_clear, 0)
        i = np.concatenate(rows)
        d = np.concatenate(d_list)
        ev = np.concatenate(ev_list)
        r_sum = np.concatenate(rsum_list)
        horiz = np.concatenate(horiz_list)
        s = np.concatenate(scale_list)
        # ellipsoidal metric between drones: work in z-scaled space, map the gradient back (F = S F')
        scale = np.column_stack([np.ones_like(s), np.ones_like(s), s])
        force, act, emer, barrier, clearance = repulsion(d * scale, ev * scale, r_sum, self.prm[i], horiz)
        force *= scale
        np.add.at(f_rep, i, force)
        np.logical_or.at(active, i, act | emer | barrier)
        np.logical_or.at(emergency, i, emer)
        np.minimum.at(min_clear, i, clearance)
        return f_rep, (active, emergency, min_clear, len(i))

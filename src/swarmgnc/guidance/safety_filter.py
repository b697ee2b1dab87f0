"""Safety filter under the potential-field guidance: a CBF-QP per robot and tick (SAFETY_SPEC §2, §4, §9).

Each robot's desired acceleration ``u_nom`` (gravity excluded) is changed as little as possible,
``min ‖u − u_nom‖²``, subject to rows that keep it safe:

- delay-aware pairwise braking barriers with reciprocal shares (§2.2, τ = dt + tau_lag), the K smallest
  by barrier value among the neighbours a hashed grid finds;
- obstacle barriers at the closest point, relative to the obstacle's velocity (§2.3): capsules and
  cylinders through their axis segment, polygon prisms through one row per nearby side face (so
  non-convex footprints work) and their top or bottom face above or below the footprint;
- a ground barrier (§2.4), the touchdown form when landing;
- speed rows and the inscribed input octagon with the vertical bounds (§2.5);
- staged relaxation when the rows conflict (§2.6): one slack on the soft rows (a robot row's share of
  it grows with its barrier value, so the rows nearest contact give least), then on all but the input
  rows, then a braking fallback.

Deterministic deadlock and squeeze breakers (SAFETY_SPEC §5) shift the nominal command before the QP:
- right-hand rule: a robot with another ahead (in a corridor along its direction of travel) that comes at
  it fast or blocks u_nom gets a bias to its right, ``sin(right_hand_deg) × 2α``; a bias, not a rotation of
  u_nom, because a tracking command rotated toward its goal leaves the steady-state course unchanged. Past
  a robot that is not coming at it (hovering, crossing), only once that one blocks u_nom, and to the side
  u_nom leans to if it leans left (our choice: one robot moving needs no shared convention);
- vertical yield (drones): of the drones ahead, the robot climbs if most have a higher index, descends
  otherwise, ``vertical_yield × α``;
- squeeze: a robot with engaged neighbours on opposite sides (a ring of robots contracting, where no pair
  row can be met by pushing along its own normal) moves vertically away from them (by index parity when
  level); a ground robot brakes by parity. Without these an exactly symmetric swap ends in a standstill
  at the centre or, for large rings, in relaxed rows.

Ground robots (``planar``) have no vertical motion: their rows act in xy only and their ``u_z`` is 0.
Between two ground robots distances are horizontal; between a drone and a ground robot they are 3-D,
and the ground robot's share of the pair is scaled by the horizontal part of the pair's direction
(all it can push along), the drone taking the rest, with a braking rate the drone alone can deliver.

Everything per robot runs in one compiled kernel; the neighbour search is a hashed uniform grid
(brute force for small teams), so a tick costs O(N).

    sf = SafetyFilter(SafetyParams(), radii, planar, a_xy, a_up, a_dn, v_xy, v_up, v_dn, dt=0.05)
    out = sf.filter(p, v, u_nom, obstacles=obstacles, ground_z=0.0)
    out.u, out.status, out.min_h
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import pack, params_layout
from swarmgnc.guidance.potential_field import Obstacles, _cell_bucket, hash_cells
from swarmgnc.guidance.small_qp import DEFAULT_MAX_ITER, DEFAULT_TOL, MAXITER, OPTIMAL, qp_project

STATUS_KEPT = 0
STATUS_MODIFIED = 1
STATUS_SLACK = 2
STATUS_RELAXED = 3
STATUS_FALLBACK = 4

GROUND_FLIGHT = 0
GROUND_LANDING = 1
GROUND_NONE = 2


# counters returned by the kernel
_C_NAMES = ("modified", "slack", "relaxed", "fallback", "inside_obstacle", "overlapping_pairs", "stage1_infeasible",
            "maxiter", "rows")
_N_C = len(_C_NAMES)

_COS8 = math.cos(math.pi / 8.0)
# right-hand rule corridor ahead of a robot (SAFETY_SPEC §5, §9)
_CORRIDOR_LEN = 3.0
_CORRIDOR_HALF = 1.0
_CORRIDOR_T = 4.0
_AXIS_MIN_SPEED = 0.2
_AXIS_MIN_ACC = 0.5
_BIAS_GAIN = 2.0
# a command leaning left of the direction of travel by more than this × α [m/s²] passes a robot that is not
# coming at it on the left
_LEAN_MIN = 0.1
_BRUTE_FORCE_UP_TO = 48
# barrier value [m/s] a pair or obstacle still has when it enters the search radius
_H_ENTRY = 1.0
# the deadlock breakers act on a robot ahead closing faster than _CLOSING [m/s] below this barrier value
# [m/s], or whose row u_nom violates (a formation flying or hovering together is left alone)
_H_TRIGGER = 2.0
_CLOSING = 0.3
# squeeze detection: two engaged neighbours whose horizontal directions are this opposite (cosine), closing
_OPPOSITE = 0.7
_SQUEEZE_CLOSING = 0.1
_H_SQUEEZE = 1.5
_SQ_GAIN = 1.0
# barrier value [m/s] at which a robot row takes twice the relaxation of a row at h = 0
_H_SLACK = 0.5
_FALLBACK_CLIMB_BELOW = 1.0
# a car's reference near a hazard accelerates across the car's heading by at most v²/R_min (what the car can
# turn at its speed v), and at least this [m/s²] (SAFETY_SPEC §1: a unicycle moves along its axis)
_LAT_FLOOR = 0.25
# how much of the slack a car's moving-obstacle row takes, relative to a robot row at h = 0
_OBS_SLACK_CAR = 0.2


@dataclass(frozen=True)
class SafetyParams:
    """Parameters of the safety filter for one robot (SAFETY_SPEC §9 defaults).

    enabled: filter this robot's command (False: its u is u_nom and the others take the whole share).
    gamma: class-K gain of the barrier rows, κ(h) = γ h [1/s]; small keeps the QPs feasible.
    gamma_v: gain of the speed rows [1/s].
    eta_alpha: braking rate α = η_α × the radius of the largest ball in the robot's input set (the
        reserve covers the tracking lag and lets several rows bind at once), in (0, 1].
    delta_m: extra separation margin added to the sum of the radii [m].
    tau_lag_s: tracking lag beyond the guidance period; the barriers assume a dead time τ = dt + tau_lag [s].
    downwash_kz: vertical scaling between two drones (separation kz times larger vertically; 1 = spheres).
    ground_clearance_m: smallest height above ground in flight [m].
    touchdown_speed: the descent speed the landing barrier allows at the ground [m/s].
    max_neighbours: most robot rows per robot (the smallest barrier values).
    max_obstacle_rows: most obstacle rows per robot (the smallest barrier values).
    slack_weight: ρ, cost of the slack s on the soft rows (ρ s²).
    slack_c_robot: how much a unit of slack relaxes a robot row (and a moving obstacle's).
    slack_c_speed: how much a unit of slack relaxes a speed row.
    right_hand_deg: bias u_nom sideways by sin(this angle) × 2α when another robot is ahead in a
        3 m × ±1 m corridor (deadlock prevention; the module's docstring says when and to which side); 0 = off.
    id_share: if > 0.5, of each pair of robots the lower index takes this share of the pair's
        constraint (deterministic symmetry breaking, SAFETY_SPEC §5); 0 = off (shares by braking rate,
        or the ``share`` weights given to ``filter``).
    vertical_yield: when the right-hand rule acts between drones, also bias u_z by this fraction of α:
        the drone with the lower index among those ahead climbs, the higher descends (breaks the squeeze
        of a symmetric swap at one altitude, where no pair row can stop the ring contracting); 0 = off.
    """

    enabled: bool = True
    gamma: float = 2.0
    gamma_v: float = 2.0
    eta_alpha: float = 0.5
    delta_m: float = 0.05
    tau_lag_s: float = 0.1
    downwash_kz: float = 1.0
    ground_clearance_m: float = 0.3
    touchdown_speed: float = 0.3
    max_neighbours: int = 16
    max_obstacle_rows: int = 8
    slack_weight: float = 100.0
    slack_c_robot: float = 1.0
    slack_c_speed: float = 3.0
    right_hand_deg: float = 30.0
    id_share: float = 0.0
    vertical_yield: float = 1.5

    def __post_init__(self):
        def positive(name):
            x = getattr(self, name)
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x > 0):
                raise UserError(f"safety.{name}: must be a finite number > 0, got {x!r}")

        def non_negative(name):
            x = getattr(self, name)
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x >= 0):
                raise UserError(f"safety.{name}: must be a finite number >= 0, got {x!r}")

        if not isinstance(self.enabled, (bool, np.bool_)):
            raise UserError(f"safety.enabled: must be true or false, got {self.enabled!r}")
        for name in ("gamma", "gamma_v", "slack_weight", "slack_c_robot", "slack_c_speed"):
            positive(name)
        for name in ("delta_m", "tau_lag_s", "ground_clearance_m", "touchdown_speed", "right_hand_deg",
                     "vertical_yield"):
            non_negative(name)
        if not (isinstance(self.eta_alpha, (int, float)) and 0 < self.eta_alpha <= 1):
            raise UserError(f"safety.eta_alpha: must be in (0, 1], got {self.eta_alpha!r}")
        if not (isinstance(self.downwash_kz, (int, float)) and 1 <= self.downwash_kz < 100):
            raise UserError(f"safety.downwash_kz: must be in [1, 100), got {self.downwash_kz!r}")
        if self.right_hand_deg >= 90:
            raise UserError(f"safety.right_hand_deg: must be below 90, got {self.right_hand_deg!r}")
        if not (self.id_share == 0 or 0.5 < self.id_share < 1):
            raise UserError(f"safety.id_share: must be 0 (off) or in (0.5, 1), got {self.id_share!r}")
        for name, top in (("max_neighbours", 32), ("max_obstacle_rows", 16)):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or not 0 <= x <= top:
                raise UserError(f"safety.{name}: must be an integer from 0 to {top}, got {x!r}")

    def to_array(self) -> np.ndarray:
        return pack(SF, self, right_hand_deg=math.radians(self.right_hand_deg))


# the per-robot parameter array (the bias angle in radians)
SF = params_layout(SafetyParams, "safety_params")


@dataclass
class SafetyOutput:
    """One filter tick for N robots.

    u (N, 3): the filtered accelerations [m/s²]; status (N,) int8: 0 u_nom kept, 1 modified, 2 slack used,
    3 relaxed (only the input rows hard), 4 solver fallback (braking); min_h (N,): the smallest barrier
    value among the robot's pairs, obstacles and ground [m/s] (inf when nothing is near); n_rows (N,):
    rows in the robot's QP; slack (N,): the slack used; counts: totals over the team for this tick.
    """

    u: np.ndarray
    status: np.ndarray
    min_h: np.ndarray
    n_rows: np.ndarray
    slack: np.ndarray
    counts: dict


# ---------------------------------------------------------------------------------------------------- kernels

@njit
def _phi(s, alpha, tau):
    """Delay-aware allowed closing speed at gap s and its slope (SAFETY_SPEC §2.2)."""
    if s >= 0.0:
        root = math.sqrt(2.0 * alpha * s + alpha * alpha * tau * tau)
        return root - alpha * tau, alpha / root
    return s / tau, 1.0 / tau


@njit
def _entry_gap(v_rel, alpha, tau):
    """The gap at which a pair closing at ``v_rel`` still has barrier value _H_ENTRY (φ(s) = v_rel + _H_ENTRY)."""
    q = v_rel + _H_ENTRY + alpha * tau
    return (q * q - alpha * alpha * tau * tau) / (2.0 * alpha)


@njit
def _box_max(a0, a1, a2, axy, aup, adn):
    """Largest value of a·u over the octagon's bounding box and the vertical bounds."""
    return axy * (abs(a0) + abs(a1)) + max(a2 * adn, -a2 * aup)


@njit
def _keep_smallest(h, a0, a1, a2, bb, soft, kh, ka, kb, ksoft, count, cap):
    """Insert a row into the list of the ``cap`` rows with the smallest h (sorted ascending)."""
    if cap == 0:
        return count
    if count == cap:
        if h >= kh[cap - 1]:
            return count
        pos = cap - 1
    else:
        pos = count
        count += 1
    while pos > 0 and kh[pos - 1] > h:
        kh[pos] = kh[pos - 1]
        ka[pos, 0] = ka[pos - 1, 0]
        ka[pos, 1] = ka[pos - 1, 1]
        ka[pos, 2] = ka[pos - 1, 2]
        kb[pos] = kb[pos - 1]
        ksoft[pos] = ksoft[pos - 1]
        pos -= 1
    kh[pos] = h
    ka[pos, 0] = a0
    ka[pos, 1] = a1
    ka[pos, 2] = a2
    kb[pos] = bb
    ksoft[pos] = soft
    return count


@njit
def _alpha_of(i, prm, planar, a_xy, a_up, a_dn):
    ball = a_xy[i] * _COS8
    if not planar[i]:
        ball = min(ball, a_up[i], a_dn[i])
    return prm[i, SF.eta_alpha] * ball


@njit
def _pair_terms(i, j, p, v, prm, radii, planar, margins, alpha, active, share, use_share, dt):
    """Barrier value, row (a·u_i ≤ bb) and the contact flag of robot i against robot j."""
    both_planar = planar[i] and planar[j]
    both_drones = (not planar[i]) and (not planar[j])
    kz = max(prm[i, SF.downwash_kz], prm[j, SF.downwash_kz]) if both_drones else 1.0
    inv_kz = 1.0 / kz
    d0 = p[i, 0] - p[j, 0]
    d1 = p[i, 1] - p[j, 1]
    d2 = 0.0 if both_planar else (p[i, 2] - p[j, 2]) * inv_kz
    e0 = v[i, 0] - v[j, 0]
    e1 = v[i, 1] - v[j, 1]
    e2 = 0.0 if both_planar else (v[i, 2] - v[j, 2]) * inv_kz
    d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if d > 1e-9:
        n0 = d0 / d
        n1 = d1 / d
        n2 = d2 / d
    else:
        # coincident: a direction both robots agree on (opposite for the two)
        d = 1e-9
        n0 = -1.0 if i < j else 1.0
        n1 = 0.0
        n2 = 0.0
    # shares: robot i takes w_i of the pair, α_ij a braking rate both can deliver
    if not active[j]:
        w = 1.0
        a_ij = alpha[i]
    else:
        idsh = max(prm[i, SF.id_share], prm[j, SF.id_share])
        if use_share:
            si = share[i]
            sj = share[j]
        elif idsh > 0.5:
            si = idsh if i < j else 1.0 - idsh
            sj = 1.0 - si
        else:
            si = alpha[i]
            sj = alpha[j]
        wi0 = min(max(si / max(si + sj, 1e-300), 1e-6), 1.0 - 1e-6)
        wj0 = 1.0 - wi0
        if planar[i] == planar[j]:
            a_ij = min(alpha[i] / wi0, alpha[j] / wj0)
            w = wi0
        else:
            nxy = math.sqrt(n0 * n0 + n1 * n1)
            if planar[i]:
                a_ij = min(alpha[j], alpha[i] / wi0)
                w = nxy * wi0
            else:
                a_ij = min(alpha[i], alpha[j] / wj0)
                w = 1.0 - nxy * wj0
    a_s = a_ij * inv_kz
    tau = dt + max(prm[i, SF.tau_lag_s], prm[j, SF.tau_lag_s])
    gamma = min(prm[i, SF.gamma], prm[j, SF.gamma])
    contact = radii[i] + radii[j]
    d_s = contact + max(prm[i, SF.delta_m], prm[j, SF.delta_m]) + margins[i] + margins[j]
    ndot = n0 * e0 + n1 * e1 + n2 * e2
    phi, dphi = _phi(d - d_s, a_s, tau)
    h = phi + ndot
    curv = max(e0 * e0 + e1 * e1 + e2 * e2 - ndot * ndot, 0.0) / d
    b = gamma * h + dphi * ndot + curv
    # −ñᵀ S u_i ≤ w b   (S = diag(1, 1, 1/kz))
    a0 = -n0
    a1 = -n1
    a2 = 0.0 if planar[i] else -n2 * inv_kz
    true_d = d if kz == 1.0 else math.sqrt(d0 * d0 + d1 * d1 + (d2 * kz) ** 2)
    return h, a0, a1, a2, w * b, true_d < contact


@njit
def _point_in_polygon(x, y, edges, e0, e1):
    inside = False
    for e in range(e0, e1):
        ax = edges[e, 0]
        ay = edges[e, 1]
        bx = edges[e, 2]
        by = edges[e, 3]
        if (ay > y) != (by > y):
            xc = ax + (y - ay) * (bx - ax) / (by - ay)
            if x < xc:
                inside = not inside
    return inside


@njit
def _obstacle_row(i, dp0, dp1, dp2, dv0, dv1, dv2, curvature, d_s, alpha, tau, gamma, planar):
    """Barrier value and row of robot i against a closest point at offset dp, relative velocity dv."""
    d = math.sqrt(dp0 * dp0 + dp1 * dp1 + dp2 * dp2)
    if d > 1e-9:
        n0 = dp0 / d
        n1 = dp1 / d
        n2 = dp2 / d
    else:
        d = 1e-9
        n0 = 1.0
        n1 = 0.0
        n2 = 0.0
    ndot = n0 * dv0 + n1 * dv1 + n2 * dv2
    phi, dphi = _phi(d - d_s, alpha, tau)
    h = phi + ndot
    b = gamma * h + dphi * ndot
    if curvature:
        b += max(dv0 * dv0 + dv1 * dv1 + dv2 * dv2 - ndot * ndot, 0.0) / d
    return h, -n0, -n1, 0.0 if planar else -n2, b


@njit
def _filter_kernel(p, v, u_nom, prm, radii, planar, a_xy, a_up, a_dn, v_xy, v_up, v_dn, dt, margins, ground_z,
                   responsive, ground_mode, share, use_share, turn_r, heading, gspeed, cyl_p, cyl_v, cyl_r, cyl_hh, edges, poly_first,
                   poly_z, poly_v, poly_box, u_out, status, min_h, n_rows, slack, counts):
    n = p.shape[0]
    n_cyl = cyl_p.shape[0]
    n_poly = poly_first.shape[0] - 1
    alpha = np.empty(n)
    active = np.empty(n, dtype=np.bool_)
    finite = np.empty(n, dtype=np.bool_)
    speed = np.empty(n)
    for i in range(n):
        ok = True
        for k in range(3):
            if not (math.isfinite(p[i, k]) and math.isfinite(v[i, k])):
                ok = False
        finite[i] = ok
        alpha[i] = _alpha_of(i, prm, planar, a_xy, a_up, a_dn)
        active[i] = ok and responsive[i] and prm[i, SF.enabled] > 0.5
        speed[i] = math.sqrt(v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2) if ok else 0.0

    # neighbour reach: rows enter while their barrier value is still above _H_ENTRY at any closing speed the
    # two can have, so no row appears at h < 0; farther pairs are not looked at
    kz_max = 1.0
    tau_max = 0.0
    alpha_min = np.inf
    d_base = 0.0
    delta_max = 0.0
    right = False
    n_planar = 0
    unequal = use_share
    for i in range(n):
        kz_max = max(kz_max, prm[i, SF.downwash_kz])
        tau_max = max(tau_max, dt + prm[i, SF.tau_lag_s])
        alpha_min = min(alpha_min, alpha[i])
        d_base = max(d_base, radii[i] + margins[i])
        delta_max = max(delta_max, prm[i, SF.delta_m])
        if prm[i, SF.right_hand_deg] > 0.0:
            right = True
        if planar[i]:
            n_planar += 1
        if prm[i, SF.id_share] > 0.5:
            unequal = True
    # the smallest α_ij of any pair: α_i + α_j for equal kinds and default shares, else at least min α
    if unequal or (0 < n_planar < n):
        alpha_pair = alpha_min
    else:
        alpha_pair = 2.0 * alpha_min
    alpha_pair = alpha_pair / kz_max
    reach = np.empty(n)
    r_max = 0.0
    for i in range(n):
        reach[i] = 2.0 * d_base + delta_max + _entry_gap(2.0 * speed[i], alpha_pair, tau_max)
        if right:
            reach[i] = max(reach[i], _CORRIDOR_LEN + 2.0 * d_base)
        r_max = max(r_max, reach[i])

    brute = n <= _BRUTE_FORCE_UP_TO
    cell = r_max * (1.0 + 1e-9) + 1e-9
    keys = np.zeros((n, 3), dtype=np.int64)
    low = np.zeros(3)
    if not brute:
        for k in range(3):
            low[k] = np.inf
        for i in range(n):
            if finite[i]:
                for k in range(3):
                    x = p[i, k] / kz_max if k == 2 else p[i, k]
                    low[k] = min(low[k], x)
        for i in range(n):
            if finite[i]:
                for k in range(3):
                    x = p[i, k] / kz_max if k == 2 else p[i, k]
                    q = (x - low[k]) / cell
                    if q > 2.0 ** 40:
                        brute = True
                    else:
                        keys[i, k] = int(q)
    first = np.zeros(2, dtype=np.int64)
    members = np.zeros(1, dtype=np.int64)
    mask = 0
    if not brute:
        first, members, mask = hash_cells(keys, n)

    mr = 64
    A = np.zeros((mr, 4))
    bvec = np.zeros(mr)
    kind = np.zeros(mr, dtype=np.int64)      # 0 input, 1 hard barrier (ground, static obstacle), 2 soft
    cval = np.zeros(mr)
    x3 = np.zeros(3)
    x4 = np.zeros(4)
    u03 = np.zeros(3)
    u04 = np.zeros(4)
    lam = np.zeros(mr + 1)
    act = np.zeros(5, dtype=np.int64)
    work = np.zeros((5, 12))
    kmax = 32
    kh = np.zeros(kmax)
    ka = np.zeros((kmax, 3))
    kb = np.zeros(kmax)
    ks = np.zeros(kmax, dtype=np.int64)
    oh = np.zeros(kmax)
    oa = np.zeros((kmax, 3))
    ob = np.zeros(kmax)
    osoft = np.zeros(kmax, dtype=np.int64)
    nb_list = np.zeros(max(n, 1), dtype=np.int64)
    eng = np.zeros((8, 2))
    tol = DEFAULT_TOL
    max_iter = DEFAULT_MAX_ITER

    for i in range(n):
        slack[i] = 0.0
        min_h[i] = np.inf
        n_rows[i] = 0
        un_ok = math.isfinite(u_nom[i, 0]) and math.isfinite(u_nom[i, 1]) and math.isfinite(u_nom[i, 2])
        if not active[i]:
            # not filtered (disabled, unresponsive): u_nom; a robot without a finite state: no acceleration
            ok_i = un_ok and finite[i]
            for k in range(3):
                u_out[i, k] = u_nom[i, k] if ok_i else 0.0
            status[i] = STATUS_KEPT if ok_i else STATUS_FALLBACK
            if not ok_i:
                counts[3] += 1
            if planar[i]:
                u_out[i, 2] = 0.0
            continue
        pl = planar[i]
        axy = a_xy[i]
        aup = 0.0 if pl else a_up[i]
        adn = 0.0 if pl else a_dn[i]
        tau_i = dt + prm[i, SF.tau_lag_s]
        gamma_i = prm[i, SF.gamma]
        K = int(prm[i, SF.max_neighbours])
        KO = int(prm[i, SF.max_obstacle_rows])
        # ---- neighbours
        n_nb = 0
        if brute:
            for j in range(n):
                if j != i and finite[j]:
                    nb_list[n_nb] = j
                    n_nb += 1
        else:
            cx = keys[i, 0]
            cy = keys[i, 1]
            cz = keys[i, 2]
            for zc in range(cz - 1, cz + 2):
                for yc in range(cy - 1, cy + 2):
                    for xc in range(cx - 1, cx + 2):
                        bk = _cell_bucket(xc, yc, zc, mask)
                        for m in range(first[bk], first[bk + 1]):
                            j = members[m]
                            if j == i or not finite[j]:
                                continue
                            if keys[j, 0] != xc or keys[j, 1] != yc or keys[j, 2] != zc:
                                continue
                            nb_list[n_nb] = j
                            n_nb += 1
        ahead = False
        reciprocal = False
        vote = 0
        ux = u_nom[i, 0] if un_ok else 0.0
        uy = u_nom[i, 1] if un_ok else 0.0
        uz = 0.0 if (pl or not un_ok) else u_nom[i, 2]
        uxy = math.sqrt(ux * ux + uy * uy)
        rh = prm[i, SF.right_hand_deg]
        corridor = min(_CORRIDOR_LEN + _CORRIDOR_T * speed[i], reach[i])
        # corridor axis: the direction of travel, or of the command when (nearly) at rest
        vxy_n = math.sqrt(v[i, 0] ** 2 + v[i, 1] ** 2)
        axis_n = 0.0
        ex = 0.0
        ey = 0.0
        if vxy_n > _AXIS_MIN_SPEED:
            ex = v[i, 0] / vxy_n
            ey = v[i, 1] / vxy_n
            axis_n = 1.0
        elif uxy > _AXIS_MIN_ACC:
            ex = ux / uxy
            ey = uy / uxy
            axis_n = 1.0
        n_pair = 0
        vyield = prm[i, SF.vertical_yield]
        sandwiched = False
        n_eng = 0
        eng_dz = 0.0
        for t in range(n_nb):
            j = nb_list[t]
            dx = p[j, 0] - p[i, 0]
            dy = p[j, 1] - p[i, 1]
            dz = 0.0 if (pl or planar[j]) else (p[j, 2] - p[i, 2]) / kz_max
            r = max(reach[i], reach[j])
            if dx * dx + dy * dy + dz * dz > r * r:
                continue
            h, a0, a1, a2, bb, touching = _pair_terms(i, j, p, v, prm, radii, planar, margins, alpha, active, share,
                                                      use_share, dt)
            if touching and i < j:
                counts[5] += 1
            if h < min_h[i]:
                min_h[i] = h
            # the breakers act on a robot ahead that blocks u_nom, or that closes fast; not between a drone and a
            # ground robot a separation apart vertically (a drone tracking the robot below it): they cannot meet
            closing = (dx * (v[i, 0] - v[j, 0]) + dy * (v[i, 1] - v[j, 1])) / math.sqrt(dx * dx + dy * dy + 1e-18)
            blocks = a0 * ux + a1 * uy + a2 * uz > bb
            if pl != planar[j] and abs(p[j, 2] - p[i, 2]) > radii[i] + radii[j] + prm[i, SF.delta_m] + margins[i] + \
                    margins[j]:
                blocks = False
                closing = 0.0
            # a robot coming at this one is a reciprocal encounter (both must pick the same rule); one that is
            # not (hovering, crossing, going away) needs a breaker only once it blocks u_nom
            toward = -(dx * v[j, 0] + dy * v[j, 1]) / math.sqrt(dx * dx + dy * dy + 1e-18)
            coming = toward > _CLOSING
            if rh > 0.0 and axis_n > 0.0 and active[j] and (blocks or (coming and h < _H_TRIGGER and
                                                                       closing > _CLOSING)):
                along = dx * ex + dy * ey
                lat = -dx * ey + dy * ex
                if 0.0 < along <= corridor and abs(lat) <= _CORRIDOR_HALF and abs(dz) <= _CORRIDOR_HALF:
                    ahead = True
                    if coming:
                        reciprocal = True
                    # the vertical yield only between drones that both come at each other (a swap's deadlock);
                    # past a hovering or crossing drone the sideways bias is enough
                    if not pl and not planar[j] and coming:
                        vote += 1 if j > i else -1
            if vyield > 0.0 and not sandwiched and h < _H_SQUEEZE and (blocks or closing > _SQUEEZE_CLOSING):
                # engaged neighbours on opposite sides: no pair row can be met by pushing along its normal
                hn = math.sqrt(dx * dx + dy * dy)
                if hn > 1e-9:
                    for q in range(n_eng):
                        if eng[q, 0] * dx + eng[q, 1] * dy < -_OPPOSITE * hn:
                            sandwiched = True
                    eng_dz += p[i, 2] - p[j, 2]
                    if n_eng < eng.shape[0]:
                        eng[n_eng, 0] = dx / hn
                        eng[n_eng, 1] = dy / hn
                        n_eng += 1
            if bb >= _box_max(a0, a1, a2, axy, aup, adn):
                continue
            n_pair = _keep_smallest(h, a0, a1, a2, bb, 2 if active[j] else 1, kh, ka, kb, ks, n_pair, K)
        # ---- obstacles
        n_obs = 0
        si = speed[i]
        for o in range(n_cyl):
            lo = cyl_p[o, 2] - cyl_hh[o]
            hi = cyl_p[o, 2] + cyl_hh[o]
            pz = p[i, 2]
            d_s = radii[i] + cyl_r[o] + prm[i, SF.delta_m] + margins[i]
            dp0 = p[i, 0] - cyl_p[o, 0]
            dp1 = p[i, 1] - cyl_p[o, 1]
            if pl:
                if pz < lo - d_s or pz > hi + d_s:
                    continue
                dp2 = 0.0
                interior = True
            else:
                czc = min(max(pz, lo), hi)
                dp2 = pz - czc
                interior = lo < pz < hi
            dv0 = v[i, 0] - cyl_v[o, 0]
            dv1 = v[i, 1] - cyl_v[o, 1]
            dv2 = 0.0 if interior else v[i, 2] - cyl_v[o, 2]
            vr = si + math.sqrt(cyl_v[o, 0] ** 2 + cyl_v[o, 1] ** 2 + cyl_v[o, 2] ** 2)
            reach_o = d_s + _entry_gap(vr, alpha[i], tau_i)
            if dp0 * dp0 + dp1 * dp1 + dp2 * dp2 > reach_o * reach_o:
                continue
            if dp0 * dp0 + dp1 * dp1 + dp2 * dp2 < (radii[i] + cyl_r[o]) ** 2:
                counts[4] += 1
            h, a0, a1, a2, bb = _obstacle_row(i, dp0, dp1, dp2, dv0, dv1, dv2, True, d_s, alpha[i], tau_i,
                                              gamma_i, pl)
            if h < min_h[i]:
                min_h[i] = h
            if bb >= _box_max(a0, a1, a2, axy, aup, adn):
                continue
            moving = cyl_v[o, 0] != 0.0 or cyl_v[o, 1] != 0.0 or cyl_v[o, 2] != 0.0
            n_obs = _keep_smallest(h, a0, a1, a2, bb, 2 if moving else 1, oh, oa, ob, osoft, n_obs, KO)
        for q in range(n_poly):
            zt = poly_z[q, 0]
            zb = poly_z[q, 1]
            pz = p[i, 2]
            d_s = radii[i] + prm[i, SF.delta_m] + margins[i]
            vr = si + math.sqrt(poly_v[q, 0] ** 2 + poly_v[q, 1] ** 2 + poly_v[q, 2] ** 2)
            reach_o = d_s + _entry_gap(vr, alpha[i], tau_i)
            # bounding-box distance first
            bx = max(poly_box[q, 0] - p[i, 0], 0.0, p[i, 0] - poly_box[q, 2])
            by = max(poly_box[q, 1] - p[i, 1], 0.0, p[i, 1] - poly_box[q, 3])
            bz = 0.0 if pl else max(zt - pz, 0.0, pz - zb)
            if pl and (pz < zt - d_s or pz > zb + d_s):
                continue
            if bx * bx + by * by + bz * bz > reach_o * reach_o:
                continue
            moving = poly_v[q, 0] != 0.0 or poly_v[q, 1] != 0.0 or poly_v[q, 2] != 0.0
            soft_o = 2 if moving else 1
            dv0 = v[i, 0] - poly_v[q, 0]
            dv1 = v[i, 1] - poly_v[q, 1]
            dv2 = 0.0 if pl else v[i, 2] - poly_v[q, 2]
            in_xy = _point_in_polygon(p[i, 0], p[i, 1], edges, poly_first[q], poly_first[q + 1])
            if in_xy and not pl:
                if zt < pz < zb:
                    counts[4] += 1
                elif pz <= zt:
                    h, a0, a1, a2, bb = _obstacle_row(i, 0.0, 0.0, pz - zt, dv0, dv1, dv2, False, d_s, alpha[i],
                                                      tau_i, gamma_i, pl)
                    if h < min_h[i]:
                        min_h[i] = h
                    if bb < _box_max(a0, a1, a2, axy, aup, adn):
                        n_obs = _keep_smallest(h, a0, a1, a2, bb, soft_o, oh, oa, ob, osoft, n_obs, KO)
                else:
                    h, a0, a1, a2, bb = _obstacle_row(i, 0.0, 0.0, pz - zb, dv0, dv1, dv2, False, d_s, alpha[i],
                                                      tau_i, gamma_i, pl)
                    if h < min_h[i]:
                        min_h[i] = h
                    if bb < _box_max(a0, a1, a2, axy, aup, adn):
                        n_obs = _keep_smallest(h, a0, a1, a2, bb, soft_o, oh, oa, ob, osoft, n_obs, KO)
            elif in_xy:
                counts[4] += 1
            czc = min(max(pz, zt), zb)
            dp2 = 0.0 if pl else pz - czc
            for e in range(poly_first[q], poly_first[q + 1]):
                ax = edges[e, 0]
                ay = edges[e, 1]
                ex = edges[e, 2] - ax
                ey = edges[e, 3] - ay
                ll = ex * ex + ey * ey
                tt = ((p[i, 0] - ax) * ex + (p[i, 1] - ay) * ey) / ll if ll > 0.0 else 0.0
                tt = min(max(tt, 0.0), 1.0)
                dp0 = p[i, 0] - (ax + tt * ex)
                dp1 = p[i, 1] - (ay + tt * ey)
                if dp0 * dp0 + dp1 * dp1 + dp2 * dp2 > reach_o * reach_o:
                    continue
                h, a0, a1, a2, bb = _obstacle_row(i, dp0, dp1, dp2, dv0, dv1, dv2, False, d_s, alpha[i], tau_i,
                                                  gamma_i, pl)
                if in_xy and (pl or zt < pz < zb):
                    # inside: the face pushes outward, the way out
                    h = -abs(h)
                    nrm = math.sqrt(dp0 * dp0 + dp1 * dp1) + 1e-12
                    a0 = dp0 / nrm
                    a1 = dp1 / nrm
                    a2 = 0.0
                    bb = min(bb, 0.0)
                if h < min_h[i]:
                    min_h[i] = h
                if bb >= _box_max(a0, a1, a2, axy, aup, adn):
                    continue
                n_obs = _keep_smallest(h, a0, a1, a2, bb, soft_o, oh, oa, ob, osoft, n_obs, KO)

        # ---- nominal command, with the right-hand turn when someone is ahead
        if ahead:
            # a bias to the right of the direction of travel (not a rotation of u_nom: a tracking command
            # rotated back to its goal would leave the course unchanged in the steady state)
            bias = math.sin(rh) * _BIAS_GAIN * alpha[i]
            # past robots that are not coming at it, the robot keeps the side its own command leans to (a
            # tracker whose target turns left goes round on the left); reciprocal encounters keep to the right
            lean = -ey * ux + ex * uy
            if not reciprocal and lean < -_LEAN_MIN * alpha[i]:
                bias = -bias
            u03[0] = ux - bias * ey
            u03[1] = uy + bias * ex
        else:
            u03[0] = ux
            u03[1] = uy
        u03[2] = uz
        if sandwiched:
            # squeezed between neighbours: alternate by index parity, drones up and down, ground robots
            # braking or not, so that the row of robots buckles instead of being crushed
            if pl:
                if i % 2 == 1 and vxy_n > 1e-9:
                    u03[0] -= vyield * alpha[i] * v[i, 0] / vxy_n
                    u03[1] -= vyield * alpha[i] * v[i, 1] / vxy_n
            else:
                # away from the engaged neighbours' mean height if there is one, else by parity
                if abs(eng_dz) > 0.05 * max(n_eng, 1):
                    up = eng_dz < 0.0
                else:
                    up = i % 2 == 0
                u03[2] = uz - (_SQ_GAIN * alpha[i] if up else -_SQ_GAIN * alpha[i])
        elif ahead and vote != 0 and vyield > 0.0:
            # of two drones in each other's way, the lower index climbs and the higher descends
            u03[2] = uz - (vyield * alpha[i] if vote > 0 else -vyield * alpha[i])
        # ---- rows
        m = 0
        for k in range(8):
            ang = k * (math.pi / 4.0)
            A[m, 0] = math.cos(ang)
            A[m, 1] = math.sin(ang)
            A[m, 2] = 0.0
            bvec[m] = axy * _COS8
            kind[m] = 0
            m += 1
        if not pl:
            A[m, 0] = 0.0
            A[m, 1] = 0.0
            A[m, 2] = 1.0
            bvec[m] = adn
            kind[m] = 0
            m += 1
            A[m, 0] = 0.0
            A[m, 1] = 0.0
            A[m, 2] = -1.0
            bvec[m] = aup
            kind[m] = 0
            m += 1
        if pl and turn_r[i] > 0.0 and math.isfinite(heading[i]) and n_pair + n_obs > 0:
            # a car near a hazard: its reference may not step sideways faster than the car can turn, so that the
            # way out the QP finds is along the car's axis (forward or reversing), which the car can drive
            a_lat = min(max(gspeed[i] * gspeed[i] / turn_r[i], _LAT_FLOOR), axy)
            for sgn in (1.0, -1.0):
                A[m, 0] = -sgn * math.sin(heading[i])
                A[m, 1] = sgn * math.cos(heading[i])
                A[m, 2] = 0.0
                bvec[m] = a_lat
                kind[m] = 0
                m += 1
        gv = prm[i, SF.gamma_v]
        c_speed = prm[i, SF.slack_c_speed]
        c_robot = prm[i, SF.slack_c_robot]
        vxy2 = v[i, 0] ** 2 + v[i, 1] ** 2
        if vxy2 > 1e-12:
            A[m, 0] = v[i, 0]
            A[m, 1] = v[i, 1]
            A[m, 2] = 0.0
            bvec[m] = 0.5 * gv * (v_xy[i] ** 2 - vxy2)
            kind[m] = 2
            cval[m] = c_speed * math.sqrt(vxy2)
            m += 1
        if not pl:
            A[m, 0] = 0.0
            A[m, 1] = 0.0
            A[m, 2] = 1.0
            bvec[m] = gv * (v_dn[i] - v[i, 2])
            kind[m] = 2
            cval[m] = c_speed
            m += 1
            A[m, 0] = 0.0
            A[m, 1] = 0.0
            A[m, 2] = -1.0
            bvec[m] = gv * (v_up[i] + v[i, 2])
            kind[m] = 2
            cval[m] = c_speed
            m += 1
            gm = ground_mode[i]
            if gm != GROUND_NONE:
                height = ground_z[i] - p[i, 2]
                a_g = prm[i, SF.eta_alpha] * aup
                if gm == GROUND_LANDING:
                    phi, dphi = _phi(height, a_g, tau_i)
                    phi += prm[i, SF.touchdown_speed]
                else:
                    phi, dphi = _phi(height - prm[i, SF.ground_clearance_m], a_g, tau_i)
                hg = phi - v[i, 2]
                if hg < min_h[i]:
                    min_h[i] = hg
                A[m, 0] = 0.0
                A[m, 1] = 0.0
                A[m, 2] = 1.0
                bvec[m] = gamma_i * hg - dphi * v[i, 2]
                kind[m] = 1
                cval[m] = 1.0
                m += 1
        for t in range(n_pair):
            A[m, 0] = ka[t, 0]
            A[m, 1] = ka[t, 1]
            A[m, 2] = ka[t, 2]
            bvec[m] = kb[t]
            kind[m] = ks[t]
            # relaxation goes first to the rows with the most barrier left
            cval[m] = c_robot * (1.0 + max(kh[t], 0.0) / _H_SLACK)
            m += 1
        for t in range(n_obs):
            A[m, 0] = oa[t, 0]
            A[m, 1] = oa[t, 1]
            A[m, 2] = oa[t, 2]
            bvec[m] = ob[t]
            kind[m] = osoft[t]
            # a car relaxes its moving-obstacle rows last: the robots it meets brake for it too, the vehicle not
            cval[m] = c_robot * (_OBS_SLACK_CAR if pl and turn_r[i] > 0.0 else 1.0)
            m += 1
        n_rows[i] = m
        counts[8] += m
        # ---- stage 1: all rows hard
        for t in range(m):
            A[t, 3] = 0.0
        st, _ = qp_project(u03, A[:, :3], bvec, m, tol, max_iter, x3, lam, act, work)
        res = -1
        s_used = 0.0
        if st == OPTIMAL:
            res = STATUS_MODIFIED
            for k in range(3):
                u_out[i, k] = x3[k]
        else:
            counts[6] += 1
            if st == MAXITER:
                counts[7] += 1
            # ---- stage 2, then 3: one slack σ = √ρ s on the soft rows (stage 3: on all but the input rows)
            sq = math.sqrt(prm[i, SF.slack_weight])
            for stage in range(2, 4):
                for t in range(m):
                    if kind[t] == 2 or (stage == 3 and kind[t] == 1):
                        A[t, 3] = -cval[t] / sq
                    else:
                        A[t, 3] = 0.0
                A[m, 0] = 0.0
                A[m, 1] = 0.0
                A[m, 2] = 0.0
                A[m, 3] = -1.0
                bvec[m] = 0.0
                for k in range(3):
                    u04[k] = u03[k]
                u04[3] = 0.0
                st, _ = qp_project(u04, A, bvec, m + 1, tol, max_iter, x4, lam, act, work)
                if st == OPTIMAL:
                    res = stage
                    s_used = max(x4[3], 0.0) / sq
                    for k in range(3):
                        u_out[i, k] = x4[k]
                    break
                if st == MAXITER:
                    counts[7] += 1
        if res < 0:
            # solver failure: brake along the velocity, climbing when low
            res = STATUS_FALLBACK
            sp = speed[i]
            for k in range(3):
                u_out[i, k] = -alpha[i] * v[i, k] / sp if sp > 1e-9 else 0.0
            if not pl and ground_mode[i] != GROUND_NONE and ground_z[i] - p[i, 2] < _FALLBACK_CLIMB_BELOW:
                u_out[i, 2] = -prm[i, SF.eta_alpha] * aup
        if pl:
            u_out[i, 2] = 0.0
        if res == STATUS_MODIFIED and not ahead and not sandwiched and un_ok and u_out[i, 0] == u_nom[i, 0] and \
                u_out[i, 1] == u_nom[i, 1] and u_out[i, 2] == (0.0 if pl else u_nom[i, 2]):
            res = STATUS_KEPT
        status[i] = res
        slack[i] = s_used
        if res == STATUS_MODIFIED:
            counts[0] += 1
        elif res == STATUS_SLACK:
            counts[1] += 1
        elif res == STATUS_RELAXED:
            counts[2] += 1
        elif res == STATUS_FALLBACK:
            counts[3] += 1


# ---------------------------------------------------------------------------------------------------- Python side

def _per_robot(name, x, n, dtype=float):
    a = np.asarray(x, dtype=dtype)
    if a.ndim == 0:
        a = np.full(n, a, dtype=dtype)
    a = a.reshape(-1)
    if a.shape[0] != n:
        raise UserError(f"{name}: expected {n} values, got {a.shape[0]}")
    if dtype is float and not np.all(np.isfinite(a)):
        raise UserError(f"{name}: must be finite")
    return np.ascontiguousarray(a)


class SafetyFilter:
    """The compiled CBF-QP safety filter for a team of N robots (see the module docstring).

    params: one :class:`SafetyParams` or a sequence of N; radii (N,) [m]; planar (N,) bool, True for
    ground robots; a_xy (N,) horizontal acceleration limit, a_up, a_dn (N,) upward and downward
    acceleration limits [m/s²]; v_xy, v_up, v_dn (N,) speed limits [m/s]; dt the guidance period [s].
    """

    def __init__(self, params, radii, planar, a_xy, a_up, a_dn, v_xy, v_up, v_dn, dt, turn_radius=None):
        radii = np.asarray(radii, dtype=float).reshape(-1)
        n = radii.shape[0]
        if n == 0:
            raise UserError("radii: the team is empty")
        if isinstance(params, SafetyParams):
            params = [params] * n
        params = list(params)
        if len(params) != n or not all(isinstance(x, SafetyParams) for x in params):
            raise UserError(f"params: expected one SafetyParams or {n} of them")
        self.n = n
        self.params = tuple(params)
        self._prm = np.ascontiguousarray(np.vstack([x.to_array() for x in params]))
        self.radii = _per_robot("radii", radii, n)
        if np.any(self.radii < 0):
            raise UserError("radii: must be >= 0")
        self.planar = _per_robot("planar", planar, n, dtype=np.bool_)
        limits = {}
        for name, val in (("a_xy", a_xy), ("a_up", a_up), ("a_dn", a_dn), ("v_xy", v_xy), ("v_up", v_up),
                          ("v_dn", v_dn)):
            arr = _per_robot(name, val, n)
            need = ~self.planar if name in ("a_up", "a_dn", "v_up", "v_dn") else np.ones(n, bool)
            if np.any(arr[need] <= 0):
                raise UserError(f"{name}: must be > 0")
            limits[name] = np.where(need, arr, np.maximum(arr, 1e-6))
        self.a_xy, self.a_up, self.a_dn = limits["a_xy"], limits["a_up"], limits["a_dn"]
        self.v_xy, self.v_up, self.v_dn = limits["v_xy"], limits["v_up"], limits["v_dn"]
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise UserError(f"dt: must be a finite number > 0, got {dt!r}")
        self.dt = float(dt)
        self.turn_radius = np.zeros(n) if turn_radius is None else _per_robot("turn_radius", turn_radius, n)
        if np.any(self.turn_radius < 0):
            raise UserError("turn_radius: must be >= 0")
        self._obstacle_cache = (None, None)

    def _obstacle_arrays(self, obstacles: Obstacles | None):
        if obstacles is None:
            obstacles = Obstacles.none()
        if self._obstacle_cache[0] is obstacles:
            return self._obstacle_cache[1]
        if not isinstance(obstacles, Obstacles):
            raise UserError("obstacles: expected a potential_field.Obstacles")
        edges, first, pz, pv, box = [], [0], [], [], []
        for poly in obstacles.polygons:
            a = poly.vertices
            # orientation does not matter: rows use distances, inside-ness the crossing rule
            b = np.roll(a, -1, axis=0)
            edges.append(np.hstack([a, b]))
            first.append(first[-1] + len(a))
            pz.append([poly.z_top, poly.z_bottom])
            pv.append(poly.velocity)
            box.append([*a.min(axis=0), *a.max(axis=0)])
        arrays = (np.ascontiguousarray(obstacles.positions, dtype=float),
                  np.ascontiguousarray(obstacles.velocities, dtype=float),
                  np.ascontiguousarray(obstacles.radii, dtype=float),
                  np.ascontiguousarray(obstacles.half_heights, dtype=float),
                  np.ascontiguousarray(np.vstack(edges) if edges else np.zeros((0, 4))),
                  np.asarray(first, dtype=np.int64),
                  np.ascontiguousarray(np.array(pz, dtype=float).reshape(-1, 2)),
                  np.ascontiguousarray(np.array(pv, dtype=float).reshape(-1, 3)),
                  np.ascontiguousarray(np.array(box, dtype=float).reshape(-1, 4)))
        self._obstacle_cache = (obstacles, arrays)
        return arrays

    def filter(self, p, v, u_nom, *, margins=None, obstacles=None, ground_z=0.0, responsive=None,
               ground_mode=None, share=None, heading=None, ground_speed=None) -> SafetyOutput:
        """Filter the desired accelerations ``u_nom`` (N, 3) of robots at ``p``, ``v`` (N, 3) NED.

        margins (N,): extra radius per robot [m], default 0; obstacles: ``potential_field.Obstacles``;
        ground_z: NED z of the ground under each robot, scalar or (N,); responsive (N,) bool: False for a
        robot that will not react (landed, crashed, disarmed) — a static obstacle for the others, its own
        u is u_nom; ground_mode (N,) int8: 0 flight, 1 landing, 2 no ground row; share (N,) > 0: priority
        weights of the pair split (a larger share = more responsibility); heading (N,) [rad] and ground_speed (N,)
        [m/s]: a ground robot's estimated heading and speed, for the axis rows of robots with a ``turn_radius``
        (NaN heading: none).
        """
        n = self.n
        p = np.ascontiguousarray(p, dtype=float)
        v = np.ascontiguousarray(v, dtype=float)
        u_nom = np.ascontiguousarray(u_nom, dtype=float)
        for name, a in (("p", p), ("v", v), ("u_nom", u_nom)):
            if a.shape != (n, 3):
                raise UserError(f"{name}: expected shape ({n}, 3), got {a.shape}")
        margins = np.zeros(n) if margins is None else _per_robot("margins", margins, n)
        if np.any(margins < 0):
            raise UserError("margins: must be >= 0")
        gz = _per_robot("ground_z", ground_z, n)
        resp = np.ones(n, np.bool_) if responsive is None else _per_robot("responsive", responsive, n, np.bool_)
        if ground_mode is None:
            gm = np.zeros(n, np.int8)
        else:
            gm = _per_robot("ground_mode", ground_mode, n, np.int8)
            if np.any((gm < 0) | (gm > 2)):
                raise UserError("ground_mode: 0 flight, 1 landing or 2 none")
        if share is None:
            sh = np.ones(n)
            use_share = False
        else:
            sh = _per_robot("share", share, n)
            if np.any(sh <= 0):
                raise UserError("share: weights must be > 0")
            use_share = True
        hd = np.full(n, np.nan) if heading is None else np.ascontiguousarray(np.asarray(heading, float).reshape(n))
        gs = np.zeros(n) if ground_speed is None else _per_robot("ground_speed", ground_speed, n)
        obs = self._obstacle_arrays(obstacles)
        u = np.empty((n, 3))
        status = np.empty(n, np.int8)
        min_h = np.empty(n)
        n_rows = np.empty(n, np.int64)
        slack = np.empty(n)
        counts = np.zeros(_N_C, np.int64)
        _filter_kernel(p, v, u_nom, self._prm, self.radii, self.planar, self.a_xy, self.a_up, self.a_dn,
                       self.v_xy, self.v_up, self.v_dn, self.dt, margins, gz, resp, gm, sh, use_share,
                       self.turn_radius, hd, gs, *obs,
                       u, status, min_h, n_rows, slack, counts)
        c = {name: int(x) for name, x in zip(_C_NAMES, counts)}
        c["max_slack"] = float(slack.max()) if n else 0.0
        return SafetyOutput(u, status, min_h, n_rows, slack, c)


__all__ = ["SafetyParams", "SafetyFilter", "SafetyOutput", "STATUS_KEPT", "STATUS_MODIFIED", "STATUS_SLACK",
           "STATUS_RELAXED", "STATUS_FALLBACK", "GROUND_FLIGHT", "GROUND_LANDING", "GROUND_NONE"]

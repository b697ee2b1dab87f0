"""The safety layer between the potential field and the robots (DESIGN "The second wave"; SAFETY_SPEC §2, §9).

Each guidance tick the field computes its command for every robot's virtual reference (the paper's method,
unchanged); this layer hands that command to the CBF-QP filter (``guidance.safety_filter``), which changes it
as little as possible so that the references keep their separation from each other, from the obstacles and
from the ground, within the references' acceleration and speed limits. The references are what the filter
controls exactly (a double integrator; a BS drone's is its reference model), so the robots inherit the
separation up to how far each is from its reference: that distance (the tracking error, held as a slowly
decaying maximum) and the navigation's uncertainty are added to each robot's radius.

``{enabled: false}`` in the scenario's ``safety`` block runs the paper's field alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.guidance import potential_field as pf
from swarmgnc.guidance.safety_filter import GROUND_FLIGHT, GROUND_LANDING, GROUND_NONE

# what a robot's navigation adds to its radius: how far its estimate may be from the truth [m]
NAV_MARGIN_M = {"truth": 0.0, "mocap": 0.02, "estimated": 0.5}
# per guidance tick, the held tracking error decays by this factor toward the current one
TRACKING_ERROR_DECAY = 0.995
# flight modes of the ground barrier (guidance.safety_filter): flight, landing, none (on the ground)


# on the ground and in the first centimetres of a takeoff a drone moves only vertically (PX4 climbs before it
# moves sideways): the horizontal command only brakes the reference, at this rate [1/s]
GROUND_HOLD_GAIN = 4.0


def hold_on_ground(guidance, a_nom, ground_mode, v_f=None):
    """``a_nom`` with the horizontal part replaced, for drones near the ground (``ground_mode`` GROUND_NONE), by
    a brake of their reference's horizontal velocity (``v_f``: ``guidance.filter_state()``'s, read if not given):
    a repulsion or a carrot cannot drag a drone sideways along the ground (a crash at 1 m/s)."""
    near = (np.asarray(ground_mode) == GROUND_NONE) & ~guidance.planar
    if np.any(near):
        if v_f is None:
            _, v_f = guidance.filter_state()
        a_nom[near, :2] = -GROUND_HOLD_GAIN * v_f[near, :2]
        a_xy = guidance.prm[near, pf.PARAMS.a_lim_xy]
        norm = np.hypot(a_nom[near, 0], a_nom[near, 1])
        scale = np.minimum(1.0, a_xy / np.maximum(norm, 1e-12))
        a_nom[near, :2] *= scale[:, None]
    return a_nom


class GroundHold:
    """The guidance hook without the safety layer: only ``hold_on_ground``."""

    def __init__(self, n: int, planar):
        self.ground_mode = np.where(planar, GROUND_NONE, GROUND_FLIGHT).astype(np.int8)

    def __call__(self, guidance, p_est, v_est, a_nom):
        return hold_on_ground(guidance, a_nom, self.ground_mode)


def safety_params(overrides: dict):
    """``SafetyParams`` from a scenario's ``safety`` block (unknown keys are one-line errors)."""
    from swarmgnc.guidance.safety_filter import SafetyParams

    known = {f.name for f in dataclasses.fields(SafetyParams)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise UserError(f"safety: unknown parameter {unknown[0]!r} (known: {', '.join(sorted(known))})")
    try:
        return SafetyParams(**overrides)
    except (TypeError, ValueError) as exc:
        raise UserError(f"safety: {exc}") from None


class SafetyLayer:
    """The filter of a mission's team, called by ``PotentialFieldGuidance.step`` (its ``safety`` hook).

    Before each step the engine sets ``obstacles`` (the world's, now), ``responsive`` (N,) (False: a robot
    that will not move — crashed, landed, disarmed — a static obstacle for the others) and ``ground_mode``
    (N,) (each robot's flight mode) and ``heading`` (N,) (each ground robot's estimated heading, NaN for drones).
    ``turn_radii`` (N,): each car's smallest turning radius (0 for a robot that turns in place, and drones)."""

    def __init__(self, params, guidance: pf.PotentialFieldGuidance, radii, state_sources, dt: float,
                 ground_z: float = 0.0, turn_radii=None):
        from swarmgnc.guidance.safety_filter import SafetyFilter

        self.params = params
        n = guidance.n
        prm = guidance.prm
        self.n = n
        self.nav_margin = np.array([NAV_MARGIN_M[s] for s in state_sources], dtype=float)
        self.tracking_error = np.zeros(n)
        self.ground_z = float(ground_z)
        self.obstacles = None
        self.responsive = np.ones(n, dtype=bool)
        self.ground_mode = np.where(guidance.planar, GROUND_NONE, GROUND_FLIGHT).astype(np.int8)
        self.share = None
        self.heading = np.full(n, np.nan)
        self.filter = SafetyFilter(params, np.asarray(radii, dtype=float), guidance.planar.copy(),
                                   prm[:, pf.PARAMS.a_lim_xy].copy(), prm[:, pf.PARAMS.a_lim_z].copy(),
                                   prm[:, pf.PARAMS.a_lim_z].copy(), prm[:, pf.PARAMS.v_lim_xy].copy(),
                                   prm[:, pf.PARAMS.v_lim_z].copy(), prm[:, pf.PARAMS.v_lim_z].copy(), dt,
                                   turn_radius=turn_radii)
        self.last = None
        # counts over the run, by the filter's status codes (0 kept, 1 modified, 2 slack, 3 relaxed, 4 fallback)
        self.status_counts = np.zeros(5, dtype=np.int64)
        self.min_h = np.full(n, np.inf)

    def __call__(self, guidance, p_est, v_est, a_nom):
        p_f, v_f = guidance.filter_state()
        a_nom = hold_on_ground(guidance, a_nom, self.ground_mode, v_f)
        # the leash keeps every reference within l_max of its robot's estimate after each step: a larger gap is
        # a jump of the estimate (a GNSS fix, a reset), which the next step's leash removes, not a tracking error
        err = np.minimum(np.linalg.norm(p_est - p_f, axis=1), guidance.prm[:, pf.PARAMS.l_max])
        self.tracking_error = np.maximum(err, TRACKING_ERROR_DECAY * self.tracking_error)
        margins = self.tracking_error + self.nav_margin
        # a landing drone's height estimate may put it below the ground it has not touched yet: its touchdown
        # barrier counts the ground as deeper by the navigation's uncertainty, so that it still comes down (its
        # land task sets the descent speed) instead of hovering a few centimetres up
        ground_z = self.ground_z + np.where(self.ground_mode == GROUND_LANDING, self.nav_margin, 0.0)
        out = self.filter.filter(p_f, v_f, a_nom, margins=margins, obstacles=self.obstacles, ground_z=ground_z,
                                 responsive=self.responsive, ground_mode=self.ground_mode, share=self.share,
                                 heading=self.heading, ground_speed=np.hypot(v_est[:, 0], v_est[:, 1]))
        self.last = out
        status = np.asarray(out.status)
        self.status_counts += np.bincount(np.clip(status, 0, 4), minlength=5)[:5]
        self.min_h = np.minimum(self.min_h, np.asarray(out.min_h))
        return np.ascontiguousarray(out.u, dtype=float)

    def constrained(self) -> np.ndarray:
        """(N,) bool: robots whose command the filter changed at the last step."""
        if self.last is None:
            return np.zeros(self.n, dtype=bool)
        return np.asarray(self.last.status) > 0

    def summary(self) -> dict:
        total = int(self.status_counts.sum())
        names = ("kept", "modified", "slack", "relaxed", "fallback")
        out = {f"solves_{k}": int(c) for k, c in zip(names, self.status_counts)}
        out["solves"] = total
        out["relaxed_per_1000"] = 1000.0 * float(self.status_counts[2:].sum()) / max(total, 1)
        return out


# course-based altitude layers (SAFETY_SPEC §5): drones whose courses oppose fly half a layer apart
LAYER_SPACING_M = 0.6  # between the four layers, centred on the route's altitude
LAYER_SECTORS = 4  # course sectors, each its own layer
LAYER_CROSSING_COS = 0.7  # courses that differ by more than ~45° cross
LAYER_RANGE_M = 8.0  # a drone this close horizontally, in the same altitude band, with an opposing course
LAYER_BAND_M = 1.5
LAYER_RATE_MPS = 0.5  # how fast a drone moves to, and back from, its layer
LAYER_SETTLE_S = 1.0  # the vertical loop's settling, before the arrival


@njit
def _crossing_hits(xy, z, unit, r, band, cos_max, hit):
    """``hit[k]`` = True for each of the points ``xy`` (M, 2) with another within ``r`` horizontally, within
    ``band`` in z, whose course ``unit`` (M, 2) differs (cosine < ``cos_max``): a hashed grid of cell r."""
    m = xy.shape[0]
    ix = np.floor(xy[:, 0] / r).astype(np.int64)
    iy = np.floor(xy[:, 1] / r).astype(np.int64)
    iy0 = iy.min() - 1
    span = iy.max() - iy0 + 2
    key = (ix - ix.min() + 1) * span + (iy - iy0)
    order = np.argsort(key)
    skey = key[order]
    r2 = r * r
    for a in range(m):
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                c = key[a] + dx * span + dy
                lo = np.searchsorted(skey, c)
                hi = np.searchsorted(skey, c, side="right")
                for q in range(lo, hi):
                    b = order[q]
                    if b <= a:
                        continue
                    ex = xy[a, 0] - xy[b, 0]
                    ey = xy[a, 1] - xy[b, 1]
                    if ex * ex + ey * ey > r2 or abs(z[a] - z[b]) >= band:
                        continue
                    if unit[a, 0] * unit[b, 0] + unit[a, 1] * unit[b, 1] < cos_max:
                        hit[a] = True
                        hit[b] = True


def compile_crossing_kernel() -> None:
    """Compile (or load from the cache) ``_crossing_hits`` before a run needs it (a lone point: nothing hit)."""
    _crossing_hits(np.zeros((1, 2)), np.zeros(1), np.ones((1, 2)), LAYER_RANGE_M, LAYER_BAND_M, LAYER_CROSSING_COS,
                   np.zeros(1, dtype=np.bool_))


class AltitudeLayers:
    """Breaks the symmetric deadlocks of crossing drones before they form: a drone on a route with another
    drone nearby whose course opposes its own (cos < 0) moves to a layer half a metre above its route if its
    course is in [0°, 180°) (east of north), below otherwise; with no such neighbour it returns to its
    route's altitude. Deterministic, and no change at all to a drone that meets nobody head on."""

    def __init__(self, n: int):
        self.offset = np.zeros(n)

    def apply(self, p, p_tar, v_tar, eligible, dt, goal_m=None):
        """Shifts ``p_tar``'s z in place for the ``eligible`` (N,) drones (on a route task); ``goal_m(rows)``: the
        horizontal distance of those robots to the end of each one's route (the layer is gone when the drone gets
        there), asked only for the drones that want a layer."""
        speed = np.hypot(v_tar[:, 0], v_tar[:, 1])
        moving = eligible & (speed > 0.1)
        want = np.zeros(len(p))
        idx = np.flatnonzero(moving)
        if len(idx) >= 2:
            course = np.arctan2(v_tar[idx, 1], v_tar[idx, 0])
            unit = np.column_stack([np.cos(course), np.sin(course)])
            hit = np.zeros(len(idx), dtype=np.bool_)
            _crossing_hits(np.ascontiguousarray(p[idx, :2]), np.ascontiguousarray(p[idx, 2]), unit, LAYER_RANGE_M,
                           LAYER_BAND_M + LAYER_SECTORS * LAYER_SPACING_M, LAYER_CROSSING_COS, hit)
            if hit.any():
                # sectors 0..3 from north through east; opposite sectors two layers apart (NED: up is -z)
                sector = np.floor((course % (2 * np.pi)) / (2 * np.pi) * LAYER_SECTORS).astype(int) % LAYER_SECTORS
                level = np.array([-1.5, -0.5, 1.5, 0.5])[sector] * LAYER_SPACING_M
                want[idx[hit]] = level[hit]
        layered = np.flatnonzero(want != 0.0)
        if goal_m is not None and len(layered):
            # back at the route's altitude on arrival: the wanted offset shrinks with the distance to the goal
            # as fast as the layer can move, with the vertical loop settled, before it arrives
            taper = (np.abs(want[layered]) / LAYER_RATE_MPS + LAYER_SETTLE_S) * np.maximum(speed[layered], 0.1) + 0.5
            want[layered] *= np.clip((np.asarray(goal_m(layered)) - 0.5) / taper, 0.0, 1.0)
        step = LAYER_RATE_MPS * dt
        self.offset += np.clip(want - self.offset, -step, step)
        self.offset[~eligible] = 0.0
        p_tar[:, 2] += self.offset
        return p_tar

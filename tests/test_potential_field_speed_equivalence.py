"""The compiled step of PotentialFieldGuidance against a plain numpy evaluation of MATH_SPEC §6.1–6.4, 6.6
built from the module's public vectorised functions (``attractive_force``, ``repulsion``,
``PolygonObstacle.closest_points``) and the §6.5 ``ReferenceModel``; the same step without numba; the
k-d tree search against all pairs over a run."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.guidance import potential_field as pf
from swarmgnc.guidance.reference_model import ReferenceModel

OUTPUT_FIELDS = ("f_att", "f_rep", "f_tot", "a_cmd", "p_ref", "v_ref", "a_ref", "v_d", "psi_d", "omega_d",
                 "min_clearance", "bs_jet", "bs_state")
FLAG_FIELDS = ("repulsion_active", "emergency", "escaping", "leash")


class NumpyReference:
    """MATH_SPEC §6 for every pair (no neighbour search), one numpy operation over all robots at a time."""

    def __init__(self, params, kinds, radii, exclude, controllers, omega_f=8.0):
        self.prm = np.vstack([p.to_array() for p in params])
        self.ugv = np.asarray(kinds, dtype=bool)
        self.radii = np.asarray(radii, float)
        n = len(kinds)
        self.pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if (i, j) not in exclude]
        self.bs = [i for i, c in enumerate(controllers) if c == "bs"]
        self.models = {i: ReferenceModel(omega_f, 1.0) for i in self.bs}
        self.p_ref = None

    def repulsion(self, p, v, obstacles):
        prm, n = self.prm, len(p)
        rows, d, ev, r_sum, horiz, scale = [], [], [], [], [], []
        for a, b in (0, 1), (1, 0):  # both directions of every pair
            for pair in self.pairs:
                i, j = pair[a], pair[b]
                s = prm[i, pf.PARAMS.z_scale] if not (self.ugv[i] or self.ugv[j]) else 1.0
                rows.append(i), d.append(p[j] - p[i]), ev.append(v[i] - v[j])
                r_sum.append(self.radii[i] + self.radii[j]), horiz.append(False), scale.append(s)
        for i in range(n):
            for j in range(len(obstacles.radii)):
                c, hh = obstacles.positions[j].copy(), obstacles.half_heights[j]
                dz = p[i, 2] - c[2]
                c[2] += np.clip(dz, -hh, hh)
                rows.append(i), d.append(c - p[i]), ev.append(v[i] - obstacles.velocities[j])
                r_sum.append(self.radii[i] + obstacles.radii[j]), horiz.append(abs(dz) < hh), scale.append(1.0)
        for poly in obstacles.polygons:
            closest, inside = poly.closest_points(p)
            for i in range(n):
                dd = (closest[i] - p[i]) * (-1.0 if inside[i] else 1.0)
                rows.append(i), d.append(dd), ev.append(v[i] - poly.velocity), horiz.append(False), scale.append(1.0)
                r_sum.append(np.linalg.norm(dd) + self.radii[i] + 1e-6 if inside[i] else self.radii[i])
        rows, scale = np.array(rows), np.column_stack([np.ones(len(rows)), np.ones(len(rows)), scale])
        force, act, emer, barrier, clear = pf.repulsion(np.array(d) * scale, np.array(ev) * scale, np.array(r_sum),
                                                        prm[rows], np.array(horiz))
        f_rep, active, emergency, min_clear = np.zeros((n, 3)), np.zeros(n, bool), np.zeros(n, bool), np.full(n, np.inf)
        np.add.at(f_rep, rows, force * scale)
        np.logical_or.at(active, rows, act | emer | barrier)
        np.logical_or.at(emergency, rows, emer)
        np.minimum.at(min_clear, rows, clear)
        return f_rep, active, emergency, min_clear, len(rows)

    def step(self, p, v, p_tar, v_tar, obstacles, dt):
        prm, ugv, n = self.prm, self.ugv, len(p)
        v, v_tar = v.copy(), v_tar.copy()
        v[ugv, 2] = v_tar[ugv, 2] = 0.0
        if self.p_ref is None:
            self.p_ref, self.v_ref = p.copy(), v.copy()
            self.psi = np.where(np.hypot(v[:, 0], v[:, 1]) > 0, np.arctan2(v[:, 1], v[:, 0]), 0.0)
            self.stuck, self.esc_t, self.escaping = np.zeros(n), np.zeros(n), np.zeros(n, bool)
            for i in self.bs:
                self.models[i].reset(p[i], v[i])
        p_r, v_r = self.p_ref, self.v_ref
        f_att = pf.attractive_force(p_r, v_r, p_tar, v_tar, prm)
        f_att[ugv, 2] = 0.0
        measured = (prm[:, pf.PARAMS.repulsion_from_measured] > 0.5)[:, None]
        f_rep, active, emergency, min_clear, n_inter = self.repulsion(np.where(measured, p, p_r),
                                                                      np.where(measured, v, v_r), obstacles)
        side = prm[:, pf.PARAMS.vortex_side] * prm[:, pf.PARAMS.vortex_gain] * self.escaping
        vortex = np.column_stack([-side * f_rep[:, 1], side * f_rep[:, 0], np.zeros(n)])
        f_tot = np.where(emergency[:, None], f_rep, f_att + f_rep + vortex)
        f_tot[ugv, 2] = 0.0
        # §6.6 local-minimum detector
        delta_p = np.linalg.norm(p_tar - p_r, axis=1)
        stuck = (np.linalg.norm(f_att + f_rep, axis=1) < prm[:, pf.PARAMS.f_stuck]) & (delta_p > prm[:, pf.PARAMS.p_stuck])
        self.stuck = np.where(stuck, self.stuck + dt, 0.0)
        start = ~self.escaping & (self.stuck > prm[:, pf.PARAMS.t_stuck])
        self.escaping = self.escaping | start
        self.esc_t = np.where(self.escaping & ~start, self.esc_t + dt, 0.0)
        done = self.escaping & ((delta_p <= prm[:, pf.PARAMS.p_stuck]) | (self.esc_t > prm[:, pf.PARAMS.t_escape]))
        self.escaping = self.escaping & ~done
        self.stuck[start | done] = 0.0
        # §6.3 limits, integration, leash
        a = f_tot.copy()
        a[:, :2] *= np.minimum(1.0, prm[:, pf.PARAMS.a_lim_xy] / np.maximum(np.linalg.norm(a[:, :2], axis=1), 1e-300))[:, None]
        a[:, 2] = np.clip(a[:, 2], -prm[:, pf.PARAMS.a_lim_z], prm[:, pf.PARAMS.a_lim_z])
        v_new = v_r + a * dt
        s_xy = np.linalg.norm(v_new[:, :2], axis=1)
        for i in np.flatnonzero(s_xy > prm[:, pf.PARAMS.v_lim_xy]):
            a[i, :2] = (v_new[i, :2] * (prm[i, pf.PARAMS.v_lim_xy] / s_xy[i]) - v_r[i, :2]) / dt
        for i in np.flatnonzero(np.abs(v_new[:, 2]) > prm[:, pf.PARAMS.v_lim_z]):
            a[i, 2] = (np.sign(v_new[i, 2]) * prm[i, pf.PARAMS.v_lim_z] - v_r[i, 2]) / dt
        a[ugv, 2] = 0.0
        a_r = a.copy()
        v_r = v_r + a * dt
        p_r = p_r + v_r * dt
        p_r[ugv, 2], v_r[ugv, 2] = p[ugv, 2], 0.0
        jet, state = np.full((n, 5, 3), np.nan), np.full((n, 4, 3), np.nan)
        for i in self.bs:
            state[i] = self.models[i].state
            jet[i] = self.models[i].step(a[i], dt)
            p_r[i], v_r[i], a_r[i] = self.models[i].state[:3]
        gap = p_r - p
        g = np.linalg.norm(gap, axis=1)
        leash = g > prm[:, pf.PARAMS.l_max]
        for i in np.flatnonzero(leash):
            p_r[i] = p[i] + gap[i] * (prm[i, pf.PARAMS.l_max] / g[i])
            v_r[i] = v[i]
            if i in self.models:
                self.models[i].reset(p_r[i], v_r[i])
                a_r[i] = 0.0
        self.p_ref, self.v_ref = p_r, v_r
        speed = np.hypot(v_r[:, 0], v_r[:, 1])
        moving = speed >= np.maximum(prm[:, pf.PARAMS.v_min], 1e-9)
        self.psi = np.where(moving, np.arctan2(v_r[:, 1], v_r[:, 0]), self.psi)
        omega = np.where(moving, (v_r[:, 0] * a[:, 1] - v_r[:, 1] * a[:, 0]) / np.where(moving, speed ** 2, 1.0), 0.0)
        return dict(f_att=f_att, f_rep=f_rep + vortex, f_tot=f_tot, a_cmd=a, p_ref=p_r, v_ref=v_r, a_ref=a_r, v_d=speed,
                    psi_d=self.psi, omega_d=omega, min_clearance=min_clear, bs_jet=jet, bs_state=state,
                    repulsion_active=active, emergency=emergency, escaping=self.escaping, leash=leash,
                    n_interactions=n_inter)


def _mixed_team(n=9, seed=4):
    """Drones (PID and BS) and ground robots close together, with parameters that exercise every branch."""
    rng = np.random.default_rng(seed)
    kinds = [True if i % 4 == 3 else False for i in range(n)]
    controllers = ["ugv" if k else ("bs" if i % 3 == 0 else "pid") for i, k in enumerate(kinds)]
    variants = [pf.PotentialFieldParams(), pf.PotentialFieldParams(rho_0=1.5, z_scale=0.5, l_max=0.2),
                pf.PotentialFieldParams(repulsion_from_measured=False, vortex_side=-1, t_stuck=0.3, f_stuck=50.0,
                                         t_escape=1.0),
                pf.PotentialFieldParams(v_eps=0.0, taper_fraction=0.0, eta_static=0.0, v_lim_xy=2.5)]
    params = [variants[i % 4] for i in range(n)]
    radii = rng.uniform(0.2, 0.35, n)
    p = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(-2.0, -0.8, n)])
    p[np.array(kinds, dtype=bool), 2] = 0.0
    return params, kinds, controllers, radii, p, rng


def _obstacles_at(k, dt):
    t = k * dt
    round_ = (pf.Obstacles.spheres([[2.0 - 0.7 * t, 0.3, -1.2]], 0.3, velocities=[[-0.7, 0.0, 0.0]])
              + pf.Obstacles.cylinders([[0.0, 1.5]], 0.3)
              + pf.Obstacles(np.array([[-1.5, -1.0, -1.0]]), np.zeros((1, 3)), np.array([0.25]), np.array([0.6])))
    box = pf.PolygonObstacle.box([1.0 + 0.3 * t, -2.0], [0.6, 2.0], 0.4, z_top=-2.5, z_bottom=0.0,
                                 velocity=(0.3, 0.0, 0.0))
    return round_ + pf.Obstacles(polygons=(box,))


def _closed_loop(guidance, p, rng, steps, dt=0.05, reference=None, exclude=()):
    """Imperfect point-mass trackers driven by the guidance; yields (guidance output, reference dict)."""
    n = len(p)
    ugv = guidance.planar
    v = rng.normal(0.0, 0.8, (n, 3))
    v[ugv, 2] = 0.0
    goal = -p * (1.0, 1.0, 0.0) + (0.0, 0.0, -1.2)
    goal[ugv, 2] = 0.0
    for k in range(steps):
        p_tar = goal + 0.4 * math.sin(0.1 * k)
        v_tar = np.full((n, 3), 0.04 * math.cos(0.1 * k))
        obstacles = _obstacles_at(k, dt)
        out = guidance.step(pf.RobotStates(p, v), pf.Targets(p_tar, v_tar), obstacles, dt)
        ref = reference.step(p, v, p_tar, v_tar, obstacles, dt) if reference else None
        yield out, ref
        # a lagging tracker (it coasts now and then) so that leashes and emergencies happen
        gain = 0.0 if k % 40 < 8 else 1.0
        a = gain * (out.a_ref + 8.0 * (out.p_ref - p) + 6.0 * (out.v_ref - v))
        v = v + a * dt
        p = p + v * dt
        p[ugv, 2] = 0.0
        v[ugv, 2] = 0.0


def _assert_same(out, ref, where):
    for name in OUTPUT_FIELDS:
        got, want = getattr(out, name), ref[name]
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=f"{name} at {where}")
        ok = ~np.isnan(want)
        np.testing.assert_allclose(got[ok], want[ok], rtol=1e-12, atol=1e-12, err_msg=f"{name} at {where}")
    for name in FLAG_FIELDS:
        np.testing.assert_array_equal(getattr(out, name), ref[name], err_msg=f"{name} at {where}")
    assert out.n_interactions == ref["n_interactions"]


def test_compiled_step_matches_numpy_reference_over_a_run():
    params, kinds, controllers, radii, p, rng = _mixed_team()
    exclude = [(0, 1), (2, 5)]
    g = pf.PotentialFieldGuidance(params, kinds, radii, exclude_pairs=exclude, neighbour_search="brute",
                                  smooth_reference=[c == "bs" for c in controllers])
    ref = NumpyReference(params, kinds, radii, set(exclude), controllers)
    seen = {name: 0 for name in FLAG_FIELDS}
    for k, (out, want) in enumerate(_closed_loop(g, p, rng, 160, reference=ref)):
        _assert_same(out, want, f"step {k}")
        for name in FLAG_FIELDS:
            seen[name] += int(np.sum(getattr(out, name)))
    # the run went through every branch the kernels have
    assert seen["repulsion_active"] > 100 and seen["emergency"] > 0 and seen["leash"] > 0 and seen["escaping"] > 0


def test_kdtree_matches_all_pairs_over_a_run():
    params, kinds, controllers, radii, p, rng = _mixed_team(n=40, seed=8)
    p *= (2.0, 2.0, 1.0)
    outs = {}
    for search in ("kdtree", "brute"):
        g = pf.PotentialFieldGuidance(params, kinds, radii, exclude_pairs=[(3, 4)], neighbour_search=search,
                                      smooth_reference=[c == "bs" for c in controllers])
        outs[search] = list(_closed_loop(g, p.copy(), np.random.default_rng(1), 60))
    for k, ((tree, _), (brute, _)) in enumerate(zip(outs["kdtree"], outs["brute"])):
        np.testing.assert_allclose(tree.f_rep, brute.f_rep, rtol=1e-12, atol=1e-12, err_msg=f"step {k}")
        np.testing.assert_allclose(tree.p_ref, brute.p_ref, rtol=1e-12, atol=1e-12, err_msg=f"step {k}")
        np.testing.assert_array_equal(tree.repulsion_active, brute.repulsion_active)
        np.testing.assert_array_equal(tree.emergency, brute.emergency)
        near = brute.min_clearance < 1.0
        np.testing.assert_allclose(tree.min_clearance[near], brute.min_clearance[near], rtol=1e-12)
        assert tree.n_interactions < brute.n_interactions


_SCRIPT = """
import json, sys
import numpy as np
sys.path.insert(0, {here!r})
import test_potential_field_speed_equivalence as t
from swarmgnc.guidance import potential_field as pf
params, kinds, controllers, radii, p, rng = t._mixed_team()
g = pf.PotentialFieldGuidance(params, kinds, radii, exclude_pairs=[(0, 1)], neighbour_search={search!r},
                              smooth_reference=[c == "bs" for c in controllers])
outs = [out for out, _ in t._closed_loop(g, p, rng, 40)]
np.savez({path!r}, **{{name: np.array([getattr(o, name) for o in outs]) for name in t.OUTPUT_FIELDS + t.FLAG_FIELDS}})
"""


@pytest.mark.parametrize("search", ["brute", "kdtree"])
def test_step_without_numba_gives_the_same_results(tmp_path, search):
    here = os.path.dirname(os.path.abspath(__file__))
    runs = {}
    for jit in ("0", "1"):
        path = str(tmp_path / f"out_{jit}.npz")
        env = dict(os.environ, NUMBA_DISABLE_JIT=jit)
        subprocess.run([sys.executable, "-c", _SCRIPT.format(here=here, search=search, path=path)], env=env,
                       check=True, timeout=120)
        runs[jit] = np.load(path)
    for name in OUTPUT_FIELDS:
        np.testing.assert_allclose(runs["1"][name], runs["0"][name], rtol=1e-12, atol=1e-12, err_msg=name)
    for name in FLAG_FIELDS:
        np.testing.assert_array_equal(runs["1"][name], runs["0"][name], err_msg=name)
    assert runs["0"]["repulsion_active"].sum() > 20


def test_inputs_other_than_float_arrays_and_invalid_inputs():
    g = pf.PotentialFieldGuidance(pf.PotentialFieldParams(), [False] * 2, [0.3, 0.3])
    h = pf.PotentialFieldGuidance(pf.PotentialFieldParams(), [False] * 2, [0.3, 0.3])
    p = [[0.0, 0.0, -1.0], [1.2, 0.1, -1.0]]
    v = [[0.5, 0.0, 0.0], [0, 0, 0]]  # integers and lists: converted, same results
    out_lists = g.step(pf.RobotStates(p, v), pf.Targets(p, np.zeros((2, 3), np.float32)), None, 0.02)
    out_arrays = h.step(pf.RobotStates(np.array(p), np.array(v, float)), pf.Targets(np.array(p), np.zeros((2, 3))),
                        None, 0.02)
    assert out_arrays.repulsion_active[0]
    for name in OUTPUT_FIELDS:
        np.testing.assert_array_equal(getattr(out_lists, name), getattr(out_arrays, name))
    bad = np.array(p)
    bad[1, 2] = np.nan
    with pytest.raises(UserError, match="^robots.positions: contains NaN"):
        g.step(pf.RobotStates(bad, np.zeros((2, 3))), pf.Targets(np.array(p), np.zeros((2, 3))), None, 0.02)
    with pytest.raises(UserError, match="^targets.velocities: contains NaN"):
        g.step(pf.RobotStates(np.array(p), np.zeros((2, 3))), pf.Targets(np.array(p), bad), None, 0.02)
    with pytest.raises(UserError, match="^robots.velocities: expected 2 rows"):
        g.step(pf.RobotStates(np.array(p), np.zeros((3, 3))), pf.Targets(np.array(p), np.zeros((2, 3))), None, 0.02)
    with pytest.raises(UserError, match="^dt:"):
        g.step(pf.RobotStates(np.array(p), np.zeros((2, 3))), pf.Targets(np.array(p), np.zeros((2, 3))), None, 0.0)

"""Ground references from paths: line-and-arc geometry, arc-length adapter for guidance.paths, speed
profiles, and the unicycle consistency the controllers need (MATH_SPEC §4.1)."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.guidance.ground_reference import (
    GroundReference,
    LineArcPath,
    SpeedProfile,
    as_planar_path,
    reference_velocity,
    rounded_square,
)
from swarmgnc.guidance.paths import Circle, SmoothSquare


def test_rounded_square_geometry():
    sq = rounded_square(4.0, 0.5)
    assert sq.length == pytest.approx(4 * (4.0 - 2 * 0.5) + 2 * math.pi * 0.5)
    s = np.linspace(0.0, sq.length, 40001)
    x, y, psi, kappa = sq.sample(s)
    # starts mid west edge heading North, turns clockwise (κ = +1/r_c in the corners)
    assert (x[0], y[0], psi[0]) == pytest.approx((0.0, -2.0, 0.0))
    assert set(np.round(np.unique(kappa), 9)) == {0.0, 2.0}
    assert np.mean(kappa > 0) == pytest.approx(2 * math.pi * 0.5 / sq.length, abs=1e-3)
    # the heading is the tangent of the position (finite differences)
    ds = s[1] - s[0]
    mid = psi[:-1] + 0.5 * kappa[:-1] * ds
    assert np.allclose(np.diff(x) / ds, np.cos(mid), atol=1e-3)  # O(κ ds) only where a line meets an arc
    assert np.allclose(np.diff(y) / ds, np.sin(mid), atol=1e-3)
    # closed: s wraps
    assert np.allclose(sq.sample(sq.length + 1.0)[0], sq.sample(1.0)[0])


def test_distance_to_path():
    sq = rounded_square(4.0, 0.5)
    pts = np.array([[0.0, -2.5], [0.0, -1.7], [2.2, 2.2], [0.0, 0.0], [1.5 + 0.5 / math.sqrt(2)] * 2])
    d = sq.distance(pts)
    assert d == pytest.approx([0.5, 0.3, math.hypot(0.7, 0.7) - 0.5, 2.0, 0.0], abs=1e-12)


def test_adapter_for_guidance_paths():
    circle = as_planar_path(Circle(center=(1.0, 2.0, 0.0), radius=2.0, clockwise=True))
    assert circle.length == pytest.approx(4 * math.pi, rel=1e-6)
    x, y, psi, kappa = circle.sample(np.array([0.0, 1.0, 3.0]))
    assert np.allclose(kappa, 0.5) and np.allclose(np.hypot(x - 1.0, y - 2.0), 2.0)
    assert circle.distance(np.array([[4.0, 2.0]]))[0] == pytest.approx(1.0, abs=1e-4)
    anti = as_planar_path(Circle(center=(0.0, 0.0, 0.0), radius=1.0, clockwise=False))
    assert np.allclose(anti.sample(np.array([0.5]))[3], -1.0)
    smooth = as_planar_path(SmoothSquare(side=4.0, z=0.0, corner_blend=0.5))
    assert 14.0 < smooth.length < 16.0
    assert np.all(np.isfinite(smooth.sample(np.linspace(0, smooth.length, 500))[3]))
    with pytest.raises(UserError, match="path"):
        as_planar_path("square")


def test_reference_is_consistent_with_unicycle_kinematics():
    ref = GroundReference(rounded_square(4.0, 0.5), SpeedProfile(2.0, ramp_s=1.0))
    dt = 1e-3
    t = np.arange(0.0, 6.0, dt)
    r = ref.sample(t)
    vel = reference_velocity(r)
    fd = np.diff(r[:, :2], axis=0) / dt
    assert np.max(np.abs(fd - 0.5 * (vel[1:] + vel[:-1]))) < 0.01
    dpsi = np.angle(np.exp(1j * np.diff(r[:, 2]))) / dt
    smooth = np.abs(np.diff(r[:, 4])) < 1e-3  # away from the curvature steps
    assert np.max(np.abs(dpsi - r[1:, 4])[smooth]) < 0.01
    assert r[0, 3] == 0.0 and r[-1, 3] == pytest.approx(2.0)


def test_stop_and_restart_holds_heading():
    profile = SpeedProfile(1.0, ramp_s=0.5, stops=((2.0, 1.0),))
    assert profile.speed(np.array([1.0, 2.25, 2.7, 3.2, 4.5])) == pytest.approx([1.0, 0.5, 0.0, 0.0, 1.0])
    ref = GroundReference(rounded_square(4.0, 0.5), profile)
    r = ref.sample(np.array([2.6, 3.0, 3.4]))
    assert np.allclose(r[:, 3], 0.0) and np.allclose(r[:, 4], 0.0)
    assert np.allclose(r[:, :3], r[0, :3])  # pose and ψ_d held while stopped


def test_open_path_stops_exactly_at_its_end():
    path = LineArcPath([[0, 0], [20, 0], [20, 20]], corner_radius_m=3.0)
    ref = GroundReference(path, SpeedProfile(3.0, ramp_s=1.0))
    r = ref.sample(np.array([0.0, 5.0, 30.0]))
    assert r[-1, 3] == pytest.approx(0.0, abs=1e-9)
    assert r[-1, :2] == pytest.approx([20.0, 20.0], abs=1e-3)
    assert ref.arc_length([30.0])[0] == pytest.approx(path.length, abs=1e-3)
    assert np.max(ref.sample(np.linspace(0, 30, 3001))[:, 3]) <= 3.0 + 1e-12


def test_validation():
    with pytest.raises(UserError, match="corner_radius"):
        LineArcPath([[0, 0], [1, 0], [1, 1]], corner_radius_m=2.0)
    with pytest.raises(UserError, match="waypoints"):
        LineArcPath([[0, 0], [0, 0]])
    with pytest.raises(UserError, match="U-turn"):
        LineArcPath([[0, 0], [5, 0], [0, 0]], corner_radius_m=0.5)
    with pytest.raises(UserError, match="cruise"):
        SpeedProfile(0.0)

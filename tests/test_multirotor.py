"""Rotor count as data: the general-N plant and allocator against the X quadrotor's closed forms, the
allocator's wrench and saturation order on the hexarotor, the hexarotor in hover and in flight."""

import numpy as np
import pytest

from swarmgnc.control.mixer import (
    SAT, allocate)
from swarmgnc.core.errors import UserError
from swarmgnc.vehicles.quadrotor import QuadrotorParams, hover_state, quad_derivative, quad_rk4_step, rotor_wrench

HEX = QuadrotorParams.preset("hexarotor")


def as_general(p):
    """The same X quadrotor with its hubs and spins given as data (so the kernels take the general loop)."""
    return QuadrotorParams.preset(p.name, rotor_positions=tuple(map(tuple, p.hubs)), rotor_spins=tuple(p.spins))


def random_state(rng, n):
    x = np.zeros(13 + n)
    x[0:3] = rng.normal(size=3)
    x[3:6] = rng.normal(scale=3.0, size=3)
    q = rng.normal(size=4)
    x[6:10] = q / np.linalg.norm(q)
    x[10:13] = rng.normal(scale=2.0, size=3)
    x[13:] = rng.uniform(300, 900, size=n)
    return x


@pytest.mark.parametrize("preset", ["hummingbird", "aero"])
def test_general_plant_equals_closed_form_on_the_x_frame(preset):
    p = QuadrotorParams.preset(preset)
    P, G = p.to_array(), as_general(p).to_array()
    rng = np.random.default_rng(3)
    wind, f_ext = np.array([1.0, -2.0, 0.5]), np.array([0.1, 0.2, -0.3])
    for _ in range(20):
        x = random_state(rng, 4)
        cmd = rng.uniform(300, 900, size=4)
        a, b = np.zeros(17), np.zeros(17)
        quad_derivative(x, cmd, wind, f_ext, P, a)
        quad_derivative(x, cmd, wind, f_ext, G, b)
        np.testing.assert_allclose(b, a, rtol=1e-11, atol=1e-9)
    xa, xb = random_state(rng, 4), None
    xb = xa.copy()
    cmd = rng.uniform(300, 900, size=4)
    for _ in range(100):
        quad_rk4_step(xa, cmd, wind, f_ext, P, 1e-3, np.zeros((5, 17)))
        quad_rk4_step(xb, cmd, wind, f_ext, G, 1e-3, np.zeros((5, 17)))
    np.testing.assert_allclose(xb, xa, rtol=1e-9, atol=1e-10)


def test_hexarotor_hovers():
    x = hover_state((0, 0, -5), 0.3, HEX)
    assert x.shape == (19,)
    dx = np.zeros(19)
    quad_derivative(x, x[13:].copy(), np.zeros(3), np.zeros(3), HEX.to_array(), dx)
    np.testing.assert_allclose(dx, 0.0, atol=1e-12)


def test_hexarotor_wrench_matches_effectiveness():
    om = np.array([500.0, 520, 480, 610, 450, 530])
    out = np.zeros(4)
    rotor_wrench(om, HEX.to_array(), out)
    np.testing.assert_allclose(out, HEX.effectiveness() @ om**2, rtol=1e-12)
    assert out[0] > 0


def _alloc(p, u):
    om, flags = np.zeros(p.n_rotors), np.zeros(SAT.size)
    allocate(np.asarray(u, dtype=float), p.allocator_array(), om, flags)
    back = np.zeros(4)
    rotor_wrench(om, p.to_array(), back)
    return om, flags, back


def test_allocator_reproduces_wrenches_inside_the_envelope():
    rng = np.random.default_rng(11)
    w = HEX.mass * HEX.gravity
    for _ in range(200):
        u = np.array([w * rng.uniform(0.6, 1.6), *rng.uniform(-0.3, 0.3, size=2), rng.uniform(-0.05, 0.05)])
        om, flags, back = _alloc(HEX, u)
        assert not flags.any()
        np.testing.assert_allclose(back, u, rtol=1e-9, atol=1e-9 * w)


@pytest.mark.parametrize("preset", ["hummingbird", "aero"])
def test_general_allocator_equals_the_x_closed_form(preset):
    p = QuadrotorParams.preset(preset)
    g = as_general(p)
    assert p.allocator_array()[6] == 0.0 and g.allocator_array()[6] == 1.0  # the quad keeps its closed form
    rng = np.random.default_rng(5)
    w = p.mass * p.gravity
    for _ in range(200):  # inside and far outside the envelope: the same commands and flags
        u = np.array([w * rng.uniform(0, 4), *rng.uniform(-2, 2, size=2), rng.uniform(-0.5, 0.5)])
        om_p, f_p, _ = _alloc(p, u)
        om_g, f_g, _ = _alloc(g, u)
        # (in Ω²: a rotor at Ω_min = 0 is 0 in one and a rounding error's square root in the other)
        np.testing.assert_allclose(om_g**2, om_p**2, rtol=1e-12, atol=1e-12 * p.rotor_speed_max**2)
        np.testing.assert_array_equal(f_g, f_p)


def test_allocator_saturation_order():
    w = HEX.mass * HEX.gravity
    # yaw beyond the headroom: roll, pitch and thrust kept, yaw cut (flagged in its direction)
    om, flags, back = _alloc(HEX, [w, 0.2, -0.1, 3.0])
    assert flags[SAT.tz_pos] == 1 and flags[[SAT.t_high, SAT.tx_pos, SAT.ty_neg]].sum() == 0
    np.testing.assert_allclose(back[:3], [w, 0.2, -0.1], rtol=1e-9)
    assert 0 <= back[3] < 3.0
    om, flags, back = _alloc(HEX, [w, 0.0, 0.0, -3.0])
    assert flags[SAT.tz_neg] == 1 and back[3] < 0
    # thrust beyond the maximum: roll and pitch kept exactly, thrust clipped (yaw may go too)
    om, flags, back = _alloc(HEX, [2 * HEX.max_thrust, 0.3, 0.2, 0.0])
    assert flags[SAT.t_high] == 1 and flags[SAT.tx_pos] == 0
    np.testing.assert_allclose(back[1:3], [0.3, 0.2], rtol=1e-9)
    assert back[0] < HEX.max_thrust
    assert om.max() == pytest.approx(HEX.rotor_speed_max, rel=1e-12)
    # roll/pitch beyond what the rotors can give: scaled down together (their ratio kept), both flagged
    om, flags, back = _alloc(HEX, [w, -40.0, 20.0, 0.0])
    assert flags[SAT.tx_neg] == 1 and flags[SAT.ty_pos] == 1
    assert back[1] / back[2] == pytest.approx(-2.0, rel=1e-9) and abs(back[1]) < 40.0
    assert np.all(om <= HEX.rotor_speed_max * (1 + 1e-12)) and np.all(om >= HEX.rotor_speed_min * (1 - 1e-12))


def test_bad_geometry_is_named():
    hubs = tuple(map(tuple, HEX.hubs))
    with pytest.raises(UserError, match="balanced"):
        QuadrotorParams.preset("hexarotor", rotor_positions=((0.5, 0.0, 0.0),) + hubs[1:])
    with pytest.raises(UserError, match="as many rotor_spins"):
        QuadrotorParams.preset("hexarotor", rotor_spins=(1, -1, 1, -1))
    with pytest.raises(UserError, match=r"\+1 or -1"):
        QuadrotorParams.preset("hexarotor", rotor_spins=(2, -1, 1, -1, 1, -1))


def test_hexarotor_flies_the_indoor_mission_in_a_mixed_team(tmp_path):
    from pathlib import Path

    from swarmgnc.experiments.mission_run import run_scenario
    from swarmgnc.mission.schema import load_scenario
    from swarmgnc.sim.engine import MissionEngine

    sc = load_scenario(str(Path(__file__).resolve().parents[1] / "docs/examples/hexarotor-indoor.yaml"))
    # a ground robot, a quadrotor (17 states) and a hexarotor (19 states): the two drones in separate blocks
    team = MissionEngine(sc).team
    shapes = sorted(fleet.block["x"].shape for fleet, kind, _ in team.fleets if kind == "quadrotor")
    assert shapes == [(1, 17), (1, 19)]
    _, payload, _ = run_scenario(sc, tmp_path)
    assert payload["outcome"]["success"] and payload["outcome"]["collisions"] == 0
    assert payload["outcome"]["crashes"] == 0
    hexa = payload["robots"]["traveller"]
    assert hexa["completed"] and 0 < hexa["mse_xy"] < 0.2  # as the quadrotor flying it (0.06 m²)
    assert payload["mission"]["min_separation_m"] > 0.0


def test_hexarotor_tracks_a_circle_and_logs_six_rotors():
    from swarmgnc.guidance.paths import Circle
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig

    sim = QuadSim(QuadSimConfig(preset="hexarotor", path=Circle(center=(0, 0, -1.2), radius=1.5), speed=1.0,
                                state_source="mocap"))
    assert sim.x.shape == (19,)
    log = sim.run(8.0)
    assert log.rotors.shape[1] == 6 and np.all(log.rotors[-1] > HEX.rotor_speed_min)
    late = log.t > 4.0
    err = np.linalg.norm(log.p[late] - log.p_ref[late], axis=1)
    assert err.max() < 0.02  # measured 5.4 mm (aero: 5.2 mm), docs/plant.md


def test_hexarotor_takes_off_surveys_and_lands_on_estimated_state(tmp_path):
    import yaml

    from swarmgnc.experiments.mission_run import run_scenario
    from swarmgnc.mission.schema import parse_scenario, shipped_scenarios

    data = yaml.safe_load(shipped_scenarios()["paper-survey-3"].read_text())
    (d2,) = [r for r in data["robots"] if r["id"] == "d2"]
    d2["preset"] = "hexarotor"  # from the ground, on IMU + GNSS + baro navigation, back to the ground
    _, payload, _ = run_scenario(parse_scenario(data), tmp_path)
    assert payload["outcome"]["success"] and payload["outcome"]["crashes"] == 0
    hexa = payload["robots"]["d2"]
    assert hexa["completed"] and hexa["photos"] == 6  # as many as the quadrotor takes on this lane

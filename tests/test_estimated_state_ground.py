"""Height anchoring on the ground (estimated state): a drone that starts landed takes the ground as its height
origin (not the GNSS height, ~0.9 m off), keeps its height at the ground while the LANDED latch holds it, and
after a takeoff to 10 m and a minute's flight its height error stays small; landing by the estimate completes."""

import math

import numpy as np
import pytest

from swarmgnc.sim import estimated_state as es
from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
from swarmgnc.vehicles.quadrotor import QuadrotorParams, hover_state

ALT = 10.0
CRUISE_S = 60.0


def _fly(seed):
    """On the ground until nav_ready, climb to 10 m at 1.5 m/s, 60 s on an 8 m circle, back, descend at
    0.5 m/s by the estimate until the latch holds for 1 s (the land task's end condition)."""
    x0 = hover_state((3.0, -2.0, 0.0), 0.0, QuadrotorParams.preset("aero"))
    sim = QuadSim(QuadSimConfig(initial_state=x0, state_source="estimated", seed=seed))
    est = sim.estimator
    assert sim.landed and est.landed
    r = {"ground_err": [], "flight_err": []}
    while not est.nav_ready:
        sim.advance()
        if est.out[es.EST.valid] > 0:
            r["ground_err"].append(est.out[es.EST.p + 2] - sim.x[2])
    r["gnss_z_err"] = est.gnss_error[2]
    p0 = sim.x[0:3].copy()
    sim.set_armed(True)
    t0 = sim.time
    t_up = ALT / 1.5
    while sim.time < t0 + t_up + 2.0:
        s = min(sim.time - t0, t_up)
        sim.set_reference(p0 + (0.0, 0.0, -1.5 * s), (0.0, 0.0, -1.5 if s < t_up else 0.0), (0.0, 0.0, 0.0))
        sim.advance()
    c = p0 + (0.0, 0.0, -ALT)
    t1 = sim.time
    w = 2.0 * math.pi / 30.0
    while sim.time < t1 + CRUISE_S:
        s = sim.time - t1
        rad = 8.0 * min(1.0, s / 5.0)
        sim.set_reference(c + (rad * math.cos(w * s) - rad, rad * math.sin(w * s), 0.0), (0, 0, 0), (0, 0, 0))
        sim.advance()
        r["flight_err"].append(est.out[es.EST.p + 2] - sim.x[2])
    t2 = sim.time
    pc = est.out[es.EST.p:es.EST.p + 3].copy()
    while sim.time < t2 + 10.0:
        sim.set_reference(pc + min(1.0, (sim.time - t2) / 8.0) * (c - pc), (0, 0, 0), (0, 0, 0))
        sim.advance()
    t3 = sim.time
    zc = est.out[es.EST.p + 2]
    landed_at = None
    while sim.time < t3 + 40.0 and (landed_at is None or sim.time < landed_at + 1.0):
        sim.set_reference((c[0], c[1], zc + 0.5 * (sim.time - t3)), (0.0, 0.0, 0.5), (0.0, 0.0, 0.0))
        sim.advance()
        if sim.landed and landed_at is None:
            landed_at = sim.time
    r["landed_at"] = landed_at
    r["sim"] = sim
    return r


@pytest.fixture(scope="module")
def flights():
    return [_fly(seed) for seed in range(6)]


def test_height_on_the_ground_is_the_ground_not_the_gnss_height(flights):
    for r in flights:
        assert len(r["ground_err"]) > 100
        assert np.abs(r["ground_err"]).max() < 0.03  # seeded from the placement, baro referenced to it
    # without the anchoring the estimate would sit at the receiver's height: on these seeds well off
    assert max(abs(r["gnss_z_err"]) for r in flights) > 0.5


def test_height_error_small_after_takeoff_and_a_minute_of_flight(flights):
    worst = [np.abs(r["flight_err"]).max() for r in flights]
    assert len(flights[0]["flight_err"]) >= CRUISE_S * 49
    assert max(worst) < 0.5
    assert np.median(worst) < 0.25


def test_landing_by_the_estimate_completes_and_the_height_returns_to_the_ground(flights):
    for r in flights:
        sim = r["sim"]
        assert r["landed_at"] is not None and sim.landed and not sim.crashed
        assert sim.x[2] == pytest.approx(0.0, abs=1e-9)
        # landed: the height estimate is reset to the ground
        assert abs(sim.estimator.out[es.EST.p + 2] - sim.x[2]) < 0.02
        assert sim.estimator.ground_z == pytest.approx(0.0, abs=1e-12)


def test_a_drone_started_in_the_air_seeds_its_height_from_gnss():
    from swarmgnc.guidance.paths import Circle

    sim = QuadSim(QuadSimConfig(path=Circle(center=(0, 0, -5.0), radius=1.5), speed=1.0, state_source="estimated",
                                seed=2))
    assert not sim.landed and not sim.estimator.landed
    sim.run(2.0)
    assert math.isnan(sim.estimator.ground_z)
    # its height comes from the first fix (and the barometer referenced to it): the receiver's vertical error
    err = sim.estimator.out[es.EST.p + 2] - sim.x[2]
    assert abs(err - sim.estimator.gnss_error[2]) < 0.6

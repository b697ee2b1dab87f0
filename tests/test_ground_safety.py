"""Ground robots under the safety layer (SAFETY_SPEC §1): a car is not holonomic, so near a hazard its filtered
reference moves along the car's axis, and the car may drive it in reverse."""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.guidance.potential_field import Obstacles
from swarmgnc.guidance.safety_filter import SafetyFilter, SafetyParams
from swarmgnc.mission.schema import parse_scenario
from swarmgnc.sim.engine import MissionEngine


def _car_filter(turn_radius):
    return SafetyFilter(SafetyParams(), [0.5], [True], 3.0, 1.0, 1.0, 3.0, 1.0, 1.0, 0.02, turn_radius=[turn_radius])


def _oncoming(heading):
    """An obstacle 3 m ahead and 1.5 m to the left of a car at rest at the origin, heading ``heading``, driving at
    it at 2 m/s: the car's way out is backwards (or partly sideways, for a robot that can step sideways)."""
    e = np.array([math.cos(heading), math.sin(heading)])
    left = np.array([math.sin(heading), -math.cos(heading)])
    c = 3.0 * e + 1.5 * left
    v = -2.0 * c / np.linalg.norm(c)
    return Obstacles(positions=np.array([[c[0], c[1], -1.0]]), velocities=np.array([[v[0], v[1], 0.0]]),
                     radii=np.array([1.0]), half_heights=np.array([2.0]))


def test_a_car_backs_away_along_its_axis():
    heading = math.radians(30.0)
    e = np.array([math.cos(heading), math.sin(heading)])
    e_lat = np.array([-math.sin(heading), math.cos(heading)])
    p = np.zeros((1, 3))
    v = np.zeros((1, 3))
    obstacles = _oncoming(heading)
    car = _car_filter(0.95).filter(p, v, np.zeros((1, 3)), obstacles=obstacles, heading=[heading], ground_speed=[0.0])
    u = car.u[0, :2]
    assert u @ e < -0.8  # backs away
    assert abs(u @ e_lat) <= 0.25 + 1e-9  # and barely sideways: a car at rest cannot step aside
    free = _car_filter(0.0).filter(p, v, np.zeros((1, 3)), obstacles=obstacles, heading=[heading], ground_speed=[0.0])
    assert abs(free.u[0, :2] @ e_lat) > 0.4  # a robot that turns in place is not held to its axis


def _head_on(safety: bool):
    """A car (outdoor_car) facing north holds near its start while a 1 m vehicle drives straight at it at 1.2 m/s
    and stops 4 m past where the car started."""
    doc = {"name": "head-on", "safety": {} if safety else {"enabled": False},
           "robots": [{"id": "c", "kind": "ground", "preset": "outdoor_car", "controller": "bs", "state_source": "mocap",
                       "initial": {"position": [0.0, 0.0, 0.0], "yaw_deg": 0.0}}],
           "tasks": [{"type": "goto", "robot": "c", "position": [1.0, 0.0, 0.0], "speed": 1.0}],
           "world": {"obstacles": [{"id": "vehicle", "shape": "circle", "radius": 1.0,
                                    "path": {"waypoints": [[10.0, 0.0, 0.0], [-4.0, 0.0, 0.0]], "speed": 1.2,
                                             "mode": "once"}}]},
           "run": {"duration_s": 16, "guidance_hz": 50, "log_hz": 10, "physics_hz": 1000,
                   "stop_when_done": False}}
    engine = MissionEngine(parse_scenario(doc))
    record = engine.run()
    return engine, record


def test_a_car_reverses_away_from_a_vehicle_driving_at_it():
    engine, record = _head_on(True)
    assert engine.obstacle_collisions == 0 and float(np.min(engine.min_clear_obstacle)) > 0.0
    track = record.robots["c"]
    # while the vehicle drives at it (it stops at x = -4 after 11.7 s), the car gives way backwards past where the
    # vehicle stops, still facing north: it reversed (afterwards it may turn to drive round the parked vehicle)
    driving = track.t < 11.5
    assert np.min(track.p[driving, 0]) < -4.0
    yaw = 2.0 * np.arctan2(track.q[driving, 3], track.q[driving, 0])
    assert np.max(np.abs(np.remainder(yaw + np.pi, 2 * np.pi) - np.pi)) < math.radians(30)
    alone, _ = _head_on(False)
    assert alone.obstacle_collisions > 0  # the field alone is run over

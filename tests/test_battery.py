"""The battery model: power balance, coulomb counting, the warning levels, bad parameters."""

import math

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.vehicles.battery import (
    LEVEL_CRITICAL, LEVEL_EMERGENCY, LEVEL_LOW, LEVEL_OK, PRESET_BATTERIES, Battery, BatteryParams,
    hover_endurance_s, open_circuit_voltage, shaft_power)
from swarmgnc.vehicles.quadrotor import PRESETS


def test_the_pack_delivers_the_power_drawn_at_its_terminal_voltage():
    p = BatteryParams(cells=4, capacity_ah=4.0, internal_resistance_ohm=0.05, drive_efficiency=0.5, avionics_w=6.0)
    pack = Battery([p, p])
    pack.step(0.1, [100.0, 300.0], [True, True])
    drawn = np.array([100.0, 300.0]) / 0.5 + 6.0
    assert pack.power == pytest.approx(drawn, rel=1e-12)
    e = open_circuit_voltage(1.0, 4)
    assert pack.voltage == pytest.approx(e - 0.05 * pack.current, rel=1e-12)
    assert pack.voltage[1] < pack.voltage[0] < e  # the voltage sags with the load
    assert pack.soc == pytest.approx(1.0 - pack.current * 0.1 / (3600.0 * 4.0), rel=1e-12)


def test_a_full_discharge_at_constant_power_returns_the_pack_energy_less_its_losses():
    p = BatteryParams(cells=3, capacity_ah=2.0, internal_resistance_ohm=0.05, initial_soc=1.0)
    pack = Battery([p])
    t = 0.0
    while pack.soc[0] > 0.0 and t < 10_000:
        pack.step(0.5, [100.0], [True])
        t += 0.5
    delivered_wh = pack.energy_j[0] / 3600.0
    losses_wh = 0.05 * (pack.consumed_ah[0] / (t / 3600.0)) ** 2 * t / 3600.0  # R I² at the mean current
    assert delivered_wh < p.energy_wh
    assert delivered_wh == pytest.approx(p.energy_wh - losses_wh, rel=0.02)
    assert pack.consumed_ah[0] == pytest.approx(2.0, rel=1e-3)  # coulomb counting: the whole capacity


def test_twice_the_power_lasts_about_half_as_long():
    q = PRESETS["aero"]
    b = PRESET_BATTERIES["aero"]
    t1 = hover_endurance_s(q, b)
    heavy = q.__class__(**{**q.__dict__, "mass": 2.0 ** (2.0 / 3.0) * q.mass})  # Ω³ ∝ m^1.5: twice the power
    t2 = hover_endurance_s(heavy, b)
    assert 0.45 < t2 / t1 < 0.5  # a little under half: the voltage sags more and the R I² losses grow
    assert t1 > 0 and math.isfinite(t1)


def test_levels_follow_px4s_thresholds_in_order():
    p = BatteryParams(capacity_ah=0.05, initial_soc=0.2)
    pack = Battery([p])
    seen = [int(pack.level()[0])]
    for _ in range(2000):
        lvl = int(pack.step(0.5, [150.0], [True])[0])
        if lvl != seen[-1]:
            seen.append(lvl)
        if lvl == LEVEL_EMERGENCY:
            break
    assert seen == [LEVEL_OK, LEVEL_LOW, LEVEL_CRITICAL, LEVEL_EMERGENCY]


def test_a_disarmed_drone_draws_only_its_avionics():
    p = BatteryParams(avionics_w=8.0)
    pack = Battery([p])
    pack.step(1.0, [500.0], [False])
    assert pack.power[0] == pytest.approx(8.0, rel=1e-12)


def test_shaft_power_is_the_sum_of_cq_omega_cubed():
    assert shaft_power([[100.0, -200.0, 300.0, 400.0]], 2e-7)[0] == pytest.approx(2e-7 * (1e6 + 8e6 + 27e6 + 64e6))


@pytest.mark.parametrize("kw, word", [({"cells": 0}, "cells"), ({"capacity_ah": -1.0}, "capacity_ah"),
                                      ({"drive_efficiency": 1.5}, "drive_efficiency"),
                                      ({"low_thr": 0.05, "critical_thr": 0.1}, "low_thr"),
                                      ({"avionics_w": float("nan")}, "avionics_w")])
def test_bad_parameters_are_refused_with_their_name(kw, word):
    with pytest.raises(UserError, match=word):
        BatteryParams(**kw)


def test_a_drone_whose_pack_runs_low_returns_then_lands_as_px4_does():
    """A small pack at 20 %: the mission's long leg is given up at the critical level for a return to launch, and
    the drone lands where it is at the emergency level; the events say so, and it ends landed, not crashed."""
    from swarmgnc.mission.schema import parse_scenario
    from swarmgnc.sim.engine import MissionEngine

    doc = {"name": "low-battery", "seed": 1,
           "robots": [{"id": "d", "kind": "quadrotor", "preset": "aero", "controller": "bs", "state_source": "mocap",
                       "initial": {"position": [0.0, 0.0, 0.0]}}],
           "tasks": [{"type": "takeoff", "robots": ["d"], "altitude_m": 3.0},
                     {"type": "goto", "robot": "d", "position": [200.0, 0.0, -3.0], "speed": 2.0},
                     {"type": "land", "robots": ["d"]}],
           "run": {"duration_s": 60, "physics_hz": 1000, "guidance_hz": 50, "log_hz": 10, "stop_when_done": False}}
    engine = MissionEngine(parse_scenario(doc))
    engine.battery = Battery([BatteryParams(capacity_ah=0.3, initial_soc=0.2)])
    record = engine.run()
    levels = [(e.t, e.data["level"]) for e in record.events if e.kind == "battery"]
    assert [lv for _, lv in levels] == ["low", "critical", "emergency"], levels
    replaced = [e for e in record.events if e.kind == "task_done" and e.data.get("reason") == "replaced"]
    assert replaced and replaced[0].t == pytest.approx(levels[1][0])  # the goto given up at the critical level
    starts = [(e.t, e.data.get("task")) for e in record.events if e.kind == "task_start"]
    assert any(k == "return_to_launch" and t >= levels[1][0] for t, k in starts), starts
    assert any(k == "land" and t >= levels[2][0] for t, k in starts), starts
    assert engine.crashes == 0
    track = record.robots["d"]
    assert track.p[-1, 2] > -0.2  # on the ground
    assert abs(track.p[-1, 0]) < 200.0 - 10.0  # it did not fly the leg

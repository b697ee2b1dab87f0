"""Surveys split among drones respect endurance (issue 13, item 2; mission/endurance.py): a share longer than
its drone's hover endurance on its pack is refused before anything flies, naming the drone and both times."""
from __future__ import annotations

import re

import pytest
import yaml

from swarmgnc.core.errors import UserError
from swarmgnc.mission.endurance import drone_endurance_s
from swarmgnc.mission.schema import parse_scenario
from swarmgnc.sim.engine import MissionEngine
from swarmgnc.vehicles.battery import PRESET_BATTERIES, hover_endurance_s


def survey(side_m: float, presets=("aero", "hummingbird")):
    """Two drones side by side, in the air at 20 m, surveying a side_m × side_m square at 3 m/s, split equally."""
    robots = "\n".join(f"  - {{id: d{k}, kind: quadrotor, preset: {p}, initial: {{position: [-5.0, {10.0 * k}, -20.0]}}}}"
                       for k, p in enumerate(presets))
    return parse_scenario(yaml.safe_load(
        f"name: endurance\nrobots:\n{robots}\ntasks:\n"
        f"  - {{type: survey, robots: [{', '.join(f'd{k}' for k in range(len(presets)))}], altitude_m: 20.0, speed: 3.0,"
        f" polygon: [[0, 0], [{side_m}, 0], [{side_m}, {side_m}], [0, {side_m}]]}}\n"
        "run: {duration_s: 10}\n"), "endurance.yaml")


def test_endurance_is_the_presets_pack_hovering_its_airframe():
    sc = survey(100.0)
    aero, humm = sc.robots
    assert drone_endurance_s(aero) == hover_endurance_s(aero.vehicle_params(), PRESET_BATTERIES["aero"])
    # the Hummingbird's 3S 2.1 Ah pack carries its lighter airframe for less time than the Aero's 4S 4 Ah
    assert 0.5 * drone_endurance_s(aero) < drone_endurance_s(humm) < 0.9 * drone_endurance_s(aero)


def test_a_share_beyond_the_weaker_packs_endurance_is_refused():
    """320 m square: the shares are 2.6 and 2.9 km, 900–1000 s at 3 m/s: within the Aero's endurance, not the
    Hummingbird's."""
    sc = survey(320.0)
    with pytest.raises(UserError) as err:
        MissionEngine(sc)
    msg = str(err.value)
    assert msg.startswith("tasks[0]: d1's share of the survey needs about ")
    need, have = (float(x) for x in re.search(r"needs about (\d+) s .* than its (\d+) s endurance", msg).groups())
    assert have == pytest.approx(drone_endurance_s(sc.robots[1]), abs=0.5) and need > have
    assert "hummingbird pack" in msg
    # two Aeros fly the same split: both shares are within their endurance
    engine = MissionEngine(survey(320.0, presets=("aero", "aero")))
    assert [tk.kind for tk in engine.queues["d0"]] == ["survey"]


def test_a_smaller_area_is_flown_by_the_same_unequal_team():
    engine = MissionEngine(survey(200.0))
    lengths = [share.path_length_m for share in engine.surveys[0][1].drones]
    assert all(L / 3.0 < drone_endurance_s(spec) for L, spec in zip(lengths, engine.scenario.robots))

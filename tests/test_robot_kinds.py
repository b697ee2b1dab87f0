"""The registry of robot kinds: what the schema, engine and guidance read instead of asking for a kind by name."""

from pathlib import Path

import pytest

from swarmgnc import robot_kinds
from swarmgnc.core.errors import UserError
from swarmgnc.mission.schema import Robot

DOCS = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"


def _robot(**fields):
    base = dict(id="r1", kind="quadrotor", preset="hummingbird", initial={"position": [0, 0, -2]})
    base.update(fields)
    return Robot(**base)


def test_docs_table_is_the_registry():
    text = DOCS.read_text()
    start, end = text.index("<!-- robot-kinds -->"), text.index("<!-- /robot-kinds -->")
    assert text[start:end].split("\n", 1)[1].strip() == robot_kinds.table()


def test_every_kind_builds_its_presets_and_gains():
    for name in robot_kinds.names():
        kind = robot_kinds.kind(name)
        assert kind.default_controller in kind.controllers
        for preset in kind.preset_names():
            params = kind.build_params(preset, {})
            motion = kind.motion(params)
            assert motion.min_turn_radius_m >= 0 and motion.max_turn_rate_radps > 0
        for ctrl in kind.controllers.values():
            ctrl.gains_class()()  # the gains class exists and has defaults
        # a planar robot's reference is its own: guidance drives none through the reference model
        assert not (kind.planar and any(c.smooth_reference for c in kind.controllers.values()))


def test_schema_reads_the_registry():
    with pytest.raises(ValueError, match="unknown robot kind 'boat'"):
        _robot(kind="boat")
    with pytest.raises(ValueError, match="unknown controller 'kanayama' for a quadrotor"):
        _robot(controller="kanayama")
    with pytest.raises(ValueError, match="unknown preset 'outdoor_car' for a quadrotor"):
        _robot(preset="outdoor_car")
    car = _robot(kind="ground", preset="outdoor_car", controller="kanayama", initial={"position": [0, 0, 0]})
    assert car.kind_info.planar and not car.kind_info.flies
    assert car.motion().min_turn_radius_m == pytest.approx(0.55 / 0.5773502691896258, rel=1e-9)
    assert _robot().kind_info.flies


def test_a_registered_kind_is_accepted_by_the_schema():
    quad = robot_kinds.kind("quadrotor")
    robot_kinds.register(robot_kinds.RobotKind(
        name="test_blimp", summary="test only", planar=False, flies=True, presets=quad.presets, params=quad.params,
        simulator=quad.simulator, controllers={"pid": quad.controllers["pid"]}, default_controller="pid",
        state_sources=("truth",), default_control_hz=50, motion=quad.motion))
    try:
        r = _robot(kind="test_blimp", controller="pid", state_source="truth")
        assert r.kind_info.default_control_hz == 50
        with pytest.raises(ValueError, match="state_source 'mocap' is not available on a test_blimp"):
            _robot(kind="test_blimp", controller="pid", state_source="mocap")
    finally:
        robot_kinds._KINDS.pop("test_blimp")


def test_unknown_kind_is_a_user_error():
    with pytest.raises(UserError, match="unknown robot kind"):
        robot_kinds.kind("boat")

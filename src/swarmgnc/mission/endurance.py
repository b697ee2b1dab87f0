"""Survey shares against each drone's endurance (issue 13, item 2: "surveys split among drones respect endurance").

A survey's lanes are split among its drones before the run (``engine._plan_survey``). Each share's flight time
is estimated as its route (transit from and back to above the launch point included) at the survey's speed,
plus the climb to and the descent from the survey's height at PX4's default vertical speeds (1.5 m/s); each
drone's endurance is its preset's pack hovering its preset's airframe from full down to the critical threshold,
where PX4's failsafe turns it home (``vehicles.battery.hover_endurance_s``). A share longer than its drone's
endurance is refused before anything flies, with a message that names the drone and both times: the split is
not silently rebalanced (the operator chooses: more drones, a smaller area, a ``split`` that gives the weaker
drone less, or a bigger pack).
"""
from __future__ import annotations

import json
from functools import lru_cache

from swarmgnc.core.errors import UserError
from swarmgnc.mission.flight_tasks import DESCENT_SPEED, TAKEOFF_SPEED


@lru_cache(maxsize=None)
def _endurance(kind: str, preset: str, overrides: str) -> float:
    from swarmgnc import robot_kinds
    from swarmgnc.vehicles.battery import PRESET_BATTERIES, BatteryParams, hover_endurance_s

    params = robot_kinds.kind(kind).build_params(preset, json.loads(overrides))
    return hover_endurance_s(params, PRESET_BATTERIES.get(preset, BatteryParams()))


def drone_endurance_s(spec) -> float:
    """Hover endurance (s) of the scenario robot ``spec`` on its preset's pack, down to the critical threshold
    (a team of drones of one airframe computes it once)."""
    return _endurance(spec.kind, spec.preset, json.dumps(dict(spec.overrides), sort_keys=True, default=str))


def share_flight_time_s(share, speed: float, altitude_m: float) -> float:
    """Estimated flight time (s) of one drone's survey share (``coverage.DroneSurvey``) at ``speed``."""
    return share.flight_time_s(speed) + altitude_m / TAKEOFF_SPEED + altitude_m / DESCENT_SPEED


def check_shares(k: int, task, specs, plan) -> None:
    """UserError if a drone of survey ``tasks[k]`` has a share longer than its endurance. ``specs`` are the
    task's robots' scenario entries, in the order of ``plan.drones``."""
    for spec, share in zip(specs, plan.drones):
        if not spec.kind_info.flies:
            continue
        need = share_flight_time_s(share, task.speed, task.altitude_m)
        have = drone_endurance_s(spec)
        if need > have:
            raise UserError(f"tasks[{k}]: {spec.id}'s share of the survey needs about {need:.0f} s of flight "
                            f"({share.path_length_m:.0f} m at {task.speed:g} m/s), longer than its {have:.0f} s "
                            f"endurance ({spec.preset} pack, hover to the critical threshold)")

"""A MAVLink mission (the items a ground station uploaded) as swarmgnc tasks, item by item.

Each NAV item becomes the task that flies it (takeoff → ``TakeoffTask``, waypoint → ``GotoTask`` and a
``DelayTask`` for its hold time, land → ``LandTask``, return → ``ReturnToLaunchTask``, delay →
``DelayTask``); DO items become no task and act when the item before them is reached (camera triggers) or
on the items after them (DO_CHANGE_SPEED sets the speed of the legs that follow, as in PX4). The result
is a list of ``Step``s in item order; a step is reached when its last task is done.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarmgnc.mavlink import mission as mi
from swarmgnc.mavlink.sim_tasks import DelayTask
from swarmgnc.mavlink.vehicle import MissionItem
from swarmgnc.mission import flight_tasks as F
from swarmgnc.mission import tasks as T


@dataclass
class Step:
    item: MissionItem
    tasks: list = field(default_factory=list)   # empty for a DO item: reached as soon as it is current

    @property
    def done(self) -> bool:
        return all(tk.done for tk in self.tasks)


@dataclass(frozen=True)
class FlightSettings:
    """The speeds and heights the tasks are built with (the vehicle's PX4-named parameters)."""

    cruise: float          # MPC_XY_CRUISE, m/s
    takeoff_alt: float     # MIS_TAKEOFF_ALT, m above the ground (a mission that starts on the ground)
    takeoff_speed: float   # MPC_TKO_SPEED
    descent_speed: float   # MPC_Z_V_AUTO_DN
    land_speed: float      # MPC_LAND_SPEED
    rtl_alt: float         # RTL_RETURN_ALT, m above the ground
    acceptance: float      # NAV_ACC_RAD, m


def build_steps(items, start: int, rid: str, to_world, here: np.ndarray, landed: bool, launch: np.ndarray,
                ground_z: float, s: FlightSettings) -> list[Step]:
    """Steps for items[start:]. ``to_world(item)`` → the item's world NED point, NaN where the item gives no
    position (or altitude); ``here`` is where the drone is, ``launch`` where it returns to."""
    steps, speed, last = [], s.cruise, np.array(here, dtype=float)
    needs_takeoff = landed
    for it in items[start:]:
        c, tasks = it.command, []
        if c in (mi.NAV_WAYPOINT, mi.NAV_LAND, mi.NAV_TAKEOFF):
            p = to_world(it)
            p = np.where(np.isfinite(p), p, last)   # no position (or no altitude): where it was
        if needs_takeoff and c == mi.NAV_WAYPOINT:
            # PX4 takes off before a waypoint the drone would fly to from the ground (a return or a landing
            # from the ground stays there; a return from elsewhere takes off by itself)
            tasks.append(F.TakeoffTask(rid, s.takeoff_alt, s.takeoff_speed, ground_z=ground_z))
            last = np.array([last[0], last[1], ground_z - s.takeoff_alt])
            needs_takeoff = False
        if c == mi.NAV_TAKEOFF:
            tasks.append(F.TakeoffTask(rid, max(ground_z - p[2], 0.5), s.takeoff_speed, ground_z=ground_z))
            last = np.array([last[0], last[1], p[2]])
            needs_takeoff = False
        elif c == mi.NAV_WAYPOINT:
            radius = it.param2 if math.isfinite(it.param2) and it.param2 > 0 else s.acceptance
            tasks.append(T.GotoTask(rid, p, speed, tolerance=radius))
            if math.isfinite(it.param1) and it.param1 > 0:
                tasks.append(DelayTask(rid, it.param1))
            last = p
        elif c == mi.NAV_LAND:
            tasks.append(F.LandTask(rid, None if np.allclose(p[:2], last[:2]) else p, speed=speed,
                                    descent_speed=s.descent_speed, land_speed=s.land_speed, ground_z=ground_z))
            last = np.array([p[0], p[1], ground_z])
            needs_takeoff = True
        elif c == mi.NAV_RTL:
            tasks.append(F.ReturnToLaunchTask(rid, launch, s.rtl_alt, speed, descent_speed=s.descent_speed,
                                              ground_z=ground_z))
            last = np.array([launch[0], launch[1], ground_z])
            needs_takeoff = True
        elif c == mi.NAV_DELAY:
            tasks.append(DelayTask(rid, it.param1 if math.isfinite(it.param1) else 0.0))
        elif c == mi.DO_CHANGE_SPEED and math.isfinite(it.param2) and it.param2 > 0:
            speed = float(it.param2)
        steps.append(Step(it, tasks))
    return steps

"""A kinematic point-mass drone that flies PX4's modes, for testing the endpoint without the simulator.

Takeoff climbs straight up, Hold keeps a point, Mission flies the items in turn at the cruise speed, Land
descends and disarms on the ground, RTL climbs to RTL_RETURN_ALT, flies home and lands, Offboard follows
the latest setpoint. Speeds come from PX4-named parameters. The battery drains linearly with armed time.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pymap3d

from swarmgnc.mavlink import mission as mi
from swarmgnc.mavlink import offboard as ob
from swarmgnc.mavlink.modes import Mode
from swarmgnc.mavlink.vehicle import (LandedState, MissionItem, MissionState, ParamTable, Setpoint, VehicleEvent,
                                      VehicleState)

ZURICH_HOME = (47.397742, 8.545594, 488.0)   # PX4 SITL's default home
# this close above the ground is on it (an offboard position loop only creeps towards a setpoint at the ground)
GROUND_TOL_M = 0.02


class FakeVehicle:
    def __init__(self, home_lla: tuple[float, float, float] = ZURICH_HOME, cruise: float = 5.0,
                 climb: float = 3.0, land_speed: float = 1.0, rtl_alt: float = 10.0,
                 capacity_mah: float = 5000.0, current_a: float = 15.0):
        self.home = tuple(float(c) for c in home_lla)
        self.table = ParamTable()
        for name, value, kind in (("MPC_XY_CRUISE", cruise, 9), ("MPC_Z_VEL_MAX_UP", climb, 9),
                                  ("MPC_LAND_SPEED", land_speed, 9), ("RTL_RETURN_ALT", rtl_alt, 9),
                                  ("NAV_ACC_RAD", 1.0, 9), ("COM_DISARM_LAND", 2.0, 9),
                                  ("BAT1_CAPACITY", capacity_mah, 9), ("MIS_DIST_1WP", 900, 6)):
            self.table.add(name, value, kind)
        self.current_a = current_a
        self.pos = np.zeros(3)
        self.vel = np.zeros(3)
        self.yaw = 0.0
        self.armed = False
        self.mode = Mode.HOLD
        self.landed = LandedState.ON_GROUND
        self.target = np.zeros(3)          # Hold / Takeoff / Reposition target, NED
        self.speed: float | None = None    # set by DO_CHANGE_SPEED / reposition; None = MPC_XY_CRUISE
        self.items: list[MissionItem] = []
        self.seq = 0
        self.mission_state = MissionState.NO_MISSION
        self.setpoint = Setpoint()
        self.consumed_mah = 0.0
        self.photos: list[np.ndarray] = []
        self.trigger_dist = 0.0
        self._since_photo = 0.0
        self._item_timer = 0.0
        self._landed_for = 0.0
        self._flew = False
        self._rtl_phase = ""
        self._events: list[VehicleEvent] = []
        self._t: float | None = None

    # ---- Vehicle interface ----------------------------------------------------------------------------------
    def state(self) -> VehicleState:
        lla = pymap3d.ned2geodetic(*self.pos, *self.home)
        q = np.array([math.cos(self.yaw / 2), 0.0, 0.0, math.sin(self.yaw / 2)])
        remaining = max(0.0, 1.0 - self.consumed_mah / self.table.get("BAT1_CAPACITY"))
        return VehicleState(self.pos.copy(), self.vel.copy(), tuple(float(c) for c in lla), self.home, q,
                            np.zeros(3), self.armed, self.landed, self.mode, 14.0 + 2.8 * remaining,
                            self.current_a if self.armed else 0.5, remaining, self.consumed_mah, self.seq,
                            self.mission_state)

    def events(self) -> list[VehicleEvent]:
        out, self._events = self._events, []
        return out

    def arm(self, force: bool = False) -> bool:
        if self.landed != LandedState.ON_GROUND and not force:
            return False
        self.armed = True
        self._landed_for = 0.0
        self._flew = False   # PX4 auto-disarms after a landing only once it has taken off since arming
        self._events.append(VehicleEvent("text", text="Armed", severity=6))
        return True

    def disarm(self, force: bool = False) -> bool:
        if self.landed != LandedState.ON_GROUND and not force:
            return False
        self.armed = False
        self._events.append(VehicleEvent("text", text="Disarmed", severity=6))
        return True

    def takeoff(self, alt_amsl: float) -> bool:
        self.target = np.array([self.pos[0], self.pos[1], self.home[2] - alt_amsl])
        self._set_mode(Mode.TAKEOFF)
        return True

    def land(self) -> bool:
        self._set_mode(Mode.LAND)
        return True

    def return_to_launch(self) -> bool:
        self._rtl_phase = "climb"
        self._set_mode(Mode.RTL)
        return True

    def hold(self) -> bool:
        self.target = self.pos.copy()
        self._set_mode(Mode.HOLD)
        return True

    def reposition(self, lat: float, lon: float, alt_amsl: float, speed: float | None) -> bool:
        self.target = self._ned(lat, lon, alt_amsl)
        self.speed = speed if speed is not None else self.speed
        self._set_mode(Mode.HOLD)
        return True

    def set_speed(self, speed: float) -> bool:
        self.speed = float(speed)
        return True

    def set_mission(self, items: Sequence[MissionItem]) -> None:
        self.items = list(items)
        self.seq = 0
        self.mission_state = MissionState.NOT_STARTED if self.items else MissionState.NO_MISSION
        if self.mode is Mode.MISSION:
            self.hold()

    def start_mission(self, seq: int | None = None) -> bool:
        if not self.items:
            return False
        if seq is not None:
            self.seq = min(max(seq, 0), len(self.items) - 1)
        if self.mission_state == MissionState.COMPLETE:
            self.seq = 0 if seq is None else self.seq
        self._item_timer = 0.0
        self._set_mode(Mode.MISSION)
        self.mission_state = MissionState.ACTIVE
        return True

    def set_mission_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.items):
            return False
        self.seq = seq
        self._item_timer = 0.0
        if self.mission_state == MissionState.COMPLETE:
            self.mission_state = MissionState.ACTIVE if self.mode is Mode.MISSION else MissionState.NOT_STARTED
        return True

    def start_offboard(self) -> bool:
        self._set_mode(Mode.OFFBOARD)
        return True

    def offboard_setpoint(self, sp: Setpoint) -> None:
        self.setpoint = sp

    def parameters(self):
        return list(self.table.params.values())

    def set_parameter(self, name: str, value: float) -> bool:
        # every parameter here is a speed, a time, a height or a capacity: zero or less would stall or divide
        return value > 0 and self.table.set(name, value)

    # ---- flying ---------------------------------------------------------------------------------------------
    def step(self, t: float) -> None:
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        if dt == 0.0:
            return
        before = self.pos.copy()
        if not self.armed:
            self.vel[:] = 0.0
        elif self.mode is Mode.OFFBOARD:
            self._fly_offboard(dt)
        elif self.mode is Mode.MISSION:
            self._fly_mission(dt)
        elif self.mode is Mode.RTL:
            self._fly_rtl(dt)
        elif self.mode is Mode.LAND:
            self._descend(dt)
        elif self.mode is Mode.TAKEOFF:
            if self._move_to(self.target, dt, self.table.get("MPC_Z_VEL_MAX_UP")):
                self.hold()
        else:
            self._move_to(self.target, dt, self._cruise())
        self._ground(dt)
        self._camera(float(np.linalg.norm(self.pos[:2] - before[:2])))
        if self.armed:
            self.consumed_mah += self.current_a * dt / 3.6

    def _cruise(self) -> float:
        return self.speed if self.speed else self.table.get("MPC_XY_CRUISE")

    def _set_mode(self, mode: Mode) -> None:
        if self.mode is Mode.MISSION and mode is not Mode.MISSION and self.mission_state == MissionState.ACTIVE:
            self.mission_state = MissionState.PAUSED
        self.mode = mode

    def _move_to(self, target: np.ndarray, dt: float, speed: float, tol: float = 0.05) -> bool:
        """Straight towards target at `speed`, never below the ground; True once there."""
        d = target - self.pos
        dist = float(np.linalg.norm(d))
        if dist <= max(speed * dt, tol):
            self.vel = d / dt
            self.pos = target.copy()
            return True
        self.vel = d / dist * speed
        self.pos = self.pos + self.vel * dt
        if math.hypot(self.vel[0], self.vel[1]) > 0.5:
            self.yaw = math.atan2(self.vel[1], self.vel[0])
        return False

    def _descend(self, dt: float) -> bool:
        self._move_to(np.array([self.pos[0], self.pos[1], 0.0]), dt, self.table.get("MPC_LAND_SPEED"))
        if self.pos[2] >= 0.0:
            self.landed = LandedState.ON_GROUND
        return self.landed == LandedState.ON_GROUND

    def _ground(self, dt: float) -> None:
        """Landed state, and PX4's auto-disarm COM_DISARM_LAND seconds after touching down (once it has flown since
        it was armed; in any mode: an offboard setpoint at the ground lands it too)."""
        # (not while climbing: at 3 m/s a 5 ms step rises 1.5 cm, and snapping it back kept a takeoff on the ground)
        if self.pos[2] >= -GROUND_TOL_M and self.vel[2] >= 0.0:
            self.pos[2] = 0.0
            settled = self.mode is Mode.OFFBOARD   # (and not asked to climb: the test above)
            if self.landed != LandedState.ON_GROUND and (
                    settled or self.mode not in (Mode.TAKEOFF, Mode.MISSION, Mode.OFFBOARD)):
                self.landed = LandedState.ON_GROUND
            if self.landed == LandedState.ON_GROUND and self.armed and self._flew:
                self._landed_for += dt
                if self._landed_for >= self.table.get("COM_DISARM_LAND"):
                    self.disarm()
        else:
            self._landed_for = 0.0
            self._flew = self._flew or self.armed
            if self.mode is Mode.TAKEOFF:
                self.landed = LandedState.TAKEOFF
            elif self.mode is Mode.LAND or (self.mode is Mode.RTL and self._rtl_phase == "land"):
                self.landed = LandedState.LANDING
            else:
                self.landed = LandedState.IN_AIR

    def _fly_rtl(self, dt: float) -> bool:
        climb_z = min(self.pos[2], -self.table.get("RTL_RETURN_ALT"))
        if self._rtl_phase == "climb":
            if self._move_to(np.array([self.pos[0], self.pos[1], climb_z]), dt, self.table.get("MPC_Z_VEL_MAX_UP")):
                self._rtl_phase = "return"
        elif self._rtl_phase == "return":
            if self._move_to(np.array([0.0, 0.0, self.pos[2]]), dt, self._cruise()):
                self._rtl_phase = "land"
        else:
            return self._descend(dt)
        return False

    def _fly_offboard(self, dt: float) -> None:
        """Per axis, as PX4's position controller: a position (a unit-gain loop, capped at the cruise speed) plus
        the velocity as feed-forward, or a velocity, or an acceleration alone (integrated into the velocity; as
        a feed-forward a point mass has no use for it). A setpoint PX4 would not fly stops it (its failsafe)."""
        sp = self.setpoint
        if sp.yaw is not None:
            self.yaw = sp.yaw
        elif sp.yaw_rate is not None:
            self.yaw += sp.yaw_rate * dt
        nan = np.full(3, np.nan)
        pos, vel, acc = (nan if x is None else x for x in (sp.position, sp.velocity, sp.acceleration))
        if not ob.flyable(sp):
            pos, vel, acc = nan, np.zeros(3), nan
        err = np.where(np.isfinite(pos), pos - self.pos, 0.0)
        n = float(np.linalg.norm(err))
        if n > self._cruise():
            err *= self._cruise() / n
        only_acc = np.isfinite(acc) & ~np.isfinite(pos) & ~np.isfinite(vel)
        self.vel = np.where(only_acc, self.vel + np.where(only_acc, acc, 0.0) * dt,
                            err + np.where(np.isfinite(vel), vel, 0.0))
        self.pos = self.pos + self.vel * dt

    def _ned(self, lat: float, lon: float, alt_amsl: float) -> np.ndarray:
        return np.array(pymap3d.geodetic2ned(lat, lon, alt_amsl, *self.home), dtype=float)

    def _item_target(self, it: MissionItem) -> np.ndarray:
        alt = mi.item_amsl(it, self.home[2])
        if it.x == 0 and it.y == 0:   # no position: here, at the item's altitude
            return np.array([self.pos[0], self.pos[1], self.home[2] - alt])
        return self._ned(it.x / 1e7, it.y / 1e7, alt)

    def _fly_mission(self, dt: float) -> None:
        if self.mission_state != MissionState.ACTIVE or self.seq >= len(self.items):
            self._move_to(self.target, dt, self._cruise())
            return
        it = self.items[self.seq]
        if self._run_item(it, dt):
            self._events.append(VehicleEvent("reached", seq=it.seq))
            self._item_timer = 0.0
            if self.seq + 1 < len(self.items):
                self.seq += 1
            else:
                self.mission_state = MissionState.COMPLETE
                self.target = self.pos.copy()
                self._events.append(VehicleEvent("text", text="Mission finished", severity=6))

    def _run_item(self, it: MissionItem, dt: float) -> bool:
        """Fly one item; True when it is done."""
        c = it.command
        if c == mi.NAV_TAKEOFF:
            target = self._item_target(it)
            target[:2] = self.pos[:2]
            return self._move_to(target, dt, self.table.get("MPC_Z_VEL_MAX_UP"))
        if c == mi.NAV_WAYPOINT:
            radius = it.param2 if math.isfinite(it.param2) and it.param2 > 0 else self.table.get("NAV_ACC_RAD")
            target = self._item_target(it)
            if np.linalg.norm(target - self.pos) > radius and not self._move_to(target, dt, self._cruise()):
                return False
            self.vel[:] = 0.0 if it.param1 > 0 else self.vel
            self._item_timer += dt
            return self._item_timer >= (it.param1 if math.isfinite(it.param1) else 0.0)
        if c == mi.NAV_LAND:
            if it.x or it.y:
                target = self._item_target(it)
                target[2] = self.pos[2]
                if not self._move_to(target, dt, self._cruise()):
                    return False
            if self.landed == LandedState.ON_GROUND:
                return True
            self._descend(dt)
            return False
        if c == mi.NAV_RTL:
            if self._item_timer == 0.0:
                self._rtl_phase = "climb"
            self._item_timer += dt
            return self._fly_rtl(dt)
        if c == mi.NAV_DELAY:
            self._item_timer += dt
            self.vel[:] = 0.0
            return self._item_timer >= max(it.param1, 0.0)
        if c == mi.DO_CHANGE_SPEED and math.isfinite(it.param2) and it.param2 > 0:
            self.speed = it.param2
        elif c == mi.DO_SET_CAM_TRIGG_DIST:
            self.trigger_dist = max(it.param1, 0.0)
            self._since_photo = 0.0
        elif c in (mi.DO_DIGICAM_CONTROL, mi.IMAGE_START_CAPTURE):
            self.photos.append(self.pos.copy())
        return True

    def _camera(self, travelled: float) -> None:
        if self.trigger_dist <= 0:
            return
        self._since_photo += travelled
        if self._since_photo >= self.trigger_dist:
            self._since_photo -= self.trigger_dist
            self.photos.append(self.pos.copy())

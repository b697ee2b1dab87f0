"""A `Vehicle` backed by one simulated drone of a running mission (``sim.engine.MissionEngine``).

What it reports is the drone's onboard estimate (as PX4 reports its EKF), never the simulator's truth: the
position, velocity, attitude and rates of its ``StateEstimate``, its armed and landed flags, and the flight
mode and mission progress of the commands it was given. Every command acts through swarmgnc's own tasks
(``engine.replace_tasks``), so the potential field, the safety layer and the ground stay under it:

| command | tasks |
|---|---|
| arm | ``ArmedOnGround`` (disarms after COM_DISARM_PRFLT without a takeoff) |
| disarm | none (the engine disarms a drone on the ground that has no flight task) |
| takeoff | ``TakeoffTask`` to the height asked; then Hold (no task: the engine holds it) |
| land / RTL | ``LandTask`` / ``ReturnToLaunchTask`` |
| hold | none (holds where it is) |
| reposition | ``GotoTask``, then Hold |
| mission start | the items from the current one on, as ``sim_mission.build_steps`` |
| offboard | ``OffboardTask`` on the latest setpoint |

Positions: world NED about the scenario's origin inside; the vehicle's local NED is from its home (its
launch point), as each PX4 SITL instance's is from where it was spawned.
"""
from __future__ import annotations

import math
from dataclasses import replace
from functools import partial
from typing import Sequence

import numpy as np
import pymap3d

from swarmgnc.comms.messages import Event
from swarmgnc.mavlink import mission as mi
from swarmgnc.mavlink.modes import Mode
from swarmgnc.mavlink.sim_mission import build_steps
from swarmgnc.mavlink.sim_params import SimParams
from swarmgnc.mavlink.sim_heading import OffboardHeading
from swarmgnc.mavlink.sim_tasks import ArmedOnGround, OffboardTask
from swarmgnc.mavlink.telemetry import euler
from swarmgnc.mavlink.vehicle import LandedState, MissionItem, MissionState, Setpoint, VehicleEvent, VehicleState
from swarmgnc.mission import flight_tasks as F
from swarmgnc.mission import tasks as T

# swarmgnc event kinds and their MAV_SEVERITY (others: 6 INFO)
SEVERITY = {"collision": 2, "crash": 2, "below_ground": 2, "emergency": 4, "blocked": 4, "deadlock": 4,
            "repulsion_start": 7, "repulsion_end": 7, "flight_phase": 7, "task_start": 7}


def event_text(ev) -> str:
    """A swarmgnc event as one STATUSTEXT line: its kind and its data, compact."""
    bits = []
    for key, value in ev.data.items():
        if isinstance(value, float):
            value = f"{value:.2f}"
        elif isinstance(value, (list, tuple)):
            value = "[" + ",".join(f"{x:.1f}" if isinstance(x, float) else str(x) for x in value) + "]"
        bits.append(f"{key}={value}")
    return " ".join([ev.kind] + bits)


class SimVehicle:
    """Drone row ``i`` of ``engine``; ``tick(t, states, events)`` once per guidance tick (the bridge calls it)."""

    def __init__(self, engine, i: int, origin_lla: tuple[float, float, float]):
        self.engine, self.i, self.rid = engine, i, engine.ids[i]
        self.origin = tuple(float(c) for c in origin_lla)
        spec = engine.scenario.robots[i]
        self.home_world = np.asarray(engine.world.initial_pose(spec)[0], dtype=float)
        self.ground_z = float(engine.ground_z)
        self.home_lla = self._lla(self.home_world)
        # its controller's gains: the array the fleet's compiled loop reads
        gains = engine.team.sim(i).robot.onboard.controller.gains
        self.params = SimParams(engine.guidance, i, spec.controller, gains)
        self.endpoint = None        # set by the bridge: MIS_TAKEOFF_ALT is the endpoint's parameter
        self.t = 0.0
        self.states = None
        self.mode = Mode.MISSION if engine.queues[self.rid] else Mode.HOLD
        self.items: list[MissionItem] = []
        self.steps = None            # the running mission's steps, None when not flying it
        self.step_k = 0
        self.seq = 0
        self.mission_state = MissionState.NO_MISSION
        self.setpoint: Setpoint | None = None
        self.speed: float | None = None
        self.battery_row = int(np.flatnonzero(engine.battery_rows == i)[0])  # its pack in engine.battery
        self.trigger_dist, self._since_photo, self.photos = 0.0, 0.0, 0
        self._last_xy = None
        self._events: list[VehicleEvent] = []
        self.heading = OffboardHeading(engine.team.sim(i))

    # ---- per tick ---------------------------------------------------------------------------------------
    def tick(self, t: float, states, events) -> None:
        self.t, self.states = t, states
        me = states.message(self.i)
        for ev in events:
            self._text(event_text(ev), SEVERITY.get(ev.kind, 6))
        if self.mode is Mode.TAKEOFF and self._queue_empty():
            self.mode = Mode.HOLD   # PX4: a takeoff ends in Hold
        self._camera(np.asarray(me.position, dtype=float))
        self._mission_progress()
        if self.mode is Mode.OFFBOARD and self.setpoint is not None:
            self.heading.fly(self.setpoint.yaw, self.setpoint.yaw_rate, self.engine.dt)

    def _queue_empty(self) -> bool:
        return not any(not tk.done for tk in self.engine.queues[self.rid])

    def _mission_progress(self) -> None:
        if self.steps is None:
            return
        while self.step_k < len(self.steps) and self.steps[self.step_k].done:
            step = self.steps[self.step_k]
            self._do_item(step.item)
            self._events.append(VehicleEvent("reached", seq=step.item.seq))
            self.step_k += 1
        if self.step_k < len(self.steps):
            self.seq = self.steps[self.step_k].item.seq
        else:
            self.steps = None
            self.mission_state = MissionState.COMPLETE
            self._text("Mission finished", 6)

    def _do_item(self, it: MissionItem) -> None:
        if it.command == mi.DO_SET_CAM_TRIGG_DIST:
            self.trigger_dist = max(it.param1, 0.0) if math.isfinite(it.param1) else 0.0
            self._since_photo = 0.0
        elif it.command in (mi.DO_DIGICAM_CONTROL, mi.IMAGE_START_CAPTURE):
            self._photo()

    def _camera(self, p: np.ndarray) -> None:
        if self._last_xy is not None and self.trigger_dist > 0:
            self._since_photo += float(np.hypot(*(p[:2] - self._last_xy)))
            if self._since_photo >= self.trigger_dist:
                self._since_photo -= self.trigger_dist
                self._photo()
        self._last_xy = p[:2].copy()

    def _photo(self) -> None:
        """A camera trigger: an event in the run's record and log (PX4 would send CAMERA_TRIGGER)."""
        self.photos += 1
        where = [float(x) for x in self._me().position]
        self.engine.bus.publish_event(Event(self.t, self.rid, "photo", {"source": "mavlink", "position": where}))

    def _text(self, text: str, severity: int) -> None:
        self._events.append(VehicleEvent("text", text=text, severity=severity))

    # ---- geometry ---------------------------------------------------------------------------------------
    def _lla(self, p_world) -> tuple[float, float, float]:
        return tuple(float(c) for c in pymap3d.ned2geodetic(*p_world, *self.origin))

    def _world(self, lat: float, lon: float, alt_amsl: float) -> np.ndarray:
        return np.array(pymap3d.geodetic2ned(lat, lon, alt_amsl, *self.origin), dtype=float)

    def _item_world(self, it: MissionItem) -> np.ndarray:
        alt = mi.item_amsl(it, self.home_lla[2])
        if it.x == 0 and it.y == 0:
            z = self._world(self.home_lla[0], self.home_lla[1], alt)[2]
            return np.array([math.nan, math.nan, z])
        return self._world(it.x / 1e7, it.y / 1e7, alt)

    def _me(self):
        return self.states.message(self.i)

    def _yaw_now(self) -> float:
        return euler(self._me().attitude)[2] if self.states is not None else 0.0

    def _on_ground(self, me) -> bool:
        """Landed, disarmed, or not yet clear of the ground (an armed drone's land detector may let go of it
        while it idles there)."""
        return bool(me.landed or not me.armed or self.ground_z - me.position[2] < F.FLIGHT_ABOVE_M)

    # ---- Vehicle interface --------------------------------------------------------------------------------
    def state(self) -> VehicleState:
        me = self._me()
        p = np.asarray(me.position, dtype=float)
        b, j = self.engine.battery, self.battery_row  # the engine's pack model (vehicles/battery.py)
        return VehicleState(p - self.home_world, np.asarray(me.velocity, dtype=float), self._lla(p), self.home_lla,
                            np.asarray(me.attitude, dtype=float), np.asarray(me.rates, dtype=float), bool(me.armed),
                            self._landed_state(me), self.mode, float(b.voltage[j]), float(b.current[j]),
                            float(b.soc[j]), 1000.0 * float(b.consumed_ah[j]), self.seq,
                            self.mission_state)

    def _landed_state(self, me) -> LandedState:
        if me.landed or not me.armed:
            return LandedState.ON_GROUND
        phase = getattr(self.engine.current_task(self.rid), "phase", "")
        if phase == "climb" and isinstance(self.engine.current_task(self.rid), F.TakeoffTask):
            return LandedState.TAKEOFF
        return LandedState.LANDING if phase == "descend" else LandedState.IN_AIR

    def events(self) -> list[VehicleEvent]:
        out, self._events = self._events, []
        return out

    def _run(self, tasks, mode: Mode) -> None:
        """Replace the drone's tasks (any mission in flight is paused) and report ``mode``."""
        if self.steps is not None:
            self.steps = None
            self.mission_state = MissionState.PAUSED
        self.engine.replace_tasks(self.rid, tasks, self.t)
        self.mode = mode
        self.heading.release(self._yaw_now())

    def arm(self, force: bool = False) -> bool:
        me = self._me()
        if me.crashed or not me.nav_ready or not self._on_ground(me):
            return False   # PX4's pre-arm checks: navigation ready, on the ground
        task = self.engine.current_task(self.rid)
        if isinstance(task, OffboardTask):
            task.arm()
            return True
        if getattr(task, "wants_armed", None) is True:
            return True   # a takeoff is already arming it
        self._run([ArmedOnGround(self.rid, self.params.get("COM_DISARM_PRFLT"))], self.mode)
        return True

    def disarm(self, force: bool = False) -> bool:
        me = self._me()
        if not self._on_ground(me):
            return False   # no flight termination: a drone falling out of the sky is nobody's safety layer
        self._run([], self.mode)
        return True

    def takeoff(self, alt_amsl: float) -> bool:
        me = self._me()
        if me.crashed or not me.nav_ready:
            return False
        z = self._world(self.home_lla[0], self.home_lla[1], alt_amsl)[2]
        # a climb from where it is, on the ground or in the air (never down: the climb is then done at once)
        self._run([F.TakeoffTask(self.rid, max(self.ground_z - z, 0.5), self.params.get("MPC_TKO_SPEED"),
                                 ground_z=self.ground_z)], Mode.TAKEOFF)
        return True

    def land(self) -> bool:
        if self._me().landed and not self._me().armed:
            self.mode = Mode.LAND
            return True
        s = self.params
        self._run([F.LandTask(self.rid, None, speed=self._cruise(), descent_speed=s.get("MPC_Z_V_AUTO_DN"),
                              land_speed=s.get("MPC_LAND_SPEED"), ground_z=self.ground_z,
                              landed_hold_s=s.get("COM_DISARM_LAND"))], Mode.LAND)
        return True

    def return_to_launch(self) -> bool:
        me = self._me()
        if not me.armed:
            return False   # PX4 does not take off to return
        s = self.params
        self._run([F.ReturnToLaunchTask(self.rid, self.home_world, s.get("RTL_RETURN_ALT"), self._cruise(),
                                        descent_speed=s.get("MPC_Z_V_AUTO_DN"), ground_z=self.ground_z)], Mode.RTL)
        return True

    def hold(self) -> bool:
        me = self._me()
        keep = self.engine.current_task(self.rid)
        if self._on_ground(me) and isinstance(keep, ArmedOnGround):
            self.mode = Mode.HOLD   # armed on the ground stays armed
            return True
        self._run([], Mode.HOLD)
        return True

    def reposition(self, lat: float, lon: float, alt_amsl: float, speed: float | None) -> bool:
        if self._on_ground(self._me()):
            return False
        if speed is not None:
            self.speed = float(speed)
        self._run([T.GotoTask(self.rid, self._world(lat, lon, alt_amsl), self._cruise())], Mode.HOLD)
        return True

    def set_speed(self, speed: float) -> bool:
        self.speed = float(speed)   # for the legs built from now on (a leg in flight keeps its speed)
        return True

    def _cruise(self) -> float:
        return self.speed if self.speed else self.params.get("MPC_XY_CRUISE")

    def set_mission(self, items: Sequence[MissionItem]) -> None:
        self.items = list(items)
        self.seq = 0
        self.mission_state = MissionState.NOT_STARTED if self.items else MissionState.NO_MISSION
        if self.steps is not None:
            self.hold()

    def start_mission(self, seq: int | None = None) -> bool:
        me = self._me()
        if not self.items or me.crashed or not me.nav_ready:
            return False
        if seq is not None:
            self.seq = min(max(seq, 0), len(self.items) - 1)
        elif self.mission_state == MissionState.COMPLETE:
            self.seq = 0
        alt = self.endpoint.params.value("MIS_TAKEOFF_ALT") if self.endpoint is not None else F.TAKEOFF_ALTITUDE_M
        settings = self.params.flight(alt)
        if self.speed:
            settings = replace(settings, cruise=self.speed)
        steps = build_steps(self.items, self.seq, self.rid, self._item_world, np.asarray(me.position, dtype=float),
                            self._on_ground(me), self.home_world, self.ground_z, settings)
        self._run([tk for st in steps for tk in st.tasks], Mode.MISSION)
        self.steps, self.step_k = steps, 0
        self.mission_state = MissionState.ACTIVE
        return True

    def set_mission_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.items):
            return False
        self.seq = seq
        if self.steps is not None:
            return self.start_mission(seq)
        if self.mission_state == MissionState.COMPLETE:
            self.mission_state = MissionState.NOT_STARTED
        return True

    def start_offboard(self) -> bool:
        me = self._me()
        if me.crashed:
            return False
        self._run([OffboardTask(self.rid, self._offboard_world, bool(me.armed), self._field_gains, self.ground_z,
                                partial(self.params.get, "COM_DISARM_LAND"))], Mode.OFFBOARD)
        self.heading.take(self._yaw_now())
        return True

    def _field_gains(self) -> tuple[float, float, float, float]:
        """The potential field's k_p_xy, k_p_z, k_v_xy, k_v_z now (an acceleration feed-forward goes through them)."""
        return tuple(self.params.get(n) for n in ("SG_KP_XY", "SG_KP_Z", "SG_KV_XY", "SG_KV_Z"))

    def offboard_setpoint(self, sp: Setpoint) -> None:
        self.setpoint = sp

    def _offboard_world(self) -> Setpoint | None:
        """The latest setpoint with its position moved from the vehicle's local NED (from home) to the world's."""
        sp = self.setpoint
        if sp is None or sp.position is None:
            return sp
        return Setpoint(sp.position + self.home_world, sp.velocity, sp.acceleration, sp.yaw, sp.yaw_rate)

    def parameters(self):
        return self.params.all()

    def set_parameter(self, name: str, value: float) -> bool:
        return self.params.set(name, value)

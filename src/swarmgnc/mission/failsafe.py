"""What a robot's body does once its companion computer (its ``swarmgnc robot`` process) is gone, and what a
robot does once its radio link to the coordinator is (``LinkLossTask``, at the end).

A drone's autopilot keeps flying without its companion, as PX4 does on the loss of offboard control: it brakes
and holds where it stopped (``COM_OF_LOSS_T``, then the ``COM_OBL_RC_ACT`` action "hold"), then, after
``hold_s``, lands where it is with PX4's landing profile (``flight_tasks.LandTask``) and disarms once landed.
A ground robot stops where it is. The timeouts come from the scenario's ``companion_loss`` (schema), with these
defaults:

| setting | default | PX4 counterpart |
|---|---|---|
| ``hold_s`` | 5.0 s | how long Hold lasts before the landing (``COM_OBL_RC_ACT`` hold, then land) |
| ``brake_mps2`` | 3.0 m/s² | the braking limit of the hold (``MPC_ACC_HOR``) |
| ``descent_speed`` | 1.5 m/s | ``MPC_Z_V_AUTO_DN`` (0.7 m/s below 5 m, ``MPC_LAND_SPEED``) |

``CompanionLossTask`` is the same behaviour as a mission task: ``swarmgnc run`` flies a lost robot's body
with it (one process: guidance stands in for the autopilot), and the networked simulator's failover
(``net.failover``) turns its targets into the autopilot's reference itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmgnc.mission import flight_tasks as F


@dataclass(frozen=True)
class CompanionLoss:
    hold_s: float = 5.0
    brake_mps2: float = 3.0
    descent_speed: float = F.DESCENT_SPEED

    @classmethod
    def of(cls, scenario) -> "CompanionLoss":
        spec = getattr(scenario, "companion_loss", None)
        return cls() if spec is None else cls(spec.hold_s, spec.brake_mps2, spec.descent_speed)


def stopping_point(p, v, brake_mps2: float) -> np.ndarray:
    """Where a body at ``p`` moving at ``v`` comes to rest braking at ``brake_mps2`` (horizontally and vertically)."""
    p, v = np.asarray(p, dtype=float), np.asarray(v, dtype=float)
    return p + v * np.abs(v) / (2.0 * brake_mps2)


def _brake_to_hold(task, me) -> None:
    """A failsafe's start: a drone in the air holds at its stopping point (motors armed), one on the ground or
    a ground robot where it is."""
    airborne = task.flies and bool(me.armed) and not me.landed
    task.wants_armed = airborne
    if airborne:
        task.hold_at = stopping_point(me.position, me.velocity, task.config.brake_mps2)
    else:
        task.hold_at = np.asarray(me.position, dtype=float).copy()


class CompanionLossTask(F.FlightTask):
    """Hold at the stopping point for ``hold_s``, then land where it is (a drone); a ground robot stops.
    Finite: the mission waits until the body is down and disarmed (the landing's ``landed_hold_s``)."""

    kind = "companion_loss"

    def __init__(self, robot_id, config: CompanionLoss = CompanionLoss(), flies: bool = True, ground_z: float = 0.0,
                 **kw):
        super().__init__(robot_id, ground_z=ground_z, **kw)
        self.config = config
        self.flies = flies
        self.hold_at = None
        self.land = None

    def start(self, t, me):
        super().start(t, me)
        _brake_to_hold(self, me)

    def target(self, t, dt, me, states, emit):
        if not self.flies:
            self._phase(t, emit, "stop")
            self.finish(t, emit)
            return self.hold_at, np.zeros(3)
        if self.land is None and (t < self.started_t + self.config.hold_s - 1e-9 and me.armed and not me.landed):
            self._phase(t, emit, "hold")
            self.ground_mode = F.GROUND_FLIGHT
            return self.hold_at, np.zeros(3)
        if self.land is None:
            self.land = F.LandTask(self.robot_id, None, descent_speed=self.config.descent_speed, ground_z=self.ground_z)
            self.land.start(t, me)
        self._phase(t, emit, "land" if not me.landed else "landed")
        p_tar, v_tar = self.land.target(t, dt, me, states, F._Quiet(emit))
        self.wants_armed, self.ground_mode = self.land.wants_armed, self.land.ground_mode
        if self.land.done or not me.armed:
            self.wants_armed = False
            self.finish(t, emit)
        return p_tar, v_tar


def is_companion_loss(task) -> bool:
    return isinstance(task, CompanionLossTask)


# ---------------------------------------------------------------------------------------------- link loss
@dataclass(frozen=True)
class LinkLoss:
    """The scenario's ``link_loss`` (schema.LinkLossSpec): PX4's data-link loss (``COM_DL_LOSS_T``, then
    ``NAV_DLL_ACT``), with a hold before the action as ``COM_OBL_RC_ACT``'s hold modes have it."""

    timeout_s: float = 3.0  # PX4's COM_DL_LOSS_T is 10 s; a team needs to know sooner, a stall is shorter
    hold_s: float = 5.0
    action: str = "return"
    return_altitude_m: float = 10.0
    brake_mps2: float = 3.0

    @classmethod
    def of(cls, scenario) -> "LinkLoss":
        spec = getattr(scenario, "link_loss", None)
        brake = CompanionLoss.of(scenario).brake_mps2
        if spec is None:
            return cls(brake_mps2=brake)
        return cls(spec.timeout_s, spec.hold_s, spec.action, spec.return_altitude_m, brake)


class LinkLossTask(F.FlightTask):
    """A robot that hears nothing from its coordinator, flying on its own computer (its guidance and safety
    layer still run): brake and hold at its stopping point for ``hold_s``, then return to ``launch_position``
    and land there (``action: return``) or land where it is; a ground robot stops. Finite: done once landed
    and disarmed. It does not give the robot back when the link returns (PX4 stays in its failsafe mode
    until someone switches it out)."""

    kind = "link_loss"

    def __init__(self, robot_id, launch_position, config: LinkLoss = LinkLoss(), flies: bool = True,
                 ground_z: float = 0.0, **kw):
        super().__init__(robot_id, ground_z=ground_z, **kw)
        self.config = config
        self.flies = flies
        self.launch_position = np.asarray(launch_position, dtype=float).copy()
        self.hold_at = None
        self.action = None  # the ReturnToLaunchTask or LandTask after the hold

    def start(self, t, me):
        super().start(t, me)
        _brake_to_hold(self, me)

    def target(self, t, dt, me, states, emit):
        if not self.flies or (self.action is None and not me.armed):  # a ground robot, or a drone down already
            self._phase(t, emit, "stop" if not self.flies else "landed")
            self.wants_armed = False
            self.finish(t, emit)
            return self.hold_at, np.zeros(3)
        if self.action is None and t < self.started_t + self.config.hold_s - 1e-9 and not me.landed:
            self._phase(t, emit, "hold")
            self.ground_mode = F.GROUND_FLIGHT
            return self.hold_at, np.zeros(3)
        if self.action is None:
            if self.config.action == "return":
                self.action = F.ReturnToLaunchTask(self.robot_id, self.launch_position,
                                                   altitude_m=self.config.return_altitude_m, ground_z=self.ground_z)
            else:
                self.action = F.LandTask(self.robot_id, None, ground_z=self.ground_z)
            self.action.start(t, me)
        phase = "return" if self.config.action == "return" else "land"
        self._phase(t, emit, phase if not me.landed else "landed")
        p_tar, v_tar = self.action.target(t, dt, me, states, F._Quiet(emit))
        self.wants_armed, self.ground_mode = self.action.wants_armed, self.action.ground_mode
        if self.action.done:
            self.wants_armed = False
            self.finish(t, emit)
        return p_tar, v_tar


"""The heading of a simulated drone flown offboard: yaw and yaw-rate setpoints become its controller's yaw jet.

swarmgnc's quadrotor controllers fly a yaw jet (ψ_d, ψ̇_d, ψ̈_d) in their "given" yaw mode (the settings array's
``yaw_mode`` = ``YAW_GIVEN``, ``control.backstepping``; the PID controller always flies the jet). While a drone
is in OFFBOARD the jet is the setpoint's yaw, slewed at most at PX4's ``MC_YAWRATE_MAX`` (a yaw step is not a
torque step), or its yaw rate (clipped to the same) integrated; with neither it keeps the heading it had when
OFFBOARD began. PX4 takes the yaw when both are given and the yaw rate alone otherwise (``PositionControl``: the
yaw rate is a feed-forward there); here the yaw wins as well. Leaving OFFBOARD, the controller gets back its own yaw
mode and holds the heading the drone has then, as PX4 holds its heading in Hold. The arrays written are the ones
the fleet's compiled loop reads (``Team.sim``): the change acts from the next control step.
"""
from __future__ import annotations

import math

from swarmgnc.control.backstepping import SETTINGS, YAW_CONSTANT, YAW_GIVEN

# PX4's MC_YAWRATE_MAX (rad/s)
YAW_RATE_MAX = math.radians(200.0)


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class OffboardHeading:
    """The yaw reference (3,) and settings array of one drone's simulator (``sim.yaw_ref``, ``sim.settings``)."""

    def __init__(self, sim):
        self.yaw_ref, self.settings = sim.yaw_ref, sim.settings
        self.own_mode: float | None = None   # the controller's yaw mode, while OFFBOARD has the heading
        self.psi = 0.0

    @property
    def held(self) -> bool:
        return self.own_mode is not None

    def take(self, yaw_now: float) -> None:
        """OFFBOARD begins: the heading is the setpoints' from now on, starting where the drone points."""
        if self.own_mode is None:
            self.own_mode = float(self.settings[SETTINGS.yaw_mode])
        self.psi = float(yaw_now)
        self._write(self.psi, 0.0)
        self.settings[SETTINGS.yaw_mode] = YAW_GIVEN

    def fly(self, yaw: float | None, yaw_rate: float | None, dt: float) -> None:
        """One guidance tick of the latest setpoint's yaw / yaw rate."""
        if self.own_mode is None or dt <= 0:
            return
        if yaw is not None and math.isfinite(yaw):
            rate = max(-YAW_RATE_MAX, min(YAW_RATE_MAX, wrap(yaw - self.psi) / dt))
        elif yaw_rate is not None and math.isfinite(yaw_rate):
            rate = max(-YAW_RATE_MAX, min(YAW_RATE_MAX, yaw_rate))
        else:
            rate = 0.0
        self.psi = wrap(self.psi + rate * dt)
        self._write(self.psi, rate)

    def release(self, yaw_now: float) -> None:
        """OFFBOARD ends: the controller's own yaw mode, holding the heading it has now."""
        if self.own_mode is None:
            return
        self._write(float(yaw_now), 0.0)
        self.settings[SETTINGS.yaw] = float(yaw_now)
        mode, self.own_mode = self.own_mode, None
        self.settings[SETTINGS.yaw_mode] = YAW_CONSTANT if mode == YAW_GIVEN else mode

    def _write(self, psi: float, rate: float) -> None:
        self.yaw_ref[0], self.yaw_ref[1], self.yaw_ref[2] = psi, rate, 0.0

"""The onboard GNC as an API: what a robot's own computer runs, on plain numpy arrays, outside the simulator.

``Onboard(robot_spec, ...)`` returns the onboard GNC for a robot description: a ``sim.quad_loop.QuadSimConfig``
gives a ``QuadOnboard`` (``onboard.quadrotor``); a ground robot's description gives a ``GroundOnboard``
(``onboard.ground``, where that module exists). Each runs the same compiled parts as the simulator's loop
(docs/onboard.md).
"""

from __future__ import annotations

import importlib.util

from swarmgnc.core.errors import UserError


def Onboard(robot_spec, *args, **kwargs):  # noqa: N802 - it reads as a class at the call sites
    """The onboard GNC of the robot ``robot_spec`` describes (a quadrotor's ``QuadSimConfig`` or a ground
    robot's description), set up as the simulator sets it up."""
    from swarmgnc.sim.quad_loop import QuadSimConfig

    if isinstance(robot_spec, QuadSimConfig):
        from swarmgnc.onboard.quadrotor import QuadOnboard

        return QuadOnboard(robot_spec, *args, **kwargs)
    if importlib.util.find_spec("swarmgnc.onboard.ground") is not None:
        from swarmgnc.onboard.ground import GroundOnboard

        return GroundOnboard(robot_spec, *args, **kwargs)
    raise UserError(f"Onboard: no onboard GNC for a {type(robot_spec).__name__} (a QuadSimConfig is a quadrotor's)")

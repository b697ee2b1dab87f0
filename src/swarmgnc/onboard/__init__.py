"""The onboard GNC as an API (issue 11, item 5): what a robot's own computer runs, on plain numpy arrays, outside
the simulator.

``Onboard(robot_spec, ...)`` returns the onboard GNC for a robot description: a ``QuadSimConfig``
(``onboard.quad_setup``) gives a ``QuadOnboard`` (``onboard.quadrotor``, docs/onboard.md); a ground robot's
``GroundRobotParams`` gives a ``GroundOnboard`` (``onboard.ground``, docs/onboard_ground.md). Each runs the same compiled parts as the
simulator's loop.
"""

from __future__ import annotations

from swarmgnc.core.errors import UserError


def Onboard(robot_spec, *args, **kwargs):  # noqa: N802 - it reads as a class at the call sites
    """The onboard GNC of the robot ``robot_spec`` describes (a quadrotor's ``QuadSimConfig`` or a ground
    robot's ``GroundRobotParams``), set up as the simulator sets it up."""
    from swarmgnc.onboard.quad_setup import QuadSimConfig
    from swarmgnc.vehicles.ground_robot import GroundRobotParams

    if isinstance(robot_spec, QuadSimConfig):
        from swarmgnc.onboard.quadrotor import QuadOnboard

        return QuadOnboard(robot_spec, *args, **kwargs)
    if isinstance(robot_spec, GroundRobotParams):
        from swarmgnc.onboard.ground import GroundOnboard

        return GroundOnboard(robot_spec, *args, **kwargs)
    raise UserError(f"Onboard: no onboard GNC for a {type(robot_spec).__name__} (a QuadSimConfig or a "
                    "GroundRobotParams)")

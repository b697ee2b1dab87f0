"""swarmgnc drones as PX4-like MAVLink 2 vehicles (issue 13): a protocol endpoint over a `Vehicle` interface.

Modules: ports (SITL layout), modes (PX4 custom modes), vehicle (the interface and its data), telemetry
(streams and rates), commands, mission, params, offboard, signing, endpoint (the UDP vehicle), fake (a
kinematic test drone), runner (real-time drivers). Needs the `mavlink` extra (pymavlink).
"""
from swarmgnc.mavlink.endpoint import VehicleEndpoint
from swarmgnc.mavlink.modes import Mode
from swarmgnc.mavlink.ports import sitl_ports
from swarmgnc.mavlink.vehicle import LandedState, MissionItem, MissionState, Param, Setpoint, Vehicle, VehicleState

__all__ = ["VehicleEndpoint", "Mode", "sitl_ports", "LandedState", "MissionItem", "MissionState", "Param",
           "Setpoint", "Vehicle", "VehicleState"]

"""The parameters a simulated drone serves: PX4-named flight settings and its guidance gains.

Flight settings (PX4's names and defaults) size the tasks a command or a mission builds from then on.
Guidance gains (``SG_*``) are the drone's potential-field parameters (``guidance.potential_field``), changed
in flight through ``PotentialFieldGuidance.set_params`` and validated as a scenario's are. The field's
limits (``a_lim_*``, ``v_lim_*``) are not served: the safety layer copies them when the run starts. The
controller's gains are not served either: they live in the robots' compiled loops, which have no
in-flight setter.
"""
from __future__ import annotations

from swarmgnc.core.errors import UserError
from swarmgnc.mavlink.sim_mission import FlightSettings
from swarmgnc.mavlink.sim_tasks import DISARM_PREFLIGHT_S
from swarmgnc.mavlink.vehicle import Param, ParamTable
from swarmgnc.mission import flight_tasks as F

REAL32, INT32 = 9, 6

# name → (default, what it is); all REAL32 and > 0
FLIGHT = {
    "MPC_XY_CRUISE": (5.0, "m/s, missions, reposition, return"),
    "MPC_TKO_SPEED": (F.TAKEOFF_SPEED, "m/s, takeoff climb"),
    "MPC_Z_V_AUTO_DN": (F.DESCENT_SPEED, "m/s, descent above 10 m"),
    "MPC_LAND_SPEED": (F.LAND_SPEED, "m/s, descent below 5 m"),
    "RTL_RETURN_ALT": (10.0, "m above the ground, return height"),
    "NAV_ACC_RAD": (1.0, "m, waypoint acceptance radius"),
    "COM_DISARM_PRFLT": (DISARM_PREFLIGHT_S, "s, armed on the ground before it disarms"),
}
# MAVLink name → potential-field parameter (guidance.potential_field.PotentialFieldParams)
GAINS = {
    "SG_KP_XY": "k_p_xy", "SG_KP_Z": "k_p_z", "SG_KV_XY": "k_v_xy", "SG_KV_Z": "k_v_z",
    "SG_ETA": "eta", "SG_RHO0": "rho_0", "SG_A_MAX": "a_max", "SG_L_MAX": "l_max",
}


class SimParams:
    """One drone's parameter table, bound to its row ``i`` of the engine's guidance."""

    def __init__(self, guidance, i: int):
        self.guidance, self.i = guidance, i
        self.table = ParamTable()
        for name, (value, _) in FLIGHT.items():
            self.table.add(name, value, REAL32)
        for name, attr in GAINS.items():
            self.table.add(name, getattr(guidance.params[i], attr), REAL32)

    def all(self) -> list[Param]:
        return list(self.table.params.values())

    def get(self, name: str) -> float:
        return self.table.get(name)

    def set(self, name: str, value: float) -> bool:
        if name in FLIGHT:
            return value > 0 and self.table.set(name, value)
        attr = GAINS.get(name)
        if attr is None or not self.table.set(name, value):
            return False
        try:
            self.guidance.set_params(self.i, **{attr: self.table.get(name)})
        except UserError:   # out of the field's range: keep the old value
            self.table.add(name, getattr(self.guidance.params[self.i], attr), REAL32)
            return False
        return True

    def flight(self, takeoff_alt: float) -> FlightSettings:
        g = self.table.get
        return FlightSettings(g("MPC_XY_CRUISE"), takeoff_alt, g("MPC_TKO_SPEED"), g("MPC_Z_V_AUTO_DN"),
                              g("MPC_LAND_SPEED"), g("RTL_RETURN_ALT"), g("NAV_ACC_RAD"))

"""The parameters a simulated drone serves: PX4-named flight settings and its guidance gains.

Flight settings (PX4's names and defaults) size the tasks a command or a mission builds from then on.
Guidance gains (``SG_*``) are the drone's potential-field parameters (``guidance.potential_field``), changed
in flight through ``PotentialFieldGuidance.set_params`` and validated as a scenario's are. The field's
limits (``a_lim_*``, ``v_lim_*``) are not served: the safety layer copies them when the run starts.
Controller gains (``BS_*``, ``SE3_*``, ``PID_*``, those of the drone's own controller) are entries of its
controller part's gains array (``control.backstepping`` / ``geometric`` / ``pid`` ``GAINS``): a set writes the
array the compiled loop reads, so it acts from the next control step.
"""
from __future__ import annotations

import math

from swarmgnc.control import backstepping as bs
from swarmgnc.control import geometric as geo
from swarmgnc.control import pid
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
    "COM_DISARM_LAND": (2.0, "s, landed before it disarms (LAND, offboard)"),
}
# MAVLink name → potential-field parameter (guidance.potential_field.PotentialFieldParams)
GAINS = {
    "SG_KP_XY": "k_p_xy", "SG_KP_Z": "k_p_z", "SG_KV_XY": "k_v_xy", "SG_KV_Z": "k_v_z",
    "SG_ETA": "eta", "SG_RHO0": "rho_0", "SG_A_MAX": "a_max", "SG_L_MAX": "l_max",
}


def _backstepping_check(field):
    """BacksteppingGains' own check of one gain (the others at their defaults)."""
    return lambda value: bs.BacksteppingGains(**{field: value}) is not None


def _positive(value) -> bool:
    return math.isfinite(value) and value > 0.0


def _non_negative(value) -> bool:
    return math.isfinite(value) and value >= 0.0


# controller → {MAVLink name: (its GAINS layout field, the entries of that field it sets, what it is, check)};
# the check raises UserError or returns False on a bad value. PID's 3-vectors are served as PX4 serves its
# cascade: one value for x and y (or roll and pitch), one for z (or yaw).
XY, Z = (0, 1), (2,)
CONTROLLER_GAINS = {
    "bs": {**{f"BS_{f.upper()}": (f, (0,), what, _backstepping_check(f)) for f, what in (
        ("k1", "1/s, position error"), ("k2", "1/s, velocity error (> 1/4)"), ("k3", "1/s, attitude error"),
        ("k4", "1/s, rate error"), ("l1", "1/s, path parameter"), ("l2", "1/s, path parameter rate"))},
        "BS_KD": ("k_d", (0,), "disturbance estimator gain (0 = off)", _backstepping_check("k_d"))},
    "se3": {"SE3_KX": ("kx", (0,), "N/m", _positive), "SE3_KV": ("kv", (0,), "N s/m", _positive),
            "SE3_KR": ("kr", (0,), "N m/rad", _positive), "SE3_KW": ("kw", (0,), "N m s/rad", _positive)},
    "pid": {"PID_POS_XY": ("k_pos", XY, "1/s", _positive), "PID_POS_Z": ("k_pos", Z, "1/s", _positive),
            "PID_VEL_P_XY": ("k_vel_p", XY, "1/s", _positive), "PID_VEL_P_Z": ("k_vel_p", Z, "1/s", _positive),
            "PID_VEL_I_XY": ("k_vel_i", XY, "1/s2", _non_negative),
            "PID_VEL_I_Z": ("k_vel_i", Z, "1/s2", _non_negative),
            "PID_VEL_D_XY": ("k_vel_d", XY, "s", _non_negative), "PID_VEL_D_Z": ("k_vel_d", Z, "s", _non_negative),
            "PID_ATT_RP": ("k_att", XY, "1/s", _positive), "PID_ATT_Y": ("k_att", Z, "1/s", _positive),
            "PID_RATE_P_RP": ("k_rate_p", XY, "1/s", _positive), "PID_RATE_P_Y": ("k_rate_p", Z, "1/s", _positive),
            "PID_RATE_I_RP": ("k_rate_i", XY, "1/s2", _non_negative),
            "PID_RATE_I_Y": ("k_rate_i", Z, "1/s2", _non_negative)},
}
LAYOUTS = {"bs": bs.GAINS, "se3": geo.GAINS, "pid": pid.GAINS}


class SimParams:
    """One drone's parameter table, bound to its row ``i`` of the engine's guidance and (optionally) to its
    controller's gains array ``gains`` (the compiled loop's own; ``controller`` its name: bs, se3, pid)."""

    def __init__(self, guidance, i: int, controller: str | None = None, gains=None):
        self.guidance, self.i = guidance, i
        self.table = ParamTable()
        for name, (value, _) in FLIGHT.items():
            self.table.add(name, value, REAL32)
        for name, attr in GAINS.items():
            self.table.add(name, getattr(guidance.params[i], attr), REAL32)
        self.controller_gains = CONTROLLER_GAINS.get(controller, {}) if gains is not None else {}
        self.gains = gains
        for name, (field, entries, _, _) in self.controller_gains.items():
            self.table.add(name, float(gains[getattr(LAYOUTS[controller], field) + entries[0]]), REAL32)
        self._layout = LAYOUTS.get(controller)

    def all(self) -> list[Param]:
        return list(self.table.params.values())

    def get(self, name: str) -> float:
        return self.table.get(name)

    def set(self, name: str, value: float) -> bool:
        if name in FLIGHT:
            return value > 0 and self.table.set(name, value)
        if name in self.controller_gains:
            return self._set_controller_gain(name, value)
        attr = GAINS.get(name)
        if attr is None or not self.table.set(name, value):
            return False
        try:
            self.guidance.set_params(self.i, **{attr: self.table.get(name)})
        except UserError:   # out of the field's range: keep the old value
            self.table.add(name, getattr(self.guidance.params[self.i], attr), REAL32)
            return False
        return True

    def _set_controller_gain(self, name: str, value: float) -> bool:
        field, entries, _, check = self.controller_gains[name]
        try:
            ok = check(float(value))
        except UserError:
            ok = False
        if not ok or not self.table.set(name, value):
            return False
        at = getattr(self._layout, field)
        for k in entries:
            self.gains[at + k] = self.table.get(name)
        return True

    def flight(self, takeoff_alt: float) -> FlightSettings:
        g = self.table.get
        return FlightSettings(g("MPC_XY_CRUISE"), takeoff_alt, g("MPC_TKO_SPEED"), g("MPC_Z_V_AUTO_DN"),
                              g("MPC_LAND_SPEED"), g("RTL_RETURN_ALT"), g("NAV_ACC_RAD"))

"""A drone's battery: energy drawn by the rotors, a LiPo pack's voltage under load, PX4's warning levels.

Model (per drone, stepped at the guidance rate from the plant's rotor speeds):

- shaft power of the rotors: P_shaft = Σ c_q Ω_i³ (each rotor's reaction torque c_q Ω_i² times its speed);
- electrical power drawn from the pack: P = P_shaft / η + P_avionics, with η the motor, ESC and wiring
  efficiency (electrical to shaft);
- the pack: open-circuit voltage E(SoC) (cells × a LiPo cell curve) behind an internal resistance R, so the
  current I solves P = (E − R I) I: I = (E − sqrt(E² − 4 R P)) / (2 R), and the terminal voltage is E − R I;
  the state of charge falls by I dt / capacity (coulomb counting). Past the pack's peak power (E² / 4R) the
  pack delivers what it can at E / 2.

The cell curve is a generic LiPo open-circuit curve (our table, typical of published discharge data: 4.20 V full,
about 3.8 V at half charge, a knee below 10 %), not a particular cell's. Each quadrotor preset has a pack
(``PRESET_BATTERIES``): the Intel Aero's 4S 4000 mAh, the AscTec Hummingbird's 3S 2100 mAh, and a 6S 5000 mAh for
the hexarotor; the efficiencies and resistances are our placeholders, not identified on hardware.

Warning levels as PX4's battery failsafe (``BAT_LOW_THR`` 15 %, ``BAT_CRIT_THR`` 7 %, ``BAT_EMERGEN_THR`` 5 %;
with ``COM_LOW_BAT_ACT`` = 3: warn when low, return at critical, land at emergency).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmgnc.core.errors import UserError

# state of charge → open-circuit voltage of one LiPo cell (V)
_SOC = np.array([0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00])
_CELL_V = np.array([3.27, 3.61, 3.69, 3.73, 3.77, 3.79, 3.82, 3.87, 3.93, 4.00, 4.08, 4.20])

LEVEL_OK, LEVEL_LOW, LEVEL_CRITICAL, LEVEL_EMERGENCY = 0, 1, 2, 3
LEVEL_NAMES = ("ok", "low", "critical", "emergency")


@dataclass(frozen=True)
class BatteryParams:
    """A LiPo pack (SI, except the capacity in Ah as packs are labelled)."""

    cells: int = 4
    capacity_ah: float = 4.0
    internal_resistance_ohm: float = 0.05  # the whole pack
    drive_efficiency: float = 0.65  # electrical to shaft power: motors, ESCs, wiring
    avionics_w: float = 8.0  # flight computer, radios, sensors
    initial_soc: float = 1.0
    low_thr: float = 0.15  # PX4 BAT_LOW_THR
    critical_thr: float = 0.07  # PX4 BAT_CRIT_THR
    emergency_thr: float = 0.05  # PX4 BAT_EMERGEN_THR

    def __post_init__(self):
        if isinstance(self.cells, bool) or not isinstance(self.cells, (int, np.integer)) or not 1 <= self.cells <= 14:
            raise UserError(f"battery.cells: must be an integer from 1 to 14, got {self.cells!r}")
        for name in ("capacity_ah", "internal_resistance_ohm"):
            x = getattr(self, name)
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x > 0):
                raise UserError(f"battery.{name}: must be a finite number > 0, got {x!r}")
        if not (isinstance(self.avionics_w, (int, float)) and math.isfinite(self.avionics_w) and self.avionics_w >= 0):
            raise UserError(f"battery.avionics_w: must be a finite number >= 0, got {self.avionics_w!r}")
        for name in ("drive_efficiency", "initial_soc"):
            x = getattr(self, name)
            if not (isinstance(x, (int, float)) and 0 < x <= 1):
                raise UserError(f"battery.{name}: must be in (0, 1], got {x!r}")
        if not 0 <= self.emergency_thr <= self.critical_thr <= self.low_thr < 1:
            raise UserError("battery: need 0 <= emergency_thr <= critical_thr <= low_thr < 1, got "
                            f"{self.emergency_thr}, {self.critical_thr}, {self.low_thr}")

    @property
    def energy_wh(self) -> float:
        """Energy from full to empty at no load (the integral of E over the charge), in Wh."""
        soc = np.linspace(0.0, 1.0, 201)
        return float(np.trapezoid(open_circuit_voltage(soc, self.cells), soc) * self.capacity_ah)


PRESET_BATTERIES = {
    "aero": BatteryParams(cells=4, capacity_ah=4.0, internal_resistance_ohm=0.05),
    "hummingbird": BatteryParams(cells=3, capacity_ah=2.1, internal_resistance_ohm=0.06, avionics_w=5.0),
    "hexarotor": BatteryParams(cells=6, capacity_ah=5.0, internal_resistance_ohm=0.06, avionics_w=10.0),
}


def open_circuit_voltage(soc, cells: int):
    """The pack's open-circuit voltage (V) at state of charge ``soc`` (0..1, array or scalar)."""
    return cells * np.interp(np.clip(soc, 0.0, 1.0), _SOC, _CELL_V)


def shaft_power(rotor_speeds, torque_coeff: float):
    """Σ c_q Ω³ over the last axis of ``rotor_speeds`` (rad/s): the rotors' shaft power (W)."""
    w = np.abs(np.asarray(rotor_speeds, dtype=float))
    return torque_coeff * np.sum(w * w * w, axis=-1)


class Battery:
    """The packs of ``n`` drones, stepped together (arrays of shape (n,))."""

    def __init__(self, params: list[BatteryParams]):
        self.params = list(params)
        self.cells = np.array([p.cells for p in params], dtype=float)
        self.capacity_c = np.array([3600.0 * p.capacity_ah for p in params])
        self.r = np.array([p.internal_resistance_ohm for p in params])
        self.eta = np.array([p.drive_efficiency for p in params])
        self.avionics = np.array([p.avionics_w for p in params])
        self.thresholds = np.array([[p.low_thr, p.critical_thr, p.emergency_thr] for p in params])
        self.soc = np.array([p.initial_soc for p in params])
        n = len(params)
        self.voltage = open_circuit_voltage(self.soc, self.cells)
        self.current = np.zeros(n)
        self.power = np.zeros(n)
        self.consumed_ah = np.zeros(n)
        self.energy_j = np.zeros(n)

    def step(self, dt: float, shaft_w, powered) -> np.ndarray:
        """Draw ``shaft_w`` (W, per drone) for ``dt`` s; a drone not ``powered`` (disarmed) draws only its
        avionics. Returns the warning level of each drone (``LEVEL_*``)."""
        p = np.where(powered, np.asarray(shaft_w, dtype=float) / self.eta, 0.0) + self.avionics
        e = open_circuit_voltage(self.soc, self.cells)
        disc = np.maximum(e * e - 4.0 * self.r * p, 0.0)
        i = (e - np.sqrt(disc)) / (2.0 * self.r)
        self.current = i
        self.voltage = e - self.r * i
        self.power = self.voltage * i
        self.soc = np.maximum(self.soc - i * dt / self.capacity_c, 0.0)
        self.consumed_ah += i * dt / 3600.0
        self.energy_j += self.power * dt
        return self.level()

    def level(self) -> np.ndarray:
        """0 ok, 1 low, 2 critical, 3 emergency, by the state of charge against each pack's thresholds."""
        return np.sum(self.soc[:, None] <= self.thresholds, axis=1)


def hover_endurance_s(quad, battery: BatteryParams, reserve: float | None = None) -> float:
    """How long ``quad`` (a ``QuadrotorParams``) hovers on ``battery`` from its initial charge down to
    ``reserve`` (default: the critical threshold, where PX4 returns), stepping the pack model at 1 s."""
    reserve = battery.critical_thr if reserve is None else reserve
    n = quad.n_rotors
    omega_h = math.sqrt(quad.mass * quad.gravity / (n * quad.thrust_coeff))
    shaft = shaft_power(np.full(n, omega_h), quad.torque_coeff)
    pack = Battery([battery])
    t = 0.0
    while pack.soc[0] > reserve and t < 86_400.0:
        pack.step(1.0, [shaft], [True])
        t += 1.0
    return t

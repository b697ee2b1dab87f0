"""Ground-robot backstepping tracking controller (MATH_SPEC §4.3), with every singularity rule of §4.3.

This law is derived in swarmgnc's MATH_SPEC [D]: it has the structure of the paper's Eq. (11)–(12) (a
virtual control on sin ε3, then a division by a cosine-type term) but it is not the paper's printed law,
which is singular at v_d = 0 and at |ε3| = π/2 (MATH_SPEC §4.2).

With the errors ε1, ε2, ε3 of §4.1 (see ``ugv_kanayama`` for the shared interface):
    sgn = +1 if v_d ≥ 0 else −1
    ρ(ε2) = a k ε2 / sqrt(1 + k² ε2²),  ρ'(ε2) = a k (1 + k² ε2²)^(−3/2)      (0 < a < 1)
    z   = sin ε3 + sgn ρ(ε2)                 (sin ε3 minus its virtual value −sgn ρ)
    v_c = v_d cos ε3 + K_x ε1
    D   = cos ε3 + sgn ρ' ε1
    ω_c = [cos ε3 ω_d + sgn ρ' v_d sin ε3 + k_z z + v_d ε2] / D
    V = ½ε1² + ½ε2² + ½z²,   V̇ = −K_x ε1² − |v_d| ε2 ρ(ε2) − k_z z² ≤ 0.

Singularity rules, in order of precedence:
3. at the first call, a heading error above 90° starts a turn in place (v_c = 0,
   ω_c = ω_d + K_ψ0 ŝin ε3) that lasts until |ε3| < ``turn_exit_deg``;
2. |v_d| < v_min: posture mode, v_c = K_x ε1, ω_c = ω_d + K_ψ0 ŝin ε3;
1. D < D_min: the Kanayama law (§4.4) until D > D_min + hysteresis;
4. the output is scaled by one factor (curvature kept) to |v_c| ≤ v_max, |ω_c| ≤ ω_max.
Here ŝin ε3 is sin ε3 for |ε3| ≤ 90° and ±1 beyond, so a robot facing backwards still turns at the full
rate K_ψ0 instead of stalling at the unstable equilibrium ε3 = π of sin.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from swarmgnc.control.ugv_kanayama import (
    MODE_BS,
    MODE_KANAYAMA,
    MODE_POSTURE,
    MODE_TURN_IN_PLACE,
    OUT,
    REF,
    check_positive_fields,
    kanayama_law,
    saturate_output,
    tracking_error_tuple,
)
from swarmgnc.core.errors import UserError
from swarmgnc.control.ugv_part import controller_part, new_part, ugv_control
from swarmgnc.core.jit import njit
from swarmgnc.core.parts import implements
from swarmgnc.core.layout import Layout, pack

NAME = "bs"

# packed gains
GAINS = Layout(
    "ugv_backstepping_gains",
    k_x=1,
    a=1,
    k=1,
    k_z=1,
    d_min=1,
    d_hysteresis=1,
    v_min_mps=1,
    k_psi0=1,
    turn_in_place=1,
    turn_exit=1,
    k_y=1,
    k_theta=1,
    v_max_mps=1,
    omega_max_radps=1,
)

BsController = controller_part("BsController", __name__)

# controller memory; events: how many times the D < D_min fallback was entered
MEMORY = Layout("ugv_backstepping_memory", started=1, turning=1, fallback=1, events=1)


@dataclass
class BacksteppingUGVParams:
    """Gains and singularity thresholds (MATH_SPEC §4.3 defaults; the fallback uses §4.4's K_y, K_θ)."""

    k_x: float = 2.0  # K_x (1/s)
    a: float = 0.9  # bound of the virtual sin ε3, 0 < a < 1
    k: float = 2.0  # shape of ρ (1/m)
    k_z: float = 4.0  # (1/s)
    d_min: float = 0.3  # switch to Kanayama below this D
    d_hysteresis: float = 0.1  # return to BS above d_min + d_hysteresis
    v_min_mps: float = 0.05  # posture mode below this |v_d|
    k_psi0: float = 2.0  # posture-mode heading gain (1/s)
    turn_in_place: bool = True  # rule 3 (disable for car-like robots, which cannot turn in place)
    turn_exit_deg: float = 30.0  # the turn in place ends below this heading error
    k_y: float = 4.0  # Kanayama fallback (1/m²)
    k_theta: float = 4.0  # Kanayama fallback (1/m)
    v_max_mps: float = 5.0
    omega_max_radps: float = 10.0

    def __post_init__(self):
        check_positive_fields("controller.bs", self, ("k_x", "k", "k_z", "d_min", "v_min_mps", "k_psi0",
                                               "turn_exit_deg", "k_y", "k_theta", "v_max_mps", "omega_max_radps"))
        if not 0.0 < self.a < 1.0:
            raise UserError(f"controller.bs.a: must be in (0, 1), got {self.a}")
        if not self.d_min < 1.0:
            raise UserError(f"controller.bs.d_min: must be below 1 (D = 1 with zero error), got {self.d_min}")
        if not self.d_hysteresis >= 0.0:
            raise UserError(f"controller.bs.d_hysteresis: must be zero or positive, got {self.d_hysteresis}")
        if not self.turn_exit_deg < 90.0:
            raise UserError(f"controller.bs.turn_exit_deg: must be below 90, got {self.turn_exit_deg}")

    def to_array(self) -> np.ndarray:
        return pack(GAINS, self, turn_exit=math.radians(self.turn_exit_deg))

    def part(self):
        return new_part(BsController, self, MEMORY)

    def as_dict(self) -> dict:
        return asdict(self)


@njit
def _sin_full(e3):
    """sin ε3 up to 90°, ±1 beyond (keeps the posture turn at full rate when facing backwards)."""
    if e3 > 0.5 * math.pi:
        return 1.0
    if e3 < -0.5 * math.pi:
        return -1.0
    return math.sin(e3)


@njit
def bs_lyapunov(e1, e2, e3, v_d, a, k):
    """V = ½ε1² + ½ε2² + ½z² of the BS law."""
    sgn = 1.0 if v_d >= 0.0 else -1.0
    rho = a * k * e2 / math.sqrt(1.0 + k * k * e2 * e2)
    z = math.sin(e3) + sgn * rho
    return 0.5 * (e1 * e1 + e2 * e2 + z * z)


@njit
def backstepping_control(meas, ref, gains, mem, dt, out):
    """Backstepping law with its singularity rules (interface: see ``ugv_kanayama``)."""
    e1, e2, e3 = tracking_error_tuple(meas, ref)
    v_d = ref[REF.v]
    w_d = ref[REF.w]
    k_x = gains[GAINS.k_x]
    a = gains[GAINS.a]
    k = gains[GAINS.k]
    sgn = 1.0 if v_d >= 0.0 else -1.0
    q = 1.0 + k * k * e2 * e2
    rho = a * k * e2 / math.sqrt(q)
    drho = a * k / (q * math.sqrt(q))
    cos3 = math.cos(e3)
    sin3 = math.sin(e3)
    z = sin3 + sgn * rho
    D = cos3 + sgn * drho * e1

    # rule 1 bookkeeping every call, so the hysteresis state is right whichever mode runs
    if mem[MEMORY.fallback] == 0.0 and D < gains[GAINS.d_min]:
        mem[MEMORY.fallback] = 1.0
        mem[MEMORY.events] += 1.0
    elif mem[MEMORY.fallback] != 0.0 and D > gains[GAINS.d_min] + gains[GAINS.d_hysteresis]:
        mem[MEMORY.fallback] = 0.0

    # rule 3: a large initial heading error starts a turn in place
    if mem[MEMORY.started] == 0.0:
        mem[MEMORY.started] = 1.0
        if gains[GAINS.turn_in_place] != 0.0 and abs(e3) > 0.5 * math.pi:
            mem[MEMORY.turning] = 1.0
    if mem[MEMORY.turning] != 0.0 and abs(e3) < gains[GAINS.turn_exit]:
        mem[MEMORY.turning] = 0.0

    if mem[MEMORY.turning] != 0.0:
        out[OUT.v] = 0.0
        out[OUT.w] = w_d + gains[GAINS.k_psi0] * _sin_full(e3)
        out[OUT.mode] = MODE_TURN_IN_PLACE
        out[OUT.lyap] = np.nan
    elif abs(v_d) < gains[GAINS.v_min_mps]:
        # rule 2: lateral error is not controllable without forward motion
        out[OUT.v] = k_x * e1
        out[OUT.w] = w_d + gains[GAINS.k_psi0] * _sin_full(e3)
        out[OUT.mode] = MODE_POSTURE
        out[OUT.lyap] = np.nan
    elif mem[MEMORY.fallback] != 0.0:
        kanayama_law(e1, e2, e3, v_d, w_d, k_x, gains[GAINS.k_y], gains[GAINS.k_theta], out)
        out[OUT.mode] = MODE_KANAYAMA
    else:
        out[OUT.v] = v_d * cos3 + k_x * e1
        out[OUT.w] = (cos3 * w_d + sgn * drho * v_d * sin3 + gains[GAINS.k_z] * z + v_d * e2) / D
        out[OUT.mode] = MODE_BS
        out[OUT.lyap] = 0.5 * (e1 * e1 + e2 * e2 + z * z)
    saturate_output(out, gains[GAINS.v_max_mps], gains[GAINS.omega_max_radps])


@implements(ugv_control, BsController)
def _bs_control(ctrl, meas, ref, dt):
    backstepping_control(meas, ref, ctrl.gains, ctrl.mem, dt, ctrl.out)

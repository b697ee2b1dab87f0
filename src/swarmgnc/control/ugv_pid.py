"""Ground-robot PID baseline: speed PI on the along-track error, heading PID with a Stanley-like
cross-track correction (MATH_SPEC §5.2; derived in swarmgnc's MATH_SPEC [D]).

With the errors ε1, ε2, ε3 of §4.1 (interface: see ``ugv_kanayama``):
    speed:   v_c = v_d + K_pv ε1 + I_v,            I_v += K_iv ε1 Δt
    heading: e_ψ = wrap(ε3 + atan(K_ct ε2))
             ω_c = ω_d + K_pψ e_ψ + I_ψ − K_dψ (ω_meas − ω_d)   (D on the measured yaw rate)
             I_ψ += K_iψ e_ψ Δt
Both integrators are clamped to ±I_lim and frozen while their output is saturated and the error would
push it further (conditional integration). The output is then scaled by one factor (curvature kept) to
|v_c| ≤ v_max, |ω_c| ≤ ω_max.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from swarmgnc.control.ugv_kanayama import (
    MEAS,
    MODE_PID,
    OUT,
    REF,
    check_positive_fields,
    saturate_output,
    tracking_error_tuple,
)
from swarmgnc.core.errors import UserError
from swarmgnc.control.ugv_part import controller_part, new_part, ugv_control
from swarmgnc.core.jit import njit
from swarmgnc.core.parts import implements
from swarmgnc.core.layout import Layout, pack
from swarmgnc.core.rotations import wrap_angle

NAME = "pid"

GAINS = Layout(
    "ugv_pid_gains",
    k_pv=1,
    k_iv=1,
    k_ppsi=1,
    k_ipsi=1,
    k_dpsi=1,
    k_ct=1,
    i_lim=1,
    v_max_mps=1,
    omega_max_radps=1,
)

PidController = controller_part("PidController", __name__)

# controller memory: the speed integrator (m/s), the heading integrator (rad/s)
MEMORY = Layout("ugv_pid_memory", i_v=1, i_psi=1)


@dataclass
class PIDUGVParams:
    """Gains of the ground-robot PID (MATH_SPEC §5.2 defaults)."""

    k_pv: float = 1.5  # 1/s
    k_iv: float = 0.3  # 1/s²
    k_ppsi: float = 4.0  # 1/s
    k_ipsi: float = 0.2  # 1/s²
    k_dpsi: float = 0.1  # dimensionless
    k_ct: float = 1.5  # rad/m
    i_lim: float = 1.0  # integrator clamp (m/s for I_v, rad/s for I_ψ)
    v_max_mps: float = 5.0
    omega_max_radps: float = 10.0

    def __post_init__(self):
        check_positive_fields("controller.pid", self, ("k_ppsi", "k_ct", "v_max_mps", "omega_max_radps"))
        for key in ("k_pv", "k_iv", "k_ipsi", "k_dpsi", "i_lim"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and value >= 0 and math.isfinite(value)):
                raise UserError(f"controller.pid.{key}: must be zero or positive, got {value}")

    def to_array(self) -> np.ndarray:
        return pack(GAINS, self)

    def part(self):
        return new_part(PidController, self, MEMORY)

    def as_dict(self) -> dict:
        return asdict(self)


@njit
def _integrate(integ, rate, dt, raw_output, limit, clamp):
    """Conditional integration: skip when the output is beyond its limit and the error pushes outward."""
    if abs(raw_output) > limit and rate * raw_output > 0.0:
        return integ
    integ += rate * dt
    return min(clamp, max(-clamp, integ))


@njit
def pid_control(meas, ref, gains, mem, dt, out):
    """Heading-plus-speed PID (interface: see ``ugv_kanayama``)."""
    e1, e2, e3 = tracking_error_tuple(meas, ref)
    v_d = ref[REF.v]
    w_d = ref[REF.w]
    e_psi = wrap_angle(e3 + math.atan(gains[GAINS.k_ct] * e2))
    v_raw = v_d + gains[GAINS.k_pv] * e1 + mem[MEMORY.i_v]
    w_raw = w_d + gains[GAINS.k_ppsi] * e_psi + mem[MEMORY.i_psi] - gains[GAINS.k_dpsi] * (meas[MEAS.w] - w_d)
    out[OUT.v] = v_raw
    out[OUT.w] = w_raw
    out[OUT.mode] = MODE_PID
    out[OUT.lyap] = np.nan
    saturate_output(out, gains[GAINS.v_max_mps], gains[GAINS.omega_max_radps])
    lim = gains[GAINS.i_lim]
    mem[MEMORY.i_v] = _integrate(mem[MEMORY.i_v], gains[GAINS.k_iv] * e1, dt, v_raw, gains[GAINS.v_max_mps], lim)
    mem[MEMORY.i_psi] = _integrate(mem[MEMORY.i_psi], gains[GAINS.k_ipsi] * e_psi, dt, w_raw, gains[GAINS.omega_max_radps], lim)


@implements(ugv_control, PidController)
def _pid_control(ctrl, meas, ref, dt):
    pid_control(meas, ref, ctrl.gains, ctrl.mem, dt, ctrl.out)

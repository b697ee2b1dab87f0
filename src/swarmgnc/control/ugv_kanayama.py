"""Kanayama tracking controller for ground robots (MATH_SPEC §4.4), and the tracking errors of §4.1
shared by every ground-robot controller.

Common interface of the ground-robot controllers (``ugv_backstepping``, ``ugv_kanayama``, ``ugv_pid``):
- measurement ``meas`` (MEAS.size,): ``[x, y, ψ, ω]`` — NED position (m), heading (rad, from North toward
  East) and measured yaw rate (rad/s, about +z down);
- reference ``ref`` (REF.size,): ``[x_d, y_d, ψ_d, v_d, ω_d]`` (m, m, rad, m/s, rad/s), which must satisfy
  the unicycle kinematics;
- ``gains`` from the controller's ``*Params.to_array()``, ``mem`` the controller's own memory (its ``MEMORY`` layout)
  (integrators, mode flags; zeros at start), ``dt`` the controller period (s);
- output ``out`` (OUT.size,): ``[v_c, ω_c, mode, V]`` — commanded speed (m/s) and yaw rate (rad/s), the
  active mode (``MODE_*``) and the Lyapunov value of the active law (NaN where none applies).

Errors (robot frame):
    ε1 = (x_d − x) cos ψ + (y_d − y) sin ψ   (along track),  ε2 = −(x_d − x) sin ψ + (y_d − y) cos ψ
    (cross track, positive when the reference is to the robot's right),  ε3 = wrap(ψ_d − ψ).
Kanayama (1990):
    v_c = v_d cos ε3 + K_x ε1,   ω_c = ω_d + v_d K_y ε2 + |v_d| K_θ sin ε3,
    V = ½(ε1² + ε2²) + (1 − cos ε3)/K_y,  V̇ = −K_x ε1² − (|v_d| K_θ / K_y) sin² ε3 ≤ 0.
Outputs are saturated by one common factor (curvature kept) to |v_c| ≤ v_max, |ω_c| ≤ ω_max.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.control.ugv_part import controller_part, new_part, ugv_control
from swarmgnc.core.jit import njit
from swarmgnc.core.parts import implements
from swarmgnc.core.layout import Layout, pack
from swarmgnc.core.rotations import wrap_angle

NAME = "kanayama"

# measurement layout
MEAS = Layout(
    "ugv_kanayama_meas",
    x=1,
    y=1,
    psi=1,
    w=1,
)

# reference layout (guidance.ground_reference writes the same columns)
REF = Layout(
    "ugv_kanayama_ref",
    x=1,
    y=1,
    psi=1,
    v=1,
    w=1,
)

# output layout
OUT = Layout(
    "ugv_kanayama_out",
    v=1,
    w=1,
    mode=1,
    lyap=1,
)


# modes reported in out[OUT.mode]
MODE_BS = 0
MODE_KANAYAMA = 1
MODE_POSTURE = 2
MODE_TURN_IN_PLACE = 3
MODE_PID = 4
MODE_NAMES = {MODE_BS: "bs", MODE_KANAYAMA: "kanayama", MODE_POSTURE: "posture",
              MODE_TURN_IN_PLACE: "turn_in_place", MODE_PID: "pid"}

KanayamaController = controller_part("KanayamaController", __name__)

# packed gains
GAINS = Layout(
    "ugv_kanayama_gains",
    k_x=1,
    k_y=1,
    k_theta=1,
    v_max_mps=1,
    omega_max_radps=1,
)


def check_positive_fields(prefix: str, obj, names) -> None:
    for key in names:
        value = getattr(obj, key)
        if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
            raise UserError(f"{prefix}.{key}: must be a positive number, got {value}")


@dataclass
class KanayamaParams:
    """Gains of the Kanayama law (MATH_SPEC §4.4 defaults; K_y = K_θ²/4 is critically damped)."""

    k_x: float = 2.0  # 1/s
    k_y: float = 4.0  # 1/m²
    k_theta: float = 4.0  # 1/m
    v_max_mps: float = 5.0
    omega_max_radps: float = 10.0

    def __post_init__(self):
        check_positive_fields("controller.kanayama", self, ("k_x", "k_y", "k_theta", "v_max_mps", "omega_max_radps"))

    def to_array(self) -> np.ndarray:
        return pack(GAINS, self)

    def part(self):
        return new_part(KanayamaController, self)

    def as_dict(self) -> dict:
        return asdict(self)


@njit
def tracking_error_tuple(meas, ref):
    """(ε1, ε2, ε3) of MATH_SPEC §4.1 (a tuple: the controllers run without temporary arrays)."""
    dx = ref[REF.x] - meas[MEAS.x]
    dy = ref[REF.y] - meas[MEAS.y]
    c = math.cos(meas[MEAS.psi])
    s = math.sin(meas[MEAS.psi])
    return dx * c + dy * s, -dx * s + dy * c, wrap_angle(ref[REF.psi] - meas[MEAS.psi])


@njit
def tracking_errors(meas, ref, out):
    """ε1, ε2, ε3 of MATH_SPEC §4.1 into out[0:3]."""
    e1, e2, e3 = tracking_error_tuple(meas, ref)
    out[0] = e1
    out[1] = e2
    out[2] = e3


@njit
def saturate_output(out, v_max, w_max):
    """Scale out[0:2] = (v_c, ω_c) by one factor so |v_c| ≤ v_max and |ω_c| ≤ ω_max; returns the factor."""
    scale = 1.0
    if abs(out[OUT.v]) > v_max:
        scale = v_max / abs(out[OUT.v])
    if abs(out[OUT.w]) * scale > w_max:
        scale = w_max / abs(out[OUT.w])
    out[OUT.v] *= scale
    out[OUT.w] *= scale
    return scale


@njit
def kanayama_law(e1, e2, e3, v_d, w_d, k_x, k_y, k_theta, out):
    """The unsaturated Kanayama law; writes v_c, ω_c, V into out."""
    out[OUT.v] = v_d * math.cos(e3) + k_x * e1
    out[OUT.w] = w_d + v_d * k_y * e2 + abs(v_d) * k_theta * math.sin(e3)
    out[OUT.lyap] = 0.5 * (e1 * e1 + e2 * e2) + (1.0 - math.cos(e3)) / k_y


@njit
def kanayama_control(meas, ref, gains, mem, dt, out):
    """Kanayama tracking law (see the module docstring for the interface). ``mem`` is unused."""
    e1, e2, e3 = tracking_error_tuple(meas, ref)
    kanayama_law(e1, e2, e3, ref[REF.v], ref[REF.w], gains[GAINS.k_x], gains[GAINS.k_y], gains[GAINS.k_theta], out)
    out[OUT.mode] = MODE_KANAYAMA
    saturate_output(out, gains[GAINS.v_max_mps], gains[GAINS.omega_max_radps])


@implements(ugv_control, KanayamaController)
def _kanayama_control(ctrl, meas, ref, dt):
    kanayama_control(meas, ref, ctrl.gains, ctrl.mem, dt, ctrl.out)

"""The ground robot's onboard GNC as an API (issue 11, item 5): navigation fed by sensor samples, then the
controller — the same compiled step the simulator runs between sampling its sensors and stepping its plant
(``sim.ground_loop``), usable outside it with plain numpy arrays::

    onboard = GroundOnboard("indoor_diffdrive", "bs", "mocap", physics_hz=1000, control_hz=100)
    command, estimate = onboard.step(t, {"mocap": sample}, reference)

``step`` is called once per instant of the robot's fast clock (``physics_hz``: the simulator's physics rate);
every ``physics_hz / control_hz``-th call, the first included, is a controller tick. The samples of each state
source, their units and frames are documented in ``onboard.ground_sources``; ``reference`` is
``[x_d, y_d, ψ_d, v_d, ω_d]`` (NED m, rad, m/s, rad/s), needed on ticks. ``command`` is the controller's output
``[v_c, ω_c, mode, V]`` (m/s, rad/s about +z down; the plant turns it into wheel speeds within its limits),
held between ticks; ``estimate`` is the source's ``POSE`` (x, y, ψ, ω, v, degraded, valid).
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc import robot_kinds
from swarmgnc.control.ugv_kanayama import OUT, REF
from swarmgnc.control.ugv_part import ugv_control
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.parts import inline_glue
from swarmgnc.onboard.ground_sources import SAMPLES, make_source, source_update


@inline_glue  # inlined into the simulator's loop (and into ground_onboard_tick) as the part code it calls is
def ground_onboard_step(source, controller, t, tick, samples, refs, j, dt_ctrl):
    """One instant of the onboard GNC: the source's navigation takes the samples; on a controller tick the
    controller runs on its pose against the reference ``refs[j]`` (read on ticks only; dt_ctrl: the controller
    period, s) and writes ``controller.out`` — or, with no usable pose yet, the robot stands still (mode −1)."""
    have = source_update(source, t, tick, samples)
    if tick:
        out = controller.out
        if have:
            ugv_control(controller, source.pose, refs[j], dt_ctrl)
        else:
            out[OUT.v] = 0.0
            out[OUT.w] = 0.0
            out[OUT.mode] = -1.0
            out[OUT.lyap] = np.nan


@njit
def ground_onboard_tick(source, controller, t, tick, samples, refs, j, dt_ctrl):
    """``ground_onboard_step`` called from Python (``GroundOnboard.step``)."""
    ground_onboard_step(source, controller, t, tick, samples, refs, j, dt_ctrl)


def controller_classes() -> dict:
    """Ground controller name -> its parameters class (the registry's ground kind)."""
    return {name: c.gains_class() for name, c in robot_kinds.kind("ground").controllers.items()}


def make_controller_params(name: str, robot, **overrides):
    """Default gains of controller ``name`` (bs, kanayama, pid) with the robot's v_max and ω_max."""
    classes = controller_classes()
    if name not in classes:
        raise UserError(f"controller: unknown controller {name!r}; known: {sorted(classes)}")
    fields = {"v_max_mps": robot.v_max_mps, "omega_max_radps": robot.omega_max_radps}
    if name == "bs" and robot.kind == "car":
        fields["turn_in_place"] = False  # a car cannot turn in place
    fields.update(overrides)
    return classes[name](**fields)


def controller_name(params) -> str:
    for name, cls in controller_classes().items():
        if isinstance(params, cls):
            return name
    raise UserError(f"controller: expected one of {sorted(controller_classes())} or its params, "
                    f"got {type(params).__name__}")


def rate_divisor(base_hz: float, rate: float, name: str) -> int:
    """base_hz / rate as an int ≥ 1, or a one-line error."""
    if not (rate > 0 and math.isfinite(rate)):
        raise UserError(f"{name}: must be a positive number of Hz, got {rate}")
    div = base_hz / rate
    if abs(div - round(div)) > 1e-9 or round(div) < 1:
        raise UserError(f"{name}: {rate} Hz must divide the physics rate {base_hz} Hz")
    return int(round(div))


class GroundOnboard:
    """The onboard GNC of one ground robot (see the module docstring).

    ``robot``: a ``GroundRobotParams`` or a preset name; ``controller``: a name or a params object;
    ``state_source``: ``truth``, ``mocap`` or ``estimated`` (``navigation``: a
    ``navigation.estimated_source.GroundEstimatorConfig``, default the robot's wheels and typical sensors);
    ``pose0``: where the robot was placed (x, y NED m, ψ rad: the estimated source's prior);
    ``hold_until_nav_ready``: the estimated source stands still until its navigation is ready; ``name``: the
    robot's name."""

    def __init__(self, robot, controller="bs", state_source: str = "mocap", *, physics_hz: float = 1000.0,
                 control_hz: float = 100.0, navigation=None, pose0=(0.0, 0.0, 0.0),
                 hold_until_nav_ready: bool = False, name: str = "ugv0"):
        if isinstance(robot, str):
            from swarmgnc.vehicles.ground_robot import preset

            robot = preset(robot)
        self.robot = robot
        self.name = name
        self.ctrl_div = rate_divisor(physics_hz, control_hz, "control_hz")
        self.dt_ctrl = (1.0 / physics_hz) * self.ctrl_div  # as the simulator forms it
        params = make_controller_params(controller, robot) if isinstance(controller, str) else controller
        self.controller_name = controller_name(params)
        self.controller = params.part()
        self.state_source = state_source
        pose0 = tuple(float(v) for v in pose0)
        self.source, self.estimator = make_source(state_source, robot, physics_hz, navigation, pose0,
                                                  hold_until_nav_ready)
        self.sample_names = tuple(n for n, _ in SAMPLES[state_source])
        self._sizes = tuple(m for _, m in SAMPLES[state_source])
        self._ref = np.zeros((1, REF.size))  # the reference of the last tick
        self.k = 0

    @property
    def next_is_tick(self) -> bool:
        """Whether the next ``step`` runs the controller."""
        return self.k % self.ctrl_div == 0

    @property
    def navigation_output(self) -> np.ndarray | None:
        """The estimated source's full estimate (``navigation.quad_nav.EST`` layout), else None."""
        return getattr(self.source, "out", None)

    def _samples(self, samples) -> tuple:
        if isinstance(samples, dict):
            missing = [n for n in self.sample_names if n not in samples]
            if missing:
                raise UserError(f"samples: the {self.state_source} source needs {list(self.sample_names)}, "
                                f"missing {missing}")
            samples = [samples[n] for n in self.sample_names]
        elif isinstance(samples, np.ndarray) and samples.ndim == 1 and len(self._sizes) == 1:
            samples = [samples]
        if len(samples) != len(self._sizes):
            raise UserError(f"samples: expected {len(self._sizes)} arrays {list(self.sample_names)}, got {len(samples)}")
        out = []
        for name, size, a in zip(self.sample_names, self._sizes, samples):
            a = np.ascontiguousarray(a, dtype=float)
            if a.shape != (size,):
                raise UserError(f"samples.{name}: expected {size} values, got shape {a.shape}")
            out.append(a)
        return tuple(out)

    def step(self, t: float, samples, reference=None):
        """Feed the samples of instant ``t`` (s); returns (command, estimate) as copies."""
        tick = self.next_is_tick
        if tick:
            if reference is None:
                raise UserError("reference: needed on a controller tick (x_d, y_d, psi_d, v_d, omega_d)")
            ref = np.ascontiguousarray(reference, dtype=float)
            if ref.shape != (REF.size,) or not np.all(np.isfinite(ref)):
                raise UserError(f"reference: expected {REF.size} finite values, got {np.asarray(reference)!r}")
            self._ref[0] = ref
        ground_onboard_tick(self.source, self.controller, float(t), tick, self._samples(samples), self._ref, 0,
                            self.dt_ctrl)
        self.k += 1
        return self.controller.out.copy(), self.source.pose.copy()

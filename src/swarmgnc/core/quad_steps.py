"""The quadrotor's part functions (``core.parts``): the steps its loop and its onboard GNC call, each part class
bringing its code with ``@implements(step, Cls)``.

- state source (``navigation.truth_source``, ``navigation.mocap_fusion``, ``sim.estimated_state``): what the
  onboard computer makes of its sensor samples;
- sensors (simulator only: ``sim.quad_sensors``, ``sim.estimated_state``): the samples drawn from the plant;
- reference (``control.backstepping.PathReference``, ``guidance.reference_model.TrajectoryReference``);
- controller (``control.backstepping``, ``control.pid``, ``control.geometric``).

Units and frames (DESIGN): SI, world NED, body FRD, Hamilton scalar-first quaternions body→world; a state
``x`` is laid out as the plant's: p (3), v (3), q (4), ω (3).
"""

from __future__ import annotations

from swarmgnc.core.jit import njit
from swarmgnc.core.parts import part_function


@part_function
def controller_step(ctrl, ref, x, t, dt, mass, J, T_min, T_max, landed, sat_flags, wrench, out, R):
    """One control step of the controller part ``ctrl`` on the state ``x`` (13) following the reference part
    ``ref``; writes the wrench [T, τ] (N, N·m, body FRD) and returns the Lyapunov value V (0 where the law has
    none). ``out`` and ``R`` (3, 3) are work arrays."""


@part_function
def reference_begin(ref):
    """Before a control step (a reference model's jet)."""


@part_function
def reference_end(ref, dt):
    """After a control step (a reference model's step)."""


@part_function
def reference_sample(ref, t, dt, p, v):
    """The reference's jet in ``ref.jet`` for a controller that does not fuse the reference into its law (the
    path's timing law advances)."""


@part_function
def source_begin(source):
    """At the start of a loop call (caches rebuilt)."""


@part_function
def source_update(source, t, dt, landed):
    """One physics step of the state source ``source`` on the sensor samples in its arrays (``landed``: the land
    detector's flag)."""


@part_function
def source_holds(source, t):
    """True while the rotor commands are held (navigation aligning)."""


@part_function
def source_measure(source, x):
    """The state the controller flies on into ``x`` (13)."""


@part_function
def source_log(source, p, v, q):
    """The source's estimate as the log records it into p, v, q (raw: before a first mocap sample, its zeros);
    returns the degraded flag."""


@part_function
def source_estimate(source, x, p, v, q, w):
    """What the onboard computer believes into p, v, q, w (the plant's state ``x`` where the source has none
    yet)."""


@part_function
def sensors_sample(sensors, x, spec_force, t, step, control_now):
    """The simulator samples the sensors from the plant's true state ``x`` and specific force into the source's
    sample arrays (the ones the onboard step reads)."""


@njit
def pose_into(a, o_p, o_v, o_q, p, v, q):
    """p, v, q (3, 3, 4) from the array ``a`` at the offsets given (an estimate's or a state's layout)."""
    for i in range(3):
        p[i] = a[o_p + i]
        v[i] = a[o_v + i]
    for i in range(4):
        q[i] = a[o_q + i]


@njit
def estimate_into(a, o_p, o_v, o_q, o_w, p, v, q, w):
    """p, v, q, ω (3, 3, 4, 3) from the array ``a`` at the offsets given."""
    pose_into(a, o_p, o_v, o_q, p, v, q)
    for i in range(3):
        w[i] = a[o_w + i]

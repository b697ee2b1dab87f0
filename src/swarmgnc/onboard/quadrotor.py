"""The quadrotor's onboard GNC: state source, reference, controller and allocator, one compiled step.

``onboard_step`` is what the simulator's loop (``sim.quad_loop.quad_advance``) runs every physics step between
sampling the sensors from the plant and stepping the plant, and what ``QuadOnboard`` runs outside the
simulator on sensor samples given as plain arrays: the same compiled parts (core.parts), so that a robot's
process and the simulator fly the same code (tests/test_onboard.py holds them bit-identical).

One step at time t (s), every tick of the physics rate:
1. the state source takes this tick's sensor samples (``source_update``: the mocap filter predicts with the
   accelerometer and fuses a pose that became visible; the estimated source runs the navigation filters);
2. at the control ticks: disarmed, the rotor commands are 0; while navigation aligns, they are held; else the
   controller flies on the source's state: reference → controller → attitude recovery → allocator.

Attitude recovery (SAFETY_SPEC §6): at the control ticks, a tilt past 45° (and 15° past what the reference's
acceleration asks for) or rates past 300°/s hand the rotors to a level-attitude controller until below 15°
and 50°/s. (The simulator's loss-of-control detector, on the true attitude, is the simulator's.)

Units and frames (DESIGN): SI, world NED, body FRD, Hamilton scalar-first quaternions body→world.
See docs/onboard.md for the samples each source takes and a robot's main loop.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from swarmgnc.control import backstepping as bs
from swarmgnc.control.mixer import allocate
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.core.parts import inline_glue
from swarmgnc.core.quad_steps import (
    controller_step, reference_begin, reference_end, source_begin, source_estimate, source_holds, source_measure,
    source_update)
from swarmgnc.vehicles.quad_ground import GROUND  # noqa: F401 (re-exported: the onboard step's status)
from swarmgnc.vehicles.quadrotor import GRAVITY, QP

# the parts of one quadrotor's onboard GNC: ``params`` the vehicle's parameters (QP: the controllers' nominal
# model), ``status`` its GROUND array (armed, landed in; recovery out), ``work`` WORK, ``rot`` (3, 3, 3)
QuadOnboardParts = namedtuple("QuadOnboardParts", "source reference controller allocator params status work rot")

# the work array ("work", held by the robot so that a step allocates nothing): scratch values rewritten before
# they are read, and the simulator's gust-factor cache (checked each call against what it depends on)
WORK = Layout(
    "quad_work",
    J=3,  # the inertia diagonal
    meas=13,  # what the controller sees, laid out as the state: p, v, q, ω
    gust=6,  # Gauss–Markov gust factors (vehicles.wind.gust_coefficients) ...
    gust_key=8,  # ... computed for this gust model, σ (3), τ (3) and dt (NaN = not computed yet)
    ctrl=bs.OUT.size,  # the controllers' out array
)
# the (3, 3, 3) "rot" work array: rotation matrices of the true attitude (simulator) and the controller's
ROT = Layout("quad_rotation_work", spare=1, true=1, ctrl=1)

# attitude recovery
COS_REC_IN = math.cos(math.radians(45.0))
REC_MARGIN = math.radians(15.0)  # ... and this much past the tilt its reference's acceleration asks for
COS_REC_OUT = math.cos(math.radians(15.0))
W2_REC_IN = math.radians(300.0) ** 2
W2_REC_OUT = math.radians(50.0) ** 2
REC_KP = 100.0  # 1/s², level-attitude loop (10 rad/s, critically damped)
REC_KD = 20.0  # 1/s
REC_KD_YAW = 5.0  # 1/s: yaw rate damped only, no yaw angle (yaw weight 0)


def new_work() -> np.ndarray:
    work = np.zeros(WORK.size)
    work[WORK.gust_key:WORK.gust_key + 8] = np.nan
    return work


@njit
def _attitude_recovery(q, w, ref_jet, mass, J, T_min, T_max, status, wrench):
    """SAFETY_SPEC §6: while tilted past 45° or spinning past 300°/s (the controller's own estimate), a
    level-attitude controller replaces the wrench — tilt first, no yaw angle (rate damped), collective
    mg/max(cos θ, 0.5), no position loop — until below 15° and 50°/s. A tilt past 45° starts it only when it is
    also 15° past the tilt the reference asks for (atan of its horizontal acceleration over g − a_z): a drone
    flying a 47° turn its reference demands is not upset."""
    n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    r20 = 2.0 * (qx * qz - qw * qy) / n2
    r21 = 2.0 * (qy * qz + qw * qx) / n2
    r22 = (qw * qw - qx * qx - qy * qy + qz * qz) / n2
    w2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    if status[GROUND.recover] == 0.0:
        if w2 <= W2_REC_IN:
            if r22 >= COS_REC_IN:
                return
            ax, ay, az = ref_jet[2, 0], ref_jet[2, 1], ref_jet[2, 2]
            tilt_ref = math.atan2(math.sqrt(ax * ax + ay * ay), max(GRAVITY - az, 1e-6))
            if math.acos(min(1.0, max(-1.0, r22))) <= tilt_ref + REC_MARGIN:
                return
        status[GROUND.recover] = 1.0
        status[GROUND.recoveries] += 1.0
    elif r22 > COS_REC_OUT and w2 < W2_REC_OUT:
        status[GROUND.recover] = 0.0
        return
    # rotate the body z axis onto the world's down: axis e3 × (Rᵀ e3) in the body frame, angle θ
    s = math.sqrt(r20 * r20 + r21 * r21)
    theta = math.atan2(s, r22)
    if s > 1e-9:
        ex = -r21 / s * theta
        ey = r20 / s * theta
    else:
        ex = theta  # upright (θ = 0) or exactly inverted: roll over
        ey = 0.0
    wrench[1] = J[0] * (REC_KP * ex - REC_KD * w[0])
    wrench[2] = J[1] * (REC_KP * ey - REC_KD * w[1])
    wrench[3] = -J[2] * REC_KD_YAW * w[2]
    wrench[0] = min(T_max, max(T_min, mass * GRAVITY / max(r22, 0.5)))


# onboard_begin and onboard_step are glue, inlined into the simulator's loop (and into quad_onboard_tick) as the
# part code they call is (core.parts.inline_glue); they read the parts one attribute per statement
@inline_glue
def onboard_begin(ob):
    """Before a run of steps: the inertia diagonal into the work array, the source's caches."""
    P = ob.params
    J = ob.work[WORK.J:WORK.J + 3]
    J[0] = P[QP.inertia]
    J[1] = P[QP.inertia + 1]
    J[2] = P[QP.inertia + 2]
    source_begin(ob.source)


@inline_glue
def onboard_step(ob, t, dt, dt_c, control_now):
    """One tick (time ``t``, tick period ``dt``, control period ``dt_c``) of the onboard GNC on the samples in
    its source's arrays; at a control tick the rotor commands go to ``ob.allocator.omega``. Returns (whether
    the controller ran, its Lyapunov value)."""
    status = ob.status
    al = ob.allocator
    source = ob.source
    source_update(source, t, dt, status[GROUND.landed] != 0.0)
    if not control_now:
        return False, 0.0
    if status[GROUND.armed] == 0.0:
        for i in range(4):
            al.wrench[i] = 0.0
        for i in range(al.omega.shape[0]):
            al.omega[i] = 0.0  # disarmed (or crashed): motors off
        return False, 0.0
    if source_holds(source, t):
        return False, 0.0  # navigation aligning: the rotor commands held
    P = ob.params
    work = ob.work
    reference = ob.reference
    controller = ob.controller
    meas = work[WORK.meas:WORK.meas + 13]
    source_measure(source, meas)
    mass = P[QP.mass]
    T_min = P[QP.n_rotors] * P[QP.ct] * P[QP.omega_min] * P[QP.omega_min]
    T_max = P[QP.n_rotors] * P[QP.ct] * P[QP.omega_max] * P[QP.omega_max]
    J = work[WORK.J:WORK.J + 3]
    landed = status[GROUND.landed] != 0.0
    reference_begin(reference)
    lyap = controller_step(controller, reference, meas, t, dt_c, mass, J, T_min, T_max, landed, al.sat,
                           al.wrench, work[WORK.ctrl:WORK.ctrl + bs.OUT.size], ob.rot[ROT.ctrl])
    reference_end(reference, dt_c)
    # attitude recovery: tested inline on the controller's attitude and rates (a call only when needed)
    q = meas[6:10]
    w = meas[10:13]
    qn2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    if (status[GROUND.recover] != 0.0 or w[0] * w[0] + w[1] * w[1] + w[2] * w[2] > W2_REC_IN
            or 2.0 * (q[1] * q[1] + q[2] * q[2]) > (1.0 - COS_REC_IN) * qn2):
        _attitude_recovery(q, w, reference.jet, mass, J, T_min, T_max, status, al.wrench)
    allocate(al.wrench, al.matrix, al.omega, al.sat)
    return True, lyap


@njit
def quad_onboard_tick(ob, t, dt, dt_c, control_now):
    """``onboard_step`` called from Python (``QuadOnboard.step``)."""
    onboard_begin(ob)
    return onboard_step(ob, t, dt, dt_c, control_now)


@njit
def quad_onboard_estimate(source, fallback, out):
    """The source's estimate (p, v, q, ω) into out (13); ``fallback`` (13) where it has none yet."""
    source_estimate(source, fallback, out[0:3], out[3:6], out[6:10], out[10:13])


class QuadOnboard:
    """One quadrotor's onboard GNC outside the simulator, on plain arrays.

    ``QuadOnboard(robot_spec)``: ``robot_spec`` a ``QuadSimConfig`` (``onboard.quad_setup``: the preset,
    controller, state source, path or trajectory mode, rates, gains: what the simulator would fly), set up by
    the ``QuadSetup`` the simulator starts from too (placed where the config places it), with no simulator. ``step(t, samples, reference=None)`` once per
    tick of ``physics_hz`` (t = k / physics_hz) → (rotor speed commands (N,) rad/s, estimate (13,): p (m, NED),
    v (m/s, NED), q (body→NED, Hamilton scalar-first), ω (rad/s, body FRD)). ``samples`` by state source:

    * ``truth``: the state (≥ 13: p, v, q, ω).
    * ``mocap``: a ``MOCAP_SAMPLES`` array, or a dict with ``accel`` (3, specific force m/s², body FRD, every
      tick), ``gyro`` (3, rad/s body FRD; None between samples), ``pose`` ((stamp s, p (3) m NED, q (4)) of a
      pose that became visible at this tick; None if none) and ``prior`` (13: the state flown on until a first
      pose; default: where the config placed it, at rest).
    * ``estimated``: a dict with the sensor records that arrived at this tick, each laid out as its sensor's
      ``OUT`` (``sensors.imu.OUT``, ``magnetometer.OUT``, ``gnss`` ``OUT_*``, ``barometer.OUT``; a missing key:
      no sample), and ``gnss_instant`` (the receiver takes a fix at this IMU sample).

    ``reference`` (trajectory mode): (position, velocity, acceleration) NED, as ``QuadSim.set_reference``.
    ``armed`` / ``landed`` set the arming switch and the land detector's flag.
    """

    def __init__(self, robot_spec, physics_hz: int | None = None):
        from dataclasses import replace

        from swarmgnc.onboard.quad_setup import QuadSetup, QuadSimConfig  # (it builds on this module's parts)

        if not isinstance(robot_spec, QuadSimConfig):
            raise UserError(f"QuadOnboard: robot_spec must be a QuadSimConfig, got {type(robot_spec).__name__}")
        spec = robot_spec if physics_hz is None else replace(robot_spec, physics_hz=int(physics_hz))
        setup = QuadSetup(spec)
        self.config = spec
        self.kind = spec.state_source
        self.dt = setup.dt
        self.ctrl_every = setup.ctrl_every
        self.n_rotors = setup.params.n_rotors
        self.parts = setup.onboard
        self.initial_state = setup.x.copy()  # where the config places it: p, v, q, ω and the rotor speeds
        self._x0 = setup.x[0:13].copy()
        self._x0[3:6] = 0.0
        self._x0[10:13] = 0.0
        self._estimate = np.zeros(13)
        self._trajectory = setup.ref_kind != 0

    @property
    def armed(self) -> bool:
        return bool(self.parts.status[GROUND.armed])

    @property
    def rotor_commands(self) -> np.ndarray:
        return self.parts.allocator.omega.copy()

    def _put_samples(self, samples):
        from swarmgnc.navigation.mocap_fusion import MOCAP_SAMPLES
        from swarmgnc.navigation import estimated_source as es

        src = self.parts.source
        if self.kind == "truth":
            state = np.asarray(samples, dtype=float).reshape(-1)
            if state.shape[0] < 13:
                raise UserError(f"QuadOnboard.step: truth samples need 13 numbers, got {state.shape[0]}")
            src.state[:13] = state[:13]
            return src.state
        if self.kind == "mocap":
            smp = src.samples
            if isinstance(samples, np.ndarray) and samples.shape == (MOCAP_SAMPLES.size,):
                smp[:] = samples
                return smp[MOCAP_SAMPLES.prior:MOCAP_SAMPLES.prior + 13]
            view = MOCAP_SAMPLES.view(smp)
            view["accel"][:] = samples["accel"]
            gyro, pose = samples.get("gyro"), samples.get("pose")
            smp[MOCAP_SAMPLES.gyro_new] = 0.0 if gyro is None else 1.0
            if gyro is not None:
                view["gyro"][:] = gyro
            smp[MOCAP_SAMPLES.pose_new] = 0.0 if pose is None else 1.0
            if pose is not None:
                view["pose"][:] = pose
                smp[MOCAP_SAMPLES.visible] += 1.0
            view["prior"][:] = samples.get("prior", self._x0)
            return view["prior"]
        st = src.st
        for key, lo, hi in (("imu", es.QS.imu_out, es.QS.mag), ("mag", es.QS.mag_out, es.QS.gnss),
                            ("gnss", es.QS.gnss_out, es.QS.baro), ("baro", es.QS.baro_out, es.QS.nav)):
            record = samples.get(key)
            if record is None:
                st[lo] = 0.0  # the record's "new" flag (its first field)
            else:
                st[lo:hi] = record
        src.flags[es.EST_FLAGS.gnss_instant] = 1.0 if samples.get("gnss_instant", False) else 0.0
        return self._x0

    def step(self, t: float, samples, reference=None, armed: bool | None = None, landed: bool | None = None):
        """One tick at time ``t`` (s): the samples in, (rotor commands (N,) rad/s, estimate (13,)) out."""
        ob = self.parts
        if armed is not None:
            ob.status[GROUND.armed] = 1.0 if armed else 0.0
        if landed is not None:
            ob.status[GROUND.landed] = 1.0 if landed else 0.0
        if reference is not None:
            if not self._trajectory:
                raise UserError("QuadOnboard.step: a path-following robot takes no reference")
            position, velocity, acceleration = (np.asarray(r, dtype=float) for r in reference)
            ref = ob.reference
            ref.command[:] = acceleration + 4.0 * (position - ref.model[0]) + 4.0 * (velocity - ref.model[1])
        fallback = self._put_samples(samples)
        tick = int(round(float(t) / self.dt))
        quad_onboard_tick(ob, float(t), self.dt, self.dt * self.ctrl_every, tick % self.ctrl_every == 0)
        quad_onboard_estimate(ob.source, np.ascontiguousarray(fallback, dtype=float), self._estimate)
        return ob.allocator.omega.copy(), self._estimate.copy()

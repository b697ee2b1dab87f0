"""The quadrotor's compiled fast loop (DESIGN "The two loops").

One call of ``quad_advance`` advances one quadrotor by ``n_steps`` physics steps (normally one guidance
period). Each step: the sensors sampled from the plant (``sensors_sample``) → the onboard GNC step
(``onboard.quadrotor.onboard_step``: state source every step; reference → controller → allocator at the
control rate) → wind and RK4 plant and ground → a log row at the log rate. No Python runs per physics step.

The loop takes the robot as one named tuple of parts (``QuadRobot``: the onboard parts, the sensors, the
plant; core.parts): each part kind is its own class, and numba picks its code when it types the loop, so a
run compiles only the parts it flies (a mocap-fed backstepping drone never types the estimated navigation,
the PID or the SE(3) controller). The registries ``CONTROLLERS`` and ``SOURCES`` name the parts a
``QuadSimConfig`` can choose.

State sources (what the onboard controller sees; the onboard step never reads the plant state, only the
samples the sensors part writes):
* ``truth``: the plant state itself (controller-only studies).
* ``mocap``: motion-capture pose (``sensors.mocap``: rate, noise, latency) fused with an accelerometer at the
  physics rate in a small position/velocity complementary filter (``navigation.mocap_fusion``: the
  position-only variant of MATH_SPEC §8.2, triple pole at −ω_c, the latency compensated by back-propagating
  the estimate), attitude from the mocap sample, body rates from a noisy gyro — what an indoor quadrotor
  flying on mocap runs (``sim.quad_sensors``: the gyro is sampled at the control steps only). Until a first
  pose is fused the controller flies on the true state, handed over as a sample (``MOCAP_SAMPLES.prior``).
* ``estimated``: IMU, magnetometer, GNSS and barometer through the attitude and position complementary
  filters (``navigation.quad_nav``, fed by ``sim.estimated_state``'s sensors), every physics step. For
  ``navigation_align_s`` (3 s) the rotor commands are held at their initial (hover) values while navigation
  aligns, as a real vehicle does on the pad, and the path's speed ramp starts after it.

References:
* ``REF_PATH``: path following. The path parameter γ follows the timing law of MATH_SPEC §3.6 (its
  critically damped chain gives γ̇…γ⁗), and p_d(γ(t)) with its time jet goes to the controller. The PID gets
  the same time-synchronised reference (position, velocity and acceleration feed-forward).
* ``REF_TRAJECTORY``: a 4th-order reference model (MATH_SPEC §6.5) driven by an acceleration command held
  over the guidance period — how potential-field guidance drives a robot.

The ground (SAFETY_SPEC §6), per physics step and only when the centre is within an arm's length of it (one
comparison otherwise; a run that never comes near the ground is bit-identical to one without it):
* contact on four feet at the rotor hubs: spring-damper normal force (ω_n = 0.2/dt, ζ = 1) and tanh Coulomb
  friction, applied after the RK4 step as one explicit update of v, ω and p; the accelerometer feels it;
* a crash at first contact faster than 1 m/s down or sideways, tilted past 60°, or after a loss of control
  (tilted past 60° for 0.3 s in the air), and when tipping past 60° on the ground: disarmed, rotors stopped,
  resting where it touched for good, with the time, impact speeds, tilt and cause in ``gnd``;
* the LANDED latch: at rest on the ground with less thrust than weight, the pose is held (level, heading
  kept) until the thrust exceeds the weight; a drone built on the ground starts latched and disarmed;
* a foot more than 5 cm deep is put back (counted in ``gnd[GROUND.clamps]``; it should stay 0).
Disarmed, the rotor commands are 0. At the control steps, a tilt past 45° (and 15° past what the reference's
acceleration asks for) or rates past 300°/s hand the rotors to a level-attitude controller until below 15°
and 50°/s (onboard: ``onboard.quadrotor._attitude_recovery``); meanwhile ``_loss_of_control`` watches the true
tilt.

The Python class ``QuadSim`` holds the configuration, the state buffers and the log, and is what users call.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from swarmgnc.control import backstepping as bs
from swarmgnc.core import rng
from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.core.parts import borrow, entry_point, rows, tree_map
from swarmgnc.core.quad_steps import sensors_sample, source_log
from swarmgnc.core.rotations import quat_to_rot_into, rot_apply_t_into
from swarmgnc.navigation.mocap_fusion import SOURCE, SOURCE_PARAMS  # noqa: F401 (SOURCE_PARAMS: re-exported)
from swarmgnc.onboard.quad_setup import (  # noqa: F401 (the config, registries and kinds: re-exported)
    CONTROLLERS, REF_PATH, REF_TRAJECTORY, SOURCES, SRC_ESTIMATED, SRC_MOCAP, SRC_TRUTH, QuadSetup, QuadSimConfig)
from swarmgnc.onboard.quadrotor import (  # noqa: F401 (the work and ground layouts: re-exported)
    GROUND, ROT, WORK, onboard_begin, onboard_step)
from swarmgnc.sensors.mocap import new_buffer
from swarmgnc.sim import estimated_state as es
from swarmgnc.sim.quad_sensors import MocapSensors, TruthSensors
from swarmgnc.vehicles.quad_ground import (  # noqa: F401 (ON_GROUND_TOL, new_ground_state: re-exported)
    ON_GROUND_TOL, freeze_level, hold_rest_pose, new_ground_state)
from swarmgnc.vehicles.quadrotor import GRAVITY, MAX_ROTORS, QP, quad_rk4_step
from swarmgnc.vehicles.wind import GUST_NONE, WIND, gust_coefficients, gust_state_new, gust_step_cached, wind_at


def _truth_sensors(sim):
    return TruthSensors(sim.x)


def _mocap_sensors(sim):
    return MocapSensors(sim.mocap_par, sim.mocap_buf, sim.stream, sim.src_par, sim.mocap_samples)


def _estimated_sensors(sim):
    return es.EstimatedSensors(sim.est_prm, sim.est_st, sim.est_streams, sim.est_flags, sim.est_out)


# the sensors part of each state source (onboard.quad_setup.SOURCES: the source's own part)
SENSORS = {"truth": _truth_sensors, "mocap": _mocap_sensors, "estimated": _estimated_sensors}

# the simulator's robot: its onboard parts, its sensors, the plant; ``chain`` the path parameter's chain the
# log records (the backstepping state array, bs.STATE.gamma); ``rates`` (2,) int64: physics steps per control
# step and per log row
QuadRobot = namedtuple("QuadRobot", "onboard sensors plant chain rates")
# ``stream``: the random stream of the gusts (and of the mocap sensors)
QuadPlant = namedtuple("QuadPlant", "x params wind gust f_ext scratch wind_now spec_force ground stream")


# log columns
LOG = Layout(
    "quad_loop_log",
    t=1,
    p=3,
    v=3,
    q=4,
    w=3,
    rotor=MAX_ROTORS,  # the N rotors' speeds, then zeros
    pref=3,
    vref=3,
    pest=3,
    vest=3,
    u=4,
    sat=1,
    gamma=1,
    wind=3,
    lyap=1,
    qest=4,  # attitude the controller flew on (4)
    degraded=1,  # 1 while navigation dead-reckons (GNSS dropout)
)

# the work array's gust-factor cache (onboard.quadrotor.WORK)
WK_GUST = WORK.gust
WK_GUST_KEY = WORK.gust_key


@njit
def _cached_gust_coefficients(W, dt, work):
    """The Gauss–Markov factors in work[WK_GUST:+6], recomputed only when the gust parameters in W (which a
    user may change between calls) or dt differ from those they were computed for."""
    key = work[WK_GUST_KEY:WK_GUST_KEY + 8]
    same = key[0] == W[WIND.gust_model] and key[7] == dt
    for i in range(3):
        same = same and key[1 + i] == W[WIND.sigma + i] and key[4 + i] == W[WIND.scale + i]
    if same:
        return
    gust_coefficients(W, dt, work[WK_GUST:WK_GUST + 6])
    key[0] = W[WIND.gust_model]
    key[7] = dt
    for i in range(3):
        key[1 + i] = W[WIND.sigma + i]
        key[4 + i] = W[WIND.scale + i]


CAUSE_NONE = 0
CAUSE_VZ = 1
CAUSE_VH = 2
CAUSE_TILT = 3
CAUSE_LOC = 4
CAUSES = {CAUSE_NONE: "", CAUSE_VZ: "vertical_speed", CAUSE_VH: "horizontal_speed", CAUSE_TILT: "tilt",
          CAUSE_LOC: "loss_of_control"}

# contact and crash constants (SAFETY_SPEC §6)
CRASH_VZ = 1.0  # m/s down at first contact
CRASH_VH = 1.0  # m/s horizontal at first contact
COS_CRASH_TILT = 0.5  # cos 60°
LOC_TIME = 0.3  # s past 60° in the air (PX4 FD_FAIL_R/P with its 0.3 s trigger)
CONTACT_MU = 0.5
CONTACT_V_EPS = 0.05  # m/s, the tanh friction's slip scale
CONTACT_OMEGA_DT = 0.2  # ω_n dt of the normal spring (ζ = 1): stable for the explicit contact update
PEN_MAX = 0.05  # m: a foot deeper than this is put back on the ground (the last resort, counted)
LAND_VZ = 0.25  # m/s, the latch's |v_z| (LNDMC_Z_VEL_MAX)
LAND_VXY = 0.25  # m/s (stricter than the land detector's 1.5: the latch zeroes the velocity)
LAND_W = math.radians(20.0)  # rad/s
COS_LAND_TILT = math.cos(math.radians(10.0))


@njit
def _ground_step(t, dt, x, P, gnd, spec_force):
    """Ground contact after the physics step that ended at ``t``: crash at a hard first contact, the LANDED
    latch, else penalty forces on the four feet (the rotor hubs, body (±d, ±d, 0)): F_n = max(0, kδ + cδ̇),
    k = mω_n²/4, c = 2mω_n/4 (ζ = 1), ω_n = 0.2/dt; tanh Coulomb friction; applied as one explicit update of
    v, ω and p (the levelling torque comes from the feet's lever arms). Only called near the ground."""
    gz = gnd[GROUND.z]
    if gnd[GROUND.crashed] != 0.0:
        hold_rest_pose(x, gnd)
        _rest_force(x, spec_force)
        return
    m = P[QP.mass]
    d = P[QP.arm]
    w2sum = 0.0
    for i in range(13, x.shape[0]):
        w2sum += x[i] * x[i]
    thrust = P[QP.ct] * w2sum
    if gnd[GROUND.landed] != 0.0:
        if thrust <= m * GRAVITY:
            freeze_level(x, gnd, spec_force, False)
            return
        gnd[GROUND.landed] = 0.0  # thrust exceeds weight: the plant takes over (the springs still carry it)
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    r02 = 2.0 * (qx * qz + qw * qy)
    r12 = 2.0 * (qy * qz - qw * qx)
    deepest = -1.0
    for f in range(4):
        sx = 1.0 if f == 0 or f == 3 else -1.0  # the four corners (±d, ±d)
        sy = 1.0 if f == 0 or f == 1 else -1.0
        deepest = max(deepest, x[2] + d * (sx * r20 + sy * r21) - gz)
    if deepest <= 0.0:
        gnd[GROUND.contact] = 0.0
        return
    vz = x[5]
    vh = math.sqrt(x[3] * x[3] + x[4] * x[4])
    if gnd[GROUND.contact] == 0.0:
        # first contact: a crash if too fast, too tilted, or after a loss of control
        cause = CAUSE_NONE
        if gnd[GROUND.loc] != 0.0:
            cause = CAUSE_LOC
        elif vz > CRASH_VZ:
            cause = CAUSE_VZ
        elif vh > CRASH_VH:
            cause = CAUSE_VH
        elif r22 < COS_CRASH_TILT:
            cause = CAUSE_TILT
        if cause != CAUSE_NONE:
            _crash(t, x, gnd, cause, deepest, r22, spec_force)
            return
    elif r22 < COS_CRASH_TILT:
        _crash(t, x, gnd, CAUSE_TILT, deepest, r22, spec_force)  # tipped over on the ground
        return
    gnd[GROUND.contact] = 1.0
    wn = CONTACT_OMEGA_DT / dt
    k = 0.25 * m * wn * wn
    c = 0.5 * m * wn
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    wx, wy, wz = x[10], x[11], x[12]
    for f in range(4):
        sx = 1.0 if f == 0 or f == 3 else -1.0
        sy = 1.0 if f == 0 or f == 1 else -1.0
        bx = sx * d
        by = sy * d
        pen = x[2] + r20 * bx + r21 * by - gz
        if pen <= 0.0:
            continue
        # foot velocity v + R (ω × r), r = (bx, by, 0)
        cx = -wz * by
        cy = wz * bx
        cz = wx * by - wy * bx
        vfx = x[3] + r00 * cx + r01 * cy + r02 * cz
        vfy = x[4] + r10 * cx + r11 * cy + r12 * cz
        vfz = x[5] + r20 * cx + r21 * cy + r22 * cz
        fn = max(0.0, k * pen + c * vfz)
        vt = math.sqrt(vfx * vfx + vfy * vfy)
        if vt > 1e-12:
            ft = CONTACT_MU * fn * math.tanh(vt / CONTACT_V_EPS) / vt
        else:
            ft = 0.0
        gx = -ft * vfx  # world force on the foot (the ground pushes up: −z)
        gy = -ft * vfy
        gzf = -fn
        fx += gx
        fy += gy
        fz += gzf
        # body force Rᵀ F, torque r × F_B
        bfx = r00 * gx + r10 * gy + r20 * gzf
        bfy = r01 * gx + r11 * gy + r21 * gzf
        bfz = r02 * gx + r12 * gy + r22 * gzf
        tx += by * bfz
        ty += -bx * bfz
        tz += bx * bfy - by * bfx
    ax = fx / m
    ay = fy / m
    az = fz / m
    x[3] += ax * dt
    x[4] += ay * dt
    x[5] += az * dt
    x[0] += ax * dt * dt
    x[1] += ay * dt * dt
    x[2] += az * dt * dt
    x[10] += tx / P[QP.inertia] * dt
    x[11] += ty / P[QP.inertia + 1] * dt
    x[12] += tz / P[QP.inertia + 2] * dt
    # the accelerometer also feels the ground
    spec_force[0] += r00 * ax + r10 * ay + r20 * az
    spec_force[1] += r01 * ax + r11 * ay + r21 * az
    spec_force[2] += r02 * ax + r12 * ay + r22 * az
    if deepest + az * dt * dt > PEN_MAX:
        x[2] -= deepest + az * dt * dt - PEN_MAX
        if x[5] > 0.0:
            x[5] = 0.0
        gnd[GROUND.clamps] += 1.0
    # the LANDED latch: at rest on the ground with less thrust than weight
    w2 = x[10] * x[10] + x[11] * x[11] + x[12] * x[12]
    if (thrust < m * GRAVITY and abs(x[5]) < LAND_VZ and x[3] * x[3] + x[4] * x[4] < LAND_VXY * LAND_VXY
            and w2 < LAND_W * LAND_W and r22 > COS_LAND_TILT):
        gnd[GROUND.landed] = 1.0
        freeze_level(x, gnd, spec_force, True)


@njit
def _crash(t, x, gnd, cause, deepest, cos_tilt, spec_force):
    """Crashed: disarmed, rotors cut, at rest where it touched (lifted so that no foot is below the ground)."""
    gnd[GROUND.crashed] = 1.0
    gnd[GROUND.armed] = 0.0
    gnd[GROUND.landed] = 0.0
    gnd[GROUND.contact] = 1.0
    gnd[GROUND.recover] = 0.0
    gnd[GROUND.crash_t] = t
    gnd[GROUND.crash_vz] = x[5]
    gnd[GROUND.crash_vh] = math.sqrt(x[3] * x[3] + x[4] * x[4])
    gnd[GROUND.crash_tilt] = math.acos(min(1.0, max(-1.0, cos_tilt)))
    gnd[GROUND.cause] = cause
    x[2] -= deepest
    for i in range(3):
        gnd[GROUND.rest_p + i] = x[i]
    for i in range(4):
        gnd[GROUND.rest_q + i] = x[6 + i]
    for i in range(3):
        x[3 + i] = 0.0
        x[10 + i] = 0.0
    for i in range(13, x.shape[0]):
        x[i] = 0.0
    _rest_force(x, spec_force)


@njit
def _rest_force(x, spec_force):
    """What the accelerometer of a body at rest reads: Rᵀ (0, 0, −g)."""
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    spec_force[0] = -GRAVITY * 2.0 * (qx * qz - qw * qy)
    spec_force[1] = -GRAVITY * 2.0 * (qy * qz + qw * qx)
    spec_force[2] = -GRAVITY * (1.0 - 2.0 * (qx * qx + qy * qy))


@njit
def _loss_of_control(t, x, gnd, was_recovering):
    """After a control step: while attitude recovery holds (onboard), track the TRUE tilt — past 60° for 0.3 s
    in the air is a loss of control (a crash if it then touches the ground); when recovery has just ended, the
    episode is over."""
    if gnd[GROUND.recover] == 0.0:
        if was_recovering:
            gnd[GROUND.loc] = 0.0
            gnd[GROUND.tilt_since] = np.nan
        return
    ct = 1.0 - 2.0 * (x[7] * x[7] + x[8] * x[8])
    if ct < COS_CRASH_TILT and gnd[GROUND.contact] == 0.0:
        if math.isnan(gnd[GROUND.tilt_since]):
            gnd[GROUND.tilt_since] = t
        elif t - gnd[GROUND.tilt_since] >= LOC_TIME and gnd[GROUND.loc] == 0.0:
            gnd[GROUND.loc] = 1.0
            gnd[GROUND.loc_count] += 1.0
    else:
        gnd[GROUND.tilt_since] = np.nan


@njit
def quad_advance(robot, log, log_row, n_steps, step0, dt):
    """Advance ``robot`` (a ``QuadRobot``, its arrays borrowed: ``quad_fleet_advance``) by ``n_steps`` physics steps
    from step ``step0``, log rows into ``log`` from ``log_row`` on; return the next free log row. See the module
    docstring."""
    # borrowed here, although a fleet's rows come borrowed: the arrays' owners are then known to be none in
    # this function, and the compiler drops the reference counts of its views and calls (docs/dev/kernels.md)
    robot = borrow(robot)
    log = borrow(log)
    # the parts by attribute, one per statement (core.parts)
    onboard = robot.onboard
    sensors = robot.sensors
    plant = robot.plant
    chain = robot.chain
    source = onboard.source
    allocator = onboard.allocator
    reference = onboard.reference
    ctrl_every = robot.rates[0]
    log_every = robot.rates[1]
    x = plant.x
    P = plant.params
    W = plant.wind
    gust = plant.gust
    f_ext = plant.f_ext
    scratch = plant.scratch
    wind_now = plant.wind_now
    spec_force = plant.spec_force
    gnd = plant.ground
    stream = plant.stream
    omega_cmd = allocator.omega
    wrench = allocator.wrench
    sat_flags = allocator.sat
    work = onboard.work
    ref_jet = reference.jet
    dt_c = dt * ctrl_every
    onboard_begin(onboard)
    # no foot can touch the ground while the centre is above this (the only ground test of a step in the air)
    z_near = gnd[GROUND.near]
    _cached_gust_coefficients(W, dt, work)
    # without gusts the gust step does nothing (no draws): skip its call (docs/dev/kernels.md); without
    # fans either, the wind is the same all along the call
    gusty = W[WIND.gust_model] != GUST_NONE
    steady_wind = not gusty and W[WIND.nfan] == 0.0
    if steady_wind and n_steps > 0:
        wind_at(W, gust, (x[0], x[1], x[2]), wind_now)
    gust_coef = work[WK_GUST:WK_GUST + 6]
    R_true = onboard.rot[ROT.true]
    # step counters instead of two integer divisions per step
    ctrl_phase = step0 % ctrl_every
    log_phase = (step0 + 1) % log_every
    lyap = 0.0
    for k in range(n_steps):
        step = step0 + k
        t = step * dt
        control_now = ctrl_phase == 0
        ctrl_phase += 1
        if ctrl_phase == ctrl_every:
            ctrl_phase = 0
        # --- the sensors sampled from the plant, then the onboard GNC on their samples ---
        sensors_sample(sensors, x, spec_force, t, step, control_now)
        was_recovering = gnd[GROUND.recover] != 0.0
        ran, v_lyap = onboard_step(onboard, t, dt, dt_c, control_now)
        if ran:
            lyap = v_lyap
            _loss_of_control(t, x, gnd, was_recovering)
        elif control_now and gnd[GROUND.armed] == 0.0:
            for i in range(omega_cmd.shape[0]):
                if abs(x[13 + i]) < 1e-3:
                    x[13 + i] = 0.0  # stopped (an exponential spin-down would reach slow subnormal numbers)
        # --- environment and plant ---
        if gusty:
            gust_step_cached(W, gust, math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5]), dt, stream, gust_coef)
        if not steady_wind:
            wind_at(W, gust, (x[0], x[1], x[2]), wind_now)
        quad_rk4_step(x, omega_cmd, wind_now, f_ext, P, dt, scratch)
        # the accelerometer reads the specific force of the step just taken (its first RK4 stage)
        quat_to_rot_into((x[6], x[7], x[8], x[9]), R_true)
        rot_apply_t_into(R_true, (scratch[0, 3], scratch[0, 4], scratch[0, 5] - P[QP.gravity]), spec_force)
        if x[2] > z_near:
            _ground_step(t + dt, dt, x, P, gnd, spec_force)
        # --- log ---
        log_now = log_phase == 0
        log_phase += 1
        if log_phase == log_every:
            log_phase = 0
        if log_now and log_row < log.shape[0]:
            row = log[log_row]
            row[LOG.t] = t + dt
            for i in range(x.shape[0]):  # p, v, q, ω and the rotor speeds, laid out as the state
                row[LOG.p + i] = x[i]
            row[LOG.degraded] = source_log(source, row[LOG.pest:LOG.pest + 3], row[LOG.vest:LOG.vest + 3],
                                           row[LOG.qest:LOG.qest + 4])
            for i in range(3):
                row[LOG.pref + i] = ref_jet[0, i]
                row[LOG.vref + i] = ref_jet[1, i]
                row[LOG.wind + i] = wind_now[i]
            for i in range(4):
                row[LOG.u + i] = wrench[i]
            s = 0.0
            for i in range(sat_flags.shape[0]):
                s = max(s, sat_flags[i])
            row[LOG.sat] = s
            row[LOG.gamma] = chain[bs.STATE.gamma]
            row[LOG.lyap] = lyap
            log_row += 1
    return log_row


@njit
def quad_fleet_advance(block, logs, log_rows, n_steps, step0, dt):
    """Advance every quadrotor of a block (a ``QuadRobot`` of arrays stacked robot first: a fleet, or one robot) by
    ``n_steps`` physics steps from step ``step0``; robot i logs into ``logs[i]`` (rows, LOG.size) from row
    ``log_rows[i]`` on, the next free row back into ``log_rows[i]``. (Threads: ``sim.fleet`` runs it on slices.)"""
    # robot i's parts are row i of each of the block's arrays, borrowed (core.parts.rows: no reference counts)
    for i in range(log_rows.shape[0]):
        log_rows[i] = quad_advance(rows(block, i), rows(logs, i), log_rows[i], n_steps, step0, dt)


def ground_crash_info(g) -> "dict | None":
    """The crash record of one robot's ground state row ``g`` (None if it has not crashed)."""
    if g[GROUND.crashed] == 0.0:
        return None
    return {"time": float(g[GROUND.crash_t]), "cause": CAUSES.get(int(g[GROUND.cause]), "unknown"),
            "impact_vz": float(g[GROUND.crash_vz]), "impact_vh": float(g[GROUND.crash_vh]),
            "tilt_deg": math.degrees(float(g[GROUND.crash_tilt])),
            "position": [float(v) for v in g[GROUND.rest_p:GROUND.rest_p + 3]]}


@dataclass
class QuadLog:
    """What a run recorded, one row per log period (arrays over time)."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    q: np.ndarray
    omega: np.ndarray
    rotors: np.ndarray
    p_ref: np.ndarray
    v_ref: np.ndarray
    p_est: np.ndarray
    v_est: np.ndarray
    wrench: np.ndarray
    saturated: np.ndarray
    gamma: np.ndarray
    wind: np.ndarray
    lyapunov: np.ndarray
    q_est: np.ndarray
    degraded: np.ndarray

    @classmethod
    def from_rows(cls, rows: np.ndarray, n_rotors: int = 4) -> "QuadLog":
        return cls(t=rows[:, LOG.t], p=rows[:, LOG.p:LOG.p + 3], v=rows[:, LOG.v:LOG.v + 3], q=rows[:, LOG.q:LOG.q + 4],
                   omega=rows[:, LOG.w:LOG.w + 3], rotors=rows[:, LOG.rotor:LOG.rotor + n_rotors],
                   p_ref=rows[:, LOG.pref:LOG.pref + 3], v_ref=rows[:, LOG.vref:LOG.vref + 3],
                   p_est=rows[:, LOG.pest:LOG.pest + 3], v_est=rows[:, LOG.vest:LOG.vest + 3], wrench=rows[:, LOG.u:LOG.u + 4],
                   saturated=rows[:, LOG.sat] > 0, gamma=rows[:, LOG.gamma], wind=rows[:, LOG.wind:LOG.wind + 3],
                   lyapunov=rows[:, LOG.lyap], q_est=rows[:, LOG.qest:LOG.qest + 4], degraded=rows[:, LOG.degraded] > 0)

    @property
    def tilt(self) -> np.ndarray:
        """Angle between the body z axis and the vertical (rad)."""
        q = self.q
        return np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0, 1.0))


class QuadSim(QuadSetup):
    """One simulated quadrotor: plant, wind, state source, reference and controller in a compiled loop.

    Its onboard arrays and parts are a ``QuadSetup``'s (``onboard.quad_setup``: what ``QuadOnboard`` flies too);
    the simulator adds the plant (``x`` the placed state), the wind, the sensors and the log.

    >>> from swarmgnc.guidance.paths import Circle
    >>> sim = QuadSim(QuadSimConfig(path=Circle(center=(0, 0, -1.2), radius=1.5), speed=1.0))
    >>> log = sim.run(5.0)
    """

    def __init__(self, config: QuadSimConfig):
        super().__init__(config)
        c = self.config
        self.W = c.wind.to_array()
        self.gust = gust_state_new()
        self.log_every = c.physics_hz // c.log_hz
        self.steps_per_period = c.physics_hz // c.guidance_hz
        self.step = 0
        self.stream = rng.make_stream(c.seed, f"{c.name}/sim")
        self.f_ext = np.zeros(3)
        self.scratch = np.zeros((5, 13 + self.params.n_rotors))
        self.wind_now = np.zeros(3)
        self.spec_force = np.array([0.0, 0.0, -GRAVITY])
        self.mocap_par = c.mocap.to_array()
        self.mocap_buf = new_buffer(c.mocap)
        self.est_streams = (self.estimator.streams if self.estimator is not None
                            else np.zeros((es.STREAM.size, 4), np.uint64))
        self._rows = np.zeros((0, LOG.size))
        self._log_row = 0
        self._counts = np.zeros(1, dtype=np.int64)  # the log row, for the kernel
        self._block = None  # (the robot it was made from, the robot as a block of one, the kernel's entry point)
        plant = QuadPlant(self.x, self.P, self.W, self.gust, self.f_ext, self.scratch, self.wind_now, self.spec_force,
                          self.gnd, self.stream)
        rates = np.array([self.ctrl_every, self.log_every], dtype=np.int64)
        self.robot = QuadRobot(self.onboard, SENSORS[c.state_source](self), plant, self.bs_state, rates)

    def _navigation(self, config, initial_position, initial_yaw):
        """The estimated source's arrays with the simulated sensors' regions (``sim.estimated_state``)."""
        return es.QuadEstimator(config, self.config.physics_hz, seed=self.config.seed, name=self.config.name,
                                initial_position=initial_position, initial_yaw=initial_yaw)

    @property
    def est_arrays(self) -> tuple:
        """The estimated source's arrays (prm, st, hist, streams, out) (placeholders for another source)."""
        return self.est_prm, self.est_st, self.est_hist, self.est_streams, self.est_out

    @property
    def time(self) -> float:
        return self.step * self.dt

    def set_acceleration_command(self, a_cmd) -> None:
        """Trajectory mode: the acceleration command (NED, m/s²) held until the next call."""
        self.a_cmd[:] = a_cmd

    def set_reference(self, position, velocity, acceleration, k_p: float = 4.0, k_v: float = 4.0) -> None:
        """Trajectory mode: follow a guidance reference (p, v) and its acceleration command a, given once
        per guidance period.

        The onboard reference model is driven by ``a + k_p (p − p_m) + k_v (v − v_m)``, so that it stays on
        the guidance's reference (p_m, v_m: the model's own state) even when guidance resets its reference
        (a leash, a new task); its bandwidth (√k_p = 2 rad/s) stays well below the model's ω_f."""
        pm, vm = self.refm_state[0], self.refm_state[1]
        self.a_cmd[:] = (np.asarray(acceleration, float) + k_p * (np.asarray(position, float) - pm)
                         + k_v * (np.asarray(velocity, float) - vm))

    def estimate(self):
        """What the onboard computer believes: (p, v, q, ω) from the state source (truth before the first
        mocap sample)."""
        if self.src_kind == SRC_ESTIMATED:
            o = self.est_arrays[4]
            return o[es.EST.p:es.EST.p + 3].copy(), o[es.EST.v:es.EST.v + 3].copy(), o[es.EST.q:es.EST.q + 4].copy(), \
                o[es.EST.w:es.EST.w + 3].copy()
        if self.src_kind == SRC_TRUTH or self.src[SOURCE.valid] == 0.0:
            return self.x[0:3].copy(), self.x[3:6].copy(), self.x[6:10].copy(), self.x[10:13].copy()
        src = self.src
        return (src[SOURCE.p:SOURCE.p + 3].copy(), src[SOURCE.v:SOURCE.v + 3].copy(), src[SOURCE.q:SOURCE.q + 4].copy(),
                src[SOURCE.w:SOURCE.w + 3].copy())

    def _ensure_log(self, n_steps: int) -> None:
        need = self._log_row + n_steps // self.log_every + 1
        if need > self._rows.shape[0]:
            grown = np.zeros((max(need, 2 * self._rows.shape[0]), LOG.size))
            grown[: self._log_row] = self._rows[: self._log_row]
            self._rows = grown

    def advance(self, n_steps: int | None = None) -> None:
        """Advance by ``n_steps`` physics steps (default: one guidance period)."""
        n = self.steps_per_period if n_steps is None else int(n_steps)
        self._ensure_log(n)
        if self._block is None or self._block[0] is not self.robot:
            # the robot as a block of one (views, no copy): the fleet kernel's code, by its entry point
            block = tree_map(lambda a: a[None], self.robot)
            self._block = (self.robot, block, entry_point(quad_fleet_advance, block, self._rows[None], self._counts, n,
                                                          self.step, self.dt))
        self._counts[0] = self._log_row
        self._block[2](self._block[1], self._rows[None], self._counts, n, self.step, self.dt)
        self._log_row = int(self._counts[0])
        self.step += n

    def set_armed(self, armed: bool) -> None:
        """Arm (the rotors follow the controller) or disarm (rotor commands 0: on the ground it stays, in flight
        it falls — a kill switch). A crashed drone cannot be armed again."""
        if armed and self.gnd[GROUND.crashed] != 0.0:
            raise UserError(f"{self.config.name}: crashed at t = {self.gnd[GROUND.crash_t]:.2f} s, it cannot be armed")
        self.gnd[GROUND.armed] = 1.0 if armed else 0.0

    @property
    def armed(self) -> bool:
        return bool(self.gnd[GROUND.armed])

    @property
    def landed(self) -> bool:
        return bool(self.gnd[GROUND.landed])

    @property
    def crashed(self) -> bool:
        return bool(self.gnd[GROUND.crashed])

    def crash_info(self) -> "dict | None":
        """When, where and how it crashed (None if it has not)."""
        return ground_crash_info(self.gnd)

    def status(self) -> dict:
        """Arming, landed latch, crash, recovery and clamp counts (one robot; ``QuadFleet.status`` for many)."""
        g = self.gnd
        return {"armed": bool(g[GROUND.armed]), "landed": bool(g[GROUND.landed]), "crashed": bool(g[GROUND.crashed]),
                "crash_time": float(g[GROUND.crash_t]), "below_ground_clamps": int(g[GROUND.clamps]),
                "recovering": bool(g[GROUND.recover]), "recoveries": int(g[GROUND.recoveries]),
                "loss_of_control": int(g[GROUND.loc_count]), "crash_info": self.crash_info()}

    def run(self, duration: float, progress: bool = False) -> QuadLog:
        """Advance for ``duration`` seconds (in guidance periods) and return the whole log so far."""
        if not duration > 0:
            raise UserError(f"duration: must be positive, got {duration}")
        total = int(round(duration / self.dt))
        chunk = self.steps_per_period * 50  # one second of guidance periods per compiled call
        done = 0
        while done < total:
            n = min(chunk, total - done)
            self.advance(n)
            done += n
        return self.log

    @property
    def log(self) -> QuadLog:
        return QuadLog.from_rows(self._rows[: self._log_row].copy(), self.params.n_rotors)

"""Ground-robot navigation (MATH_SPEC §9): the attitude filter and the wheel-odometry fusion with GNSS, fed with
sensor samples (IMU, magnetometer, GNSS, wheel encoders). ``sim.estimated_state`` samples the simulated sensors
from the plant and calls ``ground_nav_update``; the recorded-data replay calls ``navigation.odometry`` directly.

  * every IMU sample: attitude filter, fed the accelerometer minus the kinematic acceleration of a
    level robot [v̇, v ω, 0] (encoder speed, gyro), so that turns do not tilt the estimate;
  * every encoder sample: the odometry fusion (``navigation.odometry``) predicts with the wheel
    distance and the attitude filter's heading increment (not the encoders' δψ, which slips);
  * every GNSS fix: moved forward by the odometry displacement since its measurement time (the
    latency), then the fusion's position / scale / track-heading correction.
  * Initialisation: the fusion starts at the first fix that passes the readiness gate and is confirmed by
    the good fixes before it (as on the quadrotor, ``navigation.quad_nav``), with the attitude filter's heading
    (magnetometer); ``valid`` is 0 before, and the estimate is the pose the robot was placed at (the prior).
    Readiness as on the quadrotor (no height channel; the velocity check compares the GNSS velocity with the
    encoder speed along the fused heading). ``degraded``: the fusion's dropout flag.

Arrays: parameters ``prm`` (``NP_SIZE``) and state ``st`` (``NS_SIZE``) at the offsets ``NP_*`` / ``NS_*``;
``out`` (``N_EST``): the estimate, ``navigation.quad_nav``'s ``E_*`` layout.
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.jit import njit
from swarmgnc.core.layout import Layout
from swarmgnc.core.rotations import wrap_angle
from swarmgnc.navigation import attitude as att
from swarmgnc.navigation import odometry as odo
from swarmgnc.navigation import readiness as rdy
from swarmgnc.navigation.quad_nav import EST, _turning
from swarmgnc.sensors import encoders as enc
from swarmgnc.sensors import gnss
from swarmgnc.sensors import imu
from swarmgnc.sensors import magnetometer as mag

NP_ATT = 0
NP_WHEEL = NP_ATT + att.PARAMS.size
NP_ODO = NP_WHEEL + odo.WHEEL.size
NP_ATT_MOVING = NP_ODO + odo.PARAMS.size  # the attitude parameters without rest bias learning
NP_EST = NP_ATT_MOVING + att.PARAMS.size
# the navigation's own parameters, relative to NP_EST
GROUND_EST_PARAMS = Layout(
    "ground_nav_ground_est_params",
    dt=1,  # physics step (s; the simulator's)
    enc_dt=1,  # encoder sample period (s)
    use_mag=1,
    latency=1,  # s
    imu_dt=1,
    acc_comp=1,  # 0/1: subtract the odometry's kinematic acceleration from the accelerometer
    vdot_tau=1,  # s
    hold_until_ready=1,  # 0/1: the robot's loop (sim.ground_loop) keeps it still until nav_ready, not only valid
)
NP_READY = NP_EST + GROUND_EST_PARAMS.size  # navigation.readiness parameters
NP_SIZE = NP_READY + rdy.PARAMS.size

NS_ATT = 0
NS_ODO = NS_ATT + att.STATE.size
NS_EST = NS_ODO + odo.STATE.size
# the navigation's own state, relative to NS_EST (the first slots and the event window are the simulator's)
GE_ANGLE = 0  # 2: integrated wheel angles R, L (rad; the simulator's plant → encoder input)
GE_V_PREV = 2  # plant speed at the previous step (the simulator's, for v̇)
GE_STARTED = 3
GE_YAW_PREV = 4  # attitude-filter yaw at the previous encoder sample
GE_HAVE_YAW = 5
GE_READY = 6
GE_T_FIX = 7
GE_HAVE_MAG = 8
GE_GYRO = 9  # 3: bias-corrected gyro
GE_SPEED = 12  # encoder speed ŝ δs/dt (m/s)
GE_RING_HEAD = 13
GE_VDOT = 14  # low-passed derivative of GE_SPEED (m/s²)
GE_MOVING = 15  # 1 when the last encoder sample saw a wheel turn
GE_RING = 16  # GE_RING_SLOTS x (t, odo_x, odo_y): the odometry-only displacement at encoder samples
GE_RING_SLOTS = 32
GE_LAST_STEP = GE_RING + GE_RING_SLOTS * 3  # the last step index seen
GE_NEXT_EVENT = GE_LAST_STEP + 1  # the first step after it at which a sensor samples or delivers
GE_PRIOR = GE_NEXT_EVENT + 1  # 3: the pose the robot was placed at (x, y NED m, ψ rad): the prior
GE_PRIOR_SET = GE_PRIOR + 3
N_GE = GE_PRIOR_SET + 1
NS_READY = NS_EST + N_GE  # navigation.readiness state
NS_SIZE = NS_READY + rdy.STATE.size



@njit
def _odo_displacement_at(ge, t_meas, tol):
    """(found, x, y) of the odometry-only displacement stored at time t_meas (within tol s)."""
    for k in range(GE_RING_SLOTS):
        b = GE_RING + 3 * k
        if abs(ge[b] - t_meas) <= tol:
            return True, ge[b + 1], ge[b + 2]
    return False, 0.0, 0.0


@njit
def _no_filter_sample(imu_s, gnss_s, enc_s):
    return not (imu_s[imu.OUT.new] > 0.0 or enc_s[enc.OUT.new] > 0.0 or gnss_s[gnss.OUT.new] > 0.0)


@njit
def nav_idle(imu_s, mag_s, gnss_s, enc_s, out):
    """Whether ``ground_nav_update`` would only age the estimate (no new sample, a valid estimate): most
    physics steps, which a caller can then serve without the call and the views it makes."""
    return mag_s[mag.OUT.new] == 0.0 and _no_filter_sample(imu_s, gnss_s, enc_s) and out[EST.valid] > 0.0


@njit
def ground_nav_update(t, imu_s, mag_s, gnss_s, enc_s, prm, st, out):
    """Feed one instant's sensor samples (``sensors.*`` sample records, each used if its ``OUT.new`` is set) to
    the ground robot's navigation; write the estimate ``out`` (``N_EST``)."""
    ep = prm[NP_EST:NP_SIZE]
    ge = st[NS_EST:NS_SIZE]
    a_st = st[NS_ATT:NS_ODO]
    o_st = st[NS_ODO:NS_EST]
    o_prm = prm[NP_ODO:NP_ATT_MOVING]
    if mag_s[mag.OUT.new] > 0.0 and ep[GROUND_EST_PARAMS.use_mag] > 0.0:
        ge[GE_HAVE_MAG] = 1.0
    io = imu_s
    eo = enc_s
    go = gnss_s
    if _no_filter_sample(imu_s, gnss_s, enc_s) and out[EST.valid] > 0.0:
        # no sample reached the filters (most physics steps): the estimate written on the last step is
        # still exact, only the time since the fix moves (as in quad_estimate_step)
        out[EST.t_since_fix] = t - ge[GE_T_FIX]
        return
    if io[imu.OUT.new] > 0.0:
        # turning wheels or a turning body mean no rest, whatever the attitude filter's rest detector
        # says (a steady slow turn looks like rest to it, and would teach it the turn rate as gyro bias)
        moving = ge[GE_MOVING] > 0.0 or _turning(a_st)
        a_prm = prm[NP_ATT_MOVING:NP_EST] if moving else prm[NP_ATT:NP_WHEEL]
        gyro = (io[imu.OUT.gyro], io[imu.OUT.gyro + 1], io[imu.OUT.gyro + 2])
        acc_att = (io[imu.OUT.accel], io[imu.OUT.accel + 1], io[imu.OUT.accel + 2])
        if ep[GROUND_EST_PARAMS.acc_comp] > 0.0 and ge[GE_READY] > 0.0:
            acc_att = (acc_att[0] - ge[GE_VDOT], acc_att[1] - ge[GE_SPEED] * (gyro[2] - a_st[att.STATE.bias + 2]),
                       acc_att[2])
        att.attitude_update(a_st, a_prm, gyro, acc_att, mag_s[mag.OUT.field:mag.OUT.field + 3],
                            ge[GE_HAVE_MAG] > 0.0, ep[GROUND_EST_PARAMS.imu_dt])
        for i in range(3):
            ge[GE_GYRO + i] = gyro[i] - a_st[att.STATE.bias + i]

    if eo[enc.OUT.new] > 0.0 and a_st[att.STATE.init] > 0.0:
        yaw = att.yaw_of_quat(a_st[att.STATE.q:att.STATE.q + 4])
        dpsi = 0.0
        if ge[GE_HAVE_YAW] > 0.0:
            dpsi = wrap_angle(yaw - ge[GE_YAW_PREV])
        ge[GE_YAW_PREV] = yaw
        ge[GE_HAVE_YAW] = 1.0
        ds, _ = odo.wheel_increments(eo[enc.OUT.dticks_r], eo[enc.OUT.dticks_l], prm[NP_WHEEL:NP_ODO])
        ge[GE_MOVING] = 1.0 if (eo[enc.OUT.dticks_r] != 0.0 or eo[enc.OUT.dticks_l] != 0.0) else 0.0
        if ge[GE_READY] > 0.0:
            odo.odometry_fusion_predict(o_st, o_prm, ds, dpsi, ep[GROUND_EST_PARAMS.enc_dt])
            speed = o_st[odo.STATE.scale] * ds / ep[GROUND_EST_PARAMS.enc_dt]
            alpha = 1.0 - math.exp(-ep[GROUND_EST_PARAMS.enc_dt] / ep[GROUND_EST_PARAMS.vdot_tau])
            ge[GE_VDOT] += alpha * ((speed - ge[GE_SPEED]) / ep[GROUND_EST_PARAMS.enc_dt] - ge[GE_VDOT])
            ge[GE_SPEED] = speed
        head = int(ge[GE_RING_HEAD])
        b = GE_RING + 3 * head
        ge[b] = t
        ge[b + 1] = o_st[odo.STATE.odo_x]
        ge[b + 2] = o_st[odo.STATE.odo_y]
        ge[GE_RING_HEAD] = (head + 1) % GE_RING_SLOTS

    if go[gnss.OUT.new] > 0.0:
        _ground_gnss(t, gnss_s, prm, st)
    write_ground_out(t, st, out)


@njit
def _ground_gnss(t, gnss_s, prm, st):
    """A GNSS message: the readiness gate, the fusion's correction (or its seeding by the first good fix), the
    readiness checks (position innovation; GNSS velocity against the encoder speed along the fused heading)."""
    ep = prm[NP_EST:NP_SIZE]
    ge = st[NS_EST:NS_SIZE]
    a_st = st[NS_ATT:NS_ODO]
    o_st = st[NS_ODO:NS_EST]
    o_prm = prm[NP_ODO:NP_ATT_MOVING]
    go = gnss_s
    r_prm = prm[NP_READY:NP_SIZE]
    r_st = st[NS_READY:NS_SIZE]
    # still wheels: at rest, so the drift limits apply (before the first readiness, as PX4 checks them landed)
    at_rest = ge[GE_MOVING] == 0.0 and math.isnan(r_st[rdy.STATE.t_first_ready])
    good = rdy.readiness_gnss(r_prm, r_st, t, go[gnss.OUT.fix], go[gnss.OUT.n_sat], go[gnss.OUT.hdop],
                              go[gnss.OUT.vel:gnss.OUT.vel + 3], at_rest)
    if (go[gnss.OUT.fix] > 2.5 and a_st[att.STATE.init] > 0.0 and ge[GE_HAVE_YAW] > 0.0
            and (ge[GE_READY] > 0.0 or good)):
        pm_x = go[gnss.OUT.pos]
        pm_y = go[gnss.OUT.pos + 1]
        if ge[GE_READY] == 0.0 and not rdy.readiness_seed(r_prm, r_st, t, go[gnss.OUT.pos:gnss.OUT.pos + 3],
                                                          go[gnss.OUT.vel:gnss.OUT.vel + 3]):
            pass  # not confirmed yet by the fixes before it: no seed from a lone fix
        elif ge[GE_READY] == 0.0:
            # the confirmed seed: start the fusion there, heading from the attitude filter (magnetometer)
            o_st[:] = 0.0
            o_st[odo.STATE.psi] = ge[GE_YAW_PREV]
            o_st[odo.STATE.scale] = 1.0
            o_st[odo.STATE.t_gnss] = -1e9
            o_st[odo.STATE.heading_ok] = 1.0
            o_st[odo.STATE.t_reject] = np.nan
            odo.odometry_fusion_gnss(o_st, o_prm, (r_st[rdy.STATE.seed_mean], r_st[rdy.STATE.seed_mean + 1]))
            ge[GE_READY] = 1.0
            ge[GE_T_FIX] = t
        else:
            # latency: move the fix forward by the odometry displacement since it was measured
            found, ox, oy = _odo_displacement_at(ge, go[gnss.OUT.t], 0.5 * ep[GROUND_EST_PARAMS.enc_dt] + 1e-9)
            if found:
                pm_x += o_st[odo.STATE.odo_x] - ox
                pm_y += o_st[odo.STATE.odo_y] - oy
            rdy.readiness_innovation(r_prm, r_st, t, rdy.K_POS, math.hypot(pm_x - o_st[odo.STATE.x], pm_y - o_st[odo.STATE.y]))
            c = math.cos(o_st[odo.STATE.psi])
            s = math.sin(o_st[odo.STATE.psi])
            nv = math.hypot(go[gnss.OUT.vel] - ge[GE_SPEED] * c, go[gnss.OUT.vel + 1] - ge[GE_SPEED] * s)
            rdy.readiness_innovation(r_prm, r_st, t, rdy.K_VEL, nv)
            if odo.odometry_fusion_gnss(o_st, o_prm, (pm_x, pm_y)) != 1:
                ge[GE_T_FIX] = t
    rdy.readiness_update(r_prm, r_st, t)


@njit
def write_ground_out(t, st, out):
    """The ground robot's estimate from its state."""
    ge = st[NS_EST:NS_SIZE]
    a_st = st[NS_ATT:NS_ODO]
    o_st = st[NS_ODO:NS_EST]
    for i in range(4):
        out[EST.q + i] = a_st[att.STATE.q + i]
    ready = ge[GE_READY] > 0.0
    psi_hat = o_st[odo.STATE.psi] if ready else (ge[GE_YAW_PREV] if ge[GE_HAVE_YAW] > 0.0 else ge[GE_PRIOR + 2])
    # before the fusion is seeded: the pose the robot was placed at
    out[EST.p] = o_st[odo.STATE.x] if ready else ge[GE_PRIOR]
    out[EST.p + 1] = o_st[odo.STATE.y] if ready else ge[GE_PRIOR + 1]
    out[EST.p + 2] = 0.0
    out[EST.v] = ge[GE_SPEED] * math.cos(psi_hat)
    out[EST.v + 1] = ge[GE_SPEED] * math.sin(psi_hat)
    out[EST.v + 2] = 0.0
    for i in range(3):
        out[EST.w + i] = ge[GE_GYRO + i]
        out[EST.gyro_bias + i] = a_st[att.STATE.bias + i]
        out[EST.acc_bias + i] = 0.0
        out[EST.reset_dp + i] = 0.0
    out[EST.valid] = 1.0 if ready else 0.0
    out[EST.degraded] = o_st[odo.STATE.degraded] if ready else 1.0
    out[EST.t_since_fix] = t - ge[GE_T_FIX]
    out[EST.reset_count] = o_st[odo.STATE.n_reset]
    out[EST.tilt_aided] = 0.0
    out[EST.psi] = psi_hat
    out[EST.speed] = ge[GE_SPEED]
    r_st = st[NS_READY:NS_SIZE]
    nav_ready = ready and r_st[rdy.STATE.ready] > 0.0
    out[EST.nav_ready] = 1.0 if nav_ready else 0.0
    out[EST.nav_ready_t] = r_st[rdy.STATE.t_ready] if nav_ready else np.nan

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

Arrays: parameters ``prm`` (``PARAMS.size``) and state ``st`` (``STATE.size``) laid out by ``PARAMS`` / ``STATE``;
``out`` (``EST.size``): the estimate, laid out by ``navigation.quad_nav.EST``.
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.jit import njit, njit_inline
from swarmgnc.core.layout import XYZ, Layout, concat
from swarmgnc.core.rotations import wrap_angle
from swarmgnc.navigation import attitude as att
from swarmgnc.navigation import odometry as odo
from swarmgnc.navigation import readiness as rdy
from swarmgnc.navigation.quad_nav import EST, _turning
from swarmgnc.sensors import encoders as enc
from swarmgnc.sensors import gnss
from swarmgnc.sensors import imu
from swarmgnc.sensors import magnetometer as mag

# the navigation's own parameters, relative to PARAMS.est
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
# the navigation's parameters: the attitude filter's, the wheels', the odometry fusion's, the attitude filter's
# without rest bias learning (while moving), its own, the readiness check's
PARAMS = concat("ground_nav_params", att=att.PARAMS, wheel=odo.WHEEL, odo=odo.PARAMS, att_moving=att.PARAMS,
                est=GROUND_EST_PARAMS, ready=rdy.PARAMS)

RING_SLOTS = 32  # encoder samples the odometry-only displacement ring holds
# the navigation's own state (the first slots and the event window are the simulator's)
GE = Layout(
    "ground_nav_est_state",
    angle=2,  # integrated wheel angles R, L (rad; the simulator's plant → encoder input)
    v_prev=1,  # plant speed at the previous step (the simulator's, for v̇)
    started=1,
    yaw_prev=1,  # attitude-filter yaw at the previous encoder sample
    have_yaw=1,
    ready=1,
    t_fix=1,
    have_mag=1,
    gyro=XYZ,  # bias-corrected gyro
    speed=1,  # encoder speed ŝ δs/dt (m/s)
    ring_head=1,
    vdot=1,  # low-passed derivative of speed (m/s²)
    moving=1,  # 1 when the last encoder sample saw a wheel turn
    ring=3 * RING_SLOTS,  # RING_SLOTS x (t, odo_x, odo_y): the odometry-only displacement at encoder samples
    last_step=1,  # the last step index seen
    next_event=1,  # the first step after it at which a sensor samples or delivers
    prior=3,  # the pose the robot was placed at (x, y NED m, ψ rad): the prior
    prior_set=1,
)
STATE = concat("ground_nav_state", att=att.STATE, odo=odo.STATE, est=GE, ready=rdy.STATE)



@njit
def _odo_displacement_at(ge, t_meas, tol):
    """(found, x, y) of the odometry-only displacement stored at time t_meas (within tol s)."""
    for k in range(RING_SLOTS):
        b = GE.ring + 3 * k
        if abs(ge[b] - t_meas) <= tol:
            return True, ge[b + 1], ge[b + 2]
    return False, 0.0, 0.0


@njit
def _no_filter_sample(imu_s, gnss_s, enc_s):
    return not (imu_s[imu.OUT.new] > 0.0 or enc_s[enc.OUT.new] > 0.0 or gnss_s[gnss.OUT.new] > 0.0)


@njit_inline
def nav_idle(imu_s, mag_s, gnss_s, enc_s, out):
    """Whether ``ground_nav_update`` would only age the estimate (no new sample, a valid estimate): most
    physics steps, which a caller can then serve without the call and the views it makes. Inlined: on those
    steps a call, passing five arrays, cost more than the check."""
    return (imu_s[imu.OUT.new] == 0.0 and mag_s[mag.OUT.new] == 0.0 and gnss_s[gnss.OUT.new] == 0.0
            and enc_s[enc.OUT.new] == 0.0 and out[EST.valid] > 0.0)


@njit
def ground_nav_update(t, imu_s, mag_s, gnss_s, enc_s, prm, st, out):
    """Feed one instant's sensor samples (``sensors.*`` sample records, each used if its ``OUT.new`` is set) to
    the ground robot's navigation; write the estimate ``out`` (``EST.size``)."""
    ep = prm[PARAMS.est:PARAMS.size]
    ge = st[STATE.est:STATE.size]
    a_st = st[STATE.att:STATE.odo]
    o_st = st[STATE.odo:STATE.est]
    o_prm = prm[PARAMS.odo:PARAMS.att_moving]
    if mag_s[mag.OUT.new] > 0.0 and ep[GROUND_EST_PARAMS.use_mag] > 0.0:
        ge[GE.have_mag] = 1.0
    io = imu_s
    eo = enc_s
    go = gnss_s
    if _no_filter_sample(imu_s, gnss_s, enc_s) and out[EST.valid] > 0.0:
        # no sample reached the filters (most physics steps): the estimate written on the last step is
        # still exact, only the time since the fix moves (as in quad_estimate_step)
        out[EST.t_since_fix] = t - ge[GE.t_fix]
        return
    if io[imu.OUT.new] > 0.0:
        # turning wheels or a turning body mean no rest, whatever the attitude filter's rest detector
        # says (a steady slow turn looks like rest to it, and would teach it the turn rate as gyro bias)
        moving = ge[GE.moving] > 0.0 or _turning(a_st)
        a_prm = prm[PARAMS.att_moving:PARAMS.est] if moving else prm[PARAMS.att:PARAMS.wheel]
        gyro = (io[imu.OUT.gyro], io[imu.OUT.gyro + 1], io[imu.OUT.gyro + 2])
        acc_att = (io[imu.OUT.accel], io[imu.OUT.accel + 1], io[imu.OUT.accel + 2])
        if ep[GROUND_EST_PARAMS.acc_comp] > 0.0 and ge[GE.ready] > 0.0:
            acc_att = (acc_att[0] - ge[GE.vdot], acc_att[1] - ge[GE.speed] * (gyro[2] - a_st[att.STATE.bias + 2]),
                       acc_att[2])
        att.attitude_update(a_st, a_prm, gyro, acc_att, mag_s[mag.OUT.field:mag.OUT.field + 3],
                            ge[GE.have_mag] > 0.0, ep[GROUND_EST_PARAMS.imu_dt])
        for i in range(3):
            ge[GE.gyro + i] = gyro[i] - a_st[att.STATE.bias + i]

    if eo[enc.OUT.new] > 0.0 and a_st[att.STATE.init] > 0.0:
        yaw = att.yaw_of_quat(a_st[att.STATE.q:att.STATE.q + 4])
        dpsi = 0.0
        if ge[GE.have_yaw] > 0.0:
            dpsi = wrap_angle(yaw - ge[GE.yaw_prev])
        ge[GE.yaw_prev] = yaw
        ge[GE.have_yaw] = 1.0
        ds, _ = odo.wheel_increments(eo[enc.OUT.dticks_r], eo[enc.OUT.dticks_l], prm[PARAMS.wheel:PARAMS.odo])
        ge[GE.moving] = 1.0 if (eo[enc.OUT.dticks_r] != 0.0 or eo[enc.OUT.dticks_l] != 0.0) else 0.0
        if ge[GE.ready] > 0.0:
            odo.odometry_fusion_predict(o_st, o_prm, ds, dpsi, ep[GROUND_EST_PARAMS.enc_dt])
            speed = o_st[odo.STATE.scale] * ds / ep[GROUND_EST_PARAMS.enc_dt]
            alpha = 1.0 - math.exp(-ep[GROUND_EST_PARAMS.enc_dt] / ep[GROUND_EST_PARAMS.vdot_tau])
            ge[GE.vdot] += alpha * ((speed - ge[GE.speed]) / ep[GROUND_EST_PARAMS.enc_dt] - ge[GE.vdot])
            ge[GE.speed] = speed
        head = int(ge[GE.ring_head])
        b = GE.ring + 3 * head
        ge[b] = t
        ge[b + 1] = o_st[odo.STATE.odo_x]
        ge[b + 2] = o_st[odo.STATE.odo_y]
        ge[GE.ring_head] = (head + 1) % RING_SLOTS

    if go[gnss.OUT.new] > 0.0:
        _ground_gnss(t, gnss_s, prm, st)
    write_ground_out(t, st, out)


@njit
def _ground_gnss(t, gnss_s, prm, st):
    """A GNSS message: the readiness gate, the fusion's correction (or its seeding by the first good fix), the
    readiness checks (position innovation; GNSS velocity against the encoder speed along the fused heading)."""
    ep = prm[PARAMS.est:PARAMS.size]
    ge = st[STATE.est:STATE.size]
    a_st = st[STATE.att:STATE.odo]
    o_st = st[STATE.odo:STATE.est]
    o_prm = prm[PARAMS.odo:PARAMS.att_moving]
    go = gnss_s
    r_prm = prm[PARAMS.ready:PARAMS.size]
    r_st = st[STATE.ready:STATE.size]
    # still wheels: at rest, so the drift limits apply (before the first readiness, as PX4 checks them landed)
    at_rest = ge[GE.moving] == 0.0 and math.isnan(r_st[rdy.STATE.t_first_ready])
    good = rdy.readiness_gnss(r_prm, r_st, t, go[gnss.OUT.fix], go[gnss.OUT.n_sat], go[gnss.OUT.hdop],
                              go[gnss.OUT.vel:gnss.OUT.vel + 3], at_rest)
    if (go[gnss.OUT.fix] > 2.5 and a_st[att.STATE.init] > 0.0 and ge[GE.have_yaw] > 0.0
            and (ge[GE.ready] > 0.0 or good)):
        pm_x = go[gnss.OUT.pos]
        pm_y = go[gnss.OUT.pos + 1]
        if ge[GE.ready] == 0.0 and not rdy.readiness_seed(r_prm, r_st, t, go[gnss.OUT.pos:gnss.OUT.pos + 3],
                                                          go[gnss.OUT.vel:gnss.OUT.vel + 3]):
            pass  # not confirmed yet by the fixes before it: no seed from a lone fix
        elif ge[GE.ready] == 0.0:
            # the confirmed seed: start the fusion there, heading from the attitude filter (magnetometer)
            o_st[:] = 0.0
            o_st[odo.STATE.psi] = ge[GE.yaw_prev]
            o_st[odo.STATE.scale] = 1.0
            o_st[odo.STATE.t_gnss] = -1e9
            o_st[odo.STATE.heading_ok] = 1.0
            o_st[odo.STATE.t_reject] = np.nan
            odo.odometry_fusion_gnss(o_st, o_prm, (r_st[rdy.STATE.seed_mean], r_st[rdy.STATE.seed_mean + 1]))
            ge[GE.ready] = 1.0
            ge[GE.t_fix] = t
        else:
            # latency: move the fix forward by the odometry displacement since it was measured
            found, ox, oy = _odo_displacement_at(ge, go[gnss.OUT.t], 0.5 * ep[GROUND_EST_PARAMS.enc_dt] + 1e-9)
            if found:
                pm_x += o_st[odo.STATE.odo_x] - ox
                pm_y += o_st[odo.STATE.odo_y] - oy
            rdy.readiness_innovation(r_prm, r_st, t, rdy.CHECK.pos, math.hypot(pm_x - o_st[odo.STATE.x], pm_y - o_st[odo.STATE.y]))
            c = math.cos(o_st[odo.STATE.psi])
            s = math.sin(o_st[odo.STATE.psi])
            nv = math.hypot(go[gnss.OUT.vel] - ge[GE.speed] * c, go[gnss.OUT.vel + 1] - ge[GE.speed] * s)
            rdy.readiness_innovation(r_prm, r_st, t, rdy.CHECK.vel, nv)
            if odo.odometry_fusion_gnss(o_st, o_prm, (pm_x, pm_y)) != 1:
                ge[GE.t_fix] = t
    rdy.readiness_update(r_prm, r_st, t)


@njit
def write_ground_out(t, st, out):
    """The ground robot's estimate from its state."""
    ge = st[STATE.est:STATE.size]
    a_st = st[STATE.att:STATE.odo]
    o_st = st[STATE.odo:STATE.est]
    for i in range(4):
        out[EST.q + i] = a_st[att.STATE.q + i]
    ready = ge[GE.ready] > 0.0
    psi_hat = o_st[odo.STATE.psi] if ready else (ge[GE.yaw_prev] if ge[GE.have_yaw] > 0.0 else ge[GE.prior + 2])
    # before the fusion is seeded: the pose the robot was placed at
    out[EST.p] = o_st[odo.STATE.x] if ready else ge[GE.prior]
    out[EST.p + 1] = o_st[odo.STATE.y] if ready else ge[GE.prior + 1]
    out[EST.p + 2] = 0.0
    out[EST.v] = ge[GE.speed] * math.cos(psi_hat)
    out[EST.v + 1] = ge[GE.speed] * math.sin(psi_hat)
    out[EST.v + 2] = 0.0
    for i in range(3):
        out[EST.w + i] = ge[GE.gyro + i]
        out[EST.gyro_bias + i] = a_st[att.STATE.bias + i]
        out[EST.acc_bias + i] = 0.0
        out[EST.reset_dp + i] = 0.0
    out[EST.valid] = 1.0 if ready else 0.0
    out[EST.degraded] = o_st[odo.STATE.degraded] if ready else 1.0
    out[EST.t_since_fix] = t - ge[GE.t_fix]
    out[EST.reset_count] = o_st[odo.STATE.n_reset]
    out[EST.tilt_aided] = 0.0
    out[EST.psi] = psi_hat
    out[EST.speed] = ge[GE.speed]
    r_st = st[STATE.ready:STATE.size]
    nav_ready = ready and r_st[rdy.STATE.ready] > 0.0
    out[EST.nav_ready] = 1.0 if nav_ready else 0.0
    out[EST.nav_ready_t] = r_st[rdy.STATE.t_ready] if nav_ready else np.nan

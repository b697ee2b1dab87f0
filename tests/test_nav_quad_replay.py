"""The quadrotor navigation the simulator runs (sim.estimated_state → navigation.quad_nav) is the one the ULog
replay runs: fed the simulated sensors' sample records through ``quad_nav_run`` it gives the simulator's
estimates exactly, and ``replay_ulog`` on a flight built from those samples tracks the truth."""

import numpy as np
import pytest

from swarmgnc.io import datasets
from swarmgnc.io.replay_cli import replay_ulog
from swarmgnc.navigation import quad_nav as qnav
from swarmgnc.navigation.position import new_history
from swarmgnc.sensors import barometer as baro
from swarmgnc.sensors import gnss, imu
from swarmgnc.sensors import magnetometer as mag
from swarmgnc.sim import estimated_state as es

G = 9.80665
PHYSICS = 500.0


def climb_and_cruise(n):
    """Rest 3 s, then a climb with a northward acceleration to 3 m/s, at a constant yaw of 40°."""
    t = np.arange(n) / PHYSICS
    a = np.where((t > 3.0) & (t < 6.0), 1.0, 0.0)
    vn = np.cumsum(a) / PHYSICS
    vd = np.where((t > 3.0) & (t < 8.0), -0.5, 0.0)
    P = np.column_stack([np.cumsum(vn) / PHYSICS, np.zeros(n), np.cumsum(vd) / PHYSICS])
    V = np.column_stack([vn, np.zeros(n), vd])
    yaw = np.radians(40.0)
    Q = np.tile([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)], (n, 1))
    W = np.zeros((n, 3))
    c, s = np.cos(yaw), np.sin(yaw)
    # body specific force R^T (a − g u3), R a yaw rotation
    F = np.column_stack([c * a, -s * a, np.full(n, -G)])
    return t, P, V, Q, W, F


def _simulate(n=10000):
    """Step the simulator's estimated source over a flight; keep each step's sample records and estimate."""
    t, P, V, Q, W, F = climb_and_cruise(n)
    est = es.QuadEstimator(es.QuadEstimatorConfig(), PHYSICS, seed=11, initial_position=P[0], initial_yaw=0.7)
    rec = {k: np.zeros((n, w)) for k, w in (("imu", imu.OUT.size), ("mag", mag.OUT.size), ("gnss", gnss.OUT.size),
                                            ("baro", baro.OUT.size), ("out", es.EST.size))}
    for k in range(n):
        est.step(k, t[k], P[k], V[k], Q[k], W[k], F[k])
        rec["imu"][k] = est.st[es.QS.imu_out:es.QS.mag]
        rec["mag"][k] = est.st[es.QS.mag_out:es.QS.gnss]
        rec["gnss"][k] = est.st[es.QS.gnss_out:es.QS.baro]
        rec["baro"][k] = est.st[es.QS.baro_out:es.QS.nav]
        rec["out"][k] = est.out
    return est, t, P, V, rec


@pytest.fixture(scope="module")
def sim():
    return _simulate()


def test_replay_kernel_gives_the_simulators_estimates(sim):
    est, t, P, V, rec = sim
    ep = est.prm[es.QP.nav_est:es.QP.size]
    steps = np.arange(t.size)
    imu_dec, gnss_dec = int(ep[qnav.EST_PARAMS.imu_decim]), int(ep[qnav.EST_PARAMS.gnss_decim])
    new = (rec["imu"][:, imu.OUT.new] + rec["mag"][:, mag.OUT.new] + rec["gnss"][:, gnss.OUT.new]
           + rec["baro"][:, baro.OUT.new]) > 0
    rows = np.flatnonzero(new)
    st = qnav.quad_nav_state()
    out = qnav.new_estimate()
    qnav.set_quad_prior(st, out, P[0], 0.7)
    log = np.zeros((rows.size, qnav.EST.size))
    qnav.quad_nav_run(t[rows], np.full(rows.size, ep[qnav.EST_PARAMS.imu_dt]), steps[rows] % gnss_dec < imu_dec,
                      *(np.ascontiguousarray(rec[k][rows]) for k in ("imu", "mag", "gnss", "baro")),
                      np.ascontiguousarray(est.prm[es.QP.nav:es.QP.size]), st, new_history(est.position_params),
                      out, log)
    sim_out = rec["out"][rows]
    age = qnav.EST.t_since_fix  # the simulator ages it on every step; compare the rest bit for bit
    keep = [j for j in range(qnav.EST.size) if j != age]
    np.testing.assert_array_equal(log[:, keep], sim_out[:, keep])
    # and the same navigation state, but for the simulator's own event-window slots
    sim_only = [qnav.STATE.est + qnav.ES.last_step, qnav.STATE.est + qnav.ES.next_event]
    np.testing.assert_array_equal(np.delete(st, sim_only), np.delete(est.st[es.QS.nav:es.QS.size], sim_only))
    assert out[qnav.EST.valid] == 1.0 and np.abs(out[qnav.EST.p:qnav.EST.p + 3] - P[-1]).max() < 2.0


def _simulated_flight(sim, with_velocity=True):
    """A ``UlogFlight`` as a log would hold the simulator's samples: IMU rows, held magnetometer and barometer
    values flagged when new, the GNSS fixes at their arrival times; the truth as the reference."""
    est, t, P, V, rec = sim
    at_imu = rec["imu"][:, imu.OUT.new] > 0
    fixes = rec["gnss"][:, gnss.OUT.new] > 0
    ok = fixes & (rec["gnss"][:, gnss.OUT.fix] > 2.5)
    g = rec["gnss"][ok]
    vel = g[:, gnss.OUT.vel:gnss.OUT.vel + 3] if with_velocity else np.full((len(g), 3), np.nan)
    lp_rows = np.arange(0, t.size, 25)
    return ok, lp_rows, datasets.UlogFlight(
        name="simulated", t=t[at_imu], gyr=rec["imu"][at_imu, imu.OUT.gyro:imu.OUT.gyro + 3],
        acc=rec["imu"][at_imu, imu.OUT.accel:imu.OUT.accel + 3],
        mag=_held(rec["mag"], mag.OUT.new, mag.OUT.field)[at_imu],
        mag_fresh=_new_since_last(rec["mag"][:, mag.OUT.new] > 0, at_imu),
        baro_alt=_held(rec["baro"], baro.OUT.new, baro.OUT.alt, 1)[at_imu, 0],
        baro_fresh=_new_since_last(rec["baro"][:, baro.OUT.new] > 0, at_imu),
        ref_t=t[lp_rows], ref_q=np.tile([np.cos(0.35), 0.0, 0.0, np.sin(0.35)], (lp_rows.size, 1)),
        gnss_t=t[ok], gnss_ned=g[:, gnss.OUT.pos:gnss.OUT.pos + 3], gnss_vel=vel,
        gnss_fix=g[:, gnss.OUT.fix], gnss_nsat=g[:, gnss.OUT.n_sat], gnss_hdop=g[:, gnss.OUT.hdop],
        lpos_t=t[lp_rows], lpos=np.column_stack([P[lp_rows], V[lp_rows]]),
        lpos_valid=np.ones((lp_rows.size, 4), dtype=bool))


def test_replay_ulog_on_simulated_samples_tracks_the_truth(sim):
    est, t, P, V, rec = sim
    ok, lp_rows, flight = _simulated_flight(sim)
    lat = float(est.prm[es.QP.nav_est + qnav.EST_PARAMS.latency])
    res = replay_ulog(flight, attitude=est.attitude_params, latency=lat)  # the site's declination
    assert res["streams"]["gnss"] == int(ok.sum()) and res["streams"]["barometer"] > 100
    assert res["position_valid_fraction"] > 0.5
    assert res["total"]["rmse_deg"] < 2.0
    # the receiver's error is ~1 m horizontally and more vertically (white + Gauss–Markov): the replay's errors
    # are the simulator's own on the same samples (rows re-timed to the IMU, so not bit for bit)
    o, rows = rec["out"], lp_rows[t[lp_rows] >= 2.0]
    d = o[rows, :6] - np.column_stack([P[rows], V[rows]])
    sim_err = (np.sqrt(np.mean(np.sum(d[:, :2] ** 2, axis=1))), np.sqrt(np.mean(d[:, 2] ** 2)),
               np.sqrt(np.mean(np.sum(d[:, 3:5] ** 2, axis=1))), np.sqrt(np.mean(d[:, 5] ** 2)))
    ours = (res["position"]["horizontal_rmse_m"], res["position"]["vertical_rmse_m"],
            res["velocity"]["horizontal_rmse_m_s"], res["velocity"]["vertical_rmse_m_s"])
    assert ours[0] < 1.5 and ours[1] < 2.5 and ours[2] < 0.3 and ours[3] < 0.3
    np.testing.assert_allclose(ours, sim_err, rtol=0.1, atol=0.02)


def test_replay_ulog_without_gnss_velocity(sim):
    """A receiver that reports no velocity: the filter seeds at rest (v̂ = 0), runs Variant A, no tilt reference."""
    est, t, P, V, rec = sim
    _, _, flight = _simulated_flight(sim, with_velocity=False)
    res = replay_ulog(flight, attitude=est.attitude_params, latency=float(est.prm[es.QP.nav_est + qnav.EST_PARAMS.latency]))
    assert res["position_valid_fraction"] > 0.5
    # without the tilt reference the 1 m/s² acceleration leans the accelerometer's vertical by atan(1/g) = 5.8°;
    # the attitude filter's gate must keep the error well inside that
    assert res["total"]["rmse_deg"] < np.degrees(np.arctan(1.0 / G))
    assert res["position"]["horizontal_rmse_m"] < 1.5 and res["velocity"]["horizontal_rmse_m_s"] < 0.5

def _held(r, new_col, col, width=3):
    """The last sample of a sensor's records at each step (a held value, as a log writes it)."""
    idx = np.maximum.accumulate(np.where(r[:, new_col] > 0, np.arange(r.shape[0]), 0))
    return r[idx, col:col + width]


def _new_since_last(new, at):
    """Whether a new sample arrived since the previous ``at`` row (a log row flags it once)."""
    c = np.cumsum(new)[at]
    return np.diff(c, prepend=0) > 0

"""``swarmgnc replay``: the navigation filters on data recorded by others.

* ``replay broad FILE... [--json]``: the attitude filter (one parameter set,
  ``AttitudeFilterParams.robust()``) on BROAD trials, scored with the benchmark's own metric beside
  vqf (9-axis offline VQF, PyPI) and the ``ahrs`` package's Madgwick (β 0.12) and Mahony
  (k_P 0.74, k_I 0.0012). The peers are test/benchmark dependencies, imported lazily.
* ``replay ulog FILE [--json] [--out DIR]``: the full quadrotor navigation (``navigation.quad_nav``, the
  same compiled code the simulated drone runs on ``state_source: estimated``) on a PX4 log's recorded IMU,
  magnetometer, barometer and GNSS samples, against PX4's own attitude and local position / velocity in the
  same log, with a figure.
* ``replay rosbag FILE [--json] [--out DIR]``: ground-robot fusion (wheel odometry + IMU heading +
  GPS, MATH_SPEC §9) on a ROS 1 bag; distance to the GPS fixes of the fused track and of
  odometry-only dead reckoning, with a map figure.

A file that is not what its reader expects ends as one line naming it and the problem (exit 2).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from swarmgnc.core.jit import njit
from swarmgnc.core.paths import prepare_out_dir
from swarmgnc.core.rotations import quat_mul, quat_to_rot, quats_to_euler_zyx
from swarmgnc.io import datasets
from swarmgnc.navigation.attitude import AttitudeFilter, AttitudeFilterParams, attitude_from_acc_mag
from swarmgnc.navigation import quad_nav as qnav
from swarmgnc.navigation.odometry import OdometryFusion, OdometryFusionParams
from swarmgnc.navigation.position import PositionFilterParams, new_history
from swarmgnc.navigation.readiness import ReadinessParams
from swarmgnc.sensors import barometer as baro
from swarmgnc.sensors import gnss, imu
from swarmgnc.sensors import magnetometer as mag

# ahrs' Madgwick works in a north-west-up earth frame (as BROAD's example C code, which turns it by
# +90° about z to get ENU; we do the same). ahrs' Mahony already outputs body→ENU (checked on BROAD:
# its estimate agrees with the optical reference without any rotation, and its RMSE then matches the
# data README's figure).
Q_ENU_FROM_NWU = np.array([1.0 / math.sqrt(2.0), 0.0, 0.0, 1.0 / math.sqrt(2.0)])
Q_NWU_FROM_NED = np.array([0.0, 1.0, 0.0, 0.0])

BROAD_FILTERS = ("swarmgnc", "vqf", "madgwick", "mahony")


# ------------------------------------------------------------------------------------------- BROAD


def _peer_quats(name: str, trial: datasets.BroadTrial):
    """Body→ENU estimates of a peer filter, or a one-line reason it could not run."""
    ts = 1.0 / trial.rate
    q0_ned = attitude_from_acc_mag(trial.acc[0], trial.mag[0], True, 0.0)
    if name == "vqf":
        try:
            from vqf import offlineVQF
        except ImportError:
            return None, "vqf is not installed (pip install vqf)"
        out = offlineVQF(np.ascontiguousarray(trial.gyr), np.ascontiguousarray(trial.acc),
                         np.ascontiguousarray(trial.mag), ts)
        return np.asarray(out["quat9D"]), None  # vqf's earth frame is ENU already
    try:
        import ahrs.filters as af
    except ImportError:
        return None, "ahrs is not installed (pip install ahrs)"
    if name == "madgwick":
        # initial state from the first accelerometer/magnetometer sample, as BROAD's example code does
        q0 = quat_mul(Q_NWU_FROM_NED, q0_ned)
        q = af.Madgwick(gyr=trial.gyr, acc=trial.acc, mag=trial.mag, frequency=trial.rate, gain=0.12, q0=q0).Q
        return datasets.left_multiply(Q_ENU_FROM_NWU, q), None
    if name == "mahony":
        q0 = quat_mul(datasets.Q_ENU_FROM_NED, q0_ned)
        q = af.Mahony(gyr=trial.gyr, acc=trial.acc, mag=trial.mag, frequency=trial.rate,
                      k_P=0.74, k_I=0.0012, q0=q0).Q
        return np.asarray(q), None
    raise ValueError(name)


def run_broad_trial(trial: datasets.BroadTrial, filters=BROAD_FILTERS, params: AttitudeFilterParams | None = None):
    """Rows ``{trial, filter, total_rmse_deg, heading_rmse_deg, inclination_rmse_deg}`` and notes."""
    rows, notes = [], []
    for name in filters:
        if name == "swarmgnc":
            f = AttitudeFilter(params if params is not None else AttitudeFilterParams.robust())
            q_ned, _ = f.run(trial.t, trial.gyr, trial.acc, trial.mag)
            q = datasets.ned_to_enu(q_ned)
        else:
            q, why = _peer_quats(name, trial)
            if q is None:
                notes.append(f"{name}: skipped, {why}")
                continue
        row = {"trial": trial.name, "filter": name}
        row.update(datasets.broad_rmse(q, trial.opt_quat, trial.movement))
        rows.append(row)
    return rows, notes


def _cmd_broad(args) -> int:
    trials = [datasets.read_broad(f) for f in args.files]  # read all first: a bad file fails fast
    filters = BROAD_FILTERS if not args.only_swarmgnc else ("swarmgnc",)
    rows, notes = [], []
    for trial in trials:
        r, n = run_broad_trial(trial, filters)
        rows += r
        notes += [x for x in n if x not in notes]
    if args.json:
        print(json.dumps({"rows": rows}))
        return 0
    print(f"{'trial':40s} {'filter':9s} {'total°':>7s} {'heading°':>9s} {'incl.°':>7s}")
    for r in rows:
        print(f"{r['trial']:40s} {r['filter']:9s} {r['total_rmse_deg']:7.2f} {r['heading_rmse_deg']:9.2f} "
              f"{r['inclination_rmse_deg']:7.2f}")
    for name in filters:
        vals = [r["total_rmse_deg"] for r in rows if r["filter"] == name]
        if vals:
            print(f"{'mean':40s} {name:9s} {np.mean(vals):7.2f}")
    for n in notes:
        print(n)
    if "vqf" in filters:
        print("vqf = 9-axis offlineVQF (acausal, as in the data README); swarmgnc = one parameter set, "
              "AttitudeFilterParams.robust(), causal")
    return 0


# -------------------------------------------------------------------------------------------- ULog


ULOG_ATTITUDE = AttitudeFilterParams.robust(init_bias_from_rest=True)
"""The replay's attitude parameters: the set chosen once for recorded data, with the simulated drone's bias
seeding from the start-up rest window."""


def ulog_samples(flight: datasets.UlogFlight, latency: float = 0.0):
    """The log's recorded samples as the sensors' sample records, one row per IMU sample:
    ``(T, DT, GNSS_INSTANT, IMU, MAG, GNSS, BARO)`` for ``navigation.quad_nav.quad_nav_run``. A GNSS fix
    arrives on the first IMU row at or after its log time and refers to ``latency`` s before it."""
    t = np.ascontiguousarray(flight.t, float)
    n = t.size
    dt = np.diff(t, prepend=t[0])
    dt[0] = float(np.median(np.diff(t)))
    dt = np.clip(dt, 0.0, None)
    imu_s = np.zeros((n, imu.OUT.size))
    imu_s[:, imu.OUT.new] = 1.0
    imu_s[:, imu.OUT.t] = t
    imu_s[:, imu.OUT.gyro:imu.OUT.gyro + 3] = flight.gyr
    imu_s[:, imu.OUT.accel:imu.OUT.accel + 3] = flight.acc
    mag_s = np.zeros((n, mag.OUT.size))
    mag_s[:, mag.OUT.new] = flight.mag_fresh
    mag_s[:, mag.OUT.t] = t
    mag_s[:, mag.OUT.field:mag.OUT.field + 3] = flight.mag
    baro_s = np.zeros((n, baro.OUT.size))
    if flight.baro_alt is not None:
        baro_s[:, baro.OUT.new] = flight.baro_fresh
        baro_s[:, baro.OUT.t] = t
        baro_s[:, baro.OUT.alt] = flight.baro_alt
    gnss_s = np.zeros((n, gnss.OUT.size))
    instant = np.zeros(n, dtype=np.bool_)
    if flight.gnss_t is not None:
        arrive = np.searchsorted(t, flight.gnss_t, side="left")
        keep = arrive < n
        t_meas = flight.gnss_t - latency
        taken = np.clip(np.searchsorted(t, t_meas), 0, n - 1)  # the IMU row nearest the measurement
        prev = np.clip(taken - 1, 0, n - 1)
        taken = np.where(np.abs(t[prev] - t_meas) < np.abs(t[taken] - t_meas), prev, taken)
        instant[taken[keep]] = True
        rows = arrive[keep]
        gnss_s[rows, gnss.OUT.new] = 1.0
        gnss_s[rows, gnss.OUT.t] = t_meas[keep]
        gnss_s[rows, gnss.OUT.fix] = flight.gnss_fix[keep]
        gnss_s[rows, gnss.OUT.pos:gnss.OUT.pos + 3] = flight.gnss_ned[keep]
        gnss_s[rows, gnss.OUT.vel:gnss.OUT.vel + 3] = flight.gnss_vel[keep]
        gnss_s[rows, gnss.OUT.n_sat] = flight.gnss_nsat[keep]
        gnss_s[rows, gnss.OUT.hdop] = flight.gnss_hdop[keep]
    return t, dt, instant, imu_s, mag_s, gnss_s, baro_s


def _median_period(times, default):
    return float(np.median(np.diff(times))) if times is not None and len(times) > 2 else default


def ulog_navigation(flight: datasets.UlogFlight, attitude: AttitudeFilterParams | None = None,
                    latency: float = 0.0) -> np.ndarray:
    """The full quadrotor navigation (``navigation.quad_nav``, what the simulated drone runs on
    ``state_source: estimated``) on the log's samples; the estimates (N, ``N_EST``), one row per IMU sample.
    The prior is the origin of the local frame (where PX4 starts its own)."""
    t, dt, instant, imu_s, mag_s, gnss_s, baro_s = ulog_samples(flight, latency)
    has_vel = flight.gnss_vel is not None and bool(np.isfinite(flight.gnss_vel).all())
    baro_t = flight.t[flight.baro_fresh] if flight.baro_alt is not None else None
    position = PositionFilterParams(t_gnss=_median_period(flight.gnss_t, 0.2), t_baro=_median_period(baro_t, 0.02),
                                    latency=latency, use_gnss_velocity=has_vel, k_bb=qnav.BARO_OFFSET_RATE,
                                    use_baro=flight.baro_alt is not None)
    t_gnss = position.t_gnss
    prm = qnav.quad_nav_params(attitude if attitude is not None else ULOG_ATTITUDE, position, ReadinessParams(),
                               imu_dt=float(np.median(dt)), latency=latency, tilt_hold=2.5 * t_gnss,
                               use_gnss_velocity=has_vel, tilt_aiding=has_vel)  # the tilt reference needs v_GNSS
    st = qnav.quad_nav_state()
    out = qnav.new_estimate()
    qnav.set_quad_prior(st, out, (0.0, 0.0, 0.0), 0.0)
    log = np.zeros((t.size, qnav.EST.size))
    qnav.quad_nav_run(t, dt, instant, imu_s, mag_s, gnss_s, baro_s, prm, st, new_history(position), out, log)
    return log


def _rmse(x):
    return float(np.sqrt(np.mean(x ** 2))) if x.size else None


def replay_ulog(flight: datasets.UlogFlight, attitude: AttitudeFilterParams | None = None,
                latency: float = 0.0) -> dict:
    """Run the quadrotor navigation on a PX4 log; attitude errors (degrees) at PX4's attitude timestamps and
    local position / velocity errors (m, m/s) at its ``vehicle_local_position`` timestamps, where PX4 flags
    the quantity valid. ``latency`` s: how long before its log time a GNSS fix was measured."""
    est = ulog_navigation(flight, attitude, latency)
    q = np.ascontiguousarray(est[:, qnav.EST.q:qnav.EST.q + 4])
    # our estimate at each reference time: the last IMU sample at or before it
    idx = np.clip(np.searchsorted(flight.t, flight.ref_t, side="right") - 1, 0, len(flight.t) - 1)
    valid = (flight.ref_t >= flight.t[0] + 2.0) & np.all(np.isfinite(flight.ref_q), axis=1)
    ours = quats_to_euler_zyx(np.ascontiguousarray(q[idx]))
    ref = quats_to_euler_zyx(np.ascontiguousarray(flight.ref_q))
    err = np.degrees(np.angle(np.exp(1j * (ours - ref))))[valid]
    total = np.degrees([_angle(a, b) for a, b in zip(q[idx][valid], flight.ref_q[valid])])

    def stats(x):
        return {"rmse_deg": float(np.sqrt(np.mean(x ** 2))), "max_deg": float(np.max(np.abs(x)))}

    streams = {"imu": int(flight.t.size), "magnetometer": int(flight.mag_fresh.sum()),
               "barometer": 0 if flight.baro_alt is None else int(flight.baro_fresh.sum()),
               "gnss": 0 if flight.gnss_t is None else int(flight.gnss_t.size)}
    out = {"file": flight.name, "reference": flight.estimator, "samples": int(len(flight.t)),
           "reference_samples": int(valid.sum()), "duration_s": float(flight.t[-1] - flight.t[0]),
           "streams": streams}
    for i, name in enumerate(("roll", "pitch", "yaw")):
        out[name] = stats(err[:, i])
    out["total"] = stats(total)
    out["gyro_bias_rad_s"] = [float(b) for b in est[-1, qnav.EST.gyro_bias:qnav.EST.gyro_bias + 3]]
    out["position_valid_fraction"] = float(np.mean(est[:, qnav.EST.valid] > 0.0))
    series = {"att_t": flight.ref_t[valid], "att_ours": np.degrees(ours[valid]), "att_ref": np.degrees(ref[valid])}
    if flight.lpos_t is not None:
        li = np.clip(np.searchsorted(flight.t, flight.lpos_t, side="right") - 1, 0, len(flight.t) - 1)
        mine = np.column_stack([est[li, qnav.EST.p:qnav.EST.p + 3], est[li, qnav.EST.v:qnav.EST.v + 3]])
        d = mine - flight.lpos
        ok = flight.lpos_valid & (flight.lpos_t >= 2.0)[:, None]
        h_p, v_p, h_v, v_v = (ok[:, k] for k in range(4))
        out["position"] = {"horizontal_rmse_m": _rmse(np.hypot(d[h_p, 0], d[h_p, 1])),
                           "vertical_rmse_m": _rmse(d[v_p, 2]),
                           "reference_samples": [int(h_p.sum()), int(v_p.sum())]}
        out["velocity"] = {"horizontal_rmse_m_s": _rmse(np.hypot(d[h_v, 3], d[h_v, 4])),
                           "vertical_rmse_m_s": _rmse(d[v_v, 5]),
                           "reference_samples": [int(h_v.sum()), int(v_v.sum())]}
        series.update(lpos_t=flight.lpos_t, lpos_ours=mine, lpos_ref=np.where(flight.lpos_valid.repeat(
            [2, 1, 2, 1], axis=1), flight.lpos, np.nan))
    out["_series"] = series
    return out


def _angle(a, b):
    d = abs(float(np.dot(a, b))) / (np.linalg.norm(a) * np.linalg.norm(b))
    return 2.0 * math.acos(min(1.0, d))


def _ulog_figure(res, out_dir: Path) -> Path:
    from swarmgnc.io.figures import new_figure, save

    sr = res["_series"]
    rows = 3 if "lpos_t" in sr else 1
    fig, axes = new_figure(3, rows, size=(4.2, 2.6))
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax = axes[0, i]
        ax.plot(sr["att_t"], sr["att_ref"][:, i], color="k", lw=1.0, label=res["reference"])
        ax.plot(sr["att_t"], sr["att_ours"][:, i], color="tab:blue", lw=1.0, ls="--", label="swarmgnc navigation")
        ax.set_ylabel(f"{name} (deg)")
    if rows == 3:
        labels = ("x (m)", "y (m)", "z (m)", "vx (m/s)", "vy (m/s)", "vz (m/s)")
        for k in range(6):
            ax = axes[1 + k // 3, k % 3]
            ax.plot(sr["lpos_t"], sr["lpos_ref"][:, k], color="k", lw=1.0)
            ax.plot(sr["lpos_t"], sr["lpos_ours"][:, k], color="tab:blue", lw=1.0, ls="--")
            ax.set_ylabel(labels[k])
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
    for i in range(3):
        axes[rows - 1, i].set_xlabel("time (s)")
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[0, 1].set_title(f"{res['file']}: navigation vs {res['reference']} (PX4/pyulog sample log, BSD-3)")
    return save(fig, out_dir / "ulog_navigation.png")


def _public(res: dict) -> dict:
    return {k: v for k, v in res.items() if not k.startswith("_")}


def _with_figure(res: dict, out_dir: Path, figure) -> dict:
    """Draw ``figure(res, out_dir)`` into the prepared folder ``out_dir`` and return the public results with the
    figure's path."""
    fig = figure(res, out_dir)
    pub = _public(res)
    pub["figure"] = str(fig)
    return pub


def _cmd_ulog(args) -> int:
    flight = datasets.read_ulog(args.file)
    out_dir = prepare_out_dir(args.out)  # before the filter runs: a bad folder fails at once
    res = replay_ulog(flight)
    pub = _with_figure(res, out_dir, _ulog_figure)
    if args.json:
        print(json.dumps(pub))
        return 0
    st = pub["streams"]
    print(f"{flight.name}: {pub['duration_s']:.1f} s; samples: IMU {st['imu']}, magnetometer {st['magnetometer']}, "
          f"barometer {st['barometer']}, GNSS {st['gnss']}; reference {pub['reference']} "
          f"({pub['reference_samples']} attitude samples)")
    for name in ("roll", "pitch", "yaw", "total"):
        print(f"  {name:5s} RMSE {pub[name]['rmse_deg']:6.2f}°  max {pub[name]['max_deg']:6.2f}°")
    if "position" in pub:
        def fmt(x, unit):
            return "n/a (reference not valid)" if x is None else f"{x:.3f} {unit}"

        p, v = pub["position"], pub["velocity"]
        print(f"  position RMSE: horizontal {fmt(p['horizontal_rmse_m'], 'm')}, "
              f"vertical {fmt(p['vertical_rmse_m'], 'm')}")
        print(f"  velocity RMSE: horizontal {fmt(v['horizontal_rmse_m_s'], 'm/s')}, "
              f"vertical {fmt(v['vertical_rmse_m_s'], 'm/s')}")
        print(f"  position filter seeded for {100 * pub['position_valid_fraction']:.0f} % of the log"
              + ("" if st["gnss"] else " (no GNSS fix in the log: the estimate stays at the prior, the origin)"))
    print(f"  figure: {pub['figure']}")
    return 0


# ----------------------------------------------------------------------------------------- ROS bag


def imu_heading_increments(drive: datasets.RosbagDrive, at_t) -> np.ndarray:
    """Heading (rad, NED: about down) accumulated from the IMU gyro by the attitude filter, at ``at_t``.

    The filter (no magnetometer) gives the sensor→NED attitude whatever the mounting; the yaw rate
    of the vehicle is the world-vertical component of the bias-corrected gyro, R̂ (ω − b̂)."""
    f = AttitudeFilter(AttitudeFilterParams.robust())
    q, b = f.run(drive.imu_t, drive.imu_gyr, drive.imu_acc)
    rate = _down_rate(np.ascontiguousarray(q), np.ascontiguousarray(drive.imu_gyr - b))
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(drive.imu_t))])
    return np.interp(at_t, drive.imu_t, psi)


@njit
def _down_rate(Q, W):
    out = np.empty(Q.shape[0])
    for k in range(Q.shape[0]):
        out[k] = (quat_to_rot(Q[k]) @ W[k])[2]
    return out


def replay_rosbag(drive: datasets.RosbagDrive, params: OdometryFusionParams | None = None) -> dict:
    """Fused track (odometry + IMU heading + GPS) and two dead-reckoning baselines, scored against GPS."""
    t_gnss = float(np.median(np.diff(drive.gps_t)))
    if params is None:
        params = OdometryFusionParams(t_gnss=t_gnss, k_p=min(1.0, 0.9 / t_gnss), k_s=0.0)
    # wheel distance per odometry step: the pose increment along the odometry heading (signed)
    dxy = np.diff(drive.odom_xy, axis=0, prepend=drive.odom_xy[:1])
    ds = dxy[:, 0] * np.cos(drive.odom_yaw) + dxy[:, 1] * np.sin(drive.odom_yaw)
    psi_imu = imu_heading_increments(drive, drive.odom_t)
    dpsi_imu = np.diff(psi_imu, prepend=psi_imu[0])
    # ROS odometry yaw is counter-clockwise about z up; NED heading turns the other way
    dpsi_wheel = -np.diff(np.unwrap(drive.odom_yaw), prepend=drive.odom_yaw[0])
    gps = drive.gps_ned[:, :2]

    tracks = {}
    fused = OdometryFusion(params)
    tracks["fused"] = fused.run(drive.odom_t, ds, dpsi_imu, drive.gps_t, gps)
    # dead reckoning: start at the first fix, heading from the first track_len metres of GPS track,
    # then no GPS at all (k_p = k_h = 0; the first heading match is always applied in full)
    dr = dict(k_p=0.0, k_s=0.0, k_h=0.0, t_gnss=t_gnss, gate=1e12, v_min=params.v_min, track_len=params.track_len)
    tracks["odometry_imu_heading"] = OdometryFusion(OdometryFusionParams(**dr)).run(
        drive.odom_t, ds, dpsi_imu, drive.gps_t, gps)
    tracks["odometry_only"] = OdometryFusion(OdometryFusionParams(**dr)).run(
        drive.odom_t, ds, dpsi_wheel, drive.gps_t, gps)

    res = {"file": drive.name, "duration_s": float(drive.odom_t[-1] - drive.odom_t[0]),
           "gps_fixes": int(len(drive.gps_t)),
           "odometry_path_m": float(np.sum(np.abs(ds))),
           "gps_path_m": float(np.sum(np.linalg.norm(np.diff(gps, axis=0), axis=1))),
           "origin_lat_lon_h": list(drive.origin), "k_p": params.k_p, "t_gnss_s": t_gnss}
    for name, tr in tracks.items():
        x = np.interp(drive.gps_t, tr[:, 0], tr[:, 1])
        y = np.interp(drive.gps_t, tr[:, 0], tr[:, 2])
        d = np.hypot(x - gps[:, 0], y - gps[:, 1])
        res[name] = {"mean_dist_to_gps_m": float(d.mean()), "rms_dist_to_gps_m": float(np.sqrt(np.mean(d ** 2))),
                     "max_dist_to_gps_m": float(d.max()), "final_dist_to_gps_m": float(d[-1])}
    res["fused"]["scale"] = fused.scale
    res["_tracks"] = tracks
    res["_gps"] = gps
    return res


def _rosbag_figure(res, out_dir: Path) -> Path:
    from swarmgnc.io.figures import new_figure, save, top_view

    fig, axes = new_figure(1, 1, size=(7.0, 7.0))
    ax = axes[0, 0]
    gps = res["_gps"]
    ax.plot(gps[:, 1], gps[:, 0], ".", ms=2.5, color="0.5", label="GPS fixes")
    styles = {"fused": dict(color="tab:blue", lw=1.5, label="fused (odometry + IMU heading + GPS)"),
              "odometry_imu_heading": dict(color="tab:green", lw=1.0, label="dead reckoning, IMU heading"),
              "odometry_only": dict(color="tab:red", lw=1.0, label="dead reckoning, wheel odometry only")}
    for name, st in styles.items():
        tr = res["_tracks"][name]
        top_view(ax, tr[:, 1], tr[:, 2], **st)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{res['file']} (robot_localization test data, BSD-3)")
    return save(fig, out_dir / "rosbag_map.png")


def _cmd_rosbag(args) -> int:
    drive = datasets.read_rosbag(args.file)
    out_dir = prepare_out_dir(args.out)
    res = replay_rosbag(drive)
    pub = _with_figure(res, out_dir, _rosbag_figure)
    if args.json:
        print(json.dumps(pub))
        return 0
    print(f"{drive.name}: {pub['duration_s']:.0f} s, {pub['gps_fixes']} GPS fixes, odometry path "
          f"{pub['odometry_path_m']:.0f} m, GPS path {pub['gps_path_m']:.0f} m")
    for name in ("fused", "odometry_imu_heading", "odometry_only"):
        r = pub[name]
        print(f"  {name:22s} distance to GPS: mean {r['mean_dist_to_gps_m']:6.2f} m  rms {r['rms_dist_to_gps_m']:6.2f} m"
              f"  max {r['max_dist_to_gps_m']:6.2f} m  final {r['final_dist_to_gps_m']:6.2f} m")
    print(f"  figure: {pub['figure']}")
    return 0


# -------------------------------------------------------------------------------------------- CLI


def add_commands(subparsers) -> None:
    rp = subparsers.add_parser("replay", help="run the navigation filters on recorded data")
    sub = rp.add_subparsers(dest="replay", metavar="KIND", required=True)

    p = sub.add_parser("broad", help="attitude filter on BROAD trials vs vqf, Madgwick, Mahony")
    p.add_argument("files", nargs="+", metavar="FILE", help="BROAD HDF5 trial(s)")
    p.add_argument("--json", action="store_true", help='print {"rows": [...]} instead of a table')
    p.add_argument("--only-swarmgnc", action="store_true", help="skip the peer filters")
    p.set_defaults(handler=_cmd_broad)

    p = sub.add_parser("ulog", help="quadrotor navigation on a PX4 ULog vs PX4's own estimate")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--out", default="runs/replay-ulog", help="figure folder (default: %(default)s)")
    p.set_defaults(handler=_cmd_ulog)

    p = sub.add_parser("rosbag", help="ground-robot fusion on a ROS 1 bag (odometry + IMU + GPS)")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--out", default="runs/replay-rosbag", help="figure folder (default: %(default)s)")
    p.set_defaults(handler=_cmd_rosbag)


__all__ = ["add_commands", "run_broad_trial", "replay_ulog", "replay_rosbag"]

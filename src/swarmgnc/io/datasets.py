"""Readers for recorded datasets: timestamped sensor streams for the navigation filters.

* ``read_broad(path)``: a BROAD trial (HDF5; Laidig et al., Data 6(7), 2021, CC BY 4.0). Sensor axes
  as recorded (a z-up body), reference ``opt_quat`` body→ENU.
* ``read_ulog(path)``: a PX4 ULog (pyulog): ``sensor_combined`` (gyro, accelerometer, magnetometer,
  baro), ``vehicle_gps_position`` (GNSS, to local NED about the first 3-D fix) and PX4's own estimate
  ``vehicle_attitude`` (body FRD→NED) and ``vehicle_local_position`` as the reference; the estimator that
  wrote it is named from ``SYS_MC_EST_GROUP`` (the sample log's is LPE + attitude_estimator_q, not EKF2).
* ``read_rosbag(path)``: a ROS 1 bag (rosbags) with ``/imu/data`` (sensor_msgs/Imu), a wheel odometry
  topic (nav_msgs/Odometry) and ``/fix`` (sensor_msgs/NavSatFix). GPS fixes are converted once, here,
  to local NED about the first valid fix (pymap3d).

Times are float seconds from the first sample of the file. A file that is not what its reader expects
(wrong format, missing datasets/topics/fields, truncated) raises ``UserError("<file>: <problem>")``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit
from swarmgnc.core.rotations import quat_conj, quat_mul

# body→NED to body→ENU: the NED→ENU rotation (x_E = y_N, y_E = x_N, z_E = −z_N), 180° about (1, 1, 0)/√2
Q_ENU_FROM_NED = np.array([0.0, 1.0 / np.sqrt(2.0), 1.0 / np.sqrt(2.0), 0.0])


@dataclass(frozen=True)
class BroadTrial:
    """One BROAD trial. ``t`` s; ``gyr`` rad/s, ``acc`` m/s², ``mag`` µT (N, 3), sensor axes;
    ``opt_quat`` (N, 4) body→ENU, scalar first, NaN where markers were lost; ``opt_pos`` m;
    ``movement`` (N,) bool, the samples that are scored; ``rate`` Hz."""

    name: str
    rate: float
    t: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    opt_quat: np.ndarray
    opt_pos: np.ndarray
    movement: np.ndarray


@dataclass(frozen=True)
class UlogFlight:
    """Sensor samples and PX4's own estimate from a ULog; every ``*_t`` in s from the first IMU sample.

    IMU (``sensor_combined``, autopilot body frame FRD): ``t`` (N,), ``gyr`` rad/s, ``acc`` m/s², ``mag`` gauss
    (N, 3); ``mag_fresh`` (N,) bool marks rows with a new magnetometer sample. Barometer: ``baro_alt`` m (up)
    (N,) and ``baro_fresh`` (N,) bool, or None where the log has no barometer samples. GNSS
    (``vehicle_gps_position``), or None: ``gnss_t`` (K,), ``gnss_ned`` (K, 3) m about the first 3-D fix,
    ``gnss_vel`` (K, 3) NED m/s (NaN if not reported), ``gnss_fix`` (K,) fix type, ``gnss_nsat``, ``gnss_hdop``.
    Reference: ``ref_t`` (M,) s, ``ref_q`` (M, 4) ``vehicle_attitude`` body→NED, scalar first;
    ``lpos_t`` (L,), ``lpos`` (L, 6) ``vehicle_local_position`` x, y, z, vx, vy, vz (NED), ``lpos_valid``
    (L, 4) bool its xy, z, vxy, vz validity flags (None without the topic). ``estimator``: which PX4 estimator
    wrote the reference (from ``SYS_MC_EST_GROUP``)."""

    name: str
    t: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    mag_fresh: np.ndarray
    baro_alt: np.ndarray | None
    ref_t: np.ndarray
    ref_q: np.ndarray
    baro_fresh: np.ndarray | None = None
    gnss_t: np.ndarray | None = None
    gnss_ned: np.ndarray | None = None
    gnss_vel: np.ndarray | None = None
    gnss_fix: np.ndarray | None = None
    gnss_nsat: np.ndarray | None = None
    gnss_hdop: np.ndarray | None = None
    lpos_t: np.ndarray | None = None
    lpos: np.ndarray | None = None
    lpos_valid: np.ndarray | None = None
    estimator: str = "PX4"


@dataclass(frozen=True)
class RosbagDrive:
    """A ground-robot drive from a ROS 1 bag. All ``*_t`` in s from the bag's first message.

    IMU (sensor frame, as recorded): ``imu_gyr`` rad/s, ``imu_acc`` m/s², ``imu_q`` the IMU's own
    orientation (ROS convention, scalar first here). Odometry (ROS odom frame, z up): ``odom_xy`` m,
    ``odom_yaw`` rad (counter-clockwise), ``odom_v`` m/s (forward), ``odom_w`` rad/s (z up).
    GPS: ``gps_ned`` (K, 3) m about ``origin`` = (lat°, lon°, h m) of the first valid fix;
    ``gps_sigma_h`` (K,) m from the reported covariance (NaN if unknown); ``gps_status`` (K,) int."""

    name: str
    imu_t: np.ndarray
    imu_gyr: np.ndarray
    imu_acc: np.ndarray
    imu_q: np.ndarray
    odom_t: np.ndarray
    odom_xy: np.ndarray
    odom_yaw: np.ndarray
    odom_v: np.ndarray
    odom_w: np.ndarray
    gps_t: np.ndarray
    gps_ned: np.ndarray
    gps_sigma_h: np.ndarray
    gps_status: np.ndarray
    origin: tuple[float, float, float]


def _existing(path) -> Path:
    p = Path(path)
    if not p.exists():
        raise UserError(f"{p}: no such file")
    if not p.is_file():
        raise UserError(f"{p}: not a file")
    return p


# ---------------------------------------------------------------------------------------------- BROAD

_BROAD_FIELDS = ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "opt_pos", "movement")


def read_broad(path) -> BroadTrial:
    """Read a BROAD HDF5 trial (datasets ``imu_gyr``, ``imu_acc``, ``imu_mag``, ``opt_quat``,
    ``opt_pos``, ``movement``; attribute ``sampling_rate``)."""
    import h5py

    p = _existing(path)
    with open(p, "rb") as fh:
        signature = fh.read(8)
    if signature != b"\x89HDF\r\n\x1a\n":
        raise UserError(f"{p}: not an HDF5 file (bad signature)")
    try:
        f = h5py.File(p, "r")
    except OSError:
        raise UserError(f"{p}: truncated or corrupt HDF5 file (cannot be opened)") from None
    try:
        with f:
            missing = [k for k in _BROAD_FIELDS if k not in f]
            if missing:
                raise UserError(f"{p}: not a BROAD trial, missing dataset(s) {', '.join(missing)}")
            if "sampling_rate" not in f.attrs:
                raise UserError(f"{p}: not a BROAD trial, missing attribute sampling_rate")
            not_data = [k for k in _BROAD_FIELDS if not isinstance(f[k], h5py.Dataset)]
            if not_data:
                raise UserError(f"{p}: not a BROAD trial, {not_data[0]} is a group, not a dataset")
            try:
                rate = float(np.asarray(f.attrs["sampling_rate"]).ravel()[0])
            except (ValueError, TypeError, IndexError):
                raise UserError(f"{p}: attribute sampling_rate is not a number") from None
            try:
                data = {k: np.asarray(f[k][()]) for k in _BROAD_FIELDS}
            except (OSError, KeyError, ValueError, TypeError) as exc:
                raise UserError(f"{p}: truncated or corrupt HDF5 data ({exc})") from None
    except OSError as exc:
        raise UserError(f"{p}: truncated or corrupt HDF5 file ({exc})") from None
    n = data["imu_gyr"].shape[0] if data["imu_gyr"].ndim == 2 else -1
    for k in ("imu_gyr", "imu_acc", "imu_mag", "opt_pos"):
        if data[k].shape != (n, 3):
            raise UserError(f"{p}: dataset {k} has shape {data[k].shape}, expected ({n}, 3)")
    if data["opt_quat"].shape != (n, 4):
        raise UserError(f"{p}: dataset opt_quat has shape {data['opt_quat'].shape}, expected ({n}, 4)")
    movement = data["movement"].reshape(-1).astype(bool)
    if movement.shape != (n,):
        raise UserError(f"{p}: dataset movement has {movement.size} samples, expected {n}")
    if not (rate > 0 and np.isfinite(rate)):
        raise UserError(f"{p}: sampling_rate must be positive, got {rate}")
    if n < 2:
        raise UserError(f"{p}: too few samples ({n})")
    for k in ("imu_gyr", "imu_acc", "imu_mag"):
        if not np.all(np.isfinite(data[k])):
            raise UserError(f"{p}: dataset {k} contains non-finite values")
    if not movement.any():
        raise UserError(f"{p}: dataset movement marks no sample: nothing to score")
    return BroadTrial(
        name=p.stem,
        rate=rate,
        t=np.arange(n) / rate,
        gyr=np.ascontiguousarray(data["imu_gyr"], float),
        acc=np.ascontiguousarray(data["imu_acc"], float),
        mag=np.ascontiguousarray(data["imu_mag"], float),
        opt_quat=np.ascontiguousarray(data["opt_quat"], float),
        opt_pos=np.ascontiguousarray(data["opt_pos"], float),
        movement=movement,
    )


@njit
def _left_multiply(a, Q, out):
    for k in range(Q.shape[0]):
        out[k] = quat_mul(a, Q[k])


def left_multiply(a, Q) -> np.ndarray:
    """a ⊗ Q[k] for each row of Q (N, 4): a change of world frame."""
    Q = np.ascontiguousarray(Q, float)
    out = np.empty_like(Q)
    _left_multiply(np.asarray(a, float), Q, out)
    return out


def ned_to_enu(q_ned) -> np.ndarray:
    """Body→NED quaternions (N, 4) to body→ENU (the body frame is unchanged)."""
    return left_multiply(Q_ENU_FROM_NED, q_ned)


@njit
def _error_quats(qe, qr, out):
    for k in range(qe.shape[0]):
        out[k] = quat_mul(qe[k], quat_conj(qr[k]))


def broad_rmse(q_est, q_ref, movement) -> dict:
    """BROAD's metric (data README): e = q_est ⊗ q_ref⁻¹ (both body→ENU); total 2·acos|e_w|,
    heading 2·atan(|e_z|/|e_w|), inclination 2·acos√(e_w² + e_z²); RMSE in degrees over the
    ``movement`` samples with finite ground truth. No offset is removed."""
    q_est = np.ascontiguousarray(q_est, float)
    q_ref = np.ascontiguousarray(q_ref, float)
    ok = np.asarray(movement, bool) & np.all(np.isfinite(q_ref), axis=1) & np.all(np.isfinite(q_est), axis=1)
    if not ok.any():
        return {"total_rmse_deg": float("nan"), "heading_rmse_deg": float("nan"), "inclination_rmse_deg": float("nan")}
    e = np.empty((int(ok.sum()), 4))
    _error_quats(np.ascontiguousarray(q_est[ok]), np.ascontiguousarray(q_ref[ok]), e)
    w = np.abs(e[:, 0])
    total = 2.0 * np.arccos(np.clip(w, 0.0, 1.0))
    heading = 2.0 * np.arctan(np.abs(e[:, 3]) / np.maximum(w, 1e-300))
    incl = 2.0 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0.0, 1.0))

    def rmse(x):
        return float(np.degrees(np.sqrt(np.mean(x ** 2))))

    return {"total_rmse_deg": rmse(total), "heading_rmse_deg": rmse(heading), "inclination_rmse_deg": rmse(incl)}


# ----------------------------------------------------------------------------------------------- ULog


def _ulog_topic(ulog, p, name, required=True):
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return d.data
    if not required:
        return None
    raise UserError(f"{p}: ULog has no topic {name}")


def _ulog_field(data, p, topic, field):
    if field not in data:
        raise UserError(f"{p}: ULog topic {topic} has no field {field}")
    return np.asarray(data[field], float)


def _ulog_ends_cleanly(p: Path) -> bool:
    """Walk the ULog message headers (uint16 size, uint8 type): False if the last message is cut off."""
    data = p.read_bytes()
    pos = 16  # file header: magic (7), version (1), timestamp (8)
    n = len(data)
    while pos + 3 <= n:
        size = data[pos] | (data[pos + 1] << 8)
        pos += 3 + size
    return pos == n


# PX4 marks a sensor_combined stream that has no sample with this relative timestamp (RELATIVE_TIMESTAMP_INVALID)
_ULOG_NO_SAMPLE = 2147483647
# SYS_MC_EST_GROUP of the PX4 releases that had it
_PX4_ESTIMATORS = {0: "PX4 INAV + attitude_estimator_q", 1: "PX4 LPE + attitude_estimator_q", 2: "PX4 EKF2"}
_ULOG_TOPICS = ["sensor_combined", "vehicle_attitude", "vehicle_local_position", "vehicle_gps_position"]


def _ulog_baro(sc, n):
    """Barometer altitude and new-sample flags from ``sensor_combined``, or (None, None) without samples."""
    if "baro_alt_meter" not in sc:
        return None, None
    alt = np.asarray(sc["baro_alt_meter"], float)
    rel = np.asarray(sc["baro_timestamp_relative"]) if "baro_timestamp_relative" in sc else np.zeros(n)
    has = rel != _ULOG_NO_SAMPLE
    if not has.any():
        return None, None
    fresh = has.copy()
    fresh[1:] &= alt[1:] != alt[:-1]
    return alt, fresh


def _ulog_gnss(gp, p, t0):
    """``vehicle_gps_position`` as NED about its first 3-D fix (None if the topic is absent or has no fix)."""
    if gp is None:
        return None
    fix = _ulog_field(gp, p, "vehicle_gps_position", "fix_type")
    ok = fix >= 3
    if not ok.any():
        return None
    import pymap3d

    lat = _ulog_field(gp, p, "vehicle_gps_position", "lat") * 1e-7
    lon = _ulog_field(gp, p, "vehicle_gps_position", "lon") * 1e-7
    alt = _ulog_field(gp, p, "vehicle_gps_position", "alt") * 1e-3
    k0 = int(np.argmax(ok))
    ned = np.column_stack(pymap3d.geodetic2ned(lat, lon, alt, lat[k0], lon[k0], alt[k0]))
    vel = np.full((fix.size, 3), np.nan)
    if gp.get("vel_ned_valid") is not None and "vel_n_m_s" in gp:
        good = np.asarray(gp["vel_ned_valid"]) > 0
        for i, f in enumerate(("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")):
            vel[good, i] = np.asarray(gp[f], float)[good]
    hdop = np.asarray(gp["hdop"], float) if "hdop" in gp else np.full(fix.size, np.nan)
    nsat = np.asarray(gp["satellites_used"], float) if "satellites_used" in gp else np.full(fix.size, np.nan)
    t = _ulog_field(gp, p, "vehicle_gps_position", "timestamp") * 1e-6 - t0
    return t, ned, vel, fix, nsat, hdop


def read_ulog(path) -> UlogFlight:
    """Read a PX4 ULog: ``sensor_combined`` (gyro_rad, accelerometer_m_s2, magnetometer_ga, baro_alt_meter
    where its samples exist), ``vehicle_gps_position`` if present, and PX4's own estimate
    ``vehicle_attitude`` (q) and, if present, ``vehicle_local_position`` as the reference."""
    from pyulog import ULog

    p = _existing(path)
    with open(p, "rb") as fh:
        head = fh.read(7)
    if head != b"ULog\x01\x12\x35":
        raise UserError(f"{p}: not a ULog file (bad header)")
    if not _ulog_ends_cleanly(p):
        raise UserError(f"{p}: truncated ULog (the last message is cut off)")
    try:
        ulog = ULog(str(p), _ULOG_TOPICS)
    except Exception as exc:  # pyulog raises many kinds on corrupt input
        raise UserError(f"{p}: corrupt ULog ({exc.__class__.__name__}: {exc})") from None
    sc = _ulog_topic(ulog, p, "sensor_combined")
    va = _ulog_topic(ulog, p, "vehicle_attitude")
    ts = _ulog_field(sc, p, "sensor_combined", "timestamp") * 1e-6
    gyr = np.column_stack([_ulog_field(sc, p, "sensor_combined", f"gyro_rad[{i}]") for i in range(3)])
    acc = np.column_stack([_ulog_field(sc, p, "sensor_combined", f"accelerometer_m_s2[{i}]") for i in range(3)])
    mag = np.column_stack([_ulog_field(sc, p, "sensor_combined", f"magnetometer_ga[{i}]") for i in range(3)])
    rt = _ulog_field(va, p, "vehicle_attitude", "timestamp") * 1e-6
    rq = np.column_stack([_ulog_field(va, p, "vehicle_attitude", f"q[{i}]") for i in range(4)])
    if ts.size < 10 or rt.size < 2:
        raise UserError(f"{p}: too few samples (sensor_combined {ts.size}, vehicle_attitude {rt.size})")
    # the magnetometer is logged at the IMU rate but only changes at its own rate: flag new samples
    fresh = np.ones(ts.size, dtype=bool)
    fresh[1:] = np.any(np.diff(mag, axis=0) != 0.0, axis=1)
    baro, baro_fresh = _ulog_baro(sc, ts.size)
    t0 = ts[0]
    gn = _ulog_gnss(_ulog_topic(ulog, p, "vehicle_gps_position", required=False), p, t0)
    lp = _ulog_topic(ulog, p, "vehicle_local_position", required=False)
    lpos_t = lpos = lpos_valid = None
    if lp is not None:
        lpos_t = _ulog_field(lp, p, "vehicle_local_position", "timestamp") * 1e-6 - t0
        lpos = np.column_stack([_ulog_field(lp, p, "vehicle_local_position", f)
                                for f in ("x", "y", "z", "vx", "vy", "vz")])
        lpos_valid = np.column_stack([_ulog_field(lp, p, "vehicle_local_position", f) > 0
                                      for f in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid")])
    group = ulog.initial_parameters.get("SYS_MC_EST_GROUP")
    return UlogFlight(
        name=p.stem,
        t=ts - t0,
        gyr=np.ascontiguousarray(gyr),
        acc=np.ascontiguousarray(acc),
        mag=np.ascontiguousarray(mag),
        mag_fresh=fresh,
        baro_alt=baro,
        ref_t=rt - t0,
        ref_q=np.ascontiguousarray(rq),
        baro_fresh=baro_fresh,
        gnss_t=None if gn is None else gn[0],
        gnss_ned=None if gn is None else gn[1],
        gnss_vel=None if gn is None else gn[2],
        gnss_fix=None if gn is None else gn[3],
        gnss_nsat=None if gn is None else gn[4],
        gnss_hdop=None if gn is None else gn[5],
        lpos_t=lpos_t,
        lpos=lpos,
        lpos_valid=lpos_valid,
        estimator=_PX4_ESTIMATORS.get(int(group), "PX4") if group is not None else "PX4",
    )


# -------------------------------------------------------------------------------------------- ROS bag

_ODOM_TOPICS = ("/husky_velocity_controller/odom", "/odometry/wheel", "/odom", "/jackal_velocity_controller/odom")


def read_rosbag(path, imu_topic: str = "/imu/data", odom_topic: str | None = None,
                fix_topic: str = "/fix") -> RosbagDrive:
    """Read a ROS 1 bag with an IMU, wheel odometry and GPS fixes (``odom_topic`` None = the first of
    the usual names present)."""
    from rosbags.highlevel import AnyReader

    p = _existing(path)
    with open(p, "rb") as fh:
        head = fh.read(13)
    if head != b"#ROSBAG V2.0\n":
        raise UserError(f"{p}: not a ROS 1 bag (bad header)")
    try:
        reader = AnyReader([p])
        reader.open()
    except Exception as exc:  # rosbags raises its own error types on corrupt input
        raise UserError(f"{p}: truncated or corrupt ROS bag ({exc.__class__.__name__}: {exc})") from None
    try:
        topics = {c.topic for c in reader.connections}
        if odom_topic is None:
            odom_topic = next((t for t in _ODOM_TOPICS if t in topics), None)
            if odom_topic is None:
                raise UserError(f"{p}: ROS bag has no wheel odometry topic (looked for {', '.join(_ODOM_TOPICS)})")
        for topic in (imu_topic, odom_topic, fix_topic):
            if topic not in topics:
                raise UserError(f"{p}: ROS bag has no topic {topic}")
        imu, odom, fix = [], [], []
        wanted = [c for c in reader.connections if c.topic in (imu_topic, odom_topic, fix_topic)]
        for con, _, raw in reader.messages(connections=wanted):
            m = reader.deserialize(raw, con.msgtype)
            ts = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
            if con.topic == imu_topic:
                w, a, q = m.angular_velocity, m.linear_acceleration, m.orientation
                imu.append((ts, w.x, w.y, w.z, a.x, a.y, a.z, q.w, q.x, q.y, q.z))
            elif con.topic == odom_topic:
                pp, qq = m.pose.pose.position, m.pose.pose.orientation
                yaw = np.arctan2(2.0 * (qq.w * qq.z + qq.x * qq.y), 1.0 - 2.0 * (qq.y ** 2 + qq.z ** 2))
                odom.append((ts, pp.x, pp.y, yaw, m.twist.twist.linear.x, m.twist.twist.angular.z))
            else:
                cov = np.asarray(m.position_covariance, float)
                sig = float(np.sqrt(0.5 * (cov[0] + cov[4]))) if cov.size == 9 and cov[0] > 0 else np.nan
                fix.append((ts, m.latitude, m.longitude, m.altitude, m.status.status, sig))
    except UserError:
        raise
    except Exception as exc:
        raise UserError(f"{p}: truncated or corrupt ROS bag ({exc.__class__.__name__}: {exc})") from None
    finally:
        reader.close()
    for name, rows in (("IMU", imu), ("odometry", odom), ("GPS", fix)):
        if len(rows) < 2:
            raise UserError(f"{p}: too few {name} messages ({len(rows)})")
    imu_a = np.array(sorted(imu))
    odom_a = np.array(sorted(odom))
    fix_a = np.array(sorted(fix))
    fix_a = fix_a[np.isfinite(fix_a[:, 1]) & np.isfinite(fix_a[:, 2]) & (fix_a[:, 4] >= 0)]
    if len(fix_a) < 2:
        raise UserError(f"{p}: fewer than two valid GPS fixes")
    t0 = min(imu_a[0, 0], odom_a[0, 0], fix_a[0, 0])
    import pymap3d

    lat0, lon0, h0 = fix_a[0, 1], fix_a[0, 2], fix_a[0, 3]
    n, e, d = pymap3d.geodetic2ned(fix_a[:, 1], fix_a[:, 2], fix_a[:, 3], lat0, lon0, h0)
    return RosbagDrive(
        name=p.stem,
        imu_t=imu_a[:, 0] - t0,
        imu_gyr=np.ascontiguousarray(imu_a[:, 1:4]),
        imu_acc=np.ascontiguousarray(imu_a[:, 4:7]),
        imu_q=np.ascontiguousarray(imu_a[:, 7:11]),
        odom_t=odom_a[:, 0] - t0,
        odom_xy=np.ascontiguousarray(odom_a[:, 1:3]),
        odom_yaw=odom_a[:, 3],
        odom_v=odom_a[:, 4],
        odom_w=odom_a[:, 5],
        gps_t=fix_a[:, 0] - t0,
        gps_ned=np.column_stack([n, e, d]),
        gps_sigma_h=fix_a[:, 5],
        gps_status=fix_a[:, 4].astype(int),
        origin=(float(lat0), float(lon0), float(h0)),
    )

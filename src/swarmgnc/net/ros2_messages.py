"""The ROS 2 messages swarmgnc puts on the wire, built from its own conventions and CDR-encoded by rosbags.

Each ``<name>_msg(**fields)`` builds a message from swarmgnc quantities (NED/FRD, Hamilton scalar-first,
SI units) and ``<name>_fields(msg)`` gives those fields back, so ``imu_msg(**imu_fields(m))`` rebuilds ``m``.
Frames follow REP 103/105 (module ``frames``); which frame each topic carries is in docs/network.md.
Stamps are integer nanoseconds (simulated time under /clock, else the Unix epoch) to keep them exact.
Types and RIHS01 hashes come from rosbags' ROS 2 Jazzy store, the distro whose peers we talk to.
"""

from __future__ import annotations

import math

import numpy as np
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from swarmgnc.core.errors import UserError
from swarmgnc.net import frames

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_T = TYPESTORE.types

IMU = "sensor_msgs/msg/Imu"
MAGNETIC_FIELD = "sensor_msgs/msg/MagneticField"
NAV_SAT_FIX = "sensor_msgs/msg/NavSatFix"
FLUID_PRESSURE = "sensor_msgs/msg/FluidPressure"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
CLOCK = "rosgraph_msgs/msg/Clock"
STRING = "std_msgs/msg/String"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
TYPES = (IMU, MAGNETIC_FIELD, NAV_SAT_FIX, FLUID_PRESSURE, POSE_STAMPED, TWIST_STAMPED, WRENCH_STAMPED,
         ODOMETRY, CLOCK, STRING, FLOAT64_MULTI_ARRAY)

_S = math.sqrt(0.5)
CDR_LE_HEADER = b"\x00\x01\x00\x00"  # encapsulation: plain CDR, little-endian


class MessageError(ValueError):
    """A received payload that is not a valid CDR encoding of its declared type."""


def type_hash(ros_type: str) -> str:
    """The RIHS01 hash rmw_zenoh puts in keys and tokens."""
    if ros_type not in _T:
        raise UserError(f"unknown ROS 2 type {ros_type!r} (not in rosbags' Jazzy store)")
    return TYPESTORE.hash_rihs01(ros_type)


def encode(msg) -> bytes:
    """CDR bytes (with the 4-byte encapsulation header) of a rosbags message."""
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


def decode(raw, ros_type: str):
    """The message in ``raw``; MessageError (one line) if it is not a complete ``ros_type``."""
    raw = bytes(raw)
    if raw[:4] != CDR_LE_HEADER:
        raise MessageError(f"{ros_type}: payload does not start with the little-endian CDR header 00 01 00 00")
    try:
        msg = TYPESTORE.deserialize_cdr(raw, ros_type)
    except (SerdeError, ValueError, IndexError, UnicodeDecodeError) as exc:
        raise MessageError(f"{ros_type}: malformed CDR payload of {len(raw)} bytes ({exc})") from None
    return msg


# ---- builtins ------------------------------------------------------------------------------------------
def _time(t_ns: int):
    if isinstance(t_ns, bool) or not isinstance(t_ns, int | np.integer) or not 0 <= t_ns < 2**31 * 10**9:
        raise UserError(f"a stamp must be a non-negative integer number of nanoseconds below 2^31 s, got {t_ns!r}")
    sec, nsec = divmod(int(t_ns), 10**9)
    return _T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def _ns(stamp) -> int:
    return stamp.sec * 10**9 + stamp.nanosec


def seconds_to_ns(t: float) -> int:
    """A swarmgnc time (float seconds) as the integer nanoseconds stamps carry."""
    if not np.isfinite(t) or t < 0:
        raise UserError(f"a time must be finite and non-negative, got {t!r}")
    return round(t * 1e9)


def _header(t_ns: int, frame_id: str):
    if not isinstance(frame_id, str) or not frame_id:
        raise UserError(f"frame_id must be a non-empty string, got {frame_id!r}")
    return _T["std_msgs/msg/Header"](stamp=_time(t_ns), frame_id=frame_id)


def _v3(a):
    return _T["geometry_msgs/msg/Vector3"](x=float(a[0]), y=float(a[1]), z=float(a[2]))


def _point(a):
    return _T["geometry_msgs/msg/Point"](x=float(a[0]), y=float(a[1]), z=float(a[2]))


def _arr(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def _quat_msg(q_wxyz):
    x, y, z, w = frames.quat_ned_frd_to_enu_flu(q_wxyz)
    return _T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _quat_back(q) -> np.ndarray:
    return frames.quat_enu_flu_to_ned_frd((q.x, q.y, q.z, q.w))


def _pose(position_ned, attitude):
    return _T["geometry_msgs/msg/Pose"](position=_point(frames.ned_to_enu(position_ned)), orientation=_quat_msg(attitude))


_ZERO3 = np.zeros((3, 3))
_UNKNOWN = np.r_[-1.0, np.zeros(8)]  # sensor_msgs: covariance[0] = -1 means "this field is not provided"


def _flat(c) -> np.ndarray:
    return np.ascontiguousarray(c, dtype=np.float64).reshape(9)


def _c3(flat) -> np.ndarray:
    return np.asarray(flat, dtype=float).reshape(3, 3)


# ---- sensor_msgs ------------------------------------------------------------------------------------
def imu_msg(t_ns: int, frame_id: str, gyro, accel, attitude=None,
            gyro_cov=_ZERO3, accel_cov=_ZERO3, attitude_cov=_ZERO3):
    """Imu in the body's FLU frame: ω (rad/s) and specific force (m/s², +g up at rest); ``attitude`` (w, x, y, z,
    body→NED) as body→ENU, or no orientation (covariance[0] = −1) when None. The attitude covariance is
    of the rotation about the world axes (ENU), the others about the body's."""
    if attitude is None:
        orientation, orientation_cov = _T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0), _UNKNOWN
    else:
        orientation, orientation_cov = _quat_msg(attitude), _flat(frames.world_cov_ned_to_enu(attitude_cov))
    return _T[IMU](
        header=_header(t_ns, frame_id), orientation=orientation, orientation_covariance=orientation_cov,
        angular_velocity=_v3(frames.frd_to_flu(gyro)),
        angular_velocity_covariance=_flat(frames.body_cov_frd_to_flu(gyro_cov)),
        linear_acceleration=_v3(frames.frd_to_flu(accel)),
        linear_acceleration_covariance=_flat(frames.body_cov_frd_to_flu(accel_cov)))


def imu_fields(msg) -> dict:
    has_attitude = msg.orientation_covariance[0] != -1.0
    return dict(
        t_ns=_ns(msg.header.stamp), frame_id=msg.header.frame_id,
        gyro=frames.flu_to_frd(_arr(msg.angular_velocity)), accel=frames.flu_to_frd(_arr(msg.linear_acceleration)),
        attitude=_quat_back(msg.orientation) if has_attitude else None,
        gyro_cov=frames.body_cov_flu_to_frd(msg.angular_velocity_covariance),
        accel_cov=frames.body_cov_flu_to_frd(msg.linear_acceleration_covariance),
        attitude_cov=frames.world_cov_enu_to_ned(msg.orientation_covariance) if has_attitude else _ZERO3)


def magnetic_field_msg(t_ns: int, frame_id: str, field, field_cov=_ZERO3):
    """MagneticField in the body's FLU frame, tesla (swarmgnc's magnetometer output, FRD)."""
    return _T[MAGNETIC_FIELD](header=_header(t_ns, frame_id), magnetic_field=_v3(frames.frd_to_flu(field)),
                              magnetic_field_covariance=_flat(frames.body_cov_frd_to_flu(field_cov)))


def magnetic_field_fields(msg) -> dict:
    return dict(t_ns=_ns(msg.header.stamp), frame_id=msg.header.frame_id,
                field=frames.flu_to_frd(_arr(msg.magnetic_field)),
                field_cov=frames.body_cov_flu_to_frd(msg.magnetic_field_covariance))


def nav_sat_fix_msg(t_ns: int, frame_id: str, latitude: float, longitude: float, altitude: float,
                    fix: bool = True, position_cov=None):
    """NavSatFix: WGS-84 degrees and metres (ellipsoidal altitude); ``position_cov`` (NED, m²) as ENU, or
    unknown when None. No fix: status NO_FIX and NaN position, as sensor_msgs documents."""
    status = _T["sensor_msgs/msg/NavSatStatus"]
    st = status(status=status.STATUS_FIX if fix else status.STATUS_NO_FIX, service=status.SERVICE_GPS)
    known = position_cov is not None
    cov = _flat(frames.world_cov_ned_to_enu(position_cov)) if known else np.zeros(9)
    lla = (latitude, longitude, altitude) if fix else (np.nan,) * 3
    return _T[NAV_SAT_FIX](header=_header(t_ns, frame_id), status=st, latitude=float(lla[0]),
                           longitude=float(lla[1]), altitude=float(lla[2]), position_covariance=cov,
                           position_covariance_type=3 if known else 0)  # KNOWN / UNKNOWN


def nav_sat_fix_fields(msg) -> dict:
    fix = msg.status.status >= 0
    known = msg.position_covariance_type != 0
    return dict(t_ns=_ns(msg.header.stamp), frame_id=msg.header.frame_id, latitude=msg.latitude,
                longitude=msg.longitude, altitude=msg.altitude, fix=fix,
                position_cov=frames.world_cov_enu_to_ned(msg.position_covariance) if known else None)


def nav_sat_fix_from_ned(t_ns: int, frame_id: str, position, origin, fix: bool = True, position_cov=None):
    """NavSatFix of a NED position about the scenario's ``origin`` (lat °, lon °, alt m), the inverse of the
    geodetic → NED conversion swarmgnc applies at load time (pymap3d, WGS-84)."""
    import pymap3d

    n, e, d = frames.check_vec3(position, "a NED position") if fix else (0.0, 0.0, 0.0)
    lat, lon, alt = (float(x) for x in pymap3d.ned2geodetic(n, e, d, *origin))
    return nav_sat_fix_msg(t_ns, frame_id, lat, lon, alt, fix, position_cov)


def ned_of_nav_sat_fix(msg, origin) -> np.ndarray:
    """The NED position (m) about ``origin`` of a NavSatFix (NaN without a fix)."""
    import pymap3d

    if msg.status.status < 0:
        return np.full(3, np.nan)
    return np.array([float(x) for x in pymap3d.geodetic2ned(msg.latitude, msg.longitude, msg.altitude, *origin)])


def fluid_pressure_msg(t_ns: int, frame_id: str, pressure: float, variance: float = 0.0):
    """FluidPressure in pascal (sensor_msgs' unit; swarmgnc's barometer gives Pa)."""
    return _T[FLUID_PRESSURE](header=_header(t_ns, frame_id), fluid_pressure=float(pressure),
                              variance=float(variance))


def fluid_pressure_fields(msg) -> dict:
    return dict(t_ns=_ns(msg.header.stamp), frame_id=msg.header.frame_id, pressure=msg.fluid_pressure,
                variance=msg.variance)


# ---- geometry_msgs ----------------------------------------------------------------------------------
def pose_stamped_msg(t_ns: int, frame_id: str, position, attitude):
    """PoseStamped in a world frame (``map``/``odom``, ENU): position NED (m), attitude body(FRD)→NED."""
    return _T[POSE_STAMPED](header=_header(t_ns, frame_id), pose=_pose(position, attitude))


def pose_stamped_fields(msg) -> dict:
    return dict(t_ns=_ns(msg.header.stamp), frame_id=msg.header.frame_id,
                position=frames.enu_to_ned(_arr(msg.pose.position)), attitude=_quat_back(msg.pose.orientation))


def _twist(linear_frd, angular_frd):
    return _T["geometry_msgs/msg/Twist"](linear=_v3(frames.frd_to_flu(linear_frd)),
                                         angular=_v3(frames.frd_to_flu(angular_frd)))


def twist_stamped_msg(t_ns: int, frame_id: str, linear, angular):
    """TwistStamped in a body frame (FLU): linear (m/s) and angular (rad/s) velocity given in FRD."""
    return _T[TWIST_STAMPED](header=_header(t_ns, frame_id), twist=_twist(linear, angular))


def twist_stamped_fields(msg) -> dict:
    return dict(t_ns=_ns(msg.header.stamp), frame_id=msg.header.frame_id,
                linear=frames.flu_to_frd(_arr(msg.twist.linear)), angular=frames.flu_to_frd(_arr(msg.twist.angular)))


def wrench_stamped_msg(t_ns: int, frame_id: str, force, torque):
    """WrenchStamped in a body frame (FLU): force (N) and torque (N·m) given in FRD (e.g. a quadrotor's
    collective thrust (0, 0, −T) and body torques)."""
    w = _T["geometry_msgs/msg/Wrench"](force=_v3(frames.frd_to_flu(force)), torque=_v3(frames.frd_to_flu(torque)))
    return _T[WRENCH_STAMPED](header=_header(t_ns, frame_id), wrench=w)


def wrench_stamped_fields(msg) -> dict:
    return dict(t_ns=_ns(msg.header.stamp), frame_id=msg.header.frame_id,
                force=frames.flu_to_frd(_arr(msg.wrench.force)), torque=frames.flu_to_frd(_arr(msg.wrench.torque)))


# ---- nav_msgs ---------------------------------------------------------------------------------------------
# Odometry is the neighbour state every robot sends at the guidance rate and receives from every other one, so
# its path works on Python floats: no numpy temporaries and no jitted rotation (a dispatch per call).
def _floats3(v, what: str) -> tuple[float, float, float]:
    try:
        x, y, z = v.tolist() if isinstance(v, np.ndarray) else v
        x, y, z = float(x), float(y), float(z)
    except (TypeError, ValueError):
        raise UserError(f"{what} must be 3 finite numbers, got {v!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise UserError(f"{what} must be 3 finite numbers, got {v!r}")
    return x, y, z


def _unit_quat(q, what: str) -> tuple[float, float, float, float]:
    try:
        w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else q
        w, x, y, z = float(w), float(x), float(y), float(z)
    except (TypeError, ValueError):
        raise UserError(f"{what} must be a unit quaternion of 4 finite numbers, got {q!r}") from None
    n2 = w * w + x * x + y * y + z * z
    if not math.isfinite(n2) or abs(n2 - 1.0) > 1e-6:  # the tolerance of frames.check_quat
        raise UserError(f"{what} must be a unit quaternion of 4 finite numbers, got {q!r}")
    return w, x, y, z


def _rotate(q, v, inverse: bool) -> tuple[float, float, float]:
    """R v (or Rᵀ v) for the body→world rotation R of the unit quaternion q (core.rotations.quat_to_rot's R)."""
    w, x, y, z = q
    r00, r01, r02 = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)
    r10, r11, r12 = 2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)
    r20, r21, r22 = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)
    a, b, c = v
    if inverse:
        return r00 * a + r10 * b + r20 * c, r01 * a + r11 * b + r21 * c, r02 * a + r12 * b + r22 * c
    return r00 * a + r01 * b + r02 * c, r10 * a + r11 * b + r12 * c, r20 * a + r21 * b + r22 * c


# a 6×6 covariance through kron(I2, T) for a signed permutation T (both of frames' changes are one):
# C'[i, j] = s_i s_j C[p_i, p_j]
def _signed_perm6(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T6 = np.kron(np.eye(2), T)
    perm = np.abs(T6).argmax(axis=1)
    sign = T6[np.arange(6), perm]
    return perm, np.outer(sign, sign)


_POSE6, _TWIST6 = _signed_perm6(frames.NED_TO_ENU), _signed_perm6(frames.FRD_TO_FLU)


def _cov6(c, change, what: str) -> np.ndarray:
    a = np.asarray(c, dtype=float)
    if a.shape == (36,):
        a = a.reshape(6, 6)
    if a.shape != (6, 6) or not np.isfinite(a).all():
        raise UserError(f"{what} must be a finite 6×6 matrix (or 36 numbers, row-major), got shape {a.shape}")
    perm, signs = change
    return (a[perm][:, perm] * signs).reshape(36)


def odometry_msg(t_ns: int, frame_id: str, child_frame_id: str, position, velocity, attitude, rates,
                 pose_cov=None, twist_cov=None):
    """Odometry as REP 105 has it: the pose in ``frame_id`` (world, ENU) and the twist in ``child_frame_id``
    (body, FLU). swarmgnc gives the velocity in NED, so it is rotated into the body first: v_b = Rᵀ v_ned.
    ``pose_cov`` (6×6: position NED, rotation about NED axes) and ``twist_cov`` (6×6, body FRD)."""
    if not isinstance(child_frame_id, str) or not child_frame_id:
        raise UserError(f"child_frame_id must be a non-empty string, got {child_frame_id!r}")
    q = _unit_quat(attitude, "an attitude (w, x, y, z)")
    n, e, d = _floats3(position, "a position")
    vx, vy, vz = _rotate(q, _floats3(velocity, "a velocity"), inverse=True)
    p, qq, r = _floats3(rates, "body rates")
    w, x, y, z = q  # frames' closed form of the attitude change, (w+z, x+y, x−y, w−z)/√2
    pose = _T["geometry_msgs/msg/Pose"](
        position=_T["geometry_msgs/msg/Point"](x=e, y=n, z=-d),
        orientation=_T["geometry_msgs/msg/Quaternion"](x=_S * (x + y), y=_S * (x - y), z=_S * (w - z), w=_S * (w + z)))
    twist = _T["geometry_msgs/msg/Twist"](linear=_T["geometry_msgs/msg/Vector3"](x=vx, y=-vy, z=-vz),
                                          angular=_T["geometry_msgs/msg/Vector3"](x=p, y=-qq, z=-r))
    pose_c = np.zeros(36) if pose_cov is None else _cov6(pose_cov, _POSE6, "pose_cov")
    twist_c = np.zeros(36) if twist_cov is None else _cov6(twist_cov, _TWIST6, "twist_cov")
    return _T[ODOMETRY](
        header=_header(t_ns, frame_id), child_frame_id=child_frame_id,
        pose=_T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=pose_c),
        twist=_T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=twist_c))


def odometry_state(msg) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(t_ns, position, velocity, attitude, rates)`` in NED/FRD of a received Odometry; MessageError if a
    value is not finite or the orientation not a unit quaternion (input from the network is not trusted)."""
    pos, o = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    try:
        position = _floats3((pos.y, pos.x, -pos.z), "position")
        # the attitude change is its own inverse: (w, x, y, z) ↦ (w+z, x+y, x−y, w−z)/√2
        q = _unit_quat((o.w, o.x, o.y, o.z), "orientation")
        q = (_S * (q[0] + q[3]), _S * (q[1] + q[2]), _S * (q[1] - q[2]), _S * (q[0] - q[3]))
        v_body = _floats3((lin.x, -lin.y, -lin.z), "linear velocity")
        rates = _floats3((ang.x, -ang.y, -ang.z), "angular velocity")
    except UserError as exc:
        raise MessageError(f"{ODOMETRY}: {exc}") from None
    return (_ns(msg.header.stamp), np.array(position), np.array(_rotate(q, v_body, inverse=False)), np.array(q),
            np.array(rates))


def odometry_fields(msg) -> dict:
    t_ns, position, velocity, attitude, rates = odometry_state(msg)
    return dict(t_ns=t_ns, frame_id=msg.header.frame_id, child_frame_id=msg.child_frame_id,
                position=position, velocity=velocity, attitude=attitude, rates=rates,
                pose_cov=_cov6(msg.pose.covariance, _POSE6, "pose_cov").reshape(6, 6),
                twist_cov=_cov6(msg.twist.covariance, _TWIST6, "twist_cov").reshape(6, 6))


def odometry_from_estimate(est, t_ns: int, frame_id: str = "odom", child_frame_id: str | None = None):
    """nav_msgs/Odometry of a ``comms.messages.StateEstimate`` (the child frame defaults to
    ``<robot_id>/base_link``)."""
    return odometry_msg(t_ns, frame_id, child_frame_id or f"{est.robot_id}/base_link", est.position,
                        est.velocity, est.attitude, est.rates)


# ---- rosgraph_msgs, std_msgs -------------------------------------------------------------------------
def clock_msg(t_ns: int):
    """/clock: the simulated time every process steps on (use_sim_time)."""
    return _T[CLOCK](clock=_time(t_ns))


def clock_fields(msg) -> dict:
    return dict(t_ns=_ns(msg.clock))


def string_msg(data: str):
    if not isinstance(data, str):
        raise UserError(f"a String message carries text, got {type(data).__name__}")
    return _T[STRING](data=data)


def string_fields(msg) -> dict:
    return dict(data=msg.data)


TICKED_LABEL = "tick,values"


def ticked_array_msg(tick: int, values):
    """std_msgs/Float64MultiArray of ``[tick, values...]``: a lockstep message (``net.lockstep``), the physics tick
    it belongs to first (exact in a float64 below 2**53), its one dimension labelled ``tick,values``."""
    v = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    data = np.empty(v.size + 1)
    data[0] = float(tick)
    data[1:] = v
    dim = _T["std_msgs/msg/MultiArrayDimension"](label=TICKED_LABEL, size=data.size, stride=data.size)
    return _T[FLOAT64_MULTI_ARRAY](layout=_T["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0), data=data)


def ticked_array_fields(msg) -> dict | None:
    """(tick, values) of a ``ticked_array_msg``, or None when it is not one (another layout, a tick that is not
    a whole number; ticks before the first physics step are negative)."""
    dims, data = msg.layout.dim, msg.data
    if len(dims) != 1 or dims[0].label != TICKED_LABEL or dims[0].size != len(data) or msg.layout.data_offset:
        return None
    tick = float(data[0]) if len(data) else math.nan
    if not (math.isfinite(tick) and tick == int(tick)):
        return None
    return dict(tick=int(tick), values=np.asarray(data[1:], dtype=np.float64))


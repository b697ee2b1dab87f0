"""log.mcap of a mission run: Foxglove-readable, streamed while the run goes.

``McapSink(path)`` implements ``swarmgnc.mission.record.RunSink``: the engine calls ``start``, then
``write_states`` / ``write_obstacles`` / ``write_event`` as the run goes, and ``finish`` from a
``finally:`` so that a run stopped by Ctrl-C still leaves a complete, indexed file of what it ran.
``write_record(record, path)`` writes a whole finished ``RunRecord`` the same way.

Encoding: JSON messages with ``jsonschema`` schemas, Foxglove's well-known schemas where they fit:

- ``/tf`` (foxglove.FrameTransforms): "world" (z up, ENU) → "ned" (our frame), once at the start.
- ``/robots/<id>/pose`` (foxglove.PoseInFrame): true position and attitude, frame "ned".
- ``/robots/<id>/reference`` (foxglove.PoseInFrame): the reference the controller tracked.
- ``/robots/<id>/estimate`` (foxglove.PoseInFrame): the onboard estimate.
- ``/robots/<id>/velocity`` (swarmgnc.Velocity): true and reference velocity, speed, repulsion flag.
- ``/team/poses``, ``/team/references``, ``/team/estimates`` (foxglove.PosesInFrame) instead of the
  per-robot topics for teams over ``per_robot_limit`` robots; the ids, in order, on ``/team/ids``.
- ``/scene`` (foxglove.SceneUpdate): robots (drones as discs, ground robots as boxes, coloured by
  kind), obstacles (cylinders, boxes, polygon prisms as lines), routes and survey areas, photo
  footprints (line loop + translucent triangles) and camera positions.
- ``/events`` (foxglove.Log): events; collisions and faults at ERROR, emergency at WARNING.
- ``/metrics`` (swarmgnc.Metrics, plain JSON): the metrics.json payload, once, at the end.

Frames: everything is published in frame ``"ned"`` (x north, y east, z down, metres; body FRD,
quaternions body→world). Foxglove's 3D panel assumes z up, so ``/tf`` relates ``"ned"`` to a z-up
``"world"`` frame (x east, y north, z up): set the 3D panel's display frame to ``world`` and altitude
is up. Time: ``log_time`` = ``publish_time`` = message ``timestamp`` = nanoseconds since the mission
start plus ``epoch_ns`` (0 by default, so Foxglove shows the run starting at 1970-01-01T00:00:00).

A photo event (kind containing "photo") with ``data["footprint"]`` ((K, 2) north, east) and
``data["position"]`` (NED) is also drawn on ``/scene``; ``write_photo`` does the same directly.

A reference has no attitude of its own, so its pose's orientation is the identity (pointing north);
the estimate's orientation is ``q_est`` when the engine gives one, else the identity.
"""

from __future__ import annotations

import json
import math
import weakref
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from swarmgnc.core.errors import UserError, holds_ctrl_c
from swarmgnc.core.serialize import json_safe
from swarmgnc.mission.record import RunRecord, RunSink

NED_FRAME = "ned"
WORLD_FRAME = "world"

# Rotation taking NED coordinates to ENU (z-up) ones: p_enu = R p_ned with R = [[0,1,0],[1,0,0],[0,0,-1]],
# the 180° turn about the north-east diagonal (1, 1, 0)/√2. As a quaternion: w = cos 90° = 0,
# (x, y, z) = sin 90° · (1, 1, 0)/√2. Foxglove orders quaternions x, y, z, w.
NED_TO_ENU_XYZW = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)

LOG_UNKNOWN, LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR, LOG_FATAL = 0, 1, 2, 3, 4, 5

KIND_COLOURS = {  # RGBA in 0..1
    "quadrotor": (0.12, 0.47, 0.71, 1.0),
    "ground": (1.0, 0.50, 0.05, 1.0),
}
OTHER_COLOUR = (0.5, 0.5, 0.5, 1.0)
OBSTACLE_COLOUR = (0.84, 0.15, 0.16, 0.45)
ROUTE_COLOUR = (0.2, 0.2, 0.2, 0.8)
SURVEY_COLOUR = (0.17, 0.63, 0.17, 0.9)
FOOTPRINT_COLOUR = (0.58, 0.40, 0.74, 0.9)
FOOTPRINT_FILL = (0.58, 0.40, 0.74, 0.15)
DEFAULT_RADIUS = {"quadrotor": 0.25, "ground": 0.3}  # display size when the caller gives none (m)
MAX_LABELS = 30  # above this many robots, no text labels in the scene


# --- Faithful JSON Schemas of the Foxglove messages used (field names as Foxglove defines them) ---------

def _number():
    return {"type": "number"}


def _xyz(title):
    return {"title": title, "type": "object",
            "properties": {"x": _number(), "y": _number(), "z": _number()}}


def _time(title="time"):
    return {"title": title, "type": "object",
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}


def _duration():
    return {"title": "duration", "type": "object",
            "properties": {"sec": {"type": "integer"},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}


def _quaternion():
    return {"title": "foxglove.Quaternion", "type": "object",
            "properties": {"x": _number(), "y": _number(), "z": _number(), "w": _number()}}


def _pose():
    return {"title": "foxglove.Pose", "type": "object",
            "properties": {"position": _xyz("foxglove.Vector3"), "orientation": _quaternion()}}


def _color():
    return {"title": "foxglove.Color", "type": "object",
            "properties": {"r": _number(), "g": _number(), "b": _number(), "a": _number()}}


def _array(items):
    return {"type": "array", "items": items}


def _enum(title, names):
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


def _object(title, properties, description=""):
    out = {"title": title, "type": "object", "properties": properties}
    if description:
        out["description"] = description
    return out


def _primitive(title, **extra):
    return _object(title, {"pose": _pose(), **extra})


def pose_in_frame_schema() -> dict:
    return _object("foxglove.PoseInFrame",
                   {"timestamp": _time(), "frame_id": {"type": "string"}, "pose": _pose()},
                   "A timestamped pose for an object or reference frame in 3D space")


def poses_in_frame_schema() -> dict:
    return _object("foxglove.PosesInFrame",
                   {"timestamp": _time(), "frame_id": {"type": "string"}, "poses": _array(_pose())},
                   "An array of timestamped poses for an object or reference frame in 3D space")


def team_ids_schema() -> dict:
    return _object("swarmgnc.TeamIds", {"timestamp": _time(), "ids": _array({"type": "string"})},
                   "The robot ids, in the order of the /team/* pose arrays")


def frame_transforms_schema() -> dict:
    transform = _object("foxglove.FrameTransform", {
        "timestamp": _time(),
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _xyz("foxglove.Vector3"),
        "rotation": _quaternion(),
    })
    return _object("foxglove.FrameTransforms", {"transforms": _array(transform)},
                   "An array of FrameTransform messages")


def log_schema() -> dict:
    return _object("foxglove.Log", {
        "timestamp": _time(),
        "level": _enum("foxglove.LogLevel", ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]),
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    }, "A log message")


def scene_update_schema() -> dict:
    point3 = _xyz("foxglove.Point3")
    size = _xyz("foxglove.Vector3")
    entity = _object("foxglove.SceneEntity", {
        "timestamp": _time(),
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": _duration(),
        "frame_locked": {"type": "boolean"},
        "metadata": _array(_object("foxglove.KeyValuePair",
                                   {"key": {"type": "string"}, "value": {"type": "string"}})),
        "arrows": _array(_primitive("foxglove.ArrowPrimitive", shaft_length=_number(),
                                    shaft_diameter=_number(), head_length=_number(),
                                    head_diameter=_number(), color=_color())),
        "cubes": _array(_primitive("foxglove.CubePrimitive", size=size, color=_color())),
        "spheres": _array(_primitive("foxglove.SpherePrimitive", size=size, color=_color())),
        "cylinders": _array(_primitive("foxglove.CylinderPrimitive", size=size, bottom_scale=_number(),
                                       top_scale=_number(), color=_color())),
        "lines": _array(_primitive(
            "foxglove.LinePrimitive",
            type=_enum("foxglove.LineType", ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]),
            thickness=_number(), scale_invariant={"type": "boolean"}, points=_array(point3),
            color=_color(), colors=_array(_color()),
            indices=_array({"type": "integer", "minimum": 0}))),
        "triangles": _array(_primitive("foxglove.TriangleListPrimitive", points=_array(point3),
                                       color=_color(), colors=_array(_color()),
                                       indices=_array({"type": "integer", "minimum": 0}))),
        "texts": _array(_primitive("foxglove.TextPrimitive", billboard={"type": "boolean"},
                                   font_size=_number(), scale_invariant={"type": "boolean"},
                                   color=_color(), text={"type": "string"})),
    })
    deletion = _object("foxglove.SceneEntityDeletion", {
        "timestamp": _time(),
        "type": _enum("foxglove.SceneEntityDeletionType", ["MATCHING_ID", "ALL"]),
        "id": {"type": "string"},
    })
    return _object("foxglove.SceneUpdate", {"deletions": _array(deletion), "entities": _array(entity)},
                   "An update to the entities displayed in a 3D scene")


def velocity_schema() -> dict:
    return _object("swarmgnc.Velocity", {
        "timestamp": _time(),
        "frame_id": {"type": "string"},
        "velocity": _xyz("swarmgnc.Vector3"),
        "velocity_ref": _xyz("swarmgnc.Vector3"),
        "speed": _number(),
        "repulsion": {"type": "boolean"},
    }, "True and reference velocity of a robot (m/s, frame ned)")


def metrics_schema() -> dict:
    return {"title": "swarmgnc.Metrics", "type": "object",
            "description": "The run's metrics.json payload: scenario, seed, mission, robots"}


SCHEMAS = {
    "foxglove.PoseInFrame": pose_in_frame_schema,
    "foxglove.PosesInFrame": poses_in_frame_schema,
    "swarmgnc.TeamIds": team_ids_schema,
    "foxglove.FrameTransforms": frame_transforms_schema,
    "foxglove.Log": log_schema,
    "foxglove.SceneUpdate": scene_update_schema,
    "swarmgnc.Velocity": velocity_schema,
    "swarmgnc.Metrics": metrics_schema,
}

# Pre-formatted message templates: the per-robot messages are the hot path (1,000 robots at 50 Hz), so
# they are written with one %-format each instead of building and dumping dicts.
_POSE_FMT = ('{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"ned","pose":{"position":'
             '{"x":%.6f,"y":%.6f,"z":%.6f},"orientation":{"x":%.8f,"y":%.8f,"z":%.8f,"w":%.8f}}}')
_VEL_FMT = ('{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"ned","velocity":{"x":%.6f,"y":%.6f,"z":%.6f},'
            '"velocity_ref":{"x":%.6f,"y":%.6f,"z":%.6f},"speed":%.6f,"repulsion":%s}')
_TEAM_POSE_FMT = ('{"position":{"x":%.6f,"y":%.6f,"z":%.6f},'
                  '"orientation":{"x":%.8f,"y":%.8f,"z":%.8f,"w":%.8f}}')
_PRIMITIVE_FMT = ('{"pose":{"position":{"x":%.4f,"y":%.4f,"z":%.4f},"orientation":{"x":%.6f,"y":%.6f,"z":%.6f,'
                  '"w":%.6f}},"size":{"x":%.4f,"y":%.4f,"z":%.4f},"color":{"r":%.3f,"g":%.3f,"b":%.3f,"a":%.3f}}')
_IDENTITY_WXYZ = (1.0, 0.0, 0.0, 0.0)


def _jsonable(value):
    """JSON-safe copy: numpy arrays to lists, numpy scalars to Python, NaN/inf to null."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    elif isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return json_safe(value)


def _stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _vec(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _rgba(c) -> dict:
    return {"r": c[0], "g": c[1], "b": c[2], "a": c[3]}


def _pose_dict(p, q_wxyz=_IDENTITY_WXYZ) -> dict:
    return {"position": _vec(p),
            "orientation": {"x": float(q_wxyz[1]), "y": float(q_wxyz[2]), "z": float(q_wxyz[3]),
                            "w": float(q_wxyz[0])}}


def _finite(values) -> bool:
    # A sum is non-finite as soon as one term is: one check instead of one per value.
    return math.isfinite(sum(values)) if values else False


def _event_level(kind: str) -> int:
    k = kind.lower()
    if "collision" in k or "fault" in k or "error" in k:
        return LOG_ERROR
    if "emergency" in k or "warn" in k or "dropout" in k:
        return LOG_WARNING
    return LOG_INFO


def _close(writer: Writer, stream) -> None:
    """Write the MCAP summary and close the file (once: run through ``weakref.finalize``)."""
    try:
        writer.finish()
    finally:
        stream.close()


class McapSink(RunSink):
    """Streams a run to an MCAP file while it goes (see the module docstring for topics and frames).

    ``rate_hz``: write robot states at most this often (samples on a grid k / rate_hz; ``None`` = every
    call). ``scene_rate_hz``: the same for the ``/scene`` robot and obstacle markers.
    ``epoch_ns``: added to every time stamp (0: nanoseconds since the mission start).
    ``column_height_m``: drawn height of obstacles of infinite height.
    ``per_robot_limit``: teams larger than this get team topics (``/team/poses``, ``/team/references``,
    ``/team/estimates`` as foxglove.PosesInFrame, ids on ``/team/ids``) instead of per-robot topics.
    Use as a context manager, or call ``finish()`` from a ``finally:``; ``finish`` is idempotent.
    """

    def __init__(self, path, rate_hz: float | None = None, scene_rate_hz: float | None = 10.0,
                 epoch_ns: int = 0, column_height_m: float = 30.0,
                 per_robot_limit: int = 100, compression: str = "zstd", chunk_size: int = 512 * 1024):
        for name, rate in (("rate_hz", rate_hz), ("scene_rate_hz", scene_rate_hz)):
            if rate is not None and not (math.isfinite(rate) and rate > 0):
                raise UserError(f"{name}: must be a positive number or None, got {rate!r}")
        if not (math.isfinite(column_height_m) and column_height_m > 0):
            raise UserError(f"column_height_m: must be a positive number, got {column_height_m!r}")
        if int(epoch_ns) < 0:
            raise UserError(f"epoch_ns: must be >= 0, got {epoch_ns!r}")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise UserError(f"compression: expected one of {sorted(comp)}, got {compression!r}")
        self.path = Path(path)
        self.rate_hz = rate_hz
        self.scene_rate_hz = scene_rate_hz
        self.epoch_ns = int(epoch_ns)
        self.column_height_m = float(column_height_m)
        self.per_robot_limit = int(per_robot_limit)
        self._team_ids: list[str] = []
        self.message_count = 0
        self.finished = False
        self._stream = open(self.path, "wb")
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=comp[compression])
        self._writer.start(profile="", library="swarmgnc")
        self._finalizer = weakref.finalize(self, _close, self._writer, self._stream)
        self._schema_ids = {name: self._writer.register_schema(
            name=name, encoding="jsonschema", data=json.dumps(make()).encode()) for name, make in SCHEMAS.items()}
        self._channels: dict[str, int] = {}
        self._robot_channels: dict[str, tuple[int, int, int, int]] = {}
        self._kinds: dict[str, str] = {}
        self._radii: dict[str, float] = {}
        self._obstacles: dict[str, dict] = {}
        self._obstacle_start: dict[str, np.ndarray] = {}
        self._obstacle_last: dict[str, np.ndarray] = {}
        self._obstacles_drawn = False
        self._last_state_tick = -1
        self._last_scene_tick = -1
        self._t_last_ns = 0
        self._started = False

    # --- plumbing ---------------------------------------------------------------------------------
    def _ns(self, t: float) -> int:
        return self.epoch_ns + max(0, int(round(float(t) * 1e9)))

    def _channel(self, topic: str, schema: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._writer.register_channel(topic=topic, message_encoding="json",
                                                schema_id=self._schema_ids[schema])
            self._channels[topic] = cid
        return cid

    def _add(self, channel_id: int, t_ns: int, data: bytes) -> None:
        if self.finished:
            return  # after finish (e.g. a late call from a finally), nothing more is written
        self._writer.add_message(channel_id=channel_id, log_time=t_ns, data=data, publish_time=t_ns)
        self.message_count += 1
        if t_ns > self._t_last_ns:
            self._t_last_ns = t_ns

    def _publish(self, topic: str, schema: str, t_ns: int, message: dict) -> None:
        self._add(self._channel(topic, schema), t_ns, json.dumps(_jsonable(message), separators=(",", ":")).encode())

    @staticmethod
    def _due(t: float, rate: float | None, last_tick: int) -> int | None:
        """Tick index if a sample at ``t`` is due on the grid k / rate (None: not due)."""
        if rate is None:
            return last_tick + 1
        tick = math.floor(float(t) * rate + 1e-6)
        return tick if tick > last_tick else None

    def _add_robot(self, robot_id: str, kind: str, radius: float | None = None) -> None:
        self._kinds[robot_id] = kind
        self._radii[robot_id] = float(radius) if radius is not None else DEFAULT_RADIUS.get(kind, 0.25)

    def _robot_topics(self, robot_id: str) -> tuple:
        base = f"/robots/{robot_id}"
        chans = (self._channel(f"{base}/pose", "foxglove.PoseInFrame"),
                 self._channel(f"{base}/reference", "foxglove.PoseInFrame"),
                 self._channel(f"{base}/estimate", "foxglove.PoseInFrame"),
                 self._channel(f"{base}/velocity", "swarmgnc.Velocity"))
        self._robot_channels[robot_id] = chans
        return chans

    # --- RunSink ----------------------------------------------------------------------------------
    @holds_ctrl_c
    def start(self, scenario: str, seed: int, robots: dict, obstacles: list[dict]) -> None:
        """``robots``: id → kind, or id → {"kind", "radius"}; ``obstacles``: dicts id, shape, size, height
        and optionally "position" (NED centre at the start, m) to draw them before any ``write_obstacles``."""
        self._started = True
        for rid, spec in robots.items():
            if isinstance(spec, dict):
                self._add_robot(rid, spec.get("kind", ""), spec.get("radius"))
            else:
                self._add_robot(rid, str(spec))
        initial = {}
        for ob in obstacles:
            self._obstacles[str(ob["id"])] = dict(ob)
            if ob.get("position") is not None:  # optional: drawn at once, even if never streamed
                initial[str(ob["id"])] = np.asarray(ob["position"], dtype=float)
        self._writer.add_metadata("swarmgnc", {
            "scenario": str(scenario), "seed": str(seed), "frame": "ned (x north, y east, z down, m)",
            "display_frame": "world (x east, y north, z up); /tf relates it to ned",
            "time": f"ns since mission start + epoch_ns ({self.epoch_ns})",
            "robots": json.dumps({rid: self._kinds[rid] for rid in self._kinds}),
        })
        t0 = self._ns(0.0)
        self._publish("/tf", "foxglove.FrameTransforms", t0, {"transforms": [{
            "timestamp": _stamp(t0), "parent_frame_id": WORLD_FRAME, "child_frame_id": NED_FRAME,
            "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
            "rotation": dict(zip("xyzw", NED_TO_ENU_XYZW)),
        }]})
        self._publish("/events", "foxglove.Log", t0, {
            "timestamp": _stamp(t0), "level": LOG_INFO, "name": "swarmgnc",
            "message": f"run start: scenario {scenario}, seed {seed}, {len(self._kinds)} robots",
            "file": "", "line": 0})
        if initial:
            self.write_obstacles(0.0, initial)

    @holds_ctrl_c
    def write_states(self, t: float, states: dict[str, dict]) -> None:
        """Per robot id: {"p", "v", "q", "p_ref", "v_ref", "p_est"} arrays (NED, m, m/s) at time t (s).

        Optional keys: "q_est" (estimated attitude), "repulsion" (bool). Non-finite values are skipped.
        """
        tick = self._due(t, self.rate_hz, self._last_state_tick)
        if tick is None or self.finished:
            return
        self._last_state_tick = tick
        t_ns = self._ns(t)
        if len(self._kinds) > self.per_robot_limit or len(states) > self.per_robot_limit:
            self._write_team_states(t_ns, states)
        else:
            self._write_robot_states(t_ns, states)
        tick = self._due(t, self.scene_rate_hz, self._last_scene_tick)
        if tick is not None:
            self._last_scene_tick = tick
            self._write_robot_scene(t_ns, states)

    def _write_robot_states(self, t_ns: int, states: dict[str, dict]) -> None:
        sec, nsec = divmod(t_ns, 1_000_000_000)
        add = self._add
        for rid, st in states.items():
            chans = self._robot_channels.get(rid)
            if chans is None:  # channels are registered on first use (none for teams in team mode)
                if rid not in self._kinds:
                    self._add_robot(rid, str(st.get("kind", "")))
                chans = self._robot_topics(rid)
            p = tuple(np.asarray(st["p"], dtype=float).tolist())
            q = tuple(np.asarray(st["q"], dtype=float).tolist()) if "q" in st else _IDENTITY_WXYZ
            pose = (sec, nsec) + p + (q[1], q[2], q[3], q[0])
            if _finite(pose):
                add(chans[0], t_ns, (_POSE_FMT % pose).encode())
            if "p_ref" in st:
                ref = (sec, nsec) + tuple(np.asarray(st["p_ref"], dtype=float).tolist()) + (0.0, 0.0, 0.0, 1.0)
                if _finite(ref):
                    add(chans[1], t_ns, (_POSE_FMT % ref).encode())
            if "p_est" in st:
                qe = tuple(np.asarray(st["q_est"], dtype=float).tolist()) if "q_est" in st else _IDENTITY_WXYZ
                est = (sec, nsec) + tuple(np.asarray(st["p_est"], dtype=float).tolist()) + (qe[1], qe[2], qe[3], qe[0])
                if _finite(est):
                    add(chans[2], t_ns, (_POSE_FMT % est).encode())
            if "v" in st:
                v = tuple(np.asarray(st["v"], dtype=float).tolist())
                vr = tuple(np.asarray(st["v_ref"], dtype=float).tolist()) if "v_ref" in st else (math.nan,) * 3
                vr = vr if _finite(vr) else (0.0, 0.0, 0.0)
                if _finite(v):
                    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                    rep = "true" if st.get("repulsion", False) else "false"
                    add(chans[3], t_ns, (_VEL_FMT % ((sec, nsec) + v + vr + (speed, rep))).encode())

    def _write_team_states(self, t_ns: int, states: dict[str, dict]) -> None:
        """Large teams: one foxglove.PosesInFrame per quantity for all robots (the MCAP writer's per-message
        cost dominates otherwise). Robot i of the arrays is the i-th id of ``/team/ids``."""
        ids = list(states)
        if ids != self._team_ids:
            self._team_ids = ids
            self._publish("/team/ids", "swarmgnc.TeamIds", t_ns, {"timestamp": _stamp(t_ns), "ids": ids})
        sec, nsec = divmod(t_ns, 1_000_000_000)
        head = '{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"ned","poses":[' % (sec, nsec)
        for topic, key, qkey in (("/team/poses", "p", "q"), ("/team/references", "p_ref", None),
                                 ("/team/estimates", "p_est", "q_est")):
            parts = []
            for st in states.values():
                if key not in st:
                    continue
                p = tuple(np.asarray(st[key], dtype=float).tolist())
                q = tuple(np.asarray(st[qkey], dtype=float).tolist()) if qkey and qkey in st else _IDENTITY_WXYZ
                pose = p + (q[1], q[2], q[3], q[0])
                # a non-finite pose is written as the origin's NaN-free placeholder to keep indices aligned
                parts.append(_TEAM_POSE_FMT % (pose if _finite(pose) else (0.0,) * 6 + (1.0,)))
            if parts:
                self._add(self._channel(topic, "foxglove.PosesInFrame"), t_ns,
                          (head + ",".join(parts) + "]}").encode())

    @holds_ctrl_c
    def write_obstacles(self, t: float, positions: dict[str, np.ndarray]) -> None:
        """Obstacle id → centre (3,) NED (m) at time t (s). Redrawn only when one has moved (> 1 mm)."""
        if self.finished:
            return
        moved = not self._obstacles_drawn
        for oid, pos in positions.items():
            pos = np.asarray(pos, dtype=float)
            self._obstacle_start.setdefault(oid, pos.copy())
            last = self._obstacle_last.get(oid)
            if last is None or np.max(np.abs(pos - last)) > 1e-3:
                moved = True
        if not moved:
            return
        if self._obstacles_drawn and self.scene_rate_hz is not None:
            # moving obstacles: redraw at most at the scene rate (own grid, like the robots')
            tick = math.floor(float(t) * self.scene_rate_hz + 1e-6)
            if tick <= getattr(self, "_last_obstacle_tick", -1):
                return
            self._last_obstacle_tick = tick
        for oid, pos in positions.items():
            self._obstacle_last[oid] = np.asarray(pos, dtype=float).copy()
        self._obstacles_drawn = True
        t_ns = self._ns(t)
        self._publish("/scene", "foxglove.SceneUpdate", t_ns, {"deletions": [], "entities": [
            self._obstacle_entity(t_ns)]})

    @holds_ctrl_c
    def write_event(self, event) -> None:
        """An ``Event`` to ``/events``; a photo event with a "footprint" ((K, 2) north, east) is also drawn."""
        if self.finished:
            return
        t_ns = self._ns(event.t)
        data = _jsonable(dict(event.data)) if event.data else {}
        text = f"{event.kind} {event.robot_id}" + (f": {json.dumps(data, separators=(',', ':'))}" if data else "")
        self._publish("/events", "foxglove.Log", t_ns, {
            "timestamp": _stamp(t_ns), "level": _event_level(event.kind), "message": text,
            "name": event.robot_id or "swarmgnc", "file": "", "line": 0})
        if "photo" in event.kind.lower() and event.data and event.data.get("footprint") is not None:
            self.write_photo(event.t, event.robot_id, event.data.get("position"), event.data["footprint"])

    @holds_ctrl_c
    def write_photo(self, t: float, robot_id: str, position, footprint) -> None:
        """A photo's ground footprint ((K, 2) north, east, m) and camera position (NED) on ``/scene``.

        Each photo is its own entity (id from robot and time), so it stays on screen for the rest of the run
        and writing the same photo twice (event and record) draws it once.
        """
        if self.finished:
            return
        t_ns = self._ns(t)
        fp = np.asarray(footprint, dtype=float).reshape(-1, 2)
        ground = [{"x": float(n), "y": float(e), "z": -0.02} for n, e in fp]
        entity = {"timestamp": _stamp(t_ns), "frame_id": NED_FRAME, "id": f"photo/{robot_id}/{t_ns}",
                  "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
                  "metadata": [{"key": "robot", "value": str(robot_id)}, {"key": "t", "value": f"{t:.3f}"}],
                  "lines": [{"type": 1, "pose": _pose_dict((0, 0, 0)), "thickness": 2.0, "scale_invariant": True,
                             "points": ground, "color": _rgba(FOOTPRINT_COLOUR), "colors": [], "indices": []}],
                  "triangles": [], "spheres": []}
        if len(ground) >= 3:  # a fan: footprints are convex camera rectangles
            tri = []
            for k in range(1, len(ground) - 1):
                tri += [ground[0], ground[k], ground[k + 1]]
            entity["triangles"] = [{"pose": _pose_dict((0, 0, 0)), "points": tri,
                                    "color": _rgba(FOOTPRINT_FILL), "colors": [], "indices": []}]
        if position is not None and _finite(tuple(np.asarray(position, dtype=float).tolist())):
            entity["spheres"] = [{"pose": _pose_dict(position), "size": {"x": 0.3, "y": 0.3, "z": 0.3},
                                  "color": _rgba(FOOTPRINT_COLOUR)}]
        self._publish("/scene", "foxglove.SceneUpdate", t_ns, {"deletions": [], "entities": [entity]})

    @holds_ctrl_c
    def write_static_scene(self, routes: dict | None = None, survey_areas: list | None = None) -> None:
        """Planned routes (robot → (K, 3) NED waypoints, dashed in figures) and survey polygons ((K, 2))."""
        t_ns = self._ns(0.0)
        lines = []
        for rid, route in (routes or {}).items():
            pts = np.asarray(route, dtype=float)
            if pts.ndim == 2 and len(pts) >= 2:
                pts3 = pts if pts.shape[1] == 3 else np.column_stack([pts, np.zeros(len(pts))])
                lines.append({"type": 0, "pose": _pose_dict((0, 0, 0)), "thickness": 1.5, "scale_invariant": True,
                              "points": [_vec(p) for p in pts3], "color": _rgba(ROUTE_COLOUR),
                              "colors": [], "indices": []})
        for area in survey_areas or []:
            a = np.asarray(area, dtype=float)
            lines.append({"type": 1, "pose": _pose_dict((0, 0, 0)), "thickness": 2.5, "scale_invariant": True,
                          "points": [{"x": float(n), "y": float(e), "z": -0.01} for n, e in a],
                          "color": _rgba(SURVEY_COLOUR), "colors": [], "indices": []})
        if lines:
            self._publish("/scene", "foxglove.SceneUpdate", t_ns, {"deletions": [], "entities": [{
                "timestamp": _stamp(t_ns), "frame_id": NED_FRAME, "id": "plan", "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False, "metadata": [], "lines": lines}]})

    @holds_ctrl_c
    def write_metrics(self, t: float, metrics: dict) -> None:
        """The metrics.json payload on ``/metrics`` (plain JSON), at time t (s), normally the end."""
        if self.finished or not metrics:
            return
        self._publish("/metrics", "swarmgnc.Metrics", self._ns(t), dict(metrics))

    @holds_ctrl_c
    def finish(self, metrics: dict | None = None, interrupted: bool = False) -> None:
        """Write the metrics (if given) and the file's summary, and close it. Safe to call twice."""
        if self.finished:
            return
        try:
            t_end = (self._t_last_ns - self.epoch_ns) / 1e9
            if metrics:
                self.write_metrics(t_end, metrics)
            if interrupted:
                t_ns = self._t_last_ns
                self._publish("/events", "foxglove.Log", t_ns, {
                    "timestamp": _stamp(t_ns), "level": LOG_WARNING, "name": "swarmgnc",
                    "message": f"run interrupted at t = {t_end:.3f} s", "file": "", "line": 0})
        finally:
            self.finished = True
            self._finalizer()  # writer.finish() + close, exactly once

    def __enter__(self) -> "McapSink":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.finish(interrupted=exc_type is not None)

    # --- scene entities ---------------------------------------------------------------------------
    def _write_robot_scene(self, t_ns: int, states: dict[str, dict]) -> None:
        # string templates again: this entity holds every robot and is rewritten at the scene rate
        spheres, cubes, texts = [], [], []
        label = len(states) <= MAX_LABELS
        for rid, st in states.items():
            p = tuple(np.asarray(st["p"], dtype=float).tolist())
            q = tuple(np.asarray(st["q"], dtype=float).tolist()) if "q" in st else _IDENTITY_WXYZ
            if not _finite(p + q):
                continue
            kind = self._kinds.get(rid, "")
            d = 2.0 * self._radii.get(rid, 0.25)
            colour = KIND_COLOURS.get(kind, OTHER_COLOUR)
            pose = p + (q[1], q[2], q[3], q[0])
            if kind == "ground":  # a flat box, oriented by the robot's heading
                cubes.append(_PRIMITIVE_FMT % (pose + (d, 0.8 * d, 0.5 * d) + colour))
            else:  # a flattened sphere: a drone's disc
                spheres.append(_PRIMITIVE_FMT % (pose + (d, d, 0.4 * d) + colour))
            if label:
                texts.append(json.dumps({"pose": _pose_dict((p[0], p[1], p[2] - d)), "billboard": True,
                                         "font_size": 14.0, "scale_invariant": True,
                                         "color": _rgba((1.0, 1.0, 1.0, 1.0)), "text": rid}))
        sec, nsec = divmod(t_ns, 1_000_000_000)
        msg = ('{"deletions":[],"entities":[{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"ned","id":"robots",'
               '"lifetime":{"sec":0,"nsec":0},"frame_locked":false,"metadata":[],"spheres":[%s],"cubes":[%s],'
               '"texts":[%s]}]}' % (sec, nsec, ",".join(spheres), ",".join(cubes), ",".join(texts)))
        self._add(self._channel("/scene", "foxglove.SceneUpdate"), t_ns, msg.encode())

    def _obstacle_entity(self, t_ns: int) -> dict:
        cylinders, cubes, lines = [], [], []
        for oid, spec in self._obstacles.items():
            pos = self._obstacle_last.get(oid)
            if pos is None:
                continue
            h = float(spec.get("height", math.inf))
            h = h if math.isfinite(h) and h > 0 else self.column_height_m
            size = spec.get("size", {})
            shape = spec.get("shape", "circle")
            # obstacles stand on the ground (z = 0) and rise to altitude h: centre at z = -h/2 in NED
            centre = (pos[0], pos[1], -0.5 * h)
            colour = _rgba(OBSTACLE_COLOUR)
            if shape == "circle":
                d = 2.0 * float(size["radius"])
                cylinders.append({"pose": _pose_dict(centre), "size": {"x": d, "y": d, "z": h},
                                  "bottom_scale": 1.0, "top_scale": 1.0, "color": colour})
            elif shape == "box":
                hx, hy = (float(v) for v in size["half_extents"][:2])
                cubes.append({"pose": _pose_dict(centre), "size": {"x": 2 * hx, "y": 2 * hy, "z": h},
                              "color": colour})
            elif shape == "polygon":
                # vertices are world (north, east) at the first position seen; moved with the centre
                shift = pos[:2] - self._obstacle_start[oid][:2]
                ne = np.asarray(size["vertices"], dtype=float) + shift
                bottom = [{"x": float(n), "y": float(e), "z": 0.0} for n, e in ne]
                top = [{"x": float(n), "y": float(e), "z": -h} for n, e in ne]
                edges = [pt for pair in zip(bottom, top) for pt in pair]
                for pts, kind in ((bottom, 1), (top, 1), (edges, 2)):
                    lines.append({"type": kind, "pose": _pose_dict((0, 0, 0)), "thickness": 2.0,
                                  "scale_invariant": True, "points": pts, "color": colour, "colors": [],
                                  "indices": []})
        return {"timestamp": _stamp(t_ns), "frame_id": NED_FRAME, "id": "obstacles",
                "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
                "cylinders": cylinders, "cubes": cubes, "lines": lines}


def write_record(record: RunRecord, path, rate_hz: float | None = None, **sink_options) -> Path:
    """Write a whole ``RunRecord`` to ``path`` as the engine would have streamed it; returns the path."""
    sink = McapSink(path, rate_hz=rate_hz, **sink_options)
    try:
        sink.start(record.scenario, record.seed,
                   {rid: {"kind": tr.kind, "radius": tr.radius} for rid, tr in record.robots.items()},
                   [{"id": ob.obstacle_id, "shape": ob.shape, "size": ob.size, "height": ob.height}
                    for ob in record.obstacles])
        sink.write_static_scene(record.planned_routes, record.survey_areas)
        # one merged timeline: robot samples, obstacle samples, events and photos in time order
        times = [tr.t for tr in record.robots.values()] + [ob.t for ob in record.obstacles]
        grid = np.unique(np.concatenate(times)) if times else np.zeros(0)
        robot_idx = {rid: 0 for rid in record.robots}
        obstacle_idx = [0] * len(record.obstacles)
        pending = sorted([(e.t, 0, k) for k, e in enumerate(record.events)]
                         + [(ph.t, 1, k) for k, ph in enumerate(record.photos)])
        next_pending = 0
        for t in grid:
            while next_pending < len(pending) and pending[next_pending][0] <= t:
                _, what, k = pending[next_pending]
                if what == 0:
                    sink.write_event(record.events[k])
                else:
                    ph = record.photos[k]
                    sink.write_photo(ph.t, ph.robot_id, ph.position, ph.footprint)
                next_pending += 1
            positions = {}
            for j, ob in enumerate(record.obstacles):
                i = obstacle_idx[j]
                if i < len(ob.t) and ob.t[i] == t:
                    positions[ob.obstacle_id] = ob.p[i]
                    obstacle_idx[j] = i + 1
            if positions:
                sink.write_obstacles(float(t), positions)
            states = {}
            for rid, tr in record.robots.items():
                i = robot_idx[rid]
                if i < len(tr.t) and tr.t[i] == t:
                    rep = bool(tr.repulsion[i]) if len(tr.repulsion) > i else False
                    states[rid] = {"p": tr.p[i], "v": tr.v[i], "q": tr.q[i], "p_ref": tr.p_ref[i],
                                   "v_ref": tr.v_ref[i], "p_est": tr.p_est[i], "repulsion": rep}
                    robot_idx[rid] = i + 1
            if states:
                sink.write_states(float(t), states)
        for _, what, k in pending[next_pending:]:
            if what == 0:
                sink.write_event(record.events[k])
            else:
                ph = record.photos[k]
                sink.write_photo(ph.t, ph.robot_id, ph.position, ph.footprint)
        sink.finish(metrics=record.metrics, interrupted=record.interrupted)
    finally:
        sink.finish()
    return Path(path)

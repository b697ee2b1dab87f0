"""A robot's health on ``/<id>/health`` as diagnostic_msgs/DiagnosticArray (the type ROS's diagnostics
aggregator and ``rqt_robot_monitor`` read), one DiagnosticStatus per message.

The status: ``name`` ``<id>/onboard``, ``hardware_id`` the robot id, ``level`` OK, WARN (navigation not ready,
or a neighbour not heard for longer than ``stale_s``) or ERROR (crashed), ``message`` a short summary, and the
flags as key/value strings: ``armed``, ``landed``, ``crashed``, ``nav_ready`` (``true``/``false``), and the
neighbour link's counts (``neighbours_heard``, ``neighbour_oldest_s``, ``neighbours_received``, ``_lost``,
``_stale``, ``_malformed``). ``HealthPublisher`` sends it at 1 Hz of simulated time and at once when the level
or a flag changes (docs/network.md, Key space per robot).
"""

from __future__ import annotations

from swarmgnc.net import ros2_messages as rm
from swarmgnc.net.ros2_names import RELIABLE_10

DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
TOPIC = "health"
OK, WARN, ERROR = 0, 1, 2
FLAGS = ("armed", "landed", "crashed", "nav_ready")
_T = rm.TYPESTORE.types


def level_of(flags: dict, oldest_s: float, stale_s: float) -> int:
    if flags["crashed"]:
        return ERROR
    if not flags["nav_ready"] or oldest_s > stale_s:
        return WARN
    return OK


def health_msg(t_ns: int, robot_id: str, flags: dict, counts: dict, level: int):
    """The DiagnosticArray of one robot's health; ``flags`` the booleans of ``FLAGS``, ``counts`` numbers."""
    words = [k for k in ("crashed", "landed") if flags[k]] + ([] if flags["armed"] else ["disarmed"])
    words += [] if flags["nav_ready"] else ["navigation not ready"]
    values = [_T["diagnostic_msgs/msg/KeyValue"](key=k, value="true" if flags[k] else "false") for k in FLAGS]
    values += [_T["diagnostic_msgs/msg/KeyValue"](key=k, value=f"{v:g}") for k, v in counts.items()]
    status = _T["diagnostic_msgs/msg/DiagnosticStatus"](
        level=int(level), name=f"{robot_id}/onboard", message=", ".join(words) or "ok", hardware_id=robot_id,
        values=values)
    return _T[DIAGNOSTIC_ARRAY](header=rm._header(t_ns, robot_id), status=[status])


def health_fields(msg) -> dict:
    """(t_ns, robot_id, level, flags, counts) of a health message built by ``health_msg``."""
    (status,) = msg.status
    kv = {v.key: v.value for v in status.values}
    return dict(t_ns=msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, robot_id=status.hardware_id,
                level=int(status.level),
                flags={k: kv[k] == "true" for k in FLAGS},
                counts={k: float(v) for k, v in kv.items() if k not in FLAGS})


class HealthPublisher:
    """Publishes on ``/<id>/health`` of ``node`` every ``period_s`` (simulated) and when the level or a flag
    changes; ``update`` is called at each guidance tick."""

    def __init__(self, node, robot_id: str, period_s: float = 1.0, stale_s: float = 1.0):
        self.robot_id = robot_id
        self.period_s, self.stale_s = period_s, stale_s
        self._pub = node.publisher(f"/{robot_id}/{TOPIC}", DIAGNOSTIC_ARRAY, RELIABLE_10)
        self._last = None  # (t, level, flags) of the last one sent
        self.sent = 0

    def update(self, t: float, flags: dict, counts: dict) -> bool:
        level = level_of(flags, counts.get("neighbour_oldest_s", 0.0), self.stale_s)
        key = (level, tuple(bool(flags[k]) for k in FLAGS))
        if self._last is not None and self._last[1] == key and t - self._last[0] < self.period_s - 1e-9:
            return False
        self._pub.publish(health_msg(rm.seconds_to_ns(t), self.robot_id, flags, counts, level))
        self._last = (t, key)
        self.sent += 1
        return True

"""The neighbour-state link: a robot publishes its own state and keeps the latest state of every other robot.

Each robot publishes nav_msgs/Odometry on ``/<id>/odometry`` (node ``/<id>/onboard``, reliable, keep last 10,
with rmw_zenoh's attachment) and subscribes to every robot's ``<domain>/*/odometry/<type>/<hash>`` key. What
it hears (and the simulator's ``/sim/<id>/odometry`` for a robot whose process is gone: ``net.failover``) goes
through the link's impairment (``impairments.DelayQueue``, when the network config has one)
into a table of the latest state per robot, with its age. Who is there is told by the Zenoh liveliness
tokens of the robots' odometry publishers: a robot appears when its token does and is gone, with its state
dropped, when the token goes (its process ended, or its session's lease ran out).

Arrays in and out are swarmgnc's: position and velocity NED (m, m/s), attitude (w, x, y, z) body(FRD)→NED,
rates FRD (rad/s); the message module does the change to ROS's frames.

Counts: ``received`` (decoded samples from other robots), ``malformed`` (dropped: bad CDR, attachment or
values), ``stale`` (not applied: its sequence number is not newer than the held state's from the same
publisher, i.e. reordered by jitter or repeated), ``lost`` (dropped by the impairment).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarmgnc.net import ros2_messages as rm
from swarmgnc.comms.impairments import NetworkConfig
from swarmgnc.core.errors import UserError
from swarmgnc.net.ros2_names import LIVELINESS_PREFIX, PUBLISHER, RELIABLE_10, dds_type_name, is_name_chunk
from swarmgnc.net.ros2_node import Ros2Context, SampleReader

TOPIC = "odometry"
NODE = "onboard"
SIM = "sim"  # the simulator's namespace: it speaks for a robot whose process is gone (net.failover)


@dataclass(frozen=True)
class NeighbourState:
    robot_id: str
    t_ns: int                 # the sender's stamp (simulated time under /clock)
    position: np.ndarray      # NED, m
    velocity: np.ndarray      # NED, m/s
    attitude: np.ndarray      # (w, x, y, z), body FRD → NED
    rates: np.ndarray         # FRD, rad/s
    sequence_number: int      # the attachment's, per publisher
    source_time_ns: int       # the attachment's: the sender's wall clock at the put
    received_at: float        # the receiver's clock (s) when the state reached the table

    def position_at(self, t: float, horizon: float) -> np.ndarray:
        """Where the neighbour is at time ``t`` (s, the stamps' clock) if it kept its velocity since its stamp:
        carried forward by the state's age, at most ``horizon`` s (never backwards)."""
        ahead = min(max(t - self.t_ns * 1e-9, 0.0), horizon)
        return self.position + self.velocity * ahead


def _robot_of_key(key: str) -> str | None:
    """The robot id of a data key ``<domain>/<id>/odometry/...``, or of the simulator's for a lost robot,
    ``<domain>/sim/<id>/odometry/...`` (``net.failover.FailoverOdometry``)."""
    parts = key.split("/", 4)
    if len(parts) >= 4 and parts[2] == TOPIC:
        return parts[1]
    if len(parts) == 5 and parts[1] == SIM and parts[3] == TOPIC:
        return parts[2]
    return None


def _robot_of_token(key: str) -> str | None:
    """The robot id of an odometry publisher's token (topic chunk ``%<id>%odometry``), else None."""
    parts = key.split("/")
    if len(parts) < 13 or parts[5] != PUBLISHER:
        return None
    chunks = parts[9].split("%")
    if len(chunks) != 3 or chunks[0] or chunks[2] != TOPIC or not is_name_chunk(chunks[1]):
        return None
    return chunks[1]


class NeighbourLink:
    """One robot's end of the neighbour-state link, on an open Zenoh session (closed by the caller).

    ``clock`` (monotonic seconds) times ages and the impairment's delays. ``on_delivery(state)`` is called
    with every sample's state as the link delivers it (after the impairment; stale ones too, before the
    table keeps the newest), ``on_presence(robot_id, alive)`` when a robot comes or goes; both run on
    Zenoh's threads, or in ``poll`` for delayed samples, and must be quick."""

    def __init__(self, session, robot_id: str, domain: int = 0, network: NetworkConfig | None = None,
                 frame_id: str = "map", clock: Callable[[], float] = time.monotonic,
                 on_delivery: Callable[[NeighbourState], None] | None = None,
                 on_presence: Callable[[str, bool], None] | None = None):
        if not is_name_chunk(robot_id):
            raise UserError(f"a robot id must be one ROS name chunk ([A-Za-z_][A-Za-z0-9_]*), got {robot_id!r}")
        self.robot_id = robot_id
        self.frame_id = frame_id
        self.child_frame_id = f"{robot_id}/base_link"
        self.clock = clock
        self.network = network or NetworkConfig()
        self.on_delivery, self.on_presence = on_delivery, on_presence
        self.received = self.malformed = self.stale = 0
        self._reader = SampleReader(rm.ODOMETRY)
        self._lock = threading.Lock()
        self._states: dict[str, NeighbourState] = {}
        self._gids: dict[str, bytes] = {}
        self._present: set[str] = set()
        self._links = {}
        self._gone_at: dict[str, float] = {}
        dds, type_hash = dds_type_name(rm.ODOMETRY), rm.type_hash(rm.ODOMETRY)
        # subscribers first: a peer that sees this robot's token has a route to them already
        self._subs = [session.declare_subscriber(f"{domain}/{who}/{TOPIC}/{dds}/{type_hash}", self._on_sample)
                      for who in ("*", f"{SIM}/*")]
        self._tokens = session.liveliness().declare_subscriber(
            f"{LIVELINESS_PREFIX}/{domain}/*/*/*/{PUBLISHER}/*/*/*/*/{dds}/{type_hash}/*", self._on_token, history=True)
        self._ctx = Ros2Context.of(session, domain)
        self.node = self._ctx.node(f"/{robot_id}", NODE)  # the robot's other topics go on it too (net.health)
        self._pub = self.node.publisher(f"/{robot_id}/{TOPIC}", rm.ODOMETRY, RELIABLE_10)

    # ---- sending -------------------------------------------------------------------------------------
    def publish(self, t_ns: int, position, velocity, attitude, rates) -> None:
        self._pub.publish(rm.odometry_msg(t_ns, self.frame_id, self.child_frame_id, position, velocity, attitude,
                                          rates))

    # ---- receiving -----------------------------------------------------------------------------------
    def _on_sample(self, sample) -> None:
        robot = _robot_of_key(str(sample.key_expr))
        if robot is None or robot == self.robot_id:
            return
        now = self.clock()
        got = self._reader.read(sample.payload, sample.attachment)
        try:
            state = None if got is None else rm.odometry_state(got[0])
        except rm.MessageError:
            state = None
        if state is None:
            with self._lock:
                self.malformed += 1
            return
        item = (robot, state, got[1])
        with self._lock:
            self.received += 1
            link = self._links.get(robot)
            if link is None:
                link = self._links[robot] = self.network.link(f"/{robot}/{TOPIC}", self.robot_id)
            if link.impairment.is_none:
                self._apply(item, now)
            else:
                link.push(item, now)

    def _apply(self, item, now: float) -> None:
        robot, (t_ns, p, v, q, w), att = item
        state = NeighbourState(robot, t_ns, p, v, q, w, att.sequence_number, att.source_timestamp_ns, now)
        if self.on_delivery is not None:
            self.on_delivery(state)
        held = self._states.get(robot)
        if held is not None and self._gids.get(robot) == att.gid and att.sequence_number <= held.sequence_number:
            self.stale += 1
            return
        self._states[robot] = state
        self._gids[robot] = att.gid

    def _on_token(self, sample) -> None:
        robot = _robot_of_token(str(sample.key_expr))
        if robot is None or robot == self.robot_id:
            return
        alive = "PUT" in str(sample.kind)
        with self._lock:
            if alive:
                self._present.add(robot)
            else:
                self._present.discard(robot)
                self._states.pop(robot, None)
                self._gids.pop(robot, None)
                if robot in self._links:
                    self._links[robot].clear()
                self._gone_at[robot] = self.clock()
        if self.on_presence is not None:
            self.on_presence(robot, alive)

    def poll(self, now: float | None = None) -> int:
        """Move the delayed samples whose time has come into the table; how many arrived."""
        now = self.clock() if now is None else now
        n = 0
        with self._lock:
            for link in self._links.values():
                for item in link.pop_due(now):
                    self._apply(item, now)
                    n += 1
        return n

    # ---- the table -----------------------------------------------------------------------------------
    def states(self, max_age: float | None = None) -> dict[str, NeighbourState]:
        """The latest state of each robot heard (and not gone), or of those not older than ``max_age`` s."""
        with self._lock:
            states = dict(self._states)
        if max_age is None:
            return states
        now = self.clock()
        return {k: s for k, s in states.items() if now - s.received_at <= max_age}

    def ages(self) -> dict[str, float]:
        """Seconds since each robot's latest state reached the table."""
        now = self.clock()
        with self._lock:
            return {k: now - s.received_at for k, s in self._states.items()}

    @property
    def present(self) -> set[str]:
        """The robots whose odometry publisher's liveliness token is alive."""
        with self._lock:
            return set(self._present)

    def gone_at(self, robot_id: str) -> float | None:
        """When (this link's clock) the robot's token was last seen to go, or None."""
        with self._lock:
            return self._gone_at.get(robot_id)

    @property
    def lost(self) -> int:
        """Samples the impairment dropped."""
        with self._lock:
            return sum(link.dropped for link in self._links.values())

    def close(self) -> None:
        """Undeclare the token, publisher and subscribers (peers see this robot go)."""
        self._ctx.release(self.node)  # (the session's context may serve the process's other nodes)
        self._tokens.undeclare()
        for sub in self._subs:
            sub.undeclare()

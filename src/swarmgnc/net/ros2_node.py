"""A ROS 2 node as rmw_zenoh shows it, on any Zenoh-like session.

``Ros2Context`` stands for one rmw context: one session, one domain, one counter that numbers its nodes and
entities from 0 (rmw_zenoh's ids). ``context.node(ns, name)`` declares the node's liveliness token;
``node.publisher(topic, type, qos)`` declares the entity token and a publisher on the data key, and
``publish(msg)`` puts the CDR bytes with the 33-byte attachment (rising sequence number, source time, GID).
``SampleReader`` is the receiving half: it decodes a sample and its attachment, and drops and counts what
is malformed rather than raising in a subscriber callback.

The session needs only ``declare_publisher(key)`` (returning something with ``put(payload, attachment=)``
and ``undeclare()``) and ``liveliness().declare_token(key)`` (returning something with ``undeclare()``), as
eclipse-zenoh's ``Session`` has; the zid is read from ``session.zid()`` unless given.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable

from swarmgnc.core.errors import UserError
from swarmgnc.net import ros2_messages
from swarmgnc.net.attachment import Attachment, AttachmentError
from swarmgnc.net.ros2_names import PUBLISHER, SENSOR_DATA, NodeName, QoS, data_key, gid


class Ros2Context:
    """One rmw context on ``session``. Use ``Ros2Context.of(session)`` where several parts of a process share a
    session: rmw_zenoh numbers the nodes and entities of a session from one counter, and two counters on one
    session would give two nodes the same id."""

    _of_session: dict[int, "Ros2Context"] = {}

    @classmethod
    def of(cls, session, domain: int = 0) -> "Ros2Context":
        """The one context of ``session`` in ``domain`` (made at the first call)."""
        ctx = cls._of_session.get(id(session))
        if ctx is None or ctx.session is not session:
            ctx = cls._of_session[id(session)] = cls(session, domain)
        elif ctx.domain != domain:
            raise UserError(f"session already has a ROS context in domain {ctx.domain}, not {domain}")
        return ctx

    def __init__(self, session, domain: int = 0, zid: str | None = None, clock: Callable[[], int] = time.time_ns):
        self.session = session
        self.domain = domain
        self.zid = zid if zid is not None else str(session.zid())
        self.clock = clock  # source time of the attachments: ns since the Unix epoch
        self._ids = itertools.count()
        self._nodes: list[Ros2Node] = []

    def next_id(self) -> int:
        return next(self._ids)

    def node(self, namespace: str, name: str, enclave: str = "") -> Ros2Node:
        n = Ros2Node(self, NodeName(self.domain, self.zid, self.next_id(), namespace, name, enclave))
        self._nodes.append(n)
        return n

    def node_once(self, namespace: str, name: str) -> Ros2Node:
        """The node of that namespace and name declared in this context, declared now if it is not yet."""
        for n in self._nodes:
            if n.name.namespace == namespace and n.name.name == name:
                return n
        return self.node(namespace, name)

    def release(self, node: Ros2Node) -> None:
        """Undeclare one node (its user is done with it); the context is dropped with its last node."""
        node.close()
        if node in self._nodes:
            self._nodes.remove(node)
        if not self._nodes:
            self.close()

    def close(self) -> None:
        """Undeclare everything (peers see the tokens' DELETE)."""
        for n in reversed(self._nodes):
            n.close()
        self._nodes.clear()
        if Ros2Context._of_session.get(id(self.session)) is self:
            del Ros2Context._of_session[id(self.session)]


class Ros2Node:
    def __init__(self, context: Ros2Context, name: NodeName):
        self.context = context
        self.name = name
        self.token_key = name.node_token()
        self._token = context.session.liveliness().declare_token(self.token_key)
        self._publishers: list[Ros2Publisher] = []

    def publisher(self, topic: str, ros_type: str, qos: QoS = SENSOR_DATA, **options) -> Ros2Publisher:
        """``options``: passed to the session's ``declare_publisher`` (e.g. Zenoh's congestion control)."""
        p = Ros2Publisher(self, self.context.next_id(), topic, ros_type, qos, **options)
        self._publishers.append(p)
        return p

    def close(self) -> None:
        for p in self._publishers:
            p.close()
        self._publishers.clear()
        if self._token is not None:
            self._token.undeclare()
            self._token = None


class Ros2Publisher:
    def __init__(self, node: Ros2Node, eid: int, topic: str, ros_type: str, qos: QoS, **options):
        self.ros_type = ros_type
        self.type_hash = ros2_messages.type_hash(ros_type)
        self.key = data_key(node.name.domain, topic, ros_type, self.type_hash)
        self.token_key = node.name.entity_token(eid, PUBLISHER, topic, ros_type, self.type_hash, qos)
        self.gid = gid(self.token_key)
        self._clock = node.context.clock
        session = node.context.session
        # the publisher exists before its token announces it, so a subscriber that reacts to the token
        # does not miss the first samples for want of a route
        self._publisher = session.declare_publisher(self.key, **options)
        self._token = session.liveliness().declare_token(self.token_key)
        self.sequence_number = 0

    def publish(self, msg) -> Attachment:
        """Encode and put ``msg``; returns the attachment sent with it."""
        if getattr(msg, "__msgtype__", None) != self.ros_type:
            raise UserError(f"publisher of {self.ros_type} given a {getattr(msg, '__msgtype__', type(msg).__name__)}")
        return self.put(ros2_messages.encode(msg))

    def put(self, cdr: bytes) -> Attachment:
        """Put CDR bytes already encoded as this publisher's type, with the attachment; returns it."""
        if self._publisher is None:
            raise UserError(f"publisher on {self.key} is closed")
        self.sequence_number += 1
        att = Attachment(self.sequence_number, int(self._clock()), self.gid)
        self._publisher.put(cdr, attachment=att.encode())
        return att

    def close(self) -> None:
        if self._token is not None:
            self._token.undeclare()
            self._publisher.undeclare()
            self._token = self._publisher = None


class SampleReader:
    """Decodes received samples of one type; malformed ones (bad CDR, missing or bad attachment) are
    dropped and counted in ``dropped`` with the last reason in ``last_error``."""

    def __init__(self, ros_type: str):
        ros2_messages.type_hash(ros_type)  # fails early on an unknown type
        self.ros_type = ros_type
        self.received = 0
        self.dropped = 0
        self.last_error = ""

    def read(self, payload, attachment) -> tuple | None:
        """``(message, Attachment)``, or None for a dropped sample."""
        try:
            if attachment is None:
                raise AttachmentError("sample without an attachment")
            att = Attachment.decode(attachment)
            msg = ros2_messages.decode(payload, self.ros_type)
        except (AttachmentError, ros2_messages.MessageError) as exc:
            self.dropped += 1
            self.last_error = str(exc)
            return None
        self.received += 1
        return msg, att

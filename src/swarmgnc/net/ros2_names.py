"""rmw_zenoh's names: data key expressions, liveliness tokens, the QoS string and the GID.

Follows ros2/rmw_zenoh ``docs/design.md`` and ``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp`` as summarised
in /work/shared/PROTOCOLS.md §9:

* data key   ``<domain>/<topic without leading/trailing '/'>/<pkg>::msg::dds_::<Type>_/<RIHS01 hash>``
* node token ``@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>``
* entity     ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/<MP|MS|SS|SC>/<enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<qos>``

Names inside tokens are mangled '/' → '%' so that each one stays a single key chunk (the root namespace and
the empty enclave become ``%``). The GID of an entity is XXH3-128 of its token.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import xxhash

from swarmgnc.core.errors import UserError

LIVELINESS_PREFIX = "@ros2_lv"
NODE = "NN"
PUBLISHER = "MP"
SUBSCRIPTION = "MS"
SERVICE = "SS"
CLIENT = "SC"
_ENTITY_KINDS = (PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT)

_ZID = re.compile(r"[0-9a-f]{1,32}")
_NAME_CHUNK = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_TYPE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)/(msg|srv)/([A-Za-z_][A-Za-z0-9_]*)")
_HASH = re.compile(r"RIHS01_[0-9a-f]{64}")


def _check_name(name: str, what: str, absolute: bool) -> None:
    """ROS 2 names: chunks of [A-Za-z_][A-Za-z0-9_]* joined by '/', absolute ones with a leading '/'."""
    if not isinstance(name, str):
        raise UserError(f"{what} must be a string, got {type(name).__name__}")
    body = name[1:] if name.startswith("/") else name
    if absolute and not name.startswith("/"):
        raise UserError(f"{what} {name!r} must start with '/'")
    if body == "" and what == "namespace":
        return
    if not all(_NAME_CHUNK.fullmatch(c) for c in body.split("/")):
        raise UserError(f"{what} {name!r} is not a valid ROS 2 name (chunks of letters, digits and '_' joined by '/')")


def is_name_chunk(text) -> bool:
    """Whether ``text`` is one ROS name chunk (a robot id, a node name): ``[A-Za-z_][A-Za-z0-9_]*``."""
    return isinstance(text, str) and _NAME_CHUNK.fullmatch(text) is not None


def mangle(name: str) -> str:
    """A ROS name as one key chunk: '/' → '%'; the empty name (root namespace, no enclave) is '%'."""
    return name.replace("/", "%") if name not in ("", "/") else "%"


def dds_type_name(ros_type: str) -> str:
    """``sensor_msgs/msg/Imu`` → ``sensor_msgs::msg::dds_::Imu_`` (the name rmw_zenoh puts on the wire)."""
    m = _TYPE.fullmatch(ros_type)
    if not m:
        raise UserError(f"ROS type {ros_type!r} must read 'package/msg/Type' (or 'package/srv/Type')")
    pkg, kind, name = m.groups()
    return f"{pkg}::{kind}::dds_::{name}_"


def _check_hash(type_hash: str) -> None:
    if not isinstance(type_hash, str) or not _HASH.fullmatch(type_hash):
        raise UserError(f"type hash {type_hash!r} must read 'RIHS01_' and 64 lowercase hex digits")


def data_key(domain: int, topic: str, ros_type: str, type_hash: str) -> str:
    """The key expression samples of ``topic`` are put on."""
    _check_domain(domain)
    _check_name(topic, "topic", absolute=True)
    _check_hash(type_hash)
    return f"{domain}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


def _check_domain(domain: int) -> None:
    # ROS_DOMAIN_ID is 0..232 for DDS; rmw_zenoh only needs a non-negative integer chunk
    if isinstance(domain, bool) or not isinstance(domain, int) or domain < 0:
        raise UserError(f"ROS domain id must be a non-negative integer, got {domain!r}")


# ---- QoS ------------------------------------------------------------------------------------------
RELIABLE, BEST_EFFORT = 1, 2  # ros2/rmw types.h: rmw_qos_reliability_policy_e
TRANSIENT_LOCAL, VOLATILE = 1, 2  # rmw_qos_durability_policy_e
KEEP_LAST, KEEP_ALL = 1, 2  # rmw_qos_history_policy_e
AUTOMATIC, MANUAL_BY_TOPIC = 1, 3  # rmw_qos_liveliness_policy_e
_DEFAULT_DEPTH = 42  # rmw_zenoh's default history depth: a field equal to its default is written empty


@dataclass(frozen=True)
class QoS:
    """A ROS 2 QoS profile; durations are (seconds, nanoseconds), None meaning infinite (the default)."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = _DEFAULT_DEPTH
    deadline: tuple[int, int] | None = None
    lifespan: tuple[int, int] | None = None
    liveliness: int = AUTOMATIC
    liveliness_lease: tuple[int, int] | None = None

    def __post_init__(self):
        for field, allowed in (("reliability", (RELIABLE, BEST_EFFORT)), ("durability", (TRANSIENT_LOCAL, VOLATILE)),
                               ("history", (KEEP_LAST, KEEP_ALL)), ("liveliness", (AUTOMATIC, MANUAL_BY_TOPIC))):
            if getattr(self, field) not in allowed:
                raise UserError(f"QoS {field} must be one of {allowed}, got {getattr(self, field)!r}")
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 0:
            raise UserError(f"QoS depth must be a non-negative integer, got {self.depth!r}")

    def key(self) -> str:
        """``R:D:H,depth:DLs,DLns:LSs,LSns:L,LLs,LLns`` with default fields left empty."""

        def opt(value, default):
            return "" if value == default else str(value)

        def dur(d):
            return ("", "") if d is None else (str(d[0]), str(d[1]))

        dl, ls, ll = dur(self.deadline), dur(self.lifespan), dur(self.liveliness_lease)
        return (f"{opt(self.reliability, RELIABLE)}:{opt(self.durability, VOLATILE)}:"
                f"{opt(self.history, KEEP_LAST)},{opt(self.depth, _DEFAULT_DEPTH)}:{dl[0]},{dl[1]}:{ls[0]},{ls[1]}:"
                f"{opt(self.liveliness, AUTOMATIC)},{ll[0]},{ll[1]}")


SENSOR_DATA = QoS(reliability=BEST_EFFORT, depth=5)  # rmw_qos_profile_sensor_data
RELIABLE_10 = QoS(depth=10)  # rclcpp's default: reliable, volatile, keep last 10
LATCHED = QoS(durability=TRANSIENT_LOCAL, depth=1)  # late joiners get the last sample


# ---- liveliness tokens ------------------------------------------------------------------------------
@dataclass(frozen=True)
class NodeName:
    """Where a node lives on the wire: its domain, session zid, node id, namespace, name and enclave."""

    domain: int
    zid: str
    nid: int
    namespace: str
    name: str
    enclave: str = ""

    def __post_init__(self):
        _check_domain(self.domain)
        if not isinstance(self.zid, str) or not _ZID.fullmatch(self.zid):
            raise UserError(f"zenoh session id {self.zid!r} must be up to 32 lowercase hex digits")
        _check_id(self.nid, "node id")
        _check_name(self.namespace, "namespace", absolute=True)
        _check_name(self.name, "node name", absolute=False)
        if "/" in self.name:
            raise UserError(f"node name {self.name!r} must not contain '/'")
        if self.enclave:
            _check_name(self.enclave, "enclave", absolute=True)

    def _prefix(self, eid: int, kind: str) -> str:
        return (f"{LIVELINESS_PREFIX}/{self.domain}/{self.zid}/{self.nid}/{eid}/{kind}/"
                f"{mangle(self.enclave)}/{mangle(self.namespace)}/{self.name}")

    def node_token(self) -> str:
        return self._prefix(self.nid, NODE)

    def entity_token(self, eid: int, kind: str, topic: str, ros_type: str, type_hash: str, qos: QoS) -> str:
        """The token of a publisher, subscription, service or client ``eid`` of this node."""
        _check_id(eid, "entity id")
        if kind not in _ENTITY_KINDS:
            raise UserError(f"entity kind must be one of {_ENTITY_KINDS}, got {kind!r}")
        _check_name(topic, "topic", absolute=True)
        _check_hash(type_hash)
        return f"{self._prefix(eid, kind)}/{mangle(topic)}/{dds_type_name(ros_type)}/{type_hash}/{qos.key()}"


def _check_id(value: int, what: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise UserError(f"{what} must be a non-negative integer, got {value!r}")


def gid(token: str) -> bytes:
    """The 16-byte GID rmw_zenoh derives from an entity's token: XXH3-128 (seed 0), low 64 bits first, each
    half little-endian, i.e. the big-endian digest reversed."""
    return xxhash.xxh3_128(token.encode()).digest()[::-1]

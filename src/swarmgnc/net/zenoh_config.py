"""Zenoh configurations for a scenario's processes: a TLS router with access control, its clients, and plain
(no TLS) peer and router configs.

Topology with security: one router (on the ground station, or this machine) enforces the access control;
every process — each robot, the coordinator, the simulator, observers such as a ROS 2 bridge or a logger —
is a *client* of it over mutual TLS with its own certificate (``swarmgnc.net.certs``). Clients never talk
to each other directly, so the router sees, and can drop, everything. Zenoh 1.x key names and ACL semantics
are in /work/shared/PROTOCOLS.md §10; the key space in docs/network.md.

Who may write what (ingress rules at the router; ``deny`` is the default, deny beats allow):

* robot X: put/delete under ``*/X/**`` except the simulator's topics there (sensors, truth), liveliness
  tokens of nodes in namespace ``/X`` except the simulator's ``/X/sim_bridge`` and plain tokens under
  ``*/X/**`` (the processes' readiness, ``net.lockstep.ready_token``), queryables/replies under ``*/X/**``
  (ROS services in its namespace);
* coordinator: put/delete, tokens (node and plain) and queryables in its own namespace ``/coordinator``; mission commands
  are its topics ``/coordinator/mission/<robot id>``. ``coordinator`` is a reserved id, so no robot's rule
  covers them;
* sim: each robot's sensor and truth topics and its ``/<id>/sim_bridge`` node tokens, ``/clock``, and its
  own namespace ``/sim`` (data, node and plain tokens);
* everyone (observers too): declare subscribers, liveliness subscribers, queries and liveliness queries on
  everything, and receive (egress) all data, tokens and replies.
"""

from __future__ import annotations

import json
from pathlib import Path

from swarmgnc.core.errors import UserError
from swarmgnc.net import certs
from swarmgnc.net.ros2_names import LIVELINESS_PREFIX as LV

PORT = 7447
# the simulator's topics inside each robot's namespace (docs/network.md key space)
SIM_TOPICS = ("imu", "mag", "gnss", "baro", "truth")
SIM_NODE = "sim_bridge"
MISSION_TOPIC = "mission"  # /coordinator/mission/<robot id>
_READ = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"]
_DELIVER = ["put", "delete", "liveliness_token", "reply", "declare_queryable"]
_WRITE = ["put", "delete"]
_SERVE = ["declare_queryable", "reply"]
_EVERYTHING = ["**", LV + "/**"]


def mission_key(robot_id: str, domain: int | str = 0) -> str:
    """The key expression (without type and hash) of the coordinator's mission commands to one robot."""
    return f"{domain}/{certs.COORDINATOR}/{MISSION_TOPIC}/{certs.check_id(robot_id)}"


def _check_robots(robot_ids) -> list[str]:
    ids = [certs.check_id(r) for r in robot_ids]
    if not ids:
        raise UserError("the access control needs at least one robot id")
    reserved = sorted(set(ids) & set(certs.RESERVED_IDS))
    if reserved:
        raise UserError(f"robot id {reserved[0]!r} is reserved for a process (reserved: {', '.join(certs.RESERVED_IDS)})")
    if len(set(ids)) != len(ids):
        raise UserError(f"robot ids repeat: {ids}")
    return ids


def _rule(rule_id, messages, keys, flows=("ingress",), permission="allow") -> dict:
    return {"id": rule_id, "messages": list(messages), "flows": list(flows), "permission": permission,
            "key_exprs": list(keys)}


def _in_ns(ns: str) -> list[str]:
    return [f"*/{ns}/**"]


def _tokens(ns: str, node: str | None = None) -> str:
    """The liveliness tokens of the nodes in namespace ``/<ns>`` (of one node there): a token's chunks are
    @ros2_lv/<dom>/<zid>/<nid>/<eid>/<kind>/<enclave>/<namespace>/<node>/..."""
    return f"{LV}/*/*/*/*/*/*/%{ns}/" + (f"{node}/**" if node else "**")


def access_control(robot_ids, observers=()) -> dict:
    """The router's ``access_control`` section for these robots, the coordinator, the sim and read-only
    observers (subjects matched by their certificate's CN over TLS links)."""
    ids = _check_robots(robot_ids)
    observers = [certs.check_id(o) for o in observers]
    clash = sorted(set(observers) & (set(ids) | set(certs.RESERVED_IDS)))
    if clash:
        raise UserError(f"observer id {clash[0]!r} is also a robot or a process id")
    rules = [_rule("read", _READ, _EVERYTHING, flows=("ingress", "egress")),
             _rule("deliver", _DELIVER, _EVERYTHING, flows=("egress",))]
    policies = []

    def policy(subject, own_rules):
        policies.append({"id": subject, "rules": ["read", "deliver", *own_rules], "subjects": [subject]})

    for r in ids:
        rules += [_rule(f"{r}_write", _WRITE + _SERVE, _in_ns(r)),
                  _rule(f"{r}_token", ["liveliness_token"], [_tokens(r), *_in_ns(r)]),
                  # the simulator's topics and node in the robot's namespace stay the simulator's
                  _rule(f"{r}_not_sim", _WRITE + _SERVE, [f"*/{r}/{t}/**" for t in SIM_TOPICS], permission="deny"),
                  _rule(f"{r}_not_sim_token", ["liveliness_token"],
                        [_tokens(r, SIM_NODE)], permission="deny")]
        policy(r, [f"{r}_write", f"{r}_token", f"{r}_not_sim", f"{r}_not_sim_token"])
    c = certs.COORDINATOR
    rules += [_rule(f"{c}_write", _WRITE + _SERVE, _in_ns(c)),
              _rule(f"{c}_token", ["liveliness_token"], [_tokens(c), *_in_ns(c)])]
    policy(c, [f"{c}_write", f"{c}_token"])
    s = certs.SIM
    rules += [_rule(f"{s}_write", _WRITE + _SERVE,
                    [*_in_ns(s), "*/clock/**", *(f"*/{r}/{t}/**" for r in ids for t in SIM_TOPICS)]),
              _rule(f"{s}_token", ["liveliness_token"],
                    [_tokens(s), *_in_ns(s), *(_tokens(r, SIM_NODE) for r in ids)])]
    policy(s, [f"{s}_write", f"{s}_token"])
    for o in observers:
        policy(o, [])
    subjects = [{"id": name, "cert_common_names": [name], "link_protocols": ["tls"]}
                for name in [*ids, c, s, *observers]]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _tls_common(ca: Path) -> dict:
    return {"root_ca_certificate": str(ca), "enable_mtls": True, "verify_name_on_connect": True,
            "close_link_on_expiration": True}


def _no_scouting() -> dict:
    # no multicast: on Wi-Fi it floods, and with TLS every link must be an explicit, authenticated one
    return {"multicast": {"enabled": False}, "gossip": {"enabled": False}}


def router_config(robot_ids, cert_dir, host: str = "127.0.0.1", port: int = PORT, observers=()) -> dict:
    """The TLS router: listens on ``tls/<host>:<port>`` (``0.0.0.0`` for every interface; its certificate must
    then name the address clients connect to: ``swarmgnc certs issue router --host ...``), requires a client
    certificate from the project CA, TLS links only, and the access control of ``access_control``."""
    d = Path(cert_dir).resolve()
    certs.load_ca(d)  # a one-line error when there is no CA
    me = certs.find_identity(d, certs.ROUTER)
    tls = {**_tls_common(d / certs.CA_CERT), "listen_certificate": str(me.cert), "listen_private_key": str(me.key)}
    return {"mode": "router",
            "listen": {"endpoints": [_endpoint("tls", host, port)]},
            "connect": {"endpoints": []},
            "scouting": _no_scouting(),
            "transport": {"link": {"protocols": ["tls"], "tls": tls}},
            "access_control": access_control(robot_ids, observers)}


def client_config(name: str, cert_dir, router_host: str = "127.0.0.1", port: int = PORT) -> dict:
    """A process's session: a client of the TLS router, presenting ``<name>.pem`` (whose CN is what the
    router's access control sees)."""
    d = Path(cert_dir).resolve()
    me = certs.find_identity(d, name)
    tls = {**_tls_common(d / certs.CA_CERT), "connect_certificate": str(me.cert), "connect_private_key": str(me.key)}
    return {"mode": "client",
            "connect": {"endpoints": [_endpoint("tls", router_host, port)]},
            "scouting": _no_scouting(),
            "transport": {"link": {"protocols": ["tls"], "tls": tls}}}


def peer_config(listen_port: int = 0, connect_port: int | None = PORT, host: str = "127.0.0.1") -> dict:
    """Plain TCP peer-to-peer on one machine (no TLS, no access control): every process listens on loopback
    and connects to the first one's well-known port; gossip then lets the peers find each other and link
    directly. The first process passes ``connect_port=None, listen_port=PORT``."""
    return {"mode": "peer",
            "listen": {"endpoints": [_endpoint("tcp", host, listen_port)]},
            "connect": {"endpoints": [] if connect_port is None else [_endpoint("tcp", host, connect_port)]},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
            "transport": {"link": {"protocols": ["tcp"]}}}


def plain_router_config(host: str = "0.0.0.0", port: int = PORT) -> dict:
    """A plain TCP router across machines (a trusted network only: anyone who reaches the port may publish
    anything); processes connect to it as peers or clients at ``tcp/<router host>:<port>``."""
    return {"mode": "router",
            "listen": {"endpoints": [_endpoint("tcp", host, port)]},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
            "transport": {"link": {"protocols": ["tcp"]}}}


def _endpoint(proto: str, host: str, port: int) -> str:
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise UserError(f"port must be 0–65535, got {port!r}")
    certs.check_host(host)
    return f"{proto}/[{host}]:{port}" if ":" in host else f"{proto}/{host}:{port}"


def dumps(config: dict) -> str:
    """The configuration as JSON5 text (plain JSON, which JSON5 accepts) for ``zenoh.Config.from_json5``."""
    return json.dumps(config, indent=2) + "\n"

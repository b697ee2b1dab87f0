"""Zenoh sessions on 127.0.0.1 for tests and benchmarks: peers and routers listen on a port the OS picks (no
fixed port to clash with), multicast scouting off; any may connect to another's locator."""

from __future__ import annotations

import json


def open_peer(connect: list[str] | tuple = (), lease_ms: int | None = None, mode: str = "peer"):
    """An open zenoh session (``mode`` peer, router or client) that listens on ``tcp/127.0.0.1:0`` unless a
    client. ``lease_ms`` shortens the link lease (default 10 000 ms), the time after which a silent peer is
    declared gone."""
    import zenoh

    if mode not in ("peer", "router", "client"):
        raise ValueError(f"zenoh mode must be peer, router or client, got {mode!r}")
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("adminspace/enabled", "true")  # so that ``locator`` can read the port back
    cfg.insert_json5("listen/endpoints", "[]" if mode == "client" else '["tcp/127.0.0.1:0"]')
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if lease_ms is not None:
        cfg.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    return zenoh.open(cfg)


def locator(session) -> str:
    """The ``tcp/127.0.0.1:PORT`` a peer or router from ``open_peer`` listens on (from its admin space)."""
    for reply in session.get(f"@/{session.zid()}/*", timeout=5.0):
        if reply.ok is not None and str(reply.ok.key_expr).rsplit("/", 1)[-1] in ("peer", "router"):
            return json.loads(bytes(reply.ok.payload))["locators"][0]
    raise RuntimeError("the session did not report its locator (adminspace off, or a client?)")

"""Zenoh peers on 127.0.0.1 for tests and benchmarks: each listens on a port the OS picks (no fixed port
to clash with), multicast scouting off, and may connect to another's locator."""

from __future__ import annotations

import json


def open_peer(connect: list[str] | tuple = (), lease_ms: int | None = None):
    """An open zenoh peer session listening on ``tcp/127.0.0.1:0``. ``lease_ms`` shortens the link lease
    (default 10 000 ms), the time after which a silent peer is declared gone."""
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("adminspace/enabled", "true")  # so that ``locator`` can read the port back
    cfg.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if lease_ms is not None:
        cfg.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    return zenoh.open(cfg)


def locator(session) -> str:
    """The ``tcp/127.0.0.1:PORT`` a session from ``open_peer`` listens on."""
    for reply in session.get(f"@/{session.zid()}/peer", timeout=5.0):
        if reply.ok is not None:
            return json.loads(bytes(reply.ok.payload))["locators"][0]
    raise RuntimeError("the session did not report its locator (adminspace off?)")

"""The address of an external MAVLink vehicle a scenario robot is bound to (``link: {mavlink: URL}``).

URL forms (MAVSDK's spelling, turned into the device strings ``pymavlink.mavutil.mavlink_connection`` takes):

| URL | pymavlink | what |
|---|---|---|
| ``udp://[HOST]:PORT``, ``udpin://[HOST]:PORT`` | ``udpin:HOST:PORT`` | listen on PORT (HOST default 0.0.0.0); answer whoever sends (PX4 SITL's onboard link sends to 14540) |
| ``udpout://HOST:PORT`` | ``udpout:HOST:PORT`` | send to HOST:PORT first (a vehicle that listens) |
| ``tcp://HOST:PORT`` | ``tcp:HOST:PORT`` | connect to a TCP server (mavlink-router, a radio bridge) |
| ``serial:///dev/ttyUSB0[:BAUD]`` | ``/dev/ttyUSB0``, baud (default 57600) | a telemetry radio or the autopilot's TELEM port |

Pure parsing, no pymavlink import: the scenario schema validates with it.
"""
from __future__ import annotations

import re
from typing import NamedTuple

DEFAULT_BAUD = 57600
_HOST_PORT = re.compile(r"^(?P<host>[A-Za-z0-9.\-]*|\[[0-9A-Fa-f:]+\]):(?P<port>\d+)$")
_SERIAL = re.compile(r"^(?P<dev>/[^:]+)(?::(?P<baud>\d+))?$")
SCHEMES = ("udp", "udpin", "udpout", "tcp", "serial")


class Address(NamedTuple):
    device: str   # what mavutil.mavlink_connection takes as its first argument
    baud: int     # serial only (ignored otherwise)


def parse(url: str) -> Address:
    """The pymavlink device of ``url``; ValueError with a one-line reason when it is not one of the forms."""
    if not isinstance(url, str) or "://" not in url:
        raise ValueError(f"expected SCHEME://ADDRESS with SCHEME one of {', '.join(SCHEMES)}, got {url!r}")
    scheme, rest = url.split("://", 1)
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r} in {url!r} (known: {', '.join(SCHEMES)})")
    if scheme == "serial":
        m = _SERIAL.match(rest)
        if not m:
            raise ValueError(f"expected serial:///dev/NAME[:BAUD], got {url!r}")
        baud = int(m["baud"]) if m["baud"] else DEFAULT_BAUD
        if baud <= 0:
            raise ValueError(f"baud must be > 0 in {url!r}")
        return Address(m["dev"], baud)
    m = _HOST_PORT.match(rest)
    if not m:
        raise ValueError(f"expected {scheme}://HOST:PORT, got {url!r}")
    port = int(m["port"])
    if not 1 <= port <= 65535:
        raise ValueError(f"port must be 1..65535 in {url!r}")
    host = m["host"]
    if scheme in ("udp", "udpin"):
        return Address(f"udpin:{host or '0.0.0.0'}:{port}", 0)
    if not host:
        raise ValueError(f"{scheme}:// needs a host in {url!r}")
    return Address(f"{'udpout' if scheme == 'udpout' else 'tcp'}:{host}:{port}", 0)

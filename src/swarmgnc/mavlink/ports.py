"""UDP ports of PX4 SITL instance i (PX4 ``init.d-posix/px4-rc.mavlink``; PROTOCOLS.md §1).

PX4 binds one UDP socket per link and sends to a fixed remote port on 127.0.0.1 until a packet arrives:
- "gcs" (normal link): binds 18570+i, sends to 14550 (QGroundControl's default);
- "api" (onboard link, MAVSDK / offboard): binds 14580+i, sends to 14540+i (14549 for every i > 9).
The system id of instance i is i+1, the autopilot's component id is 1.
"""
from __future__ import annotations

from dataclasses import dataclass

LINKS = ("gcs", "api")


@dataclass(frozen=True)
class SitlPorts:
    local: int   # the port the vehicle binds
    remote: int  # the port on 127.0.0.1 it sends to until a peer speaks
    sysid: int


def sitl_ports(instance: int, link: str = "api") -> SitlPorts:
    if not isinstance(instance, int) or not 0 <= instance <= 253:
        raise ValueError(f"SITL instance must be an int in 0..253, got {instance!r}")
    if link == "gcs":
        return SitlPorts(18570 + instance, 14550, instance + 1)
    if link == "api":
        return SitlPorts(14580 + instance, 14540 + instance if instance <= 9 else 14549, instance + 1)
    raise ValueError(f"link must be one of {LINKS}, got {link!r}")

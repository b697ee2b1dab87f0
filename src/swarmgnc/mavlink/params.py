"""The parameter protocol (PARAM_REQUEST_LIST / READ / SET → PARAM_VALUE; PROTOCOLS.md §6).

PX4 uses INT32 and REAL32 only and sends integers bytewise: the int32's bits in the float field. Both ways
are decoded that way here, which is what MAVSDK expects of a PX4 autopilot.
"""
from __future__ import annotations

import math
import struct

from swarmgnc.mavlink.vehicle import Param

INT32, REAL32 = 6, 9
INT_TYPES = frozenset({1, 2, 3, 4, 5, 6})


def encode_value(value: float, mav_type: int) -> float:
    """The float that goes in PARAM_VALUE.param_value."""
    if mav_type in INT_TYPES:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(wire: float, mav_type: int) -> float:
    """The value a PARAM_SET carries (bytewise for integer types)."""
    if mav_type in INT_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


class ParamServer:
    """Serves the endpoint's own parameters followed by the vehicle's."""

    def __init__(self, own: dict[str, Param], vehicle):
        self.own = own
        self.vehicle = vehicle

    def all(self) -> list[Param]:
        return list(self.own.values()) + list(self.vehicle.parameters())

    def value(self, name: str) -> float:
        """An endpoint parameter, else the vehicle's (KeyError if neither has it)."""
        p = self.own.get(name) or next((q for q in self.vehicle.parameters() if q.name == name), None)
        if p is None:
            raise KeyError(name)
        return p.value

    def send(self, mav, index: int, params: list[Param] | None = None) -> None:
        params = self.all() if params is None else params
        p = params[index]
        mav.param_value_send(p.name.encode(), encode_value(p.value, p.mav_type), p.mav_type, len(params), index)

    def handle(self, mav, msg) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            params = self.all()
            for i in range(len(params)):
                self.send(mav, i, params)
        elif kind == "PARAM_REQUEST_READ":
            self._send_named(mav, msg.param_id, msg.param_index)
        elif kind == "PARAM_SET":
            name = _name(msg.param_id)
            value = decode_value(msg.param_value, msg.param_type)
            if name in self.own:
                p = self.own[name]
                if math.isfinite(value):
                    v = float(int(value)) if p.mav_type in INT_TYPES else float(struct.unpack("<f", struct.pack("<f", value))[0])
                    self.own[name] = Param(name, v, p.mav_type)
            else:
                self.vehicle.set_parameter(name, value)
            # PX4 answers every PARAM_SET with the value it now holds (unchanged when refused)
            self._send_named(mav, msg.param_id, -1)

    def _send_named(self, mav, param_id, index: int) -> None:
        params = self.all()
        if index < 0:
            name = _name(param_id)
            index = next((i for i, p in enumerate(params) if p.name == name), -1)
        if 0 <= index < len(params):
            self.send(mav, index, params)


def _name(param_id) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", errors="replace")
    return param_id.split("\x00", 1)[0]

"""MAVLink 2 message signing, incoming side (mavlink.io "Message Signing"; PROTOCOLS.md §7).

The signature is checked before the replay rule updates any stream, so a forged packet with a far-future
timestamp cannot lock a real sender out (pymavlink's own check records the timestamp first).
"""
from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field

SIGNED_FLAG = 0x01
EPOCH_2015 = 1420070400          # signing timestamps count 10 µs units from 2015-01-01 UTC
NEW_STREAM_WINDOW = 6_000_000    # a new stream may lag local time by up to 1 min

# Messages that change the vehicle: with a key they must be signed (commands, missions, setpoints, PARAM_SET).
PROTECTED = frozenset({
    11,                                  # SET_MODE
    23,                                  # PARAM_SET
    39, 40, 41, 43, 44, 45, 47, 51, 73,  # mission protocol
    75, 76,                              # COMMAND_INT, COMMAND_LONG
    84, 86,                              # SET_POSITION_TARGET_LOCAL_NED / GLOBAL_INT
    256,                                 # SETUP_SIGNING
})


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key QGC and MAVProxy derive from a passphrase: SHA-256 of it."""
    return hashlib.sha256(passphrase.encode()).digest()


def now_timestamp() -> int:
    return int((time.time() - EPOCH_2015) * 1e5)


@dataclass
class SignatureChecker:
    key: bytes
    timestamp: int = field(default_factory=now_timestamp)
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)
    accepted: int = 0          # protected messages with a good signature
    ignored_unsigned: int = 0  # protected messages without a signature
    ignored_bad: int = 0       # protected messages wrongly signed or replayed

    def __post_init__(self):
        if not isinstance(self.key, (bytes, bytearray)) or len(self.key) != 32:
            raise ValueError("a MAVLink signing key must be 32 bytes")

    def verify(self, frame: bytes, sysid: int, compid: int) -> bool:
        """True when `frame` (a whole signed MAVLink 2 frame) carries a valid, fresh signature."""
        if len(frame) < 13 + 12 or not frame[2] & SIGNED_FLAG:
            return False
        if hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6] != bytes(frame[-6:]):
            return False
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, sysid, compid)
        last = self.streams.get(stream)
        if (last is not None and ts <= last) or (last is None and ts + NEW_STREAM_WINDOW < self.timestamp):
            return False
        self.streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        return True

    def admit(self, msg_id: int, frame: bytes, sysid: int, compid: int) -> tuple[bool, bool]:
        """(act on it, authentic): protected messages need a good signature, and refusals are counted."""
        signed = len(frame) > 2 and frame[0] == 0xFD and frame[2] & SIGNED_FLAG
        if msg_id not in PROTECTED:
            return True, bool(signed) and self.verify(frame, sysid, compid)
        if not signed:
            self.ignored_unsigned += 1
            return False, False
        if not self.verify(frame, sysid, compid):
            self.ignored_bad += 1
            return False, False
        self.accepted += 1
        return True, True

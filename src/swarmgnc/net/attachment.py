"""rmw_zenoh's sample attachment: sequence number, source time and the publisher's GID.

Layout (``rmw_zenoh_cpp/src/detail/attachment_helpers.cpp``; PROTOCOLS.md §9), 33 bytes::

    int64 LE sequence number (1, 2, … per publisher) | int64 LE source time (ns since the Unix epoch)
    | 0x10 (the GID's length) | 16-byte GID

rmw_zenoh drops samples without one, so every put carries it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

GID_SIZE = 16
SIZE = 8 + 8 + 1 + GID_SIZE
_LAYOUT = struct.Struct(f"<qqB{GID_SIZE}s")


class AttachmentError(ValueError):
    """A received attachment that is not rmw_zenoh's 33-byte layout."""


@dataclass(frozen=True)
class Attachment:
    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def __post_init__(self):
        if not isinstance(self.gid, bytes | bytearray) or len(self.gid) != GID_SIZE:
            raise AttachmentError(f"the GID must be {GID_SIZE} bytes")
        for name in ("sequence_number", "source_timestamp_ns"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not -(2**63) <= v < 2**63:
                raise AttachmentError(f"{name} must be a signed 64-bit integer, got {v!r}")

    def encode(self) -> bytes:
        return _LAYOUT.pack(self.sequence_number, self.source_timestamp_ns, GID_SIZE, bytes(self.gid))

    @classmethod
    def decode(cls, raw) -> Attachment:
        raw = bytes(raw)
        if len(raw) != SIZE:
            raise AttachmentError(f"an rmw_zenoh attachment is {SIZE} bytes, got {len(raw)}")
        seq, t_ns, gid_len, gid = _LAYOUT.unpack(raw)
        if gid_len != GID_SIZE:
            raise AttachmentError(f"the attachment's GID length byte is {gid_len}, expected {GID_SIZE}")
        return cls(seq, t_ns, gid)

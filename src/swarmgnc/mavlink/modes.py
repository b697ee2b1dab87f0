"""PX4 flight modes as HEARTBEAT shows them (PX4 ``px4_custom_mode.h``, PROTOCOLS.md §2)."""
from __future__ import annotations

import enum

# base_mode bits (MAV_MODE_FLAG)
CUSTOM_MODE_ENABLED = 1
AUTO_ENABLED = 4
GUIDED_ENABLED = 8
STABILIZE_ENABLED = 16
MANUAL_INPUT_ENABLED = 64
SAFETY_ARMED = 128

MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_QUADROTOR = 2


class Mode(enum.Enum):
    """The PX4 modes a swarmgnc vehicle can be in; value = (main mode, sub mode)."""

    POSCTL = (3, 0)
    READY = (4, 1)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    OFFBOARD = (6, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return main << 16 | sub << 24

    @property
    def is_auto(self) -> bool:
        return self.value[0] == 4

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> "Mode | None":
        for m in cls:
            if m.value == (main, sub):
                return m
        # PX4 treats AUTO with sub 0 as the mode it was last in; here it means Hold.
        return cls.HOLD if (main, sub) == (4, 0) else None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> "Mode | None":
        return cls.from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def base_mode(mode: Mode, armed: bool) -> int:
    """PX4's base_mode: custom bit always, armed bit, and the auto/guided/stabilize bits for auto and offboard."""
    bits = CUSTOM_MODE_ENABLED
    if armed:
        bits |= SAFETY_ARMED
    if mode.is_auto or mode is Mode.OFFBOARD:
        bits |= AUTO_ENABLED | GUIDED_ENABLED | STABILIZE_ENABLED
    elif mode is Mode.POSCTL:
        bits |= MANUAL_INPUT_ENABLED | STABILIZE_ENABLED
    return bits

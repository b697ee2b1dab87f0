"""The messages that cross the guidance ↔ robot boundary (DESIGN "Messages").

Small frozen dataclasses of plain floats and tuples, so that a networked bus (Zenoh, later) can serialise
exactly these. Nothing else is shared between guidance and a robot. ``StateEstimates`` and ``References``
carry the same messages for a whole team as arrays (one object per tick instead of one per robot); they
split into, and join from, the per-robot messages. Frames and units: NED, SI, quaternions
Hamilton scalar-first body→world, time in seconds since mission start.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class StateEstimate:
    """What a robot reports about itself: its onboard estimate (never the simulator's truth)."""

    robot_id: str
    t: float
    position: Vec3
    velocity: Vec3
    attitude: Quat
    rates: Vec3 = (0.0, 0.0, 0.0)
    armed: bool = True  # motors armed (a drone on the ground starts disarmed)
    landed: bool = False  # resting on the ground (PX4's land detector; ground robots: False)
    crashed: bool = False  # out of the mission: hit the ground, a robot or an obstacle
    nav_ready: bool = True  # the navigation filters are initialised and converged (SAFETY_SPEC §7)
    healthy: bool = True  # navigation healthy (e.g. no GNSS dropout beyond its limit)
    degraded: bool = False  # dead reckoning / reduced accuracy


@dataclass(frozen=True)
class Reference:
    """What guidance asks of a robot for the next guidance period.

    ``acceleration_command`` drives the robot's onboard reference model (trajectory mode); position,
    velocity and acceleration are the guidance's virtual reference point (p_r, v_r, a_r) at ``t``, used by
    controllers that take a setpoint and for logging. Ground robots use the horizontal components and
    ``yaw`` / ``yaw_rate`` (heading of the reference velocity).
    """

    robot_id: str
    t: float
    position: Vec3
    velocity: Vec3
    acceleration: Vec3
    acceleration_command: Vec3
    yaw: float = 0.0
    yaw_rate: float = 0.0
    hold: bool = False  # stop and hold position


@dataclass(frozen=True)
class Event:
    """Something that happened: a photo, a waypoint reached, repulsion active, a collision, a fault."""

    t: float
    robot_id: str
    kind: str
    data: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class _Batch:
    """Shared by the batch messages: ``COLUMNS`` (field name, per-robot shape) are both the batch's array
    fields and the per-robot message's fields; ``MESSAGE`` is the per-robot class."""

    robot_ids: tuple
    t: float

    COLUMNS: ClassVar[tuple] = ()
    FLAGS: ClassVar[dict] = {}  # flag column -> its value where the batch was given none
    MESSAGE: ClassVar[type] = type(None)

    def __post_init__(self):
        n = len(self.robot_ids)
        for name, tail in self.COLUMNS:
            if name in self.FLAGS:
                value = getattr(self, name)
                flags = np.full(n, self.FLAGS[name], dtype=bool) if value is None else np.array(value, dtype=bool)
                if flags.shape != (n,):
                    raise ValueError(f"{name}: expected shape {(n,)}, got {flags.shape}")
                object.__setattr__(self, name, flags)
                continue
            # a copy: the batch owns its numbers, and nobody holds a reference to change them. (Not flagged
            # read-only: numba compiles, and fails to cache, separate machine code for read-only arrays.)
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != (n, *tail):
                raise ValueError(f"{name}: expected shape {(n, *tail)}, got {arr.shape}")
            object.__setattr__(self, name, arr)

    def message(self, i: int):
        """Robot i's own message."""
        values = [getattr(self, name)[i] for name, _ in self.COLUMNS]
        return self.MESSAGE(self.robot_ids[i], self.t, *(tuple(v.tolist()) if v.ndim else v.item() for v in values))

    def split(self) -> list:
        """The per-robot messages (what a networked bus sends)."""
        return [self.message(i) for i in range(len(self.robot_ids))]

    @classmethod
    def join(cls, messages):
        """The batch of per-robot messages (their latest time stamp)."""
        m = list(messages)
        return cls(tuple(x.robot_id for x in m), max((x.t for x in m), default=0.0),
                   *([getattr(x, name) for x in m] for name, _ in cls.COLUMNS))


@dataclass(frozen=True, eq=False)
class StateEstimates(_Batch):
    """The ``StateEstimate`` of many robots at one time, as arrays (row i = ``robot_ids[i]``).

    The in-process bus hands a whole team's estimates over in one piece (no Python object per robot per
    tick); a networked bus sends ``split()`` — the per-robot messages, which are the boundary's contract —
    and a receiver rebuilds the batch with ``join``."""

    position: np.ndarray  # (n, 3)
    velocity: np.ndarray  # (n, 3)
    attitude: np.ndarray  # (n, 4)
    rates: np.ndarray  # (n, 3)
    armed: np.ndarray | None = None  # (n,) bool; None: all True
    landed: np.ndarray | None = None  # (n,) bool; None: all False
    crashed: np.ndarray | None = None  # (n,) bool; None: all False
    nav_ready: np.ndarray | None = None  # (n,) bool; None: all True

    COLUMNS: ClassVar[tuple] = (("position", (3,)), ("velocity", (3,)), ("attitude", (4,)), ("rates", (3,)),
                                ("armed", ()), ("landed", ()), ("crashed", ()), ("nav_ready", ()))
    FLAGS: ClassVar[dict] = {"armed": True, "landed": False, "crashed": False, "nav_ready": True}
    MESSAGE: ClassVar[type] = StateEstimate

    def mapping(self) -> "Mapping[str, StateEstimate]":
        """robot id → ``StateEstimate``, each built on first access (for tasks that read other robots)."""
        return _LazyStates(self)


class _LazyStates(Mapping):
    def __init__(self, batch: StateEstimates):
        self._batch = batch
        self._index = {rid: i for i, rid in enumerate(batch.robot_ids)}
        self._cache: dict = {}

    def __getitem__(self, rid):
        msg = self._cache.get(rid)
        if msg is None:
            msg = self._cache[rid] = self._batch.message(self._index[rid])
        return msg

    def __iter__(self):
        return iter(self._batch.robot_ids)

    def __len__(self):
        return len(self._batch.robot_ids)


@dataclass(frozen=True, eq=False)
class References(_Batch):
    """The ``Reference`` of many robots for one guidance period, as arrays (row i = ``robot_ids[i]``);
    ``split()`` gives the per-robot messages a networked bus sends."""

    position: np.ndarray  # (n, 3)
    velocity: np.ndarray  # (n, 3)
    acceleration: np.ndarray  # (n, 3)
    acceleration_command: np.ndarray  # (n, 3)
    yaw: np.ndarray  # (n,)
    yaw_rate: np.ndarray  # (n,)

    COLUMNS: ClassVar[tuple] = (("position", (3,)), ("velocity", (3,)), ("acceleration", (3,)), ("acceleration_command", (3,)),
               ("yaw", ()), ("yaw_rate", ()))
    MESSAGE: ClassVar[type] = Reference

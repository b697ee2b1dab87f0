"""Network impairments applied in the transport: added latency (fixed + jitter) and loss, per link.

A *link* is one (publisher's topic → receiving process) pair. The receiver puts every sample it hears into
its link's ``DelayQueue`` and takes from it only the samples whose time has come, so the impairment sits
between Zenoh and the user, on the receiving side, as netem would on a real radio (docs/network.md,
Impairments). Each link draws from its own numpy Generator, seeded from the scenario's seed and the link's
name, so the same seed drops the same samples and gives them the same delays, whatever other links do.

The configuration is what a scenario carries::

    network: {latency_ms: 100, jitter_ms: 20, loss: 0.1, seed: 7,
              topics: {odometry: {loss: 0.2}, /d2/odometry: {latency_ms: 300}}}

A topic override names the topic relative to the robot's namespace (``odometry``: every robot's) or in
full (``/d2/odometry``, which wins); its fields replace the defaults' one by one.
"""

from __future__ import annotations

import heapq
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace

import numpy as np

from swarmgnc.core.errors import UserError


@dataclass(frozen=True)
class Impairment:
    """What one link does to each sample: a delay uniform in [latency − jitter, latency + jitter] ms (never
    below 0) and a drop with probability ``loss``."""

    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0

    def __post_init__(self):
        for name in ("latency_ms", "jitter_ms", "loss"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise UserError(f"network {name} must be a finite number ≥ 0, got {v!r}")
        if self.loss > 1:
            raise UserError(f"network loss is a probability (0–1), got {self.loss!r}")

    @property
    def is_none(self) -> bool:
        return self.latency_ms == 0 and self.jitter_ms == 0 and self.loss == 0


_FIELDS = tuple(f.name for f in fields(Impairment))


def _impairment(raw, base: Impairment, where: str) -> Impairment:
    if not isinstance(raw, Mapping):
        raise UserError(f"{where} must be a mapping of {', '.join(_FIELDS)}, got {raw!r}")
    unknown = set(raw) - set(_FIELDS)
    if unknown:
        raise UserError(f"{where}: unknown key(s) {', '.join(sorted(map(str, unknown)))} (known: {', '.join(_FIELDS)})")
    return replace(base, **raw)


@dataclass(frozen=True)
class NetworkConfig:
    default: Impairment = Impairment()
    topics: Mapping[str, Impairment] = field(default_factory=dict)
    seed: int = 0

    @classmethod
    def from_dict(cls, raw: Mapping | None) -> NetworkConfig:
        """The ``network:`` block of a scenario (None or {} for a perfect network)."""
        if raw is None:
            return cls()
        if not isinstance(raw, Mapping):
            raise UserError(f"network must be a mapping, got {raw!r}")
        raw = dict(raw)
        seed = raw.pop("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise UserError(f"network seed must be a non-negative integer, got {seed!r}")
        topics = raw.pop("topics", {}) or {}
        if not isinstance(topics, Mapping):
            raise UserError(f"network topics must be a mapping of topic to overrides, got {topics!r}")
        default = _impairment(raw, Impairment(), "network")
        overrides = {}
        for name, over in topics.items():
            if not isinstance(name, str) or not name.strip("/"):
                raise UserError(f"network topics: {name!r} is not a topic name")
            overrides[name] = _impairment(over, default, f"network topics {name}")
        return cls(default, overrides, seed)

    def for_topic(self, topic: str) -> Impairment:
        """The impairment of ``topic`` (``/<robot id>/<rest>``): its full name's override, else ``<rest>``'s,
        else the default."""
        if topic in self.topics:
            return self.topics[topic]
        rest = topic.lstrip("/").partition("/")[2]
        return self.topics.get(rest, self.default)

    def link(self, topic: str, receiver: str) -> DelayQueue:
        """A fresh delay queue for ``topic`` as heard by ``receiver``, with that link's own Generator."""
        return DelayQueue(self.for_topic(topic), link_rng(self.seed, topic, receiver))


def link_rng(seed: int, topic: str, receiver: str) -> np.random.Generator:
    """The Generator of one link: the same (seed, topic, receiver) gives the same draws in any process
    (crc32 of the name, not Python's salted hash)."""
    return np.random.default_rng([seed, zlib.crc32(f"{topic}>{receiver}".encode())])


class DelayQueue:
    """Samples of one link, each dropped or held until its delivery time. Every sample takes two draws
    (loss, then delay) whether or not it is dropped, so the n-th sample's fate depends on the seed and n
    only. With jitter, samples may come out in another order than they went in, as on a real link."""

    def __init__(self, impairment: Impairment, rng: np.random.Generator):
        self.impairment = impairment
        self.rng = rng
        self.offered = 0
        self.dropped = 0
        self._heap: list = []

    def push(self, item, now: float) -> bool:
        """Queue ``item`` heard at ``now`` (s); False if the link dropped it."""
        imp = self.impairment
        self.offered += 1
        u_loss, u_delay = self.rng.random(2)
        if u_loss < imp.loss:
            self.dropped += 1
            return False
        delay_ms = max(0.0, imp.latency_ms + imp.jitter_ms * (2.0 * u_delay - 1.0))
        heapq.heappush(self._heap, (now + delay_ms * 1e-3, self.offered, item))
        return True

    def pop_due(self, now: float) -> list:
        """The held items whose delivery time is ``now`` or earlier, in delivery order."""
        out = []
        while self._heap and self._heap[0][0] <= now:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def clear(self) -> None:
        self._heap.clear()

    def __len__(self) -> int:
        return len(self._heap)

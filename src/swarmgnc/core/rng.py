"""Seeded random streams usable inside compiled kernels.

Each stream is its own xoshiro256** state (four uint64 in an array), so every robot and every
sensor draws from an independent, reproducible sequence regardless of the order in which kernels run
(and safely under ``prange``). Streams are derived from (seed, stream name) with numpy's
SeedSequence, so adding a sensor does not shift the numbers of the others.
"""

import zlib

import numpy as np

from swarmgnc.core.jit import njit

_MASK = np.uint64(0xFFFFFFFFFFFFFFFF)


def make_stream(seed: int, name: str) -> np.ndarray:
    """A fresh stream state for ``(seed, name)``: deterministic, independent per name."""
    key = zlib.crc32(name.encode("utf-8"))
    words = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, key]).generate_state(4, dtype=np.uint64)
    if not words.any():
        words[0] = np.uint64(1)
    return words.astype(np.uint64)


@njit
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit
def next_u64(s):
    result = _rotl(s[1] * np.uint64(5), 7) * np.uint64(9)
    t = s[1] << np.uint64(17)
    s[2] ^= s[0]
    s[3] ^= s[1]
    s[1] ^= s[2]
    s[0] ^= s[3]
    s[2] ^= t
    s[3] = _rotl(s[3], 45)
    return result


@njit
def uniform(s):
    """A float in [0, 1) with 53 random bits."""
    return float(next_u64(s) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit
def normal(s):
    """A standard normal draw (Box–Muller; one of the pair, so no hidden cached state)."""
    u1 = uniform(s)
    while u1 <= 1e-300:
        u1 = uniform(s)
    u2 = uniform(s)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


@njit
def normal3(s, sigma):
    """Three independent N(0, sigma²) draws."""
    out = np.empty(3)
    for i in range(3):
        out[i] = sigma * normal(s)
    return out

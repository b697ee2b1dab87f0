"""Seeded random streams usable inside compiled kernels.

Each stream is its own xoshiro256** state (four uint64 in an array), so every robot and every
sensor draws from an independent, reproducible sequence regardless of the order in which kernels run
(and safely under ``prange``). Streams are derived from (seed, stream name) with numpy's
SeedSequence, so adding a sensor does not shift the numbers of the others.
"""

import math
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


# Ziggurat tables (Marsaglia & Tsang, "The Ziggurat Method for Generating Random Variables", Journal of
# Statistical Software 5(8), 2000): 256 layers of equal area v under f(x) = exp(-x²/2), x ≥ 0. Layer 0 is the
# base strip plus the tail beyond R; layer i (≥ 1) spans heights f(X[i]) .. f(X[i+1]) and width X[i].
_ZIG_LAYERS = 256
_ZIG_R = 3.6541528853610088  # the base layer's edge for 256 layers (the recursion below closes on it)


def _ziggurat_tables():
    def f(x):
        return math.exp(-0.5 * x * x)

    r = _ZIG_R
    v = r * f(r) + math.sqrt(0.5 * math.pi) * math.erfc(r / math.sqrt(2.0))  # area of every layer
    x = np.zeros(_ZIG_LAYERS + 1)
    x[0] = v / f(r)
    x[1] = r
    for i in range(1, _ZIG_LAYERS - 1):
        x[i + 1] = math.sqrt(-2.0 * math.log(v / x[i] + f(x[i])))
    x[_ZIG_LAYERS] = 0.0  # the top layer reaches f = 1
    closure = v / x[_ZIG_LAYERS - 1] + f(x[_ZIG_LAYERS - 1]) - 1.0  # 0 when R is right
    scale = 2.0 ** 52
    width = x[:-1] / scale  # a 52-bit integer m maps to m · width[i] in [0, X[i])
    inner = np.floor(x[1:] / x[:-1] * scale).astype(np.int64)  # m < inner[i]: under the curve for sure
    fx = np.exp(-0.5 * x * x)
    return width, inner, fx, closure


_ZIG_WIDTH, _ZIG_INNER, _ZIG_F, ZIGGURAT_CLOSURE = _ziggurat_tables()
_LOW8 = np.uint64(0xFF)
_ONE = np.uint64(1)
_SHIFT_SIGN = np.uint64(8)
_SHIFT_MANT = np.uint64(12)


@njit
def normal(s):
    """A standard normal draw (the ziggurat method, tables above): one 64-bit draw and a comparison for 99 %
    of the samples — 8 bits pick the layer, one the sign, 52 the abscissa; the rest go to the wedge or tail
    test. No hidden state besides the stream."""
    while True:
        u = next_u64(s)
        i = int(u & _LOW8)
        sign = 1.0 - 2.0 * float((u >> _SHIFT_SIGN) & _ONE)  # arithmetic, not a branch: the sign is a coin flip
        m = np.int64(u >> _SHIFT_MANT)  # 52 bits: signed converts to float in one instruction, unsigned does not
        x = float(m) * _ZIG_WIDTH[i]
        if m < _ZIG_INNER[i]:
            return sign * x
        if i == 0:
            # the tail beyond R (Marsaglia 1964): exponential proposals, accepted with probability exp(-a²/2)
            while True:
                a = -math.log(1.0 - uniform(s)) / _ZIG_R
                b = -math.log(1.0 - uniform(s))
                if b + b > a * a:
                    break
            return sign * (_ZIG_R + a)
        # the wedge between the layer's inner rectangle and the curve
        if _ZIG_F[i] + uniform(s) * (_ZIG_F[i + 1] - _ZIG_F[i]) < math.exp(-0.5 * x * x):
            return sign * x


@njit
def normal3(s, sigma):
    """Three independent N(0, sigma²) draws."""
    out = np.empty(3)
    for i in range(3):
        out[i] = sigma * normal(s)
    return out

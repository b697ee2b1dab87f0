"""The compiled random streams: the ziggurat's standard normal has the normal law, tails included."""

import math

import numpy as np
from scipy import stats

from swarmgnc.core import rng
from swarmgnc.core.jit import njit


@njit
def _draws(stream, n):
    out = np.empty(n)
    for k in range(n):
        out[k] = rng.normal(stream)
    return out


def test_ziggurat_tables_close_on_the_curve():
    # the 256 equal-area layers must stack exactly up to f = 1 for the chosen base edge R
    assert abs(rng.ZIGGURAT_CLOSURE) < 1e-12
    assert np.all(np.diff(rng._ZIG_WIDTH[1:]) < 0) and rng._ZIG_INNER[-1] == 0


def test_normal_draws_follow_the_standard_normal_law():
    x = _draws(rng.make_stream(7, "law"), 2_000_000)
    n = len(x)
    assert abs(x.mean()) < 4 / math.sqrt(n)
    assert abs(x.var() - 1.0) < 4 * math.sqrt(2 / n)
    assert abs(stats.kurtosis(x)) < 4 * math.sqrt(24 / n)
    assert abs(stats.skew(x)) < 4 * math.sqrt(6 / n)
    assert stats.kstest(x, "norm").pvalue > 1e-3
    # the wedges and the tail beyond R = 3.654 (the slow paths) at their expected rates
    for a in (1.0, 2.5, rng._ZIG_R, 4.5):
        expected = 2 * stats.norm.sf(a)
        assert abs(np.mean(np.abs(x) > a) - expected) < 5 * math.sqrt(expected / n)
    # a chi-square test on 100 equiprobable bins
    edges = stats.norm.ppf(np.linspace(0, 1, 101))
    counts, _ = np.histogram(x, edges)
    assert stats.chisquare(counts).pvalue > 1e-3
    # successive draws uncorrelated, signs balanced
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 4 / math.sqrt(n)
    assert abs(np.mean(x > 0) - 0.5) < 4 * 0.5 / math.sqrt(n)


def test_streams_are_reproducible_and_independent():
    a = _draws(rng.make_stream(3, "gyro"), 10_000)
    assert np.array_equal(a, _draws(rng.make_stream(3, "gyro"), 10_000))
    b = _draws(rng.make_stream(3, "accel"), 10_000)
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.04

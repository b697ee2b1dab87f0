"""core.parts.borrow: the same memory without numba's owner, for kernels' per-step views and calls."""

import numba
import numpy as np

from swarmgnc.core.parts import borrow


@numba.njit
def _scale_rows_borrowed(a, b, k):
    a, b = borrow((a, b))
    for i in range(a.shape[0]):
        row = a[i]  # a view of a borrowed array: no owner to count on
        for j in range(row.shape[0]):
            row[j] *= k
    b[:] = a.sum(axis=1)  # a temporary the kernel allocates itself still has its own owner
    return a.shape[0]


def test_borrowed_arrays_are_the_callers_memory():
    a = np.arange(12.0).reshape(4, 3)
    b = np.zeros(4)
    expected = a * 2.5
    assert _scale_rows_borrowed(a, b, 2.5) == 4
    np.testing.assert_array_equal(a, expected)
    np.testing.assert_array_equal(b, expected.sum(axis=1))
    # and it can be called again on the same arrays (nothing freed or double-counted)
    _scale_rows_borrowed(a, b, 2.0)
    np.testing.assert_array_equal(a, expected * 2.0)

"""The one place that decides how kernels are compiled.

Every fast-loop kernel is ``@njit`` from here: numba nopython mode with an on-disk cache, so a
second run starts warm. ``NUMBA_DISABLE_JIT=1`` turns every kernel into plain Python for debugging.
"""

import numba

njit = numba.njit(cache=True, nogil=True)
"""Decorator for kernels: ``@njit`` above a function of float64 arrays and scalars."""


def njit_parallel(fn):
    """Decorator for batched kernels that loop over robots with ``numba.prange``."""
    return numba.njit(cache=True, nogil=True, parallel=True)(fn)

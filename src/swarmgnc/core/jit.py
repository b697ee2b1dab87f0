"""The one place that decides how kernels are compiled.

Every fast-loop kernel is ``@njit`` from here: numba nopython mode with an on-disk cache, so a
second run starts warm. ``NUMBA_DISABLE_JIT=1`` turns every kernel into plain Python for debugging.
"""

import contextlib
import sys
import threading

import numba

njit = numba.njit(cache=True, nogil=True)
"""Decorator for kernels: ``@njit`` above a function of float64 arrays and scalars."""


def njit_parallel(fn):
    """Decorator for batched kernels that loop over robots with ``numba.prange``."""
    return numba.njit(cache=True, nogil=True, parallel=True)(fn)


_COMPILE_NOTICE = ("compiling swarmgnc's kernels: the first run after installing or upgrading takes about a minute "
                   "for this, once; numba caches them on disk for later runs")
_compile_notice_said = threading.Event()


@contextlib.contextmanager
def compile_notice(enabled: bool = True, after_s: float = 3.0, stream=None):
    """Around work that is quick on a warm kernel cache (building an engine, its first tick): if it takes longer
    than ``after_s``, say on ``stream`` (stderr) that the kernels are compiling, once per process. Without it a
    first run sits silent for a minute before its progress bar appears."""
    if not enabled or _compile_notice_said.is_set():
        yield
        return

    def say():
        if not _compile_notice_said.is_set():
            _compile_notice_said.set()
            print(_COMPILE_NOTICE, file=stream or sys.stderr, flush=True)

    timer = threading.Timer(after_s, say)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()

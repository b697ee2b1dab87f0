"""sim.fleet.FleetCall: a fleet kernel on chunks taken in turn by the caller and helper threads."""

import threading

import numpy as np

from swarmgnc.core.jit import njit
from swarmgnc.sim import fleet as fleet_mod
from swarmgnc.sim.fleet import FleetCall


@njit
def _step(x, out, k):
    for i in range(x.shape[0]):
        s = x[i]
        for _ in range(200):
            s = 0.5 * s + np.sin(s + k)
        out[i] = s


def _expected(x, k):
    out = np.empty_like(x)
    _step(x, out, k)
    return out


def test_chunks_cover_the_fleet_once_on_any_thread_count():
    x = np.linspace(-2.0, 2.0, 37)
    want = _expected(x, 0.3)
    for threads in (1, 2, 3, 50):
        out = np.full_like(x, np.nan)
        call = FleetCall(_step, (x, out), (0.3,), x.shape[0], threads)
        call(0.3)
        assert np.array_equal(out, want), threads
    assert len(FleetCall(_step, (x, out), (0.3,), x.shape[0], 2).chunks) == 2 * fleet_mod.CHUNKS_PER_THREAD
    assert len(FleetCall(_step, (x[:3], out[:3]), (0.3,), 3, 2).chunks) == 3  # never an empty chunk


def test_a_helper_that_does_not_start_does_not_hold_the_call():
    x = np.linspace(-1.0, 1.0, 16)
    out = np.full_like(x, np.nan)
    call = FleetCall(_step, (x, out), (0.7,), x.shape[0], 2)
    busy, release = threading.Event(), threading.Event()
    blocker = fleet_mod._POOLS[1].submit(lambda: (busy.set(), release.wait(30.0)))  # the helper is taken
    done = threading.Event()
    try:
        busy.wait(10.0)
        caller = threading.Thread(target=lambda: (call(0.7), done.set()))
        caller.start()
        assert done.wait(10.0), "the call waited for a helper that never started"
        assert np.array_equal(out, _expected(x, 0.7))  # the caller ran every chunk itself
    finally:
        release.set()
        blocker.result(10.0)

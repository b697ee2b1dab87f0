"""Holding a mission run to the wall clock: simulated time t is due at wall time anchor + t / speed."""
from __future__ import annotations

import select
import time

# behind the wall clock by more than this, a run stops trying to catch up and counts an overrun
MAX_LAG_S = 0.5


class WallPacer:
    """``wait(t, files, on_ready)`` returns when simulated time ``t`` is due, calling ``on_ready(f)`` for each
    of ``files`` (sockets, file descriptors) that has data meanwhile, so a peer is answered at once."""

    def __init__(self, speed: float, max_lag_s: float = MAX_LAG_S):
        self.speed, self.max_lag_s = float(speed), float(max_lag_s)
        self.anchor = None   # (wall time, simulated time) the pacing counts from
        self.overruns = 0
        self.slipped_s = 0.0  # wall seconds given up at the overruns (the run's clock is behind by as much)

    def due(self, t: float) -> float:
        wall0, t0 = self.anchor
        return wall0 + (t - t0) / self.speed

    def wait(self, t: float, files, on_ready) -> None:
        now = time.monotonic()
        if self.anchor is None or now - self.due(t) > self.max_lag_s:
            if self.anchor is not None:
                self.overruns += 1
                self.slipped_s += now - self.due(t)
            self.anchor = (now, t)
            return
        while True:
            left = self.due(t) - time.monotonic()
            if left <= 0:
                return
            if not files:
                time.sleep(left)
                return
            for f in select.select(files, [], [], left)[0]:
                on_ready(f)

"""The ``truth`` state source: the controller flies on the plant's state itself (controller-only studies).

As a part (core.parts): ``TruthSource(state)``, ``state`` the (≥ 13) state p (m, NED), v (m/s, NED), q (body→NED,
Hamilton scalar-first), ω (rad/s, body FRD) — in the simulator the plant's state array itself, so there is
nothing to sample.
"""

from __future__ import annotations

from swarmgnc.core.parts import (
    estimate_into, part_class, source_begin, source_estimate, source_holds, source_log, source_measure, source_update)

TruthSource = part_class("TruthSource", "state")


@source_begin.of(TruthSource)
def _truth_begin(s):
    pass


@source_update.of(TruthSource)
def _truth_update(s, t, dt, landed):
    pass


@source_holds.of(TruthSource)
def _truth_holds(s, t):
    return False


@source_measure.of(TruthSource)
def _truth_measure(s, x):
    for i in range(13):
        x[i] = s.state[i]


@source_log.of(TruthSource)
def _truth_log(s):
    a = s.state
    return (a[0], a[1], a[2]), (a[3], a[4], a[5]), (a[6], a[7], a[8], a[9]), 0.0


@source_estimate.of(TruthSource)
def _truth_estimate(s, x, p, v, q, w):
    estimate_into(s.state, 0, 3, 6, 10, p, v, q, w)

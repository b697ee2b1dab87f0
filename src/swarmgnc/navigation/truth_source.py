"""The ``truth`` state source: the controller flies on the plant's state itself (controller-only studies).

As a part (core.parts): ``TruthSource(state)``, ``state`` the (≥ 13) state p (m, NED), v (m/s, NED), q (body→NED,
Hamilton scalar-first), ω (rad/s, body FRD) — in the simulator the plant's state array itself, so there is
nothing to sample.
"""

from __future__ import annotations

from collections import namedtuple

from swarmgnc.core.parts import implements
from swarmgnc.core.quad_steps import (
    estimate_into, pose_into, source_begin, source_estimate, source_holds, source_log, source_measure, source_update)

TruthSource = namedtuple("TruthSource", "state")


@implements(source_begin, TruthSource)
def _truth_begin(source):
    pass


@implements(source_update, TruthSource)
def _truth_update(source, t, dt, landed):
    pass


@implements(source_holds, TruthSource)
def _truth_holds(source, t):
    return False


@implements(source_measure, TruthSource)
def _truth_measure(source, x):
    for i in range(13):
        x[i] = source.state[i]


@implements(source_log, TruthSource)
def _truth_log(source, p, v, q):
    pose_into(source.state, 0, 3, 6, p, v, q)
    return 0.0


@implements(source_estimate, TruthSource)
def _truth_estimate(source, x, p, v, q, w):
    estimate_into(source.state, 0, 3, 6, 10, p, v, q, w)

"""The engine at scale: the record is bounded in memory, and neither the thread count nor the batching of
robots into fleets changes a number."""

import numpy as np

from swarmgnc.experiments.benchmarks import mixed_team_scenario, sky_grid_scenario
from swarmgnc.mission.schema import parse_scenario
from swarmgnc.sim.engine import MissionEngine


def _run(data, **kw):
    engine = MissionEngine(parse_scenario(data), **kw)
    return engine, engine.run()


def test_record_is_decimated_to_fit_its_budget():
    data = mixed_team_scenario(4, 2.0)
    data["run"].update(log_hz=50, record_mb=0.01)  # 101 rows x 4 robots x 201 B = 0.08 MB needed
    engine, rec = _run(data)
    events = [e for e in rec.events if e.kind == "record_decimated"]
    assert len(events) == 1
    hz = events[0].data["log_hz"]
    assert hz < 50 and events[0].data["needed_mb"] > 0.01
    t = rec.robots["d0"].t
    assert np.allclose(np.diff(t), 1.0 / hz)
    assert len(t) * 4 * MissionEngine.RECORD_ROW_BYTES <= 0.01e6
    # the default budget keeps the requested rate
    _, full = _run(mixed_team_scenario(4, 2.0))
    assert not [e for e in full.events if e.kind == "record_decimated"]
    assert np.allclose(np.diff(full.robots["d0"].t), 0.1)


def test_threads_do_not_change_the_numbers():
    data = sky_grid_scenario(9, 3.0)
    _, one = _run(data, threads=1)
    _, two = _run(data, threads=2)
    for rid in one.robots:
        assert np.array_equal(one.robots[rid].p, two.robots[rid].p)
    # and the drones really flew toward their goals (2 m/s for ~3 s)
    moved = np.linalg.norm(one.robots["d0"].p[-1] - one.robots["d0"].p[0])
    assert moved > 2.0



"""The simulator split at the robot's computer (sim/split.py): a shipped scenario, shortened, run on the plant
side + onboard side gives the fused fleet kernels' numbers bit for bit."""

import json

import numpy as np
import pytest

from swarmgnc.core.serialize import json_safe
from swarmgnc.mission import metrics as mission_metrics
from swarmgnc.mission.schema import load_scenario
from swarmgnc.sim.engine import MissionEngine
from swarmgnc.sim.split import SplitTeam


def _run(scenario, team_class=None):
    engine = MissionEngine(scenario) if team_class is None else MissionEngine(scenario, team_class=team_class)
    record = engine.run()
    metrics = json.dumps(json_safe(mission_metrics.compute(engine, record)), sort_keys=True)
    return metrics, engine.team.truth(), engine.team.status(), record


# mocap quadrotors and a mocap ground robot; estimated quadrotors (BS and PID) and estimated cars (BS and
# Kanayama) past their navigation's alignment and takeoff, among obstacles
@pytest.mark.parametrize("name, seconds", [("paper-indoor-gnc", 4.0), ("solar-farm-inspection", 16.0)])
def test_split_team_gives_the_fused_numbers(name, seconds):
    sc = load_scenario(name)
    sc = sc.model_copy(update={"run": sc.run.model_copy(update={"duration_s": seconds})})
    fused, split = _run(sc), _run(sc, SplitTeam)
    assert split[0] == fused[0]  # metrics.json, byte for byte
    for a, b in zip(fused[1], split[1]):
        np.testing.assert_array_equal(a, b)  # every robot's true p, v, q at the end
    for key in ("armed", "landed", "crashed", "recoveries"):
        np.testing.assert_array_equal(fused[2][key], split[2][key])
    for rid in fused[3].robots:  # the estimates guidance flew on, all along
        np.testing.assert_array_equal(fused[3].robots[rid].p_est, split[3].robots[rid].p_est)
    paths = [float(np.linalg.norm(np.diff(r.p, axis=0), axis=1).sum()) for r in fused[3].robots.values()]
    assert max(paths) > 0.5  # something moved: the comparison is not of robots at rest

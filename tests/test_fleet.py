"""Fleets (one compiled call per kind) give exactly what advancing each robot on its own gives; batch messages
round-trip to the per-robot messages of the guidance ↔ robot boundary."""

import numpy as np
import pytest

from swarmgnc.comms.bus import InProcessBus
from swarmgnc.comms.messages import References, StateEstimate, StateEstimates
from swarmgnc.sim.fleet import QUAD_ARRAYS, QUAD_TUPLES, GroundFleet, QuadFleet, group_by_shape
from swarmgnc.sim.ground_loop import GroundRobotSim
from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig
from swarmgnc.vehicles.ground_robot import STATE
from swarmgnc.vehicles.ground_robot import preset as ground_preset
from swarmgnc.vehicles.quadrotor import QuadrotorParams, hover_state
from swarmgnc.vehicles.wind import WindParams


def _quads(source, n=4, controller="bs"):
    p = QuadrotorParams.preset("aero")
    wind = WindParams(mean=(1.0, 0.5, 0.0), gust_model="gauss_markov", gust_sigma=(0.5, 0.5, 0.2))
    return [QuadSim(QuadSimConfig(path=None, initial_state=hover_state((2.0 * i, 0.0, -5.0), 0.1 * i, p),
                                  state_source=source, wind=wind, seed=7, name=f"d{i}",
                                  controller=controller)) for i in range(n)]


def _commands(k, n):
    a = np.random.default_rng(k).normal(size=(n, 3))
    return 0.3 * a, 0.5 * a, a


def _refs(position, velocity, acceleration_command=None, yaw=None, yaw_rate=None):
    n = len(position)
    zero3, zero = np.zeros((n, 3)), np.zeros(n)
    a = zero3 if acceleration_command is None else acceleration_command
    return References(tuple(f"r{i}" for i in range(n)), 0.0, position, velocity, zero3, a,
                      zero if yaw is None else yaw, zero if yaw_rate is None else yaw_rate)


def _estimates(fleet):
    n = fleet.n
    out = tuple(np.full((n, w), np.nan) for w in (3, 3, 4, 3))
    fleet.write_estimates(np.arange(n), *out)
    return out


@pytest.mark.parametrize("source", ["truth", "mocap", "estimated"])
@pytest.mark.parametrize("threads", [1, 2])
def test_quad_fleet_matches_robots_advanced_one_by_one(source, threads):
    # one fleet holds one set of parts (a mixed team is split by group_by_shape): the PID flies the mocap fleet
    controller = "pid" if source == "mocap" else "bs"
    alone, fleet_sims = _quads(source, controller=controller), _quads(source, controller=controller)
    fleet = QuadFleet(fleet_sims, threads=threads)
    for k in range(60):  # 1.2 s: past the mocap start-up; the estimated source still aligning is fine
        p, v, a = _commands(k, len(alone))
        for i, s in enumerate(alone):
            s.set_reference(p[i], v[i], a[i])
            s.advance()
        fleet.apply(np.arange(len(alone)), _refs(p, v, a))
        fleet.advance()
    est = _estimates(fleet)
    for i, s in enumerate(alone):
        assert np.array_equal(s.x, fleet.block["x"][i])
        assert np.array_equal(s.x, fleet_sims[i].x)  # the robot objects see the fleet's state
        for j, e in enumerate(s.estimate()):
            assert np.array_equal(e, est[j][i])
    assert fleet_sims[0].step == alone[0].step
    # the drones did move (the comparison is not between two frozen states)
    assert np.ptp(fleet.block["x"][:, 0]) > 1.0


def test_ground_fleet_matches_per_robot_kernel_calls():
    from swarmgnc.sim.agents import _Hold
    from swarmgnc.sim.ground_loop import LOG, GroundLog, ground_advance

    robot = ground_preset("indoor_diffdrive")

    def make(i, source):  # one controller per fleet (their gain arrays differ in size)
        controller = {"truth": "bs", "mocap": "pid", "estimated": "kanayama"}[source]
        return GroundRobotSim(robot, controller, reference=_Hold(i, 0.0, 0.0), pose0=(i, 0.0, 0.0),
                              control_hz=100, guidance_hz=50, log_hz=100, state_source=source, seed=3, name=f"g{i}")

    for source in ("truth", "mocap", "estimated"):
        alone = [make(i, source) for i in range(3)]
        sims = [make(i, source) for i in range(3)]
        fleet = GroundFleet(sims, heights=[0.0] * 3, poses=[(i, 0.0, 0.0) for i in range(3)])
        for k in range(100):
            pos = np.array([[i + 0.01 * k, 0.02 * k, 0.0] for i in range(3)])
            vel = np.tile([0.5, 1.0, 0.0], (3, 1))
            yaw, rate = np.full(3, 1.1), np.array([0.0, 0.3, -0.2])
            fleet.apply(np.arange(3), _refs(pos, vel, yaw=yaw, yaw_rate=rate))
            refs = fleet.refs.copy()
            fleet.advance()
            for i, s in enumerate(alone):
                log = np.full((fleet.ticks + 1, LOG.size), np.nan)
                parts = s.parts._replace(log=GroundLog(log, s.parts.log.samples))
                ground_advance(parts, s.step_index, s.guidance_div, s.dt, s.ctrl_div, s.log_div, refs[i], 0, 0)
                s.step_index += s.guidance_div
        for i, s in enumerate(alone):
            assert np.array_equal(s.state, fleet.block["state"][i])
            assert np.array_equal(s.state, sims[i].state)  # the robot objects see the fleet's state
            assert np.array_equal(s.nav_arrays[3], sims[i].nav_arrays[3], equal_nan=True)
        est = _estimates(fleet)
        # what the robots report is their navigation output of the last controller tick (10 ms ago)
        last = fleet.log[np.arange(3), fleet.n_log - 1]
        assert np.array_equal(est[0][:, :2], last[:, [LOG.x_est, LOG.y_est]])
        if source == "truth":
            assert np.allclose(est[0][:, :2], fleet.block["state"][:, [STATE.x, STATE.y]], atol=0.03)
        assert np.all(np.abs(fleet.block["state"][:, STATE.y]) > 0.5)  # they drove


def test_ground_fleet_groups_by_part_class():
    from swarmgnc.sim.agents import _Hold
    from swarmgnc.sim.fleet import GROUND_ARRAYS, GROUND_TUPLES

    robot = ground_preset("indoor_diffdrive")
    sims = [GroundRobotSim(robot, c, reference=_Hold(0.0, 0.0, 0.0), state_source=src)
            for c, src in (("bs", "mocap"), ("kanayama", "mocap"), ("bs", "mocap"), ("bs", "truth"))]
    assert group_by_shape(sims, GROUND_ARRAYS, GROUND_TUPLES) == [[0, 2], [1], [3]]
    with pytest.raises(ValueError, match="differ"):
        GroundFleet(sims[:2], heights=[0.0] * 2, poses=[(0.0, 0.0, 0.0)] * 2)


def test_fleet_groups_by_array_shapes():
    a = _quads("mocap", 2) + _quads("estimated", 2)
    groups = group_by_shape(a, QUAD_ARRAYS, QUAD_TUPLES)
    assert groups == [[0, 1], [2, 3]]  # the estimated source carries bigger navigation arrays


def test_fleet_groups_by_parts():
    a = _quads("mocap", 2) + _quads("truth", 1) + _quads("mocap", 1, controller="pid") + _quads("mocap", 1)
    assert group_by_shape(a, QUAD_ARRAYS, QUAD_TUPLES) == [[0, 1, 4], [2], [3]]
    with pytest.raises(ValueError, match="same parts"):
        QuadFleet(a[:4])


def test_batch_messages_round_trip_and_bus():
    ids = ("a", "b", "c")
    rng = np.random.default_rng(1)
    batch = StateEstimates(ids, 2.5, rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), rng.normal(size=(3, 4)),
                           rng.normal(size=(3, 3)))
    single = batch.split()
    assert isinstance(single[1], StateEstimate) and single[1].robot_id == "b"
    assert single[2].position == tuple(batch.position[2])
    again = StateEstimates.join(single)
    assert np.array_equal(again.attitude, batch.attitude) and again.robot_ids == ids
    source = np.zeros((3, 3))
    copied = StateEstimates(ids, 0.0, source, source, np.zeros((3, 4)), source)
    source[0, 0] = 1.0  # the sender changing its arrays afterwards does not change the message
    assert copied.position[0, 0] == 0.0
    with pytest.raises(ValueError, match="position"):
        StateEstimates(ids, 0.0, np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((3, 4)), np.zeros((3, 3)))
    refs = References(ids, 2.5, *(rng.normal(size=(3, 3)) for _ in range(4)), rng.normal(size=3), rng.normal(size=3))
    bus = InProcessBus()
    bus.publish_states(batch)
    bus.publish_references(refs)
    assert bus.states()["c"] == single[2]
    assert bus.reference_for("a") == refs.split()[0]
    assert References.join(refs.split()).yaw.tolist() == refs.yaw.tolist()

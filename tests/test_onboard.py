"""The onboard GNC API runs the simulator's own compiled parts: a QuadSim's sensor samples replayed through
``Onboard`` outside the simulator give the same rotor commands and estimates, bit for bit."""

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.guidance.paths import Circle
from swarmgnc.navigation.mocap_fusion import MOCAP_SAMPLES, SOURCE
from swarmgnc.onboard import Onboard
from swarmgnc.onboard.quadrotor import QuadOnboard
from swarmgnc.sim import estimated_state as es
from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig


def _config(source, controller, **kw):
    return QuadSimConfig(path=Circle(center=(0.0, 0.0, -1.2), radius=1.5), speed=1.5, state_source=source,
                         controller=controller, seed=5, **kw)


def _samples(sim):
    """What the loop's sensors handed its onboard step at the step just taken (its sample arrays keep them)."""
    if sim.config.state_source == "mocap":
        return sim.robot.onboard.source.samples.copy()
    st = sim.est_st
    return {"imu": st[es.QS.imu_out:es.QS.mag].copy(), "mag": st[es.QS.mag_out:es.QS.gnss].copy(),
            "gnss": st[es.QS.gnss_out:es.QS.baro].copy(), "baro": st[es.QS.baro_out:es.QS.nav].copy(),
            "gnss_instant": bool(sim.est_flags[es.EST_FLAGS.gnss_instant])}


def _filter_state(parts, source):
    return (parts.source.src if source == "mocap" else parts.source.out).copy()


def _fly(config, duration):
    sim = QuadSim(config)
    record = []
    for _ in range(int(round(duration / sim.dt))):
        t = sim.step * sim.dt
        sim.advance(1)
        record.append((t, _samples(sim), sim.omega_cmd.copy(), _filter_state(sim.robot.onboard, config.state_source),
                       sim.estimate(), sim.armed, sim.landed))
    return sim, record


@pytest.mark.parametrize("source, controller, duration", [("mocap", "bs", 2.0), ("mocap", "pid", 2.0),
                                                          ("estimated", "bs", 4.0)])
def test_onboard_replay_is_bit_identical_to_the_simulator(source, controller, duration):
    config = _config(source, controller)
    sim, record = _fly(config, duration)
    onboard = Onboard(config)
    assert isinstance(onboard, QuadOnboard)
    flown = 0
    for k, (t, samples, omega, state, (p, v, q, w), armed, landed) in enumerate(record):
        omega_cmd, estimate = onboard.step(t, samples, armed=armed, landed=landed)
        assert np.array_equal(omega_cmd, omega), f"rotor commands differ at step {k}"
        assert np.array_equal(_filter_state(onboard.parts, source), state, equal_nan=True), f"the source's state differs at step {k}"
        valid = state[es.EST.valid if source == "estimated" else SOURCE.valid] > 0.0
        if valid:
            assert np.array_equal(estimate, np.concatenate([p, v, q, w]), equal_nan=True), f"estimate differs at step {k}"
            flown += 1
    assert flown > 0.4 * len(record)
    # the replay is not between two idle vehicles: the commands moved and the robot flew the circle
    commands = np.array([r[2] for r in record])
    assert np.ptp(commands[len(commands) // 2:], axis=0).min() > 1.0
    if source == "mocap":  # (on estimated state it has flown 1 s after aligning 3 s on held hover commands)
        log = sim.log
        assert np.abs(log.p[-50:] - log.p_ref[-50:]).max() < 0.3


def test_onboard_samples_as_named_arrays_and_errors():
    config = _config("mocap", "bs")
    sim, record = _fly(config, 0.1)
    a, b = Onboard(config), Onboard(config)
    for t, samples, omega, *_ in record:
        view = MOCAP_SAMPLES.view(samples)
        named = {"accel": view["accel"], "gyro": view["gyro"] if view["gyro_new"] else None,
                 "pose": view["pose"] if view["pose_new"] else None, "prior": view["prior"]}
        wa, ea = a.step(t, samples)
        wb, eb = b.step(t, named)
        assert np.array_equal(wa, wb) and np.array_equal(ea, eb) and np.array_equal(wa, omega)
    with pytest.raises(UserError, match="takes no reference"):
        a.step(0.1, record[0][1], reference=((0, 0, -1), (0, 0, 0), (0, 0, 0)))
    with pytest.raises(UserError, match="QuadSimConfig"):
        QuadOnboard({"kind": "quadrotor"})

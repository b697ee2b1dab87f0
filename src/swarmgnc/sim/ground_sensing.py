"""The simulated sensors of a ground robot, as parts (``core.parts``): each state source's sensors sample the
plant's true state into the samples its onboard part reads (``onboard.ground_sources``, where the sample
layouts are documented).

``sense(sensors, source, plant, k, t, tick)`` samples physics step ``k`` (time ``t`` s; ``tick``: a controller
tick); ``sensor_samples(sensors, source)`` is the tuple of sample arrays the onboard step is fed.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from swarmgnc.core import rng
from swarmgnc.core.parts import implements, part_function
from swarmgnc.onboard.ground_sources import MOCAP_SAMPLE, TRUTH_SAMPLE
from swarmgnc.sensors.mocap import mocap_read_stamped, mocap_update, new_buffer
from swarmgnc.sim import estimated_state as es
from swarmgnc.vehicles import ground_robot as gr

TruthSensors = namedtuple("TruthSensors", "sample")  # sample: TRUTH_SAMPLE
MocapSensors = namedtuple("MocapSensors", "params buf stream sample")  # sample: MOCAP_SAMPLE
EstimatedSensors = namedtuple("EstimatedSensors", "streams")  # the sensors' state is in the source's st


def make_sensors(state_source: str, mocap, estimator, seed: int, name: str):
    """The sensors part of ``state_source`` (``mocap``: ``MocapParams``; ``estimator``: the estimated source's
    ``GroundNavigation``, whose arrays' sensors' regions are set up here to hold their parameters and state)."""
    if state_source == "truth":
        return TruthSensors(np.zeros(TRUTH_SAMPLE.size))
    if state_source == "mocap":
        sample = np.zeros(MOCAP_SAMPLE.size)
        sample[MOCAP_SAMPLE.t] = -1.0
        return MocapSensors(mocap.to_array(), new_buffer(mocap), rng.make_stream(seed, f"{name}/mocap"), sample)
    es.add_ground_sensors(estimator, seed, name)
    return EstimatedSensors(estimator.streams)


@part_function
def sense(sensors, source, plant, k, t, tick):
    """Sample the sensors at physics step ``k`` from the plant part's true state."""


@part_function
def sensor_samples(sensors, source):
    """The samples the onboard part reads (a tuple of arrays)."""


@implements(sense, TruthSensors)
def _truth_sense(sensors, source, plant, k, t, tick):
    if tick:
        s = sensors.sample
        x = plant.state
        s[TRUTH_SAMPLE.t] = t
        s[TRUTH_SAMPLE.x] = x[gr.STATE.x]
        s[TRUTH_SAMPLE.y] = x[gr.STATE.y]
        s[TRUTH_SAMPLE.psi] = x[gr.STATE.psi]
        s[TRUTH_SAMPLE.w] = x[gr.STATE.w]


@implements(sense, MocapSensors)
def _mocap_sense(sensors, source, plant, k, t, tick):
    x = plant.state
    mocap_update(t, (x[gr.STATE.x], x[gr.STATE.y], 0.0), gr.level_quat(x[gr.STATE.psi]), sensors.params,
                 sensors.buf, sensors.stream)
    if tick:  # what has arrived by now (the controller reads it on its ticks only)
        s = sensors.sample
        stamp = mocap_read_stamped(t, sensors.params, sensors.buf, s[MOCAP_SAMPLE.p:MOCAP_SAMPLE.p + 3],
                                   s[MOCAP_SAMPLE.q:MOCAP_SAMPLE.q + 4])
        s[MOCAP_SAMPLE.t] = stamp


@implements(sense, EstimatedSensors)
def _estimated_sense(sensors, source, plant, k, t, tick):
    x = plant.state
    p = plant.params
    if p[gr.PLANT.kind] == gr.KIND_CAR:  # one drive speed: both "wheels" turn at v / r
        w_r = x[gr.STATE.act1] / p[gr.PLANT.wheel_radius_m]
        w_l = w_r
    else:
        w_r = x[gr.STATE.act1]
        w_l = x[gr.STATE.act2]
    es.ground_sense_step(k, t, x[gr.STATE.x], x[gr.STATE.y], x[gr.STATE.psi], x[gr.STATE.v], x[gr.STATE.w], w_r,
                         w_l, source.prm, source.st, sensors.streams, source.out)


@implements(sensor_samples, TruthSensors)
def _truth_samples(sensors, source):
    return (sensors.sample,)


@implements(sensor_samples, MocapSensors)
def _mocap_samples(sensors, source):
    return (sensors.sample,)


@implements(sensor_samples, EstimatedSensors)
def _estimated_samples(sensors, source):
    st = source.st  # es.ground_sample_records's views, made here: a call returning them costs more
    return (st[es.GS.imu_out:es.GS.mag], st[es.GS.mag_out:es.GS.gnss], st[es.GS.gnss_out:es.GS.enc],
            st[es.GS.enc_out:es.GS.nav])


"""The simulator's side of the quadrotor's ``mocap`` and ``truth`` state sources: their sensors, sampled from
the plant (the ``estimated`` source's four sensors are in ``sim.estimated_state``).

Parts (core.parts), each writing the sample array its state source part reads (``navigation.mocap_fusion``,
``navigation.truth_source``):
* ``MocapSensors(params, buffer, stream, noise, samples)``: motion-capture poses (``sensors.mocap``: rate,
  noise, latency; a pose is delivered when it becomes visible), an accelerometer every physics step and a gyro
  at the control steps (the only ones that read it: a sample between them would be drawn and thrown away),
  with white noise ``noise[SOURCE_PARAMS.acc_sigma]`` / ``gyro_sigma``, all drawn from ``stream``, into
  ``samples`` (``MOCAP_SAMPLES``). Until a first pose, the true state goes into the samples' ``prior``.
* ``TruthSensors(state)``: nothing to sample (the truth source reads the plant's state array itself).
"""

from __future__ import annotations

from collections import namedtuple

from swarmgnc.core import rng
from swarmgnc.core.parts import implements
from swarmgnc.core.quad_steps import sensors_sample
from swarmgnc.navigation.mocap_fusion import MOCAP_SAMPLES, SOURCE_PARAMS
from swarmgnc.sensors.mocap import mocap_row, mocap_sample_due, mocap_update_state, mocap_visible_count

MocapSensors = namedtuple("MocapSensors", "params buffer stream noise samples")
TruthSensors = namedtuple("TruthSensors", "state")


@implements(sensors_sample, TruthSensors)
def _truth_sample(sensors, x, spec_force, t, step, control_now):
    pass


@implements(sensors_sample, MocapSensors)
def _mocap_sample(sensors, x, spec_force, t, step, control_now):
    smp = sensors.samples  # (one per statement: core.parts)
    stream = sensors.stream
    buf = sensors.buffer
    if mocap_sample_due(t, buf):  # (checked here: a call that finds nothing due costs more)
        mocap_update_state(t, x, sensors.params, buf, stream)
    acc_sigma = sensors.noise[SOURCE_PARAMS.acc_sigma]
    for i in range(3):
        smp[MOCAP_SAMPLES.accel + i] = spec_force[i] + acc_sigma * rng.normal(stream)
    if control_now:
        gyro_sigma = sensors.noise[SOURCE_PARAMS.gyro_sigma]
        for i in range(3):
            smp[MOCAP_SAMPLES.gyro + i] = x[10 + i] + gyro_sigma * rng.normal(stream)
    smp[MOCAP_SAMPLES.gyro_new] = 1.0 if control_now else 0.0
    # the newest pose old enough to be seen (latency); the ring is read only when a new one shows
    seen = int(smp[MOCAP_SAMPLES.visible])
    visible = mocap_visible_count(t, sensors.params, buf, seen)
    if visible > seen:
        smp[MOCAP_SAMPLES.visible] = visible
        row = buf[mocap_row(visible - 1)]
        for i in range(8):
            smp[MOCAP_SAMPLES.pose + i] = row[i]
        smp[MOCAP_SAMPLES.pose_new] = 1.0
    else:
        smp[MOCAP_SAMPLES.pose_new] = 0.0
    if control_now and visible == 0:
        for i in range(13):
            smp[MOCAP_SAMPLES.prior + i] = x[i]


"""The hummingbird plant against RotorPy's Hummingbird, open loop on the same rotor-speed commands (issue 11
item 9): within 5 cm and 1° after 3 s. Needs the ``bench`` extra (rotorpy); skipped without it."""

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("rotorpy")

_spec = importlib.util.spec_from_file_location(
    "vs_rotorpy_plant", Path(__file__).resolve().parents[1] / "benchmarks" / "vs_rotorpy_plant.py")
vs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(vs)


# the two flights where the plants differ most (the gyroscopic term, which RotorPy lacks); all eight cases:
# python benchmarks/vs_rotorpy_plant.py
@pytest.mark.parametrize("kind,start", [("yaw_step", "tilted"), ("random", "hover")])
def test_open_loop_matches_rotorpy(kind, start):
    (row,) = vs.compare(cases=[(kind, start)], seconds=3.0)
    assert row["position_diff_m"] < 0.05 and row["attitude_diff_deg"] < 1.0, row
    # the flights are not trivial: each plant moved and turned (metres and tens of degrees) in the 3 s
    assert row["displacement_m"] > 0.5 or row["rotation_deg"] > 5.0, row


def test_without_the_gyroscopic_term_the_plants_agree_to_rounding():
    # RotorPy has no rotor inertia; with ours set to zero only integration and rounding remain
    params = vs.QuadrotorParams.preset("hummingbird", rotor_inertia=0.0)
    (row,) = vs.compare(cases=[("roll_pitch_step", "tilted")], seconds=1.0, params=params)
    assert row["max_position_diff_m"] < 1e-7 and row["max_attitude_diff_deg"] < 1e-5, row

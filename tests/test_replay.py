"""The replay commands on real recorded data (../shared/data): the BROAD must-show (one parameter set
for all four trials: our total RMSE below ahrs' Madgwick and Mahony on every trial, mean within 0.5°
of vqf's), the PX4 log against PX4's own estimate, and the ground-robot fusion on test1.bag.

The ahrs peers are pure Python (~10 s per trial each), so by default they run on one trial; set
SWARMGNC_FULL_REPLAY=1 to compare on all four (about 80 s more).
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from swarmgnc.cli import main
from swarmgnc.io import datasets
from swarmgnc.io.replay_cli import replay_rosbag, replay_ulog, run_broad_trial

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
BROAD = sorted((DATA / "broad").glob("*.hdf5")) if (DATA / "broad").exists() else []
ULOG = DATA / "px4_ulog" / "sample.ulg"
BAG = DATA / "robot_localization" / "test1.bag"


def _need(ok, what):
    if not ok:
        pytest.skip(f"recorded data not found: {what} (expected in ../shared/data beside the repository)")


def test_broad_mean_within_half_degree_of_vqf():
    _need(len(BROAD) == 4, "the four BROAD trials")
    pytest.importorskip("vqf", reason="vqf (test dependency) not installed")
    ours, vqf = [], []
    for f in BROAD:
        rows, _ = run_broad_trial(datasets.read_broad(f), filters=("swarmgnc", "vqf"))
        by = {r["filter"]: r for r in rows}
        ours.append(by["swarmgnc"]["total_rmse_deg"])
        vqf.append(by["vqf"]["total_rmse_deg"])
        assert by["swarmgnc"]["total_rmse_deg"] < 2.0  # no trial falls apart (ours: 1.0–1.8°)
    assert np.mean(vqf) == pytest.approx(1.14, abs=0.02)  # the data README's figure for vqf 2.1.2
    assert np.mean(ours) <= np.mean(vqf) + 0.5


def _ahrs_trials():
    full = os.environ.get("SWARMGNC_FULL_REPLAY") == "1"
    return BROAD if full else BROAD[:1]


def test_broad_beats_madgwick_and_mahony_json(capsys):
    _need(len(BROAD) == 4, "the four BROAD trials")
    pytest.importorskip("ahrs", reason="ahrs (test dependency) not installed")
    pytest.importorskip("vqf", reason="vqf (test dependency) not installed")
    files = [str(f) for f in _ahrs_trials()]
    assert main(["replay", "broad", *files, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert len(rows) == 4 * len(files)
    for r in rows:
        assert set(r) == {"trial", "filter", "total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg"}
    for f in files:
        by = {r["filter"]: r["total_rmse_deg"] for r in rows if r["trial"] == Path(f).stem}
        assert set(by) == {"swarmgnc", "vqf", "madgwick", "mahony"}
        assert by["swarmgnc"] < by["madgwick"] and by["swarmgnc"] < by["mahony"]


def test_ulog_full_navigation_against_px4(tmp_path, capsys):
    _need(ULOG.exists(), ULOG)
    res = replay_ulog(datasets.read_ulog(ULOG))
    assert res["reference"] == "PX4 LPE + attitude_estimator_q"  # SYS_MC_EST_GROUP 1 in this log, not EKF2
    assert res["roll"]["rmse_deg"] < 0.5 and res["pitch"]["rmse_deg"] < 0.5
    assert res["yaw"]["rmse_deg"] < 3.0  # heading from the raw magnetometer vs PX4's fused one
    # the bench log has IMU and magnetometer samples only: the position filter is never seeded and the
    # estimate stays at the prior, the local origin, at rest; PX4 flags only its height and vertical speed
    assert res["streams"]["gnss"] == 0 and res["streams"]["barometer"] == 0 and res["streams"]["magnetometer"] > 5000
    assert res["position_valid_fraction"] == 0.0
    assert res["position"]["horizontal_rmse_m"] is None and res["velocity"]["horizontal_rmse_m_s"] is None
    assert 0.05 < res["position"]["vertical_rmse_m"] < 0.15  # PX4's z is ≈ 0.1 m throughout
    assert 0.03 < res["velocity"]["vertical_rmse_m_s"] < 0.15
    assert main(["replay", "ulog", str(ULOG), "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["total"]["rmse_deg"] == pytest.approx(res["total"]["rmse_deg"])
    assert out["position"]["vertical_rmse_m"] == pytest.approx(res["position"]["vertical_rmse_m"])
    assert (tmp_path / "ulog_navigation.png").stat().st_size > 10000


def test_rosbag_fusion_beats_dead_reckoning(tmp_path, capsys):
    _need(BAG.exists(), BAG)
    res = replay_rosbag(datasets.read_rosbag(BAG))
    fused = res["fused"]["mean_dist_to_gps_m"]
    dr = res["odometry_only"]["mean_dist_to_gps_m"]
    assert fused < 1.0  # GPS σ ≈ 0.8 m
    assert dr > 3.0  # 359 m of wheel odometry drifts by metres
    assert fused < 0.2 * dr
    # the IMU heading alone (no GPS after the start) keeps the final error lower than wheel heading
    assert res["odometry_imu_heading"]["final_dist_to_gps_m"] < res["odometry_only"]["final_dist_to_gps_m"]
    assert main(["replay", "rosbag", str(BAG), "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fused"]["mean_dist_to_gps_m"] == pytest.approx(fused)
    assert (tmp_path / "rosbag_map.png").exists()

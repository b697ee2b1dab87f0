"""Dataset readers on the real recorded data in ../shared/data, and their one-line errors on bad files.

Data: BROAD (Laidig et al. 2021, CC BY 4.0), PX4/pyulog sample log (BSD-3), robot_localization test
bags (BSD-3). Read in place, never copied into the repository.
"""

from pathlib import Path

import numpy as np
import pytest

from swarmgnc.cli import main
from swarmgnc.core.errors import UserError
from swarmgnc.io import datasets

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
BROAD_02 = DATA / "broad" / "02_undisturbed_slow_rotation_B.hdf5"
ULOG = DATA / "px4_ulog" / "sample.ulg"
BAG = DATA / "robot_localization" / "test1.bag"


def _need(path):
    if not path.exists():
        pytest.skip(f"recorded data not found at {path} (../shared/data beside the repository)")
    return path


def test_read_broad():
    tr = datasets.read_broad(_need(BROAD_02))
    n = tr.t.size
    assert tr.rate == pytest.approx(285.714, abs=1e-3)
    assert tr.gyr.shape == tr.acc.shape == tr.mag.shape == (n, 3)
    assert tr.movement.dtype == bool and 0 < tr.movement.sum() < n
    ok = np.all(np.isfinite(tr.opt_quat), axis=1)
    assert np.allclose(np.linalg.norm(tr.opt_quat[ok], axis=1), 1.0, atol=1e-6)
    # the trial starts at rest with a z-up sensor: the accelerometer reads about +g on z
    assert np.mean(tr.acc[:200, 2]) == pytest.approx(9.81, abs=0.1)


def test_broad_metric_zero_for_reference_and_known_offset():
    tr = datasets.read_broad(_need(BROAD_02))
    r = datasets.broad_rmse(tr.opt_quat, tr.opt_quat, tr.movement)
    assert r["total_rmse_deg"] < 1e-6
    # a pure 5° heading offset (about ENU z) is all heading, no inclination
    a = np.radians(5.0)
    qz = np.array([np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)])
    q = datasets.left_multiply(qz, np.nan_to_num(tr.opt_quat, nan=1.0))
    r = datasets.broad_rmse(q, tr.opt_quat, tr.movement)
    assert r["heading_rmse_deg"] == pytest.approx(5.0, abs=1e-6)
    assert r["inclination_rmse_deg"] < 1e-5
    assert r["total_rmse_deg"] == pytest.approx(5.0, abs=1e-6)


def test_ned_to_enu_maps_axes():
    # identity body->NED: body x is north, which in ENU is +y
    from swarmgnc.core.rotations import quat_to_rot

    R = quat_to_rot(datasets.ned_to_enu(np.array([[1.0, 0.0, 0.0, 0.0]]))[0])
    assert np.allclose(R @ [1, 0, 0], [0, 1, 0]) and np.allclose(R @ [0, 0, 1], [0, 0, -1])


def test_read_ulog():
    fl = datasets.read_ulog(_need(ULOG))
    assert fl.t.size > 10000 and fl.gyr.shape == (fl.t.size, 3)
    assert np.median(np.diff(fl.t)) == pytest.approx(0.004, abs=0.001)  # ~248 Hz
    assert 0.2 < fl.mag_fresh.mean() < 0.6  # the magnetometer runs slower than the IMU
    assert np.allclose(np.linalg.norm(fl.ref_q, axis=1), 1.0, atol=1e-3)
    # FRD body, level on the bench: the accelerometer reads about -g on z
    assert np.mean(fl.acc[:100, 2]) == pytest.approx(-9.7, abs=0.3)


def test_read_rosbag():
    d = datasets.read_rosbag(_need(BAG))
    assert d.imu_t.size == 11865 and d.odom_t.size == 3952 and d.gps_t.size > 900
    assert np.allclose(d.gps_ned[0], 0.0)  # local NED about the first fix
    assert 100 < np.ptp(d.gps_ned[:, 0]) < 200  # the lot spans ~150 m north-south
    assert np.all(np.diff(d.odom_t) > 0)


def _one_line_error(capsys, argv, fname):
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and fname in err
    return err


@pytest.mark.parametrize("kind,src", [("broad", BROAD_02), ("ulog", ULOG), ("rosbag", BAG)])
def test_truncated_and_wrong_files_exit_2_with_one_line(tmp_path, capsys, kind, src):
    _need(src)
    trunc = tmp_path / f"truncated{src.suffix}"
    trunc.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    err = _one_line_error(capsys, ["replay", kind, str(trunc), "--json"], trunc.name)
    assert "truncated" in err or "corrupt" in err
    wrong = tmp_path / f"wrong{src.suffix}"
    wrong.write_text("this is not a dataset\n")
    err = _one_line_error(capsys, ["replay", kind, str(wrong)], wrong.name)
    assert "not a" in err


def test_broad_missing_dataset(tmp_path, capsys):
    import h5py

    f = tmp_path / "partial.hdf5"
    with h5py.File(f, "w") as h:
        h["imu_gyr"] = np.zeros((10, 3))
        h["imu_acc"] = np.zeros((10, 3))
        h.attrs["sampling_rate"] = 100.0
    with pytest.raises(UserError, match="missing dataset.*imu_mag"):
        datasets.read_broad(f)
    err = _one_line_error(capsys, ["replay", "broad", str(f)], "partial.hdf5")
    assert "opt_quat" in err


def test_missing_file(capsys):
    _one_line_error(capsys, ["replay", "ulog", "/nonexistent/x.ulg"], "x.ulg")

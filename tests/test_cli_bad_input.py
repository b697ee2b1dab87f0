"""Bad input on the command line ends in one line on stderr naming the field or file and the reason, exit
status 2, and no traceback; a bad output folder fails before anything is computed.

Each case here gave a traceback, a wrong status or a misleading message before its fix. Scenarios are
validated, not run (building the engine catches what the schema cannot), so the file stays fast.
"""

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from swarmgnc.cli import main

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ULOG = DATA / "px4_ulog" / "sample.ulg"
BAG = DATA / "robot_localization" / "test1.bag"

QUAD = {"id": "d1", "kind": "quadrotor", "preset": "aero", "initial": {"position": [0.0, 0.0, -1.0]}}
BASE = {"name": "bad-input", "robots": [QUAD],
        "tasks": [{"type": "hover", "robot": "d1"}],
        "run": {"duration_s": 0.2, "physics_hz": 1000, "guidance_hz": 50, "log_hz": 50}}
ORIGIN = {"origin": {"lat_deg": 32.103, "lon_deg": 36.183, "alt_m": 580.0}}
SURVEY = {"type": "survey", "robots": ["d1"], "altitude_m": 80,
          "polygon": [[0.0, 0.0], [300.0, 0.0], [300.0, 300.0], [0.0, 300.0]]}


def one_line_error(capsys, argv, *names):
    """Run the CLI; assert status 2 and one stderr line holding every one of ``names``; return the line."""
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2, err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


def scenario_file(tmp_path, change, name="scenario.yaml", raw=None) -> str:
    """BASE, changed in place by ``change(doc)``, written to a YAML file (or ``raw`` text as it is)."""
    path = tmp_path / name
    if raw is not None:
        path.write_bytes(raw)
        return str(path)
    doc = copy.deepcopy(BASE)
    change(doc)
    # YAML spells NaN and infinity .nan and .inf; safe_dump writes them so
    path.write_text(yaml.safe_dump(doc))
    return str(path)


def test_base_scenario_is_valid(tmp_path, capsys):
    """The cases below differ from a valid file by one field."""
    assert main(["validate", scenario_file(tmp_path, lambda d: None)]) == 0
    assert "valid" in capsys.readouterr().out


@pytest.mark.parametrize("change, names", [
    # NaN or infinite numbers: a traceback (duration, yaw) or a run that silently flew NaN
    (lambda d: d["run"].update(duration_s=float("inf")), ["run.duration_s", "finite"]),
    (lambda d: d["robots"][0]["initial"].update(yaw_deg=float("inf")), ["initial.yaw_deg", "finite"]),
    (lambda d: d["robots"][0]["initial"].update(position=[float("nan"), 0.0, -1.0]),
     ["robots.0.initial.position.0", "finite"]),
    (lambda d: d.update(world={"wind": {"mean": [float("nan"), 0.0, 0.0]}}), ["world.wind.mean.0", "finite"]),
    # a physics rate no run could finish
    (lambda d: d["run"].update(physics_hz=10 ** 12), ["run.physics_hz", "100000"]),
    # impossible references between tasks and robots (were accepted, or an unclear exclude_pairs message)
    (lambda d: d["tasks"].append({"type": "track", "robot": "d1", "target": "d1"}),
     ["tasks[1].target", "cannot track itself"]),
    (lambda d: d["tasks"].__setitem__(0, {"type": "hover", "robot": "d1", "start_s": 10, "until_s": 5}),
     ["tasks.0", "until_s", "start_s"]),
    # a name that is also the output folder runs/<name>: ../ escaped the runs folder, "" wrote into it
    (lambda d: d.update(name="../../elsewhere"), ["name", "output folder"]),
    (lambda d: d.update(name=""), ["name", "output folder"]),
    # latitudes out of range were converted (one took 2 minutes to plan)
    (lambda d: (d.update(world=ORIGIN),
                d["robots"][0].update(initial={"position_lla": [132.0, 36.0, 600.0]})),
     ["robots.0.initial.position_lla", "latitude"]),
    # a string where a number is expected in the vehicle overrides: "'>' not supported between ..."
    (lambda d: d["robots"][0].update(overrides={"mass": "heavy"}), ["quadrotor.mass", "finite number", "heavy"]),
    # unknown keys of gains and guidance: "BacksteppingGains.__init__() got an unexpected keyword argument"
    (lambda d: d["robots"][0].update(gains={"k_p": 1.0}), ["robots.d1.gains", "unknown parameter 'k_p'", "k1"]),
    (lambda d: d["robots"][0].update(guidance={"bogus": 1.0}),
     ["robots.d1.guidance", "unknown parameter 'bogus'", "eta"]),
])
def test_scenario_field_errors(tmp_path, capsys, change, names):
    path = scenario_file(tmp_path, change)
    one_line_error(capsys, ["validate", path], path, *names)


def test_patrol_with_an_empty_route(tmp_path, capsys):
    """Was an IndexError from the route planner."""
    def change(d):
        d["robots"] = [{"id": "car", "kind": "ground", "preset": "outdoor_car", "initial": {"position": [0, 0, 0]}}]
        d["tasks"] = [{"type": "patrol", "robots": ["car"], "routes": [[]]}]
    one_line_error(capsys, ["validate", scenario_file(tmp_path, change)], "routes[0]", "at least one point")


@pytest.mark.parametrize("altitude, polygon_side", [(1e-9, 300.0), (5.0, 1e6)])
def test_survey_too_many_photos(tmp_path, capsys, altitude, polygon_side):
    """A near-zero altitude (a 1.9 TiB allocation) or a continent-sized area (planning for minutes)."""
    s = polygon_side
    survey = dict(SURVEY, altitude_m=altitude, polygon=[[0.0, 0.0], [s, 0.0], [s, s], [0.0, s]])
    path = scenario_file(tmp_path, lambda d: d.update(tasks=[survey]))
    line = one_line_error(capsys, ["validate", path], path, "tasks[0]", "altitude_m", "photos")
    assert "fly higher or survey a smaller area" in line


def test_survey_at_a_sane_altitude_still_plans(tmp_path, capsys):
    assert main(["validate", scenario_file(tmp_path, lambda d: d.update(tasks=[SURVEY]))]) == 0


def test_degenerate_polygon_obstacle_is_caught_by_validate(tmp_path, capsys):
    """validate said "valid"; the run then failed at its first step."""
    obstacle = {"id": "wall", "shape": "polygon", "vertices": [[0, 0], [1, 1], [2, 2]]}
    path = scenario_file(tmp_path, lambda d: d.update(world={"obstacles": [obstacle]}))
    one_line_error(capsys, ["validate", path], path, "world.obstacles.wall.vertices", "degenerate")


def test_yaml_error_with_a_newline_is_one_line(tmp_path, capsys):
    path = scenario_file(tmp_path, None, raw=b"name: a\x00b\n")
    one_line_error(capsys, ["validate", path], path, "not valid YAML", "#x0000")


@pytest.mark.parametrize("make_bad", ["file", "proc"])
def test_run_bad_out_folder(tmp_path, capsys, make_bad):
    """A traceback (FileExistsError, FileNotFoundError) before; now one line before the engine is built."""
    path = scenario_file(tmp_path, lambda d: None)
    out = tmp_path / "taken"
    out.write_text("not a folder")
    bad = str(out) if make_bad == "file" else "/proc/swarmgnc-cannot-be-here"
    one_line_error(capsys, ["run", path, "--quiet", "--out", bad], "--out", bad)
    assert out.read_text() == "not a folder"


def test_sweep_bad_out_folder_fails_before_the_runs(tmp_path, capsys):
    """The sweep ran every run and then lost them on a traceback writing runs.csv."""
    path = scenario_file(tmp_path, lambda d: None)
    out = tmp_path / "taken"
    out.write_text("")
    line = one_line_error(capsys, ["sweep", path, "--seeds", "1", "--jobs", "1", "--quiet", "--out", str(out)],
                          "--out", str(out))
    assert "not a folder" in line


def test_sweep_scheduler_that_is_not_an_address(tmp_path, capsys):
    pytest.importorskip("distributed", reason="dask distributed not installed")
    path = scenario_file(tmp_path, lambda d: None)
    one_line_error(capsys, ["sweep", path, "--seeds", "1", "--quiet", "--executor", "dask", "--scheduler",
                            "notanaddress", "--out", str(tmp_path / "sw")], "--scheduler notanaddress", "port")


@pytest.mark.parametrize("argv", [
    ["bench", "--only", "startup", "--quick"],
    ["experiment", "ugv-compare", "--speeds", "1", "--laps", "2"],  # computed everything, then failed
    ["experiment", "quad-compare", "--speeds", "1", "--laps", "2"],
])
def test_commands_with_out_on_a_file(tmp_path, capsys, argv):
    out = tmp_path / "taken"
    out.write_text("")
    one_line_error(capsys, argv + ["--out", str(out)], "--out", str(out), "not a folder")


def test_quad_compare_too_fast_for_its_circle(tmp_path, capsys):
    """Was RuntimeError("too few scored samples: increase --laps") with a traceback and status 1."""
    one_line_error(capsys, ["experiment", "quad-compare", "--speeds", "1000", "--radius", "0.3", "--laps", "2",
                            "--controllers", "bs,pid", "--quiet", "--out", str(tmp_path / "qc")],
                   "--speeds", "1000 m/s", "scored samples")


@pytest.mark.parametrize("controllers, names", [("bs,lqr", ["--controllers", "unknown 'lqr'", "choose from"]),
                                                 ("bs,se3", ["--controllers", "needs bs and pid", "missing pid"])])
def test_quad_compare_controllers_it_cannot_fly(tmp_path, capsys, controllers, names):
    one_line_error(capsys, ["experiment", "quad-compare", "--controllers", controllers, "--quiet",
                            "--out", str(tmp_path / "qc")], *names)
    assert not (tmp_path / "qc").exists()  # refused before anything is flown or written


# ------------------------------------------------------------------------------------------- replay


def _broad_file(path: Path, n=50, rate=285.7, group=None, movement=True):
    h5py = pytest.importorskip("h5py")
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        for k in ("imu_gyr", "imu_acc", "imu_mag", "opt_pos"):
            if k == group:
                f.create_group(k)
            else:
                f[k] = rng.normal(size=(n, 3))
        f["opt_quat"] = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        f["movement"] = np.full(n, movement)
        f.attrs["sampling_rate"] = rate
    return str(path)


@pytest.mark.parametrize("kwargs, names", [
    (dict(group="imu_gyr"), ["imu_gyr is a group, not a dataset"]),  # was "truncated or corrupt HDF5 data"
    (dict(rate="fast"), ["sampling_rate is not a number"]),  # also "truncated or corrupt"
    (dict(movement=False), ["movement marks no sample"]),  # was a table of NaN and status 0
])
def test_replay_broad_malformed_trials(tmp_path, capsys, kwargs, names):
    path = _broad_file(tmp_path / "trial.hdf5", **kwargs)
    one_line_error(capsys, ["replay", "broad", "--only-swarmgnc", path], path, *names)


@pytest.mark.parametrize("kind, data", [("ulog", ULOG), ("rosbag", BAG)])
def test_replay_out_on_a_file(tmp_path, capsys, kind, data):
    if not data.exists():
        pytest.skip(f"recorded data not found: {data}")
    out = tmp_path / "taken"
    out.write_text("")
    one_line_error(capsys, ["replay", kind, str(data), "--out", str(out)], "--out", str(out), "not a folder")


def test_replay_ulog_table_names_its_figure(tmp_path, capsys):
    """The table output ended in NameError: name 'fig' is not defined (after printing the results)."""
    if not ULOG.exists():
        pytest.skip(f"recorded data not found: {ULOG}")
    assert main(["replay", "ulog", str(ULOG), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    figure = Path(out.strip().splitlines()[-1].removeprefix("  figure: "))
    assert figure == tmp_path / "ulog_navigation.png" and figure.stat().st_size > 10_000

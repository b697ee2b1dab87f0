"""ugv-compare (paper Table 3): BS beats PID in MSE_xy and MSE_vxy at 1, 3 and 4 m/s; the CLI's files."""

import argparse
import json

import pytest

from swarmgnc.experiments import ugv_compare


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("ugv")
    parser = argparse.ArgumentParser()
    ugv_compare.add_arguments(parser)
    args = parser.parse_args(["--out", str(out)])
    assert ugv_compare.run_cli(args) == 0
    return out


def test_bs_beats_pid_at_every_speed(result):
    payload = json.loads((result / "metrics.json").read_text())
    assert payload["experiment"] == "ugv-compare"
    rows = {(r["controller"], r["speed_mps"]): r for r in payload["rows"]}
    assert set(rows) == {(c, v) for c in ("bs", "kanayama", "pid") for v in (1.0, 3.0, 4.0)}
    for v in (1.0, 3.0, 4.0):
        assert rows[("bs", v)]["mse_xy"] < rows[("pid", v)]["mse_xy"]
        assert rows[("bs", v)]["mse_vxy"] < rows[("pid", v)]["mse_vxy"]
        assert rows[("bs", v)]["paper_mse_xy"] == ugv_compare.PAPER[("bs", v)][0]
        assert rows[("kanayama", v)]["paper_mse_xy"] is None
    # errors grow with speed, as in the paper
    assert rows[("bs", 1.0)]["mse_xy"] < rows[("bs", 3.0)]["mse_xy"] < rows[("bs", 4.0)]["mse_xy"]
    assert payload["reproduced"] is True


def test_files_written(result):
    summary = (result / "summary.md").read_text()
    assert "MSE_xy" in summary and "| bs | 4 |" in summary
    png = (result / "top_view.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_cli_rejects_bad_values(capsys):
    from swarmgnc.cli import OneLineParser

    parser = OneLineParser(prog="ugv-compare")
    ugv_compare.add_arguments(parser)
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["--speeds", "1,-3"])
    assert exc.value.code == 2
    assert "positive" in capsys.readouterr().err

"""`swarmgnc experiment nav`: both vehicles on estimated state through a 10 s GNSS dropout."""

import json

from swarmgnc.experiments import nav


def test_nav_experiment_dropout_bounded_and_reconverges(tmp_path):
    payload = nav.run(tmp_path, quiet=True)
    rows = {(r["vehicle"], r["phase"]): r for r in payload["rows"]}
    for vehicle in ("quadrotor", "ground"):
        before, during, after = (rows[(vehicle, p)] for p in ("before", "dropout", "after"))
        # with GNSS, within the receiver's own error; through the dropout a bounded dead-reckoning drift
        assert before["position_h_m_rmse"] < 1.5
        assert during["drift_at_dropout_end_m"] < 3.0
        assert during["degraded_flag_fraction"] > 0.9  # the filter says it is dead-reckoning
        assert after["position_h_m_rmse"] < 1.5  # and re-converges once fixes return
        assert before["attitude_deg_rmse"] < 3.0 and during["attitude_deg_max"] < 5.0
        assert before["velocity_mps_rmse"] < 0.2
    assert rows[("quadrotor", "dropout")]["position_v_m_rmse"] < 1.0  # the barometer holds the height
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["experiment"] == "nav" and len(saved["rows"]) == 6
    assert (tmp_path / "nav.png").stat().st_size > 20_000

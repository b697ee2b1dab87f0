"""quad-compare over several seeds: common random numbers, the paired statistics and what they support."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from swarmgnc.experiments import quad_compare
from swarmgnc.experiments.quad_compare import paired_difference, verdict


def test_paired_difference_is_the_paired_t_interval():
    rng = np.random.default_rng(7)
    y = rng.normal(1.0, 0.5, 20)
    x = y + 0.3 + rng.normal(0.0, 0.1, 20)
    d = paired_difference(x, y)
    diff = x - y
    half = stats.t.ppf(0.975, 19) * np.std(diff, ddof=1) / math.sqrt(20)
    assert d["mean"] == pytest.approx(np.mean(diff), rel=1e-12)
    assert d["ci_low"] == pytest.approx(np.mean(diff) - half, rel=1e-12)
    assert d["ci_high"] == pytest.approx(np.mean(diff) + half, rel=1e-12)
    # scipy's own paired test agrees
    ref = stats.ttest_rel(x, y)
    ci = ref.confidence_interval(0.95)
    assert (d["ci_low"], d["ci_high"]) == pytest.approx((ci.low, ci.high), rel=1e-10)
    assert d["p_value"] == pytest.approx(ref.pvalue, rel=1e-8)
    assert d["n"] == 20 and d["n_positive"] == int(np.sum(diff > 0)) and d["n_positive"] + d["n_negative"] == 20
    assert verdict(d) == "bs"  # x − y clearly above 0
    assert verdict(paired_difference(y, x)) == "baseline"
    assert verdict(paired_difference(y + rng.normal(0.0, 0.1, 20), y)) == "tie"


def test_paired_interval_covers_a_zero_difference_95_percent_of_the_time():
    rng = np.random.default_rng(11)
    trials = 2000
    covered = 0
    for _ in range(trials):
        base = rng.normal(0.3, 0.2, 8)  # a common part, as the navigation error common to both controllers
        d = paired_difference(base + rng.normal(0.0, 0.01, 8), base)
        covered += d["ci_low"] <= 0.0 <= d["ci_high"]
    assert 0.935 < covered / trials < 0.965


def test_one_pair_has_no_interval():
    d = paired_difference([1.0], [0.5])
    assert d["mean"] == pytest.approx(0.5) and math.isnan(d["ci_low"]) and math.isnan(d["ci_high"])


def _estimated_sim(controller, seed):
    from swarmgnc.guidance.paths import Circle
    from swarmgnc.sim.quad_loop import QuadSim, QuadSimConfig

    return QuadSim(QuadSimConfig(controller=controller, path=Circle(center=(0, 0, -1.2), radius=1.5), speed=3.0,
                                 state_source="estimated", seed=seed))


def test_both_controllers_fly_through_the_same_sensor_noise():
    """Common random numbers: per robot and sensor streams, drawn the same number of times whatever the
    controller, so the GNSS's slowly varying error (and every other draw) is the same for BS and PID."""
    from swarmgnc.sensors import gnss
    from swarmgnc.sim import estimated_state as es

    gm = slice(es.QS.gnss + gnss.STATE.gm, es.QS.gnss + gnss.STATE.gm + 3)
    sims = {c: _estimated_sim(c, seed=4) for c in ("bs", "pid")}
    logs = {c: s.run(8.0) for c, s in sims.items()}
    assert np.max(np.abs(logs["bs"].p - logs["pid"].p)) > 1e-3  # they do fly differently
    np.testing.assert_array_equal(sims["bs"].estimator.streams, sims["pid"].estimator.streams)
    np.testing.assert_array_equal(sims["bs"].estimator.st[gm], sims["pid"].estimator.st[gm])
    np.testing.assert_array_equal(logs["bs"].p_ref, logs["pid"].p_ref)  # the same reference timing
    other = _estimated_sim("bs", seed=5)
    other.run(8.0)
    assert not np.array_equal(other.estimator.st[gm], sims["bs"].estimator.st[gm])


@pytest.fixture(scope="module")
def four_seeds(tmp_path_factory):
    out = tmp_path_factory.mktemp("qc_seeds")
    payload = quad_compare.run(out, speeds=(1.0, 4.0), laps=2, state_source="estimated", seeds=4, quiet=True)
    return out, payload


def test_seed_mode_tables_and_decomposition(four_seeds):
    out, payload = four_seeds
    runs, rows, comps = payload["runs"], payload["rows"], payload["comparisons"]
    assert payload["setup"]["seeds"] == [0, 1, 2, 3]
    assert len(runs) == 4 * 2 * 4 and len(rows) == 2 * 4 and len(comps) == 2 * 3 * 4
    for r in runs:  # truth error = navigation error + nav-frame error + cross term, exactly
        assert r["mse_xy"] == pytest.approx(r["nav_error_mse_xy"] + r["nav_frame_mse_xy"] + r["cross_term_xy"],
                                            rel=1e-9)
    bs1 = [r["mse_xy"] for r in runs if r["controller"] == "bs" and r["speed_mps"] == 1.0]
    row = next(r for r in rows if r["controller"] == "bs" and r["speed_mps"] == 1.0)
    assert row["mse_xy"] == pytest.approx(np.mean(bs1)) and row["n_seeds"] == 4
    assert row["paper_mse_xy"] == pytest.approx(0.0996)
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["comparisons"][0]["ci_low"] == pytest.approx(comps[0]["ci_low"])
    summary = (out / "summary.md").read_text()
    assert "## What the seeds support" in summary and payload["claims"][0] in summary
    assert (out / "paired.png").stat().st_size > 10_000 and (out / "paths.png").stat().st_size > 10_000


def test_seed_mode_supports_what_the_data_says(four_seeds):
    _, payload = four_seeds
    comp = {(c["speed_mps"], c["baseline"], c["key"]): c for c in payload["comparisons"]}
    mean = {(r["controller"], r["speed_mps"]): r for r in payload["rows"]}
    for speed in (1.0, 4.0):  # in the navigation frame BS tracks better at every speed, every seed
        c = comp[(speed, "pid", "nav_frame_mse_xy")]
        assert c["verdict"] == "bs" and c["bs_wins"] == 4
    c = comp[(4.0, "pid", "mse_xy")]  # against the truth at speed: BS well ahead
    assert c["verdict"] == "bs" and c["relative_diff"] > 0.25
    # at 1 m/s the navigation error, the same for both, swamps the controllers' own tracking errors
    # (over 64 seeds 35x BS's and 15x PID's; four seeds' means scatter, hence the looser 5x)
    b, p = mean[("bs", 1.0)], mean[("pid", 1.0)]
    assert b["nav_error_mse_xy"] == pytest.approx(p["nav_error_mse_xy"], rel=0.01)
    assert b["nav_error_mse_xy"] > 5 * p["nav_frame_mse_xy"] > 5 * b["nav_frame_mse_xy"]
    assert abs(comp[(1.0, "pid", "mse_xy")]["relative_diff"]) < 0.05
    # PID's cross term is the more negative: it follows less of the estimate's wander
    assert p["cross_term_xy"] < b["cross_term_xy"]
    assert payload["claims"][1].startswith("MSE_xy in the navigation frame") and "BS ahead at 1 and 4 m/s" in \
        payload["claims"][1]


def test_results_do_not_depend_on_the_job_count(tmp_path):
    kw = dict(speeds=(4.0,), laps=2, state_source="estimated", seeds=3, quiet=True)
    quad_compare.run(tmp_path / "one", jobs=1, **kw)
    quad_compare.run(tmp_path / "two", jobs=2, **kw)
    assert (tmp_path / "one" / "metrics.json").read_text() == (tmp_path / "two" / "metrics.json").read_text()


def test_cli_refuses_zero_seeds():
    r = subprocess.run([sys.executable, "-m", "swarmgnc.cli", "experiment", "quad-compare", "--seeds", "0"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "--seeds" in r.stderr


def _run(ctrl, speed, seed, mse, crashed=False):
    keys = dict.fromkeys(quad_compare.RUN_KEYS, math.nan if crashed else mse)
    keys.update(finite=True, crashed=1.0 if crashed else 0.0, crash_time_s=4.2 if crashed else math.nan)
    return {"controller": ctrl, "speed_mps": speed, "seed": seed, **keys}


def test_a_crashed_run_is_reported_and_kept_out_of_the_statistics():
    """Seed 2's PID run at 1 m/s crashed: its NaN metrics stay out of the means and its seed out of the pairs at
    1 m/s only; the crash is one line naming controller, speed and seed; nothing raises."""
    runs = []
    for seed, bs in enumerate((0.10, 0.12, 0.11, 0.13)):
        for speed in (1.0, 3.0):
            runs += [_run("bs", speed, seed, bs), _run("pid_no_aff", speed, seed, bs + 0.05),
                     _run("pid", speed, seed, bs + 0.02, crashed=(seed == 2 and speed == 1.0))]
    means = {(r["controller"], r["speed_mps"]): r for r in quad_compare.seed_means(runs, (1.0, 3.0))}
    assert means[("pid", 1.0)]["n_seeds"] == 3 and means[("pid", 1.0)]["n_crashed"] == 1
    assert means[("pid", 1.0)]["mse_xy"] == pytest.approx(np.mean([0.12, 0.14, 0.15]))
    assert means[("pid", 3.0)]["n_seeds"] == 4 and means[("pid", 3.0)]["n_crashed"] == 0
    comps = {(c["speed_mps"], c["baseline"], c["key"]): c for c in quad_compare.paired_comparisons(runs, (1.0, 3.0))}
    c = comps[(1.0, "pid", "mse_xy")]
    assert c["n_seeds"] == 3 and c["n_left_out"] == 1 and c["diff_mean"] == pytest.approx(0.02)
    assert c["bs_mean"] == pytest.approx(np.mean([0.10, 0.12, 0.13]))  # BS's seed 2 is out of the pair too
    assert comps[(1.0, "pid_no_aff", "mse_xy")]["n_seeds"] == 4 and comps[(3.0, "pid", "mse_xy")]["n_seeds"] == 4
    line = quad_compare.crash_line(runs)
    assert line.startswith("1 of 24 runs crashed into the ground on seed 2 (pid 1 m/s seed 2 at 4.2 s)")
    assert "not scored" in line and "\n" not in line
    sentences = quad_compare.claims(list(comps.values()), list(means.values()), "estimated")
    assert sentences[0].startswith("MSE_xy against the truth, 3–4 seeds:")
    assert quad_compare.crash_line([r for r in runs if not quad_compare.is_crashed(r)]) == ""


def test_pairs_with_every_seed_crashed_have_no_verdict():
    runs = [_run(c, 1.0, s, 0.1, crashed=(c == "bs")) for s in range(3) for c in quad_compare.CONTROLLERS]
    comps = quad_compare.paired_comparisons(runs, (1.0,))
    assert all(c["n_seeds"] == 0 and c["verdict"] == "n/a" for c in comps)
    means = {(r["controller"], r["speed_mps"]): r for r in quad_compare.seed_means(runs, (1.0,))}
    assert math.isnan(means[("bs", 1.0)]["mse_xy"]) and means[("bs", 1.0)]["n_crashed"] == 3
    assert "too few scored pairs at 1 m/s" in quad_compare.claims(comps, list(means.values()), "estimated")[0]

import numpy as np
import pytest

from swarmgnc.core.errors import UserError
from swarmgnc.core.rng import make_stream
from swarmgnc.vehicles.wind import Fan, WindParams, gust_state_new, gust_step, wind_at


def test_fan_profile_axis_decay_and_sides():
    W = WindParams(fans=[Fan(position=(0, -1.5, -1.2), direction=(0, 1, 0), speed=6.0, diameter=0.5, width=0.25)]).to_array()
    g = gust_state_new()
    out = np.zeros(3)
    wind_at(W, g, np.array([0.0, -1.5, -1.2]), out)
    np.testing.assert_allclose(out, [0, 6.0, 0], atol=1e-12)  # W0 at the exit, along n_f
    wind_at(W, g, np.array([0.0, 0.5, -1.2]), out)
    assert out[1] == pytest.approx(6.0 * 0.5 / 2.5)  # axial decay D0/(D0+s), s = 2
    wind_at(W, g, np.array([0.0, -2.5, -1.2]), out)
    np.testing.assert_allclose(out, 0.0)  # behind the fan
    wind_at(W, g, np.array([0.45, 0.5, -1.2]), out)
    b = 0.25 + 0.2
    assert out[1] == pytest.approx(6.0 * 0.5 / 2.5 * np.exp(-0.45**2 / (2 * b * b)))


def test_gusts_have_requested_std_and_add_to_mean():
    W = WindParams(mean=(2, 0, 0), gust_model="gauss_markov", gust_sigma=(1.0, 0.5, 0.0), gust_scale=(0.5, 0.5, 0.5)).to_array()
    g = gust_state_new()
    s = make_stream(3, "gust")
    out = np.zeros(3)
    samples = []
    for _ in range(200_000):
        gust_step(W, g, 0.0, 1e-3, s)
        wind_at(W, g, np.zeros(3), out)
        samples.append(out.copy())
    samples = np.array(samples)
    assert samples[:, 0].mean() == pytest.approx(2.0, abs=0.1)
    assert samples[:, 0].std() == pytest.approx(1.0, rel=0.1)
    assert samples[:, 1].std() == pytest.approx(0.5, rel=0.1)
    assert np.all(samples[:, 2] == 0)
    # correlation time: lag-τ autocorrelation ≈ e^-1
    x = samples[:, 0] - samples[:, 0].mean()
    lag = 500
    rho = np.dot(x[:-lag], x[lag:]) / np.dot(x, x)
    assert rho == pytest.approx(np.exp(-1), abs=0.12)


def test_gusts_are_seeded():
    W = WindParams(gust_model="dryden", gust_sigma=(1, 1, 1)).to_array()
    runs = []
    for _ in range(2):
        g = gust_state_new()
        s = make_stream(11, "gust")
        for _ in range(100):
            gust_step(W, g, 5.0, 1e-3, s)
        runs.append(g.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_wind_validation():
    with pytest.raises(UserError, match="wind.gust_model"):
        WindParams(gust_model="turbulent")
    with pytest.raises(UserError, match="fan.direction"):
        Fan(position=(0, 0, 0), direction=(0, 0, 0))

"""Monte Carlo harness: determinism over worker counts, statistics, bounds."""

import math

import numpy as np
import pytest

from fogcompass.model import site, units
from fogcompass.model.evaluation import MonteCarloSpec, heading_bound, run_monte_carlo
from fogcompass.model.noise import get_profile

LAT = site.latitude()


def _spec(**kw):
    base = dict(profile="imu500", latitude=LAT, headings=(0.3, 2.0), runs=3, durations_s=(30.0, 60.0),
                sample_rate_hz=10.0, seed=5)
    base.update(kw)
    return MonteCarloSpec(**base)


def test_results_do_not_depend_on_the_worker_count():
    one = run_monte_carlo(_spec(), workers=1)
    two = run_monte_carlo(_spec(), workers=2)
    assert np.array_equal(one.errors, two.errors)
    assert np.array_equal(one.sigmas, two.sigmas)
    other = run_monte_carlo(_spec(seed=6), workers=1)
    assert not np.array_equal(one.errors, other.errors)


def test_statistics_are_consistent_with_the_errors():
    calls = []
    res = run_monte_carlo(_spec(), workers=1, progress=lambda d, n: calls.append((d, n)))
    assert calls[-1] == (6, 6)
    assert res.errors.shape == (2, 3, 4, 2)
    for i, m in enumerate(res.spec.methods):
        s = res.stats_for(m)
        e = res.errors[:, :, i, :].reshape(6, 2)
        assert s.rms == pytest.approx(np.sqrt(np.mean(e**2, axis=0)))
        assert s.max == pytest.approx(np.abs(e).max(axis=0))
        assert s.efficiency == pytest.approx(np.mean(res.bound**2, axis=0) / np.mean(e**2, axis=0))
    text = res.table()
    assert "bound" in text and "swakf" in text


def test_bound_grows_with_bias_instability_and_shrinks_with_time():
    white = heading_bound(get_profile("imu500-white"), LAT, 1.0, 0.0, 0.0, 100.0, [60.0, 600.0])
    full = heading_bound(get_profile("imu500"), LAT, 1.0, 0.0, 0.0, 100.0, [60.0, 600.0])
    assert np.all(full > white) and white[1] < white[0] and full[1] < full[0]
    n_arw = get_profile("imu500-white").gyro[0].arw_deg_sqrt_h * units.DEG_PER_SQRT_H
    expected = n_arw / (7.292115e-5 * math.cos(LAT) * math.sqrt(600.0))
    assert white[1] == pytest.approx(expected, rel=0.01)


def test_bad_arguments():
    with pytest.raises(ValueError, match="runs must be an integer >= 1"):
        run_monte_carlo(_spec(runs=0))
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        run_monte_carlo(_spec(), workers=0)

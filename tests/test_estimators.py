"""The estimator layer: the registry, and every estimator through its one interface."""

import math

import numpy as np
import pytest

from fogcompass.model import estimators, noise, site
from fogcompass.model.earth import ideal_imu
from fogcompass.model.estimators import EstimatorInfo, Method, RawMean, WeightTerms, weight_terms
from fogcompass.model.gyrocompass import GyrocompassConfig, _WhiteLevel, alignment_curve, estimator_design

LAT = site.latitude()
FS = 20.0
SETTLING_S = 30.0
TIMES_S = (10.0, 45.0, 61.0, 90.0, 150.0)


@pytest.fixture(scope="module")
def record():
    """A static imu500 record, 150 s at 20 Hz, heading 47 deg, seeded."""
    n = int(round(max(TIMES_S) * FS))
    truth = ideal_imu(LAT, 0.01, -0.02, math.radians(47.0))
    model = noise.ImuModel(noise.get_profile("imu500"), FS, np.random.default_rng(20251217))
    return model.generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))


def _config(method, prior):
    return GyrocompassConfig(latitude=LAT, method=method, settling_s=SETTLING_S, swakf_window_s=2.0,
                             noise=noise.get_profile("imu500").gyro[0] if prior else None, on_motion="ignore")


def _prepared(method, prior, gyro):
    cfg = _config(method, prior)
    white = _WhiteLevel(gyro)
    first = None if prior else white.at(int(round(SETTLING_S * FS)), 0)
    return cfg, white, estimators.prepare(method, gyro, estimator_design(cfg, FS, first))


def test_registry_names_and_order():
    assert estimators.names() == ("raw", "okf", "swakf", "best")
    assert estimators.names(filtered=True) == ("okf", "swakf")
    assert estimators.names(filtered=False) == ("raw", "best")
    assert estimators.names(fmu=True) == estimators.names()
    assert estimators.names(table=None) == ("raw", "okf", "swakf", "best", "indexed")
    assert estimators.names(table=True) == ("indexed",)
    assert estimators.names(fmu=True, table=None) == estimators.names(table=None)
    assert estimators.names(moving=True) == ("swaying", "auto")
    assert estimators.names(table=None, moving=None) == ("raw", "okf", "swakf", "best", "indexed", "swaying", "auto")
    for name, info in estimators.REGISTRY.items():
        assert info.name == name
        assert estimators.get(Method(name)) is info
        if info.table:  # indexed: no weighted mean of one record, no Estimator class
            assert info.estimator is None and name == "indexed"
        elif info.moving:  # swaying, auto: they integrate increments (fogcompass.model.moving_base)
            assert info.estimator is None and name in ("swaying", "auto")
        else:
            assert info.estimator.method is Method(name)


def test_indexed_cannot_be_prepared_as_a_weighted_mean(record):
    with pytest.raises(ValueError, match=r"method indexed needs the table angle: use fogcompass.model.rotation"):
        estimators.prepare("indexed", record.gyro, estimator_design(_config("best", True), FS))


def test_get_names_the_choices():
    with pytest.raises(ValueError, match=r"method must be one of raw, okf, swakf, best, indexed, swaying, auto, got 'kf'"):
        estimators.get("kf")
    with pytest.raises(ValueError, match=r"got None"):
        estimators.get(None)


@pytest.mark.parametrize("prior", [True, False], ids=["prior", "no-prior"])
@pytest.mark.parametrize("method", estimators.names())
def test_interface_equals_alignment_curve(record, method, prior):
    """estimate(n) and the weight terms' variance are what alignment_curve reports, to the last bit."""
    cfg, white, est = _prepared(method, prior, record.gyro)
    curve = alignment_curve(record.gyro, record.accel, FS, cfg, TIMES_S)
    for i, t in enumerate(TIMES_S):
        n = int(round(t * FS))
        assert np.array_equal(est.estimate(n), curve.rate[i])
        var = np.array([est.weight_terms(n, ax).variance(*white.at(n, ax)) for ax in range(3)])
        assert np.array_equal(np.sqrt(var), curve.rate_sigma[i])
    settled = curve.times_s * FS > 2 * SETTLING_S * FS if estimators.get(method).filtered else True
    assert np.all(curve.aligned <= settled)


@pytest.mark.parametrize("method", estimators.names())
def test_weights_times_samples_is_the_estimate(record, method):
    """Every estimator is linear in the samples (the SWAKF for the gains it realised): w @ z == estimate."""
    _, _, est = _prepared(method, True, record.gyro)
    for n in (200, 1000, 1201, record.gyro.shape[0]):
        rate = est.estimate(n)
        for ax in range(3):
            w = est.weights(n, ax)
            assert w.shape == (n,)
            assert w @ record.gyro[:n, ax] == pytest.approx(rate[ax], rel=1e-10)
            np.testing.assert_allclose(est.weight_terms(n, ax), weight_terms(w, est.design.noise_low),
                                       rtol=1e-9, atol=0.0)


def test_filtered_mean_starts_after_the_settling_time(record):
    _, _, est = _prepared("okf", True, record.gyro)
    settle_n = int(round(SETTLING_S * FS))
    assert est.start(2 * settle_n) == settle_n
    assert est.start(2 * settle_n + 1) == settle_n
    assert est.start(2 * settle_n - 1) == settle_n - 1
    assert est.weights(1000, 0).sum() == pytest.approx(1.0, abs=1e-6)  # unbiased for a constant


def test_variance_of_weight_terms():
    terms = WeightTerms(0.5, 0.25, 1e-12)
    assert terms.variance(2.0, 0.1) == 4.0 * ((1.0 + 0.01) * 0.5 + 2.0 * 0.1 * 0.25) + 1e-12


class _FirstSample(RawMean):
    """A fake estimator: the first sample."""

    def estimate(self, n):
        return self._sums[0].copy()

    def weights(self, n, axis):
        w = np.zeros(n)
        w[0] = 1.0
        return w

    def weight_terms(self, n, axis):
        return weight_terms(self.weights(n, axis), self.design.noise_low)


def test_a_registered_estimator_shows_up_everywhere_the_registry_is_read(monkeypatch, record):
    registry = dict(estimators.REGISTRY)
    registry["first"] = EstimatorInfo("first", "the first sample", filtered=False, fmu=False, estimator=_FirstSample)
    monkeypatch.setattr(estimators, "REGISTRY", registry)
    assert estimators.names() == ("raw", "okf", "swakf", "best", "first")
    assert estimators.names(fmu=True) == ("raw", "okf", "swakf", "best")
    assert estimators.names(fmu=False) == ("first",)
    with pytest.raises(ValueError, match="one of raw, okf, swakf, best, indexed, swaying, auto, first, got 'x'"):
        estimators.get("x")
    design = estimator_design(_config("raw", True), FS)
    est = estimators.prepare("first", record.gyro, design)
    assert np.array_equal(est.estimate(100), record.gyro[0])
    assert est.weight_terms(100, 0).a == 1.0

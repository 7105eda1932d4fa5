"""fogcompass.model.site: the paper's test setup, and the places that take their defaults from it."""

import math

import pytest

from fogcompass.fmu.contract import CONTRACTS
from fogcompass.model import gyrocompass, site, units


def test_requirement_at_the_site_is_19_28_arcmin():
    """0.3 deg x sec(21.0278 deg) = 19.2842 arcmin (the manufacturer figure; the paper rounds it to 19.29)."""
    assert site.requirement_deg() * 60.0 == pytest.approx(19.2842, abs=5e-5)
    assert site.requirement(site.latitude()) / units.ARCMIN == pytest.approx(19.2842, abs=5e-5)
    assert site.requirement(site.latitude()) == pytest.approx(site.requirement_deg() * units.DEG, rel=1e-15)
    assert site.requirement_deg(0.0) == site.REQUIREMENT_AT_EQUATOR_DEG


def test_requirement_is_the_gyrocompass_default_bit_for_bit():
    lat = site.latitude()
    assert site.requirement(lat) == gyrocompass.required_accuracy(lat)
    assert lat == math.radians(site.LATITUDE_DEG)


def _default(fmu, name):
    (v,) = [v for v in CONTRACTS[fmu] if v.name == name]
    return v.start


def test_fmu_parameter_defaults_are_the_site():
    """The FogImu and Gyrocompass parameter defaults are the paper's setup."""
    assert _default("FogImu", "latitude_deg") == site.LATITUDE_DEG
    assert _default("FogImu", "sample_rate_hz") == site.SAMPLE_RATE_HZ
    assert _default("Gyrocompass", "latitude_deg") == site.LATITUDE_DEG
    assert _default("Gyrocompass", "sample_rate_hz") == site.SAMPLE_RATE_HZ
    assert _default("Gyrocompass", "settling_s") == site.SETTLING_S
    assert _default("Gyrocompass", "swakf_window_s") == site.SWAKF_WINDOW_S
    assert _default("Swakf", "start_s") == site.SETTLING_S
    assert _default("Swakf", "window_s") == site.SWAKF_WINDOW_S


def test_the_scenarios_and_the_demo_use_the_site():
    from fogcompass.scenarios import rapid_startup, turntable_36

    assert rapid_startup.CHAIN_STEP_S == 1.0 / site.SAMPLE_RATE_HZ
    assert rapid_startup.DESCRIPTION.startswith(f"{site.NOISE_PROFILE} at {site.LATITUDE_DEG} deg N, 100 Hz")
    assert "imu500 at 21.0278 deg N" in turntable_36.DESCRIPTION  # the printed text is the same as before
    for module in (rapid_startup, turntable_36):
        for old in ("PAPER_LATITUDE_DEG", "SETTLING_S", "SWAKF_WINDOW_S", "RATE_HZ", "requirement_deg"):
            assert not hasattr(module, old), (module.__name__, old)

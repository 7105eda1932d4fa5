"""Scenario noise_table (quick): files, Table 3 read-offs against the profile, FMU check, report completeness."""

import json
import math

import pytest

from fogcompass.model import estimators, site
from fogcompass.model.noise import get_profile
from fogcompass.scenarios.runner import run_scenario
from needs import marks_users


@pytest.fixture(scope="module")
@marks_users("slow", "fmu")
def run(scenario_out):
    out = scenario_out("noise_table")
    res = run_scenario("noise_table", out, quick=True, workers=2)
    return out, res


def test_every_declared_file_is_written(run):
    out, res = run
    meta = json.loads((out / "results.json").read_text())["meta"]
    names = ["results.json", "report.md"] + meta["tables"] + meta["figures"]
    assert set(meta["tables"]) == {"table3.csv", "allan_curves.csv", "heading_error.csv"}
    assert meta["figures"] == ["fig5_allan.png"]
    for name in names:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "fig5_allan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = (out / "table3.csv").read_text().splitlines()[0]
    assert "adev_1s_deg_h" in header and "arw_readoff_deg_sqrt_h" in header


def test_raw_readoff_matches_the_profile_and_filters_lower_it(run):
    _, res = run
    t3 = res.results["table3"]
    g = get_profile(site.NOISE_PROFILE).gyro[0]
    assert t3["raw"]["arw_deg_sqrt_h"]["mean"] == pytest.approx(g.arw_deg_sqrt_h, rel=0.05)
    assert t3["raw"]["adev_1s_deg_h"]["mean"] == pytest.approx(0.8523, rel=0.05)
    for s in estimators.names(filtered=True):
        assert t3[s]["adev_1s_deg_h"]["mean"] < 0.05 * t3["raw"]["adev_1s_deg_h"]["mean"]
        assert t3[s]["min_adev_deg_h"]["mean"] < t3["raw"]["min_adev_deg_h"]["mean"]


def test_heading_errors_are_truth_referenced_and_near_the_bound(run):
    _, res = run
    h = res.results["heading_error"]
    bound = h["gls_bound_arcmin"]
    for m in estimators.names():
        assert all(math.isfinite(v) and v > 0 for v in h[m]["rms_arcmin"])
    # the raw mean is unbiased with sigma = the bound: 8 runs put its RMS within a factor 2
    assert 0.5 * bound[0] < h["raw"]["rms_arcmin"][0] < 2.0 * bound[0]


def test_fmu_reproduces_the_model_filters(run):
    _, res = run
    f = res.results["fmu_check"]
    assert f["samples_per_step_max"] == 1
    assert f["imu_vs_model_max_abs_deg_h"] < 1e-9
    assert f["okf_fmu_vs_model_max_abs_deg_h"] < 1e-9
    assert f["swakf_fmu_vs_model_max_abs_deg_h"] < 1e-9


def test_report_has_the_paper_numbers_and_both_unit_readings(run):
    out, _ = run
    text = (out / "report.md").read_text()
    for number in ("0.8523", "0.0781", "0.0086", "0.003", "0.0048", "0.000105", "56.3", "38.6", "18.2"):
        assert number in text, number
    assert "Reading 1" in text and "Reading 2" in text and "deg/h/√Hz" in text
    for row in ("| input |", "| after OKF |", "| after SWAKF |"):
        assert row in text
    assert "GLS bound" in text and "model level" in text and "FMU" in text

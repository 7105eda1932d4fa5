"""Scenario two_position (quick): files, bias floor vs indexing, exact sigma, FMU chain = model twin, report."""

import json

import pytest

from fogcompass.scenarios.runner import run_scenario
from needs import marks_users
from fogcompass.scenarios.two_position import METHODS, PROFILES


@pytest.fixture(scope="module")
@marks_users("slow", "fmu")
def run(scenario_out):
    out = scenario_out("two_position")
    res = run_scenario("two_position", out, quick=True, workers=2)
    return out, res


def test_every_declared_file_is_written(run):
    out, _ = run
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert set(meta["tables"]) == {"errors_imu500.csv", "errors_kvh1750.csv", "fmu_chain.csv"}
    assert set(meta["figures"]) == {"two_position_rms.png", "two_position_bias.png"}
    for name in ["results.json", "report.md"] + meta["tables"] + meta["figures"]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert "rms_arcmin" in (out / "errors_kvh1750.csv").read_text().splitlines()[0]


def test_two_positions_beat_every_single_position_method(run):
    _, res = run
    for name, _ in PROFILES:
        p = res.results["profiles"][name]
        two = p["two"][-1]["rms_arcmin"]
        single = min(p["single"][m][-1]["rms_arcmin"] for m in METHODS)
        assert two < single, name
        # the measured RMS scatters around the estimator's exact sigma (16 runs: within a factor 1.6)
        sigma = p["bounds"]["two_sigma"][-1] / 2.908882086657216e-4
        assert sigma / 1.6 < two < 1.6 * sigma
    kvh = res.results["profiles"]["kvh1750"]
    floor = kvh["bounds"]["floor"] / 2.908882086657216e-4
    assert min(kvh["single"][m][-1]["rms_arcmin"] for m in METHODS) > 0.6 * floor  # at the bias floor
    assert kvh["two"][-1]["rms_arcmin"] < 0.3 * floor                              # floor removed
    assert kvh["corr_single_raw_vs_bias_floor"] > 0.9                                # the bias explains it


def test_bias_is_estimated(run):
    _, res = run
    kvh = res.results["profiles"]["kvh1750"]
    assert kvh["bias_error_rms_deg_h"][-1] < 0.3 * kvh["bias_true_rms_deg_h"]


def test_fmu_chain_matches_the_model_twin(run):
    _, res = run
    fmu = res.results["fmu_chain"]
    assert len(fmu) == len(PROFILES)
    for f in fmu:
        assert abs(f["fmu_minus_model_arcsec"]) < 1e-3
        assert f["samples_in_step_min"] == 100
        assert f["platform_heading_b_deg"] == pytest.approx(f["platform_heading_a_deg"] + 180.0, abs=1e-9)


def test_report_states_bounds_and_setup(run):
    out, _ = run
    text = (out / "report.md").read_text()
    for phrase in ("bias floor", "exact σ", "white limit", "GLS bound", "0.05 deg/h", "0.5 deg/h", "FMU chain",
                   "model level", "19.28"):
        assert phrase in text, phrase
    assert text.count("**two positions**") == 2

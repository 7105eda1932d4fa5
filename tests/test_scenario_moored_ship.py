"""Scenario moored_ship (quick): files, static methods degrade under sway, the swaying-base method holds, FMU chain."""

import json

import pytest

from fogcompass.scenarios.moored_ship import FMU_STATES, METHODS
from fogcompass.scenarios.runner import run_scenario
from needs import marks_users


@pytest.fixture(scope="module")
@marks_users("slow", "fmu")
def run(scenario_out):
    out = scenario_out("moored_ship")
    res = run_scenario("moored_ship", out, quick=True, workers=2)
    return out, res


def test_every_declared_file_is_written(run):
    out, _ = run
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert set(meta["tables"]) == {"model_level_errors.csv", "fmu_chain.csv", "chain_step_study.csv"}
    assert set(meta["figures"]) == {"moored_ship_rms.png", "moored_ship_error_vs_time.png"}
    for name in ["results.json", "report.md"] + meta["tables"] + meta["figures"]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name


def test_static_methods_degrade_and_are_flagged(run):
    _, res = run
    ml = res.results["model_level"]
    for state in ("light", "moderate"):
        for m in METHODS:
            assert ml[state]["static"][m][0]["rms_arcmin"] > 10 * ml["static"]["static"][m][0]["rms_arcmin"], (state, m)
            assert ml[state]["motion_flagged_fraction"][m] == 1.0
    assert all(v == 0.0 for v in ml["static"]["motion_flagged_fraction"].values())


def test_swaying_base_method_is_within_its_bound(run):
    """Stated bound: the static GLS bound x 1.6 (white factor 1.195 plus flicker, 4 runs of scatter)."""
    _, res = run
    ml = res.results["model_level"]
    bound = res.results["static_gls_bound_arcmin"]
    for state in ("static", "light", "moderate", "moderate+heave"):
        for j, b in enumerate(bound):
            assert ml[state]["sway"][j]["rms_arcmin"] < 1.6 * b, (state, j)
    # common random numbers: sway changes the error by little
    for j in range(len(bound)):
        assert ml["moderate"]["sway"][j]["rms_arcmin"] == pytest.approx(ml["static"]["sway"][j]["rms_arcmin"], rel=0.1)
    # without the velocity offset, heave/surge costs a lot at 3 min
    assert ml["moderate+heave"]["sway_published"][0]["rms_arcmin"] > 2 * ml["moderate+heave"]["sway"][0]["rms_arcmin"]


def test_fmu_chain_and_step_study(run):
    _, res = run
    fmu = res.results["fmu_chain"]
    assert {f["state"] for f in fmu} == set(FMU_STATES)
    for f in fmu:
        for m in METHODS:
            assert f[m]["static"] == (f["state"] == "static")
            if f["state"] != "static":
                assert not f[m]["aligned"]
    study = {s["step_s"]: s for s in res.results["chain_step_study"]}
    assert abs(study[1.0]["sway_fmu_arcmin"][0]) > 10 * abs(study[0.1]["sway_fmu_arcmin"][0])
    assert abs(study[0.1]["raw_fmu_arcmin"][0] - study[0.1]["raw_model_arcmin"][0]) < 1.0
    assert abs(study[0.1]["sway_model_arcmin"][0]) < 0.01


def test_report_states_method_source_and_bounds(run):
    out, _ = run
    text = (out / "report.md").read_text()
    for phrase in ("Gu, El-Sheimy", "Wu & Pan", "Markley", "static GLS bound", "illustrative", "full-rate",
                   "model level", "FMU chain", "heave", "1.195"):
        assert phrase in text, phrase

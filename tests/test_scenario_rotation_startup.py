"""The rotation_startup scenario (quick): files, the turning table against one position, sigma, the FMU chain.

Seeded statistical checks: the quick run has 32 runs per schedule, so an RMS carries a relative 1-sigma
sampling error of about 1/sqrt(2 * 32) = 0.125 and a coverage one of sqrt(0.68 * 0.32 / 32) = 0.08;
tolerances are 3 of those.  The full run's 800 runs are the README's figures.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from fogcompass.model import site, units
from fogcompass.scenarios import rotation_startup as rot
from fogcompass.scenarios.runner import run_scenario
from needs import marks_users
from scenario_maps import recorded_maps, rerun_alone

#: the Context.map calls of the module's run: (label, func, tasks, results)
MAPS = []
GOAL = rot.label(*rot.GOAL_PROFILE)


@pytest.fixture(scope="module")
@marks_users("slow", "fmu")
def quick(scenario_out):
    out = scenario_out("rotation_startup")
    with recorded_maps() as maps:
        result = run_scenario("rotation_startup", out, quick=True, workers=2)
    MAPS[:] = maps
    return out, result


def test_every_declared_file_exists_and_the_figures_are_pngs(quick):
    out, result = quick
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert meta["figures"] == ["rotation_errors.png", "rotation_time_to_spec.png"]
    for name in ["results.json", "report.md"] + meta["tables"] + meta["figures"]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for f in result.figures:
        assert Path(f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = (out / meta["tables"][0]).read_text().splitlines()[0].split(",")
    assert header == ["schedule_code", "time_s", "rms_arcmin", "p95_arcmin", "sigma_arcmin", "white_arcmin"]


def test_the_sensor_errors_are_linear_in_the_truth(quick):
    """The Monte Carlo applies one error record to every schedule's motion; ImuModel on the moving truth gives
    the same samples (to rounding)."""
    _, result = quick
    assert result.results["profiles"][GOAL]["linearity_check_rad_s"] < 1e-15


def test_turning_beats_one_position_and_sigma_is_calibrated(quick):
    _, result = quick
    p = result.results["profiles"][GOAL]
    static = p["static"]["at_goal"]["rms_arcmin"]
    req = site.requirement(site.latitude()) / units.ARCMIN
    assert static > req                                # one position is not there at 150 s
    for key, e in p["schedules"].items():
        g = e["at_goal"]
        assert g["rms_arcmin"] < static, key
        assert 0.45 < g["efficiency"] < 2.2, key      # sigma^2 / MSE, 32 runs
        assert 0.44 < g["coverage_1sigma"] < 0.92, key
        # the estimator's sigma lies between the white limit and the static GLS bound
        assert e["white_arcmin"][-1] < e["sigma_arcmin"][-1]
        assert g["sigma_arcmin"] < p["static"]["at_goal"]["sigma_arcmin"], key
        assert g["sigma_arcmin"] < 1.05 * req, key
    cont = p["schedules"]["cont_6"]
    assert np.all(np.diff(cont["sigma_arcmin"]) <= 1e-9)  # continuous rotation: sigma only shrinks


def test_the_fmu_chain_gives_the_model_twin(quick):
    _, result = quick
    fmu = result.results["fmu_chain"]
    assert [f["schedule"] for f in fmu][0] == rot.DEMO_SCHEDULE and fmu[0]["seed"] == rot.DEMO_SEED
    assert len(fmu) >= 2
    for f in fmu:
        assert abs(f["fmu_minus_model_arcsec"]) < 1e-3, f["schedule"]
        assert f["fmu_sigma_arcmin"] == pytest.approx(f["model_sigma_arcmin"], rel=1e-9)
        assert f["fmu_alignment_time_s"] == f["model_alignment_time_s"]
        assert 0.0 < f["fmu_alignment_time_s"] <= rot.FMU_STOP_S
        assert 0.0 <= f["table_angle_end_deg"] < 360.0
        assert abs(f["fmu_error_end_arcmin"]) < 4.0 * f["fmu_sigma_end_arcmin"]


def test_report_names_the_goal_the_paper_and_the_static_result(quick):
    out, _ = quick
    text = (out / "report.md").read_text()
    assert "0.3° sec φ = 19.28′" in text
    assert "3-minute start-up" in text and "18.2′" in text
    assert "static (best)" in text and "σ²/MSE" in text


def test_results_do_not_depend_on_the_worker_count(quick):
    assert rerun_alone(MAPS) == []

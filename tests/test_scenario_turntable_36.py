"""The turntable_36 scenario (quick): files, sanity of the numbers, FMU agreement, determinism.

Seeded statistical checks: the quick run has 6 seeds x 36 independent power-ons = 216 heading
errors per method, so their RMS carries a relative 1-sigma sampling error of about
1/sqrt(2 * 216) = 0.048; tolerances are 3 of those plus the known inefficiency of plain
averaging (< 10 %).
"""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from fogcompass.model import estimators
from fogcompass.scenarios.runner import run_scenario
from needs import marks_users
from scenario_maps import recorded_maps, rerun_alone
from fogcompass.scenarios.turntable_36 import EXT_METHODS, relative_errors


#: the Context.map calls of the module's run: (label, func, tasks, results)
MAPS = []


@pytest.fixture(scope="module")
@marks_users("slow", "fmu")
def quick(scenario_out):
    out = scenario_out("turntable_36")
    with recorded_maps() as maps:
        result = run_scenario("turntable_36", out, quick=True, workers=2)
    MAPS[:] = maps
    return out, result


def test_every_declared_file_exists_and_is_not_empty(quick):
    out, result = quick
    names = ["results.json", "report.md"] + [f"{t}.csv" for t in result.tables] + [Path(f).name for f in result.figures]
    assert len(result.figures) == 3 and len(result.tables) == 4
    for name in names:
        path = out / name
        assert path.is_file(), name
        assert path.stat().st_size > 0, name
    for f in result.figures:
        assert Path(f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for t in result.tables:
        header = (out / f"{t}.csv").read_text().splitlines()[0].split(",")
        assert all(c.endswith(("_arcmin", "_deg", "_index", "_seed")) for c in header), (t, header)


def test_relative_error_definition():
    h = np.radians([[5.0, 15.5, 24.0, 360.0 + 4.0]])
    e = np.degrees(relative_errors(h))
    assert e[0] == pytest.approx([0.0, 0.5, -1.0, -31.0])


def test_raw_rms_error_is_close_to_the_gls_bound(quick):
    _, result = quick
    r = result.results
    n = r["setup"]["seeds"] * 36
    tol = 0.10 + 3.0 / math.sqrt(2.0 * n)
    bound = r["bound"]["gls_heading_sigma_rms_arcmin"]["atan2"]
    for m in ("raw", "best"):
        rms = r["max_error"]["independent"]["atan2"][m]["abs_error_rms_arcmin"]
        assert abs(rms / bound - 1.0) < tol, (m, rms, bound)
    # the max over 35 relative errors of a GLS-efficient estimator sits near 2.5-3 relative sigmas
    b = r["bound"]["atan2"]
    rel_sigma = math.sqrt(2.0) * bound
    assert 2.0 * rel_sigma < b["max_mean_arcmin"] < 3.5 * rel_sigma
    raw_mean = r["max_error"]["independent"]["atan2"]["raw"]["max_error"]["mean_arcmin"]
    assert abs(raw_mean / b["max_mean_arcmin"] - 1.0) < 0.4


def test_acos_loses_accuracy_near_0_and_180(quick):
    _, result = quick
    r = result.results
    for m in ("raw", "best"):
        a = r["max_error"]["independent"]["atan2"][m]
        c = r["max_error"]["independent"]["acos"][m]
        assert c["abs_error_rms_arcmin"] > 2.0 * a["abs_error_rms_arcmin"]
        assert c["max_error"]["median_arcmin"] > 3.0 * a["max_error"]["median_arcmin"]
    rms = np.asarray(r["bound"]["acos"]["rms_by_position_arcmin"])
    side = np.delete(rms, [0, 17, 18, 19, 35])
    assert rms[0] > 3.0 * np.median(side) and rms[18] > 3.0 * np.median(side)


def test_fmu_chain_agrees_with_the_model_level_on_the_same_noise(quick):
    _, result = quick
    fm = result.results["fmu"]
    assert fm["positions"] == [0, 12, 24]
    for m in estimators.names():
        assert fm["vs_replica_max_abs_heading_diff_arcmin"][m] < 1e-9, m
        assert fm["vs_replica_max_abs_sigma_diff_arcmin"][m] < 1e-9, m
    d100 = fm["vs_model_100hz_max_abs_heading_diff_arcmin"]
    assert d100["raw"]["atan2"] < 1e-6 and d100["raw"]["acos"] < 1e-6
    assert d100["best"]["atan2"] < 5.0
    assert result.results["alignment_curve_check"]["max_abs_difference_deg"] < 1e-8


def test_report_puts_the_papers_numbers_beside_ours(quick):
    out, result = quick
    report = (out / "report.md").read_text()
    for text in ("56.3", "38.6", "18.2", "19.29", "GLS bound", "independent power-ons", "one continuous run",
                 "eq. 9", "step MEAN of 100 samples", "sample clock"):
        assert text in report, text
    assert not re.search(r"\bnan\b", report, flags=re.IGNORECASE)
    lines = report.splitlines()
    for m in EXT_METHODS:
        assert sum(1 for ln in lines if ln.startswith(f"| `{m}` |")) >= 3, m
    stats = result.results["max_error"]
    for reading in ("independent", "continuous"):
        for f in ("atan2", "acos"):
            for m in EXT_METHODS:
                e = stats[reading][f][m]["max_error"]
                assert 0 < e["median_arcmin"] <= e["p95_arcmin"] <= e["max_arcmin"]


def test_results_do_not_depend_on_the_worker_count(quick):
    """The run above used 2 worker processes; the first and last task of each of its maps, run again alone in
    this process (the workers=1 path) in reverse order, give identical results: the tasks are pure, and
    Context.map keeps task order for any worker count (test_scenario_runner), so workers=1 writes the same
    results.json.
    """
    assert {label for label, *_ in MAPS} == {"turntable seeds", "alignment_curve check", "FMU positions", "FMU replica"}
    assert rerun_alone(MAPS) == []

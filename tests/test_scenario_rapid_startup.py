"""The rapid_startup scenario (quick): files, sanity of the numbers, determinism, the demo's reuse of it.

Seeded statistical checks: the quick run has 4 true headings x 3 seeds = 12 Monte Carlo runs, so
the RMS of an estimator carries a relative 1-sigma sampling error of about 1/sqrt(2 * 12) = 0.20;
tolerances are 3 of those plus the known inefficiency of plain averaging (< 10 %).
"""

import io
import json
import math
import re
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from fogcompass.model import estimators
from fogcompass.scenarios.runner import run_scenario
from needs import marks_users
from scenario_maps import recorded_maps, rerun_alone


#: the Context.map calls of the module's run: (label, func, tasks, results)
MAPS = []


@pytest.fixture(scope="module")
@marks_users("slow", "fmu")
def quick(scenario_out):
    out = scenario_out("rapid_startup")
    with recorded_maps() as maps:
        result = run_scenario("rapid_startup", out, quick=True, workers=2)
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
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert meta["figures"] == [Path(f).name for f in result.figures]
    header = (out / "fig6_bias_of_mean.csv").read_text().splitlines()[0].split(",")
    assert all(c.endswith(("_min", "_deg_h")) for c in header)
    header = (out / "heading_vs_time.csv").read_text().splitlines()[0].split(",")
    assert all(c.endswith(("_s", "_arcmin", "_efficiency", "_coverage")) for c in header)


def test_errors_shrink_with_time_for_raw_and_best(quick):
    _, result = quick
    mc = result.results["heading_vs_time"]
    for m in ("raw", "best"):
        rms = np.asarray(mc[m]["rms_arcmin"])
        assert rms[-1] < rms[0], m
        assert np.mean(rms[5:]) < np.mean(rms[:5]), m
    f6 = result.results["fig6"]
    for key in ("dev_rms_deg_h", "truth_rms_deg_h"):
        v = np.asarray(f6["raw"][key])
        assert v[-1] < v[0], key


def test_raw_mean_rms_error_is_close_to_its_bound(quick):
    _, result = quick
    mc = result.results["heading_vs_time"]
    n = mc["runs"]
    tol = 0.10 + 3.0 / math.sqrt(2.0 * n)
    ratio = np.asarray(mc["raw"]["rms_arcmin"]) / np.asarray(mc["bound_rms_arcmin"])
    assert np.all(np.abs(ratio - 1.0) < tol), (ratio, tol)
    # the Fig. 6 simulation against the noise model's prediction of the same statistic
    f6 = result.results["fig6"]
    pred = np.asarray(f6["expected_raw_dev_rms_deg_h"])
    pooled = np.asarray(f6["raw"]["dev_rms_pooled_deg_h"])
    assert np.all(np.abs(pooled / pred - 1.0) < 0.6)


def test_filter_behaviour_shows_in_the_self_vs_truth_statistic(quick):
    _, result = quick
    f6 = result.results["fig6"]
    # self-referenced: the SWAKF looks far better than raw; against the truth it is not
    assert f6["swakf"]["dev_rms_deg_h"][0] < 0.1 * f6["raw"]["dev_rms_deg_h"][0]
    assert f6["swakf"]["truth_rms_deg_h"][-1] > 0.5 * f6["raw"]["truth_rms_deg_h"][-1]


def test_report_puts_the_papers_numbers_beside_ours(quick):
    out, result = quick
    report = (out / "report.md").read_text()
    for text in ("0.0795", "19.29", "SWAKF 3 min; manufacturer 10 min", "GLS bound", "0.8523 deg/h/√Hz",
                 "one sample per communication step", "(b) Heading error", "(c) FMU chain"):
        assert text in report, text
    assert not re.search(r"\bnan\b", report, flags=re.IGNORECASE)
    lines = report.splitlines()
    for t in range(1, 11):  # every duration has a row in the Fig. 6 and heading tables
        assert sum(1 for ln in lines if ln.startswith(f"| {t} |")) >= 4, t
    mc = result.results["heading_vs_time"]
    assert len(mc["raw"]["rms_arcmin"]) == 10 and all(math.isfinite(v) for v in mc["raw"]["rms_arcmin"])
    chains = result.results["fmu_chain"]["cases"]
    assert len(chains) == 1 and set(chains[0]["methods"]) == set(estimators.names())


def test_results_do_not_depend_on_the_worker_count(quick):
    """The run above used 2 worker processes; the first and last task of each of its maps, run again alone in
    this process (the workers=1 path) in reverse order, give identical results: the tasks are pure, and
    Context.map keeps task order for any worker count (test_scenario_runner), so workers=1 writes the same
    results.json.
    Its Monte Carlo part runs through run_monte_carlo, whose worker independence test_evaluation checks.
    """
    assert {label for label, *_ in MAPS} == {"fig6 records", "FMU chain runs"}
    assert rerun_alone(MAPS) == []


def test_demo_is_the_quick_scenarios_fmu_case(quick, tmp_path, monkeypatch):
    """The demo's FMU chain runs are the quick run's first FMU case: the same chain tasks (FMU folder, seed,
    heading, duration, rate, method -- asserted), so their simulations are taken from that run instead of
    being repeated (the README's first command runs the demo for real); the demo's own code prints and plots."""
    from fogcompass.demo import run_demo
    from fogcompass.scenarios import rapid_startup
    from fogcompass.scenarios.runner import FMU_CACHE

    out, result = quick
    ((_, chain_func, chain_tasks, chain_results),) = [m for m in MAPS if m[0] == "FMU chain runs"]
    real, replayed = rapid_startup.run_fmu_chains, []

    def from_the_quick_run(*args, **kwargs):
        def mapper(func, tasks):
            tasks = list(tasks)
            assert func is chain_func and tasks == chain_tasks[:len(tasks)]
            replayed.append(len(tasks))
            return chain_results[:len(tasks)]
        return real(*args, **dict(kwargs, mapper=mapper))

    monkeypatch.setattr(rapid_startup, "run_fmu_chains", from_the_quick_run)
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert run_demo(tmp_path / "demo", seed=2025, fmu_dir=out.parent / FMU_CACHE / "fmu") == 0
    text = buf.getvalue()
    assert "true heading 30 deg; requirement 0.3 deg * sec(lat) = 0.3214 deg" in text
    assert (tmp_path / "demo" / "rapid_startup.png").stat().st_size > 0
    # the rotating start-up (the rotation_startup scenario's first FMU case, run here through the native chain)
    assert "rotating start-up, continuous 6 deg/s" in text and "true vehicle heading 30 deg" in text
    line = next(ln for ln in text.splitlines() if "time to 'aligned' (sigma <= requirement)" in ln)
    rot_t = float(re.search(r"rotating table indexed ([0-9.]+) s", line).group(1))
    assert 60.0 < rot_t < 180.0
    assert (tmp_path / "demo" / "rotation_startup.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    row10 = next(ln for ln in text.splitlines() if ln.strip().startswith("10 "))
    case = result.results["fmu_chain"]["cases"][0]
    assert case["fogimu_seed"] == 2025 and case["true_heading_deg"] == 30.0
    assert f"{case['methods']['raw']['heading_10min_deg']:8.3f}" in row10
    assert f"{case['methods']['swakf']['heading_10min_deg']:8.3f}" in row10
    assert replayed == [len(estimators.names())]

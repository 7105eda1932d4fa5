"""Scenario imo_dynamic (quick): files, the figures, no aligned point of a static method on the moving base, honest
points everywhere, the moving-base targets table, and the scenario's records are the truth of the Platform FMU's
motion."""

import json
import math

import numpy as np
import pytest

from fogcompass.scenarios.imo_dynamic import EVAL_S, METHODS, MOTIONS_QUICK, MOVING, STEPS_QUICK_S, platform, record
from fogcompass.scenarios.runner import run_scenario
from needs import marks_users


@pytest.fixture(scope="module")
@marks_users("slow")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("imo_dynamic")
    return out, run_scenario("imo_dynamic", out, quick=True, workers=2)


def test_every_declared_file_is_written(run):
    out, _ = run
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert set(meta["tables"]) == {"aligned_flag.csv", "moving_base_targets.csv"}
    assert set(meta["figures"]) == {"imo_dynamic_error_vs_time.png", "imo_dynamic_rms_vs_time.png"}
    for name in ["results.json", "report.md"] + meta["tables"] + meta["figures"]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    header = (out / "aligned_flag.csv").read_text().splitlines()[0]
    assert "within_3_sigma_pct" in header and "motion_code" in header


def test_no_static_method_claims_alignment_on_the_moving_base_and_the_aligned_points_are_honest(run):
    _, res = run
    rows = res.results["flag"]
    assert len(rows) == len(MOTIONS_QUICK) * len(METHODS) * len(STEPS_QUICK_S)
    for r in rows:
        assert r["beyond_5_sigma"] == 0 and r["runs_beyond_3_req"] <= 1, r  # 4 runs: a 3-sigma run is rare
        if r["aligned_points"]:
            assert r["within_3_sigma_pct"] >= 97.0, r
        if r["motion"] != "static" and r["method"] not in MOVING:
            assert r["aligned_points"] == 0 and r["runs_aligned"] == 0, r
        elif r["motion"] == "static" and r["method"] not in MOVING:
            assert r["runs_aligned"] == r["runs"] and r["aligned_points"] > 0, r  # 400 s: every method aligns
        if r["method"] == "swaying+table":
            assert r["runs_aligned"] == r["runs"], r  # the rotating start-up aligns on the swaying base too
    report = (run[0] / "report.md").read_text()
    assert "**Static methods on the moving base:** 0 aligned points" in report


def test_the_moving_base_targets_table(run):
    _, res = run
    rows = res.results["targets"]
    assert {(r["motion"], r["method"]) for r in rows} >= {(m, "swaying") for m in MOTIONS_QUICK}
    for r in rows:
        for t in EVAL_S:
            if f"rms_{t:g}" in r:
                assert 0 < r[f"bound_{t:g}"] < 100 and 0 < r[f"eff_{t:g}"], r  # arcmin; a 4-run efficiency varies
        if r["method"] == "auto" and r["motion"] == "static":
            best = next(b for b in rows if b["method"] == "best" and b["step_s"] == r["step_s"])
            assert r["rms_300"] == best["rms_300"]  # auto is best on the static base


def test_the_test_motion_gives_the_standards_horizontal_acceleration_at_the_imu():
    """IMO A.424 / ISO 8728: up to 0.22 m/s^2 of horizontal acceleration at the compass (6 s, 5 deg, 2.3 m)."""
    from fogcompass.model.platform import platform_motion

    m = platform_motion(platform("imo_6s_5deg", 30.0, False), np.arange(0.0, 60.0, 0.01))
    horizontal = np.hypot(m.accel[:, 0], m.accel[:, 1])
    assert 0.22 <= horizontal.max() < 0.30  # the lever arm's 0.22 plus surge and the pitch term
    gyro, accel, table_end, heading_end = record("static", 30.0, True, 2.0, seed=3)
    assert gyro.shape == (200, 3) and np.isclose(table_end[-1], math.radians(6.0) * 2.0)
    assert np.allclose(heading_end, math.radians(30.0))

"""Scenario imo_dynamic (quick): files, the figure, no aligned point on the moving base, honest points on the static
base, and the scenario's records are the truth of the Platform FMU's motion."""

import json
import math

import numpy as np
import pytest

from fogcompass.scenarios.imo_dynamic import METHODS, MOTIONS_QUICK, STEPS_QUICK_S, platform, record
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
    assert set(meta["tables"]) == {"aligned_flag.csv"} and set(meta["figures"]) == {"imo_dynamic_error_vs_time.png"}
    for name in ["results.json", "report.md"] + meta["tables"] + meta["figures"]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    header = (out / "aligned_flag.csv").read_text().splitlines()[0]
    assert "within_3_sigma_pct" in header and "motion_code" in header


def test_no_method_claims_alignment_on_the_moving_base_and_the_static_points_are_honest(run):
    _, res = run
    rows = res.results["flag"]
    assert len(rows) == len(MOTIONS_QUICK) * len(METHODS) * len(STEPS_QUICK_S)
    for r in rows:
        assert r["beyond_5_sigma"] == 0 and r["runs_beyond_3_req"] <= 1, r  # 4 runs: a 3-sigma run is rare
        if r["motion"] != "static":
            assert r["aligned_points"] == 0 and r["runs_aligned"] == 0, r
        else:
            assert r["runs_aligned"] == r["runs"] and r["aligned_points"] > 0, r  # 400 s: every method aligns
            assert r["within_3_sigma_pct"] >= 99.0, r
    report = (run[0] / "report.md").read_text()
    assert "**Moving base:** 0 aligned points" in report


def test_the_test_motion_gives_the_standards_horizontal_acceleration_at_the_imu():
    """IMO A.424 / ISO 8728: up to 0.22 m/s^2 of horizontal acceleration at the compass (6 s, 5 deg, 2.3 m)."""
    from fogcompass.model.platform import platform_motion

    m = platform_motion(platform("imo_6s_5deg", 30.0, False), np.arange(0.0, 60.0, 0.01))
    horizontal = np.hypot(m.accel[:, 0], m.accel[:, 1])
    assert 0.22 <= horizontal.max() < 0.30  # the lever arm's 0.22 plus surge and the pitch term
    gyro, accel, table_end, heading_end = record("static", 30.0, True, 2.0, seed=3)
    assert gyro.shape == (200, 3) and np.isclose(table_end[-1], math.radians(6.0) * 2.0)
    assert np.allclose(heading_end, math.radians(30.0))

"""hardware_replay --quick: recorded serial frames through the FMU chain equal the simulated source."""

import json

import pytest

from fogcompass.scenarios.runner import run_scenario


@pytest.mark.slow
@pytest.mark.fmu
def test_quick_run_replay_equals_simulated(scenario_out):
    tmp_path = scenario_out("hardware_replay", python=True)
    res = run_scenario("hardware_replay", tmp_path, quick=True, workers=2)
    for name in ("results.json", "report.md", "replay_vs_simulated.csv", "replay_vs_simulated.png"):
        assert (tmp_path / name).stat().st_size > 0
    out = json.loads((tmp_path / "results.json").read_text())["results"]
    assert out["positions"] == 6
    assert out["max_abs_difference_deg"] < 1e-4  # float32 frame fields: measured ~1e-7 deg
    assert out["frames_dropped"] == 0 and out["sensor_ok_everywhere"] and out["every_frame_used"]
    assert abs(out["max_relative_error_replay_arcmin"] - out["max_relative_error_simulated_arcmin"]) < 0.01
    assert "Fig. 7" in (tmp_path / "report.md").read_text()
    assert len(res.tables["replay_vs_simulated"]["position"]) == 6

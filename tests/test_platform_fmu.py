"""The Platform FMU (both builds) in initialisation mode: its outputs are the motion at the start time, computed
from the parameters set so far, so a master that reads initial outputs (libcosim, any Jacobi master) feeds the
FogImu the right body rates from the first step."""

import math

import numpy as np
import pytest

from fogcompass.model.platform import PlatformConfig, PlatformMode, platform_motion
from fogcompass.model.table import TableKind, TableSchedule
from fmu_slave import Slave

BUILDS = ("native", "shim")
_OUT = ("roll_deg", "pitch_deg", "heading_deg", "rate_x_deg_s", "rate_y_deg_s", "rate_z_deg_s", "table_angle_deg")


def _in_init(fmu_dir, tmp, **values):
    s = Slave(fmu_dir, "Platform", tmp)
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.set(**values)
    return s


def _model_at_start(config):
    m = platform_motion(config, np.array([0.0]))
    return np.degrees([m.roll[0], m.pitch[0], m.heading[0], *m.body_rate[0], m.table_angle[0] % (2 * math.pi)])


@pytest.mark.parametrize("build", BUILDS)
def test_sway_rates_are_right_in_initialisation_mode(fmu_builds, tmp_path, build):
    s = _in_init(fmu_builds(build), tmp_path, mode="sway", heading0_deg=30.0, sway_roll_amplitude_deg=3.0,
                 sway_roll_period_s=10.0, sway_yaw_amplitude_deg=1.0)
    got = np.array(s.real(*_OUT))
    want = _model_at_start(PlatformConfig(mode=PlatformMode.SWAY, heading=math.radians(30.0),
                                          sway_amplitude=(math.radians(3.0), math.radians(1.0), math.radians(1.0)),
                                          sway_period_s=(10.0, 6.0, 15.0)))
    assert abs(got[3]) > 1.0  # the roll rate at t0 is 3 deg * 2 pi / 10 s, not 0
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    s.fmu.exitInitializationMode()
    np.testing.assert_allclose(s.real(*_OUT), want, rtol=1e-12, atol=1e-12)  # the same after initialisation
    s.free()


@pytest.mark.parametrize("build", BUILDS)
def test_a_continuous_table_rate_is_right_in_initialisation_mode_and_follows_later_settings(fmu_builds, tmp_path,
                                                                                           build):
    s = _in_init(fmu_builds(build), tmp_path, table_mode="continuous", table_rate_deg_s=6.0)
    assert s.real("rate_z_deg_s")[0] == pytest.approx(6.0, abs=1e-12)
    s.set(table_rate_deg_s=-4.0)  # a later setting in initialisation mode is seen at the next get
    assert s.real("rate_z_deg_s")[0] == pytest.approx(-4.0, abs=1e-12)
    want = _model_at_start(PlatformConfig(table=TableSchedule(TableKind.CONTINUOUS, rate=math.radians(-4.0))))
    np.testing.assert_allclose(s.real(*_OUT), want, rtol=1e-12, atol=1e-12)
    s.free()


@pytest.mark.parametrize("build", BUILDS)
def test_an_invalid_setting_in_initialisation_mode_leaves_the_outputs_and_fails_at_exit(fmu_builds, tmp_path, build):
    s = _in_init(fmu_builds(build), tmp_path, mode="sway", table_mode="continuous", table_rate_deg_s=0.0)
    assert s.real(*_OUT) == [0.0] * len(_OUT)  # not a rotation: nothing computed, no crash, no log yet
    assert not [m for status, m in s.messages if status >= 3]
    with pytest.raises(Exception, match="status 3"):
        s.fmu.exitInitializationMode()
    assert any("table_rate_deg_s = 0 is not a rotation" in m for _, m in s.messages)
    s.free()

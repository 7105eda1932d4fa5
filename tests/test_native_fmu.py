"""The native C FMUs: one contract with the Python build, the model's numbers, any step, every host.

The Python (pythonfmu + shim) build is the executable reference: for identical parameters and
inputs every output of the native FMUs equals it (and fogcompass.model) to 1e-9 relative (1e-9 deg
for angles) at every communication point.
"""

import math
import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fogcompass.fmu.build import FMU_NAMES
from fogcompass.fmu.contract import CONTRACTS
from fogcompass.fmu.cosim import chain_spec, run_system
from fogcompass.model import estimators, site, units
from fogcompass.model.angles import wrap_deg
from fogcompass.model.allan import overlapping_adev, read_noise_terms
from fogcompass.model.alignment_stream import GyrocompassStream
from fogcompass.model.earth import ideal_imu, ideal_imu_sequential
from fogcompass.model.gyrocompass import GyrocompassConfig
from fogcompass.model.kalman import FilterConfig, KalmanStream
from fogcompass.model.noise import ImuModel, get_profile, profile_names
from fogcompass.model.platform import PlatformConfig, platform_motion
from fmu_slave import Slave
from fogcompass.fmu.gyrocompass_fmu import sigma_output_deg
from needs import assert_compliant, compliance_checker, require_tool

HERE = Path(__file__).parent
LAT = site.LATITUDE_DEG
METHODS = estimators.names(fmu=True)
FORMULAS = ("atan2", "acos")
ANGLE_OUTPUTS = {"heading_deg", "pitch_deg", "roll_deg", "heading_sigma_deg"}


# --- one contract ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", FMU_NAMES)
def test_native_fmu_validates_and_declares_the_same_variables_as_the_python_build(nat, py, name):
    assert validate_fmu(str(nat / f"{name}.fmu")) == []
    a = read_model_description(str(nat / f"{name}.fmu"))
    b = read_model_description(str(py / f"{name}.fmu"))
    assert not a.coSimulation.needsExecutionTool and b.coSimulation.needsExecutionTool
    assert a.coSimulation.canHandleVariableCommunicationStepSize and b.coSimulation.canHandleVariableCommunicationStepSize
    assert a.coSimulation.canGetAndSetFMUstate and a.coSimulation.canSerializeFMUstate
    assert len(a.modelVariables) == len(b.modelVariables) == len(CONTRACTS[name])

    def num(x):
        return None if x is None else float(x)

    for va, vb in zip(a.modelVariables, b.modelVariables):
        assert (va.name, va.valueReference, va.causality, va.variability, va.type, va.unit, va.description,
                va.initial) == (vb.name, vb.valueReference, vb.causality, vb.variability, vb.type, vb.unit,
                                vb.description, vb.initial)
        assert (num(va.min), num(va.max)) == (num(vb.min), num(vb.max))
        if va.type in ("Real", "Integer"):
            assert num(va.start) == num(vb.start), va.name
        else:
            assert str(va.start).lower() == str(vb.start).lower(), va.name
    assert [u.name for u in a.unitDefinitions] == [u.name for u in b.unitDefinitions]
    assert [(o.variable.name, o.dependencies) for o in a.outputs] == [(o.variable.name, o.dependencies)
                                                                       for o in b.outputs]


@pytest.mark.parametrize("name", FMU_NAMES)
def test_native_binary_needs_only_libc_and_libm_and_exports_only_fmi(nat, tmp_path, name):
    with zipfile.ZipFile(nat / f"{name}.fmu") as z:
        z.extract(f"binaries/linux64/{name}.so", tmp_path)
        assert not [n for n in z.namelist() if n.endswith(".py")]  # no Python inside
    so = tmp_path / "binaries" / "linux64" / f"{name}.so"
    readelf = shutil.which("readelf")
    assert readelf, "readelf (binutils) comes with the C compiler the build needs"
    dyn = subprocess.run([readelf, "-d", str(so)], capture_output=True, text=True, check=True).stdout
    needed = {line.split("[")[1].split("]")[0] for line in dyn.splitlines() if "(NEEDED)" in line}
    assert needed <= {"libc.so.6", "libm.so.6"}, needed
    syms = subprocess.run([readelf, "--dyn-syms", "-W", str(so)], capture_output=True, text=True, check=True).stdout
    exported = {ln.split()[-1] for ln in syms.splitlines()
                if " GLOBAL " in ln and " UND " not in ln and "DEFAULT" in ln}
    assert exported and all(s.startswith("fmi2") for s in exported), sorted(exported)
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2SerializeFMUstate"} <= exported


# --- the same numbers: native = Python build = model ------------------------------------------------------
#: the sway of the matrix: the IMO dynamic test's 5 deg / 6 s roll with the IMU 2.3 m above the roll axis (0.22 m/s^2
#: of horizontal acceleration), heave and surge (the Platform's parameters)
SWAY_MOTION = {"sway_roll_amplitude_deg": 5.0, "sway_roll_period_s": 6.0, "lever_arm_z_m": -2.3,
               "lever_arm_x_m": 0.4, "heave_amplitude_m": 0.5, "heave_period_s": 8.0, "surge_amplitude_m": 0.3,
               "surge_period_s": 12.0}


def _matrix_spec(fmu_dir, mode, step, profile, stop=20.0):
    """Platform -> FogImu -> 2 Swakf and 8 Gyrocompass instances (every method x formula)."""
    platform = {"mode": mode}
    if mode == "turntable":
        platform.update(dwell_s=6.0, step_deg=40.0, slew_rate_deg_s=20.0, positions=4)
    if mode == "sway":
        platform.update(SWAY_MOTION)
    spec = chain_spec(fmu_dir, heading_deg=57.0, pitch_deg=1.0, roll_deg=-0.5, noise_profile=profile, seed=21,
                      step=step, stop=stop, platform=platform, imu={"height_m": 120.0},
                      compass={"settling_s": 5.0, "swakf_window_s": 1.0, "update_interval_s": 0.5})
    base = [p for p in spec.parameters if p[0] == "compass"]
    spec.fmus.pop("compass")
    spec.parameters = [p for p in spec.parameters if p[0] != "compass"]
    spec.connections = [c for c in spec.connections if c[2] != "compass"]
    imu_to_compass = [c for c in chain_spec(fmu_dir).connections if c[2] == "compass"]
    records = [("platform", v.name) for v in CONTRACTS["Platform"] if v.causality == "output"]
    records += [("imu", v.name) for v in CONTRACTS["FogImu"] if v.causality == "output"]
    for m in METHODS:
        for f in FORMULAS:
            alias = f"c_{m}_{f}"
            spec.fmus[alias] = fmu_dir / "Gyrocompass.fmu"
            spec.parameters += [(alias, k, v) for _, k, v in base if k not in ("method", "formula")]
            spec.parameters += [(alias, "method", m), (alias, "formula", f)]
            spec.connections += [(s, sv, alias, dv) for s, sv, _, dv in imu_to_compass]
            records += [(alias, v.name) for v in CONTRACTS["Gyrocompass"] if v.causality == "output"]
    for m in ("okf", "swakf"):
        alias = f"f_{m}"
        spec.fmus[alias] = fmu_dir / "Swakf.fmu"
        spec.parameters += [(alias, "method", m), (alias, "start_s", 5.0), (alias, "window_s", 1.0),
                            (alias, "sample_rate_hz", 100.0)]
        spec.connections += [("imu", f"gyro_{a}_deg_h", alias, f"gyro_{a}_deg_h") for a in "xyz"]
        spec.connections.append(("imu", "samples_in_step", alias, "samples_in_step"))
        records += [(alias, v.name) for v in CONTRACTS["Swakf"] if v.causality == "output"]
    spec.records = records
    spec.validate()
    return spec


def _assert_same(a, b, label):
    for name in a.values:
        x, y = np.asarray(a[name], dtype=float), np.asarray(b[name], dtype=float)
        var = name.split(".", 1)[1]
        if var in ANGLE_OUTPUTS:
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9, err_msg=f"{label}: {name}")
        else:
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-300, err_msg=f"{label}: {name}")


@pytest.mark.parametrize("profile", ["imu500", "kvh1750"])
@pytest.mark.parametrize("mode", ["static", "turntable", "sway"])
@pytest.mark.parametrize("step", [1.0, 0.1, 0.01])
def test_every_output_of_the_native_chain_equals_the_python_build(nat, py, profile, mode, step):
    """All four methods, both formulas, both filters, 20 s (4 x the 5 s settling): native = Python to 1e-9."""
    a = run_system(_matrix_spec(nat, mode, step, profile))
    b = run_system(_matrix_spec(py, mode, step, profile))
    _assert_same(a, b, f"{profile} {mode} step {step}")
    assert np.all(a["c_best_atan2.samples"][1:] > 0)
    assert a["c_okf_atan2.samples"][-1] == 2000  # 20 s at 100 Hz: every sample, whatever the step


@pytest.mark.parametrize("mode,step", [("static", 0.01), ("sway", 0.1), ("turntable", 1.0)])
def test_native_outputs_equal_the_model_at_every_communication_point(nat, mode, step):
    """The model replica: platform_motion, ImuModel with the FogImu's interpolation, GyrocompassStream and
    KalmanStream fed the FogImu's step means and counts -- at every communication point."""
    spec = _matrix_spec(nat, mode, step, "imu500")
    res = run_system(spec)
    t = res.time
    # Platform
    extra = {}
    if mode == "turntable":
        extra = {"dwell_s": 6.0, "step": math.radians(40.0), "slew_rate": math.radians(20.0), "positions": 4}
    if mode == "sway":
        extra = {"sway_amplitude": (math.radians(5.0), math.radians(1.0), math.radians(0.5)),
                 "sway_period_s": (6.0, 6.0, 15.0), "lever_arm_m": (0.4, 0.0, -2.3), "heave_amplitude_m": 0.5,
                 "heave_period_s": 8.0, "surge_amplitude_m": 0.3, "surge_period_s": 12.0}
    pcfg = PlatformConfig(mode=mode, heading=math.radians(57.0), pitch=math.radians(1.0), roll=math.radians(-0.5),
                          **extra)
    m = platform_motion(pcfg, t)
    np.testing.assert_allclose(res["platform.heading_deg"], np.degrees(m.heading), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res["platform.rate_z_deg_s"], np.degrees(m.body_rate[:, 2]), rtol=1e-12, atol=1e-15)
    for j, a in enumerate("ned"):
        np.testing.assert_allclose(res[f"platform.accel_{a}_m_s2"], m.accel[:, j], rtol=1e-12, atol=1e-13)
    if mode == "sway":  # the IMO test's horizontal acceleration at the IMU
        assert 0.2 < np.hypot(m.accel[:, 0], m.accel[:, 1]).max() < 0.4
    # FogImu: the samples of each step from the model, interpolated as the FMU does
    model = ImuModel(get_profile("imu500"), 100.0, 21)
    att_in = np.column_stack([res[f"platform.{n}"] for n in ("roll_deg", "pitch_deg", "heading_deg", "rate_x_deg_s",
                                                             "rate_y_deg_s", "rate_z_deg_s", "accel_n_m_s2",
                                                             "accel_e_m_s2", "accel_d_m_s2")])
    generated = 0
    gyro_means, accel_means, counts = [], [], []
    for k in range(1, len(t)):
        total = int(math.floor(t[k] * 100.0 + 1e-7))
        n = total - generated
        prev, now = att_in[k - 1], att_in[k]
        idx = np.arange(generated, total)
        frac = np.clip(((idx + 0.5) / 100.0 - t[k - 1]) / (t[k] - t[k - 1]), 0.0, 1.0)
        att = prev[None, :] + frac[:, None] * (now - prev)[None, :]
        att[:, 2] = prev[2] + frac * wrap_deg(now[2] - prev[2])
        truth = ideal_imu_sequential(math.radians(LAT), att, 120.0)
        rec = model.generate(truth.gyro, truth.accel)
        generated = total
        gyro_means.append(rec.gyro.sum(axis=0) / n)
        accel_means.append(rec.accel.sum(axis=0) / n)
        counts.append(n)
    gyro_means, accel_means = np.array(gyro_means), np.array(accel_means)
    fmu_gyro = np.column_stack([res[f"imu.gyro_{a}_deg_h"][1:] for a in "xyz"])
    np.testing.assert_allclose(fmu_gyro, gyro_means / units.DEG_PER_H, rtol=1e-12, atol=1e-9)
    assert list(res["imu.samples_in_step"][1:]) == counts
    fmu_accel = np.column_stack([res[f"imu.accel_{a}_m_s2"][1:] for a in "xyz"])
    # Gyrocompass: the stream on the FMU's own step means and counts, with the FMU's update schedule
    for mth in METHODS:
        for f in FORMULAS:
            alias = f"c_{mth}_{f}"
            cfg = GyrocompassConfig(latitude=math.radians(LAT), method=mth, formula=f,
                                    noise=get_profile("imu500").gyro[0], settling_s=5.0, swakf_window_s=1.0,
                                    on_motion="ignore")
            stream = GyrocompassStream(cfg, 100.0)
            last = None
            heading = np.zeros(len(t))
            sigma = np.full(len(t), 180.0)  # no estimate yet: sigma 180 deg
            for k in range(1, len(t)):
                stream.push_block(fmu_gyro[k - 1] * units.DEG_PER_H, fmu_accel[k - 1], counts[k - 1])
                heading[k], sigma[k] = heading[k - 1], sigma[k - 1]
                if last is None or t[k] - last >= 0.5 - 1e-9 * max(1.0, t[k]):
                    r = stream.result()
                    if r is not None:
                        last = t[k]
                        heading[k], sigma[k] = math.degrees(r.heading), sigma_output_deg(r.heading_sigma)
            np.testing.assert_allclose(res[f"{alias}.heading_deg"], heading, rtol=1e-9, atol=1e-9, err_msg=alias)
            np.testing.assert_allclose(res[f"{alias}.heading_sigma_deg"], sigma, rtol=1e-9, atol=1e-12,
                                       err_msg=alias)
    # Swakf
    for mth in ("okf", "swakf"):
        cfg = FilterConfig.from_noise(0.8523 / 60.0 * units.DEG_PER_SQRT_H, 100.0, 0.0576, mth, start_s=5.0,
                                      window_s=1.0)
        ks = KalmanStream(cfg, channels=3)
        out = []
        for k in range(len(counts)):
            r = ks.process(np.tile(fmu_gyro[k] * units.DEG_PER_H, (counts[k], 1)))
            out.append(r.filtered.sum(axis=0) / counts[k] / units.DEG_PER_H)
        got = np.column_stack([res[f"f_{mth}.filtered_{a}_deg_h"][1:] for a in "xyz"])
        np.testing.assert_allclose(got, np.array(out), rtol=1e-9, atol=1e-9)


# --- FogImu: the same samples whatever the steps ----------------------------------------------------------
_IMU_OUT = ("gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")


def _imu_samples(fmu_dir, tmp, n, fs, **params):
    s = Slave(fmu_dir, "FogImu", tmp).start(sample_rate_hz=fs, heading_deg=30.0, pitch_deg=0.5, roll_deg=-0.3,
                                            **params)
    out = np.empty((n, 6))
    for k in range(n):
        s.fmu.doStep(k / fs, 1.0 / fs)
        out[k] = s.real(*_IMU_OUT)
    s.free()
    return out


@pytest.mark.parametrize("profile", profile_names())
@pytest.mark.parametrize("fs", [100.0, 1000.0])
def test_native_fogimu_gives_the_models_samples_for_the_same_seed(nat, py, tmp_path, profile, fs):
    n = 3000
    params = dict(noise_profile=profile, seed=11, latitude_deg=LAT, height_m=250.0)
    native_out = _imu_samples(nat, tmp_path, n, fs, **params)
    truth = ideal_imu(math.radians(LAT), math.radians(-0.3), math.radians(0.5), math.radians(30.0), height=250.0)
    rec = ImuModel(get_profile(profile), fs, 11).generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))
    ref = np.column_stack([rec.gyro / units.DEG_PER_H, rec.accel])
    scale = np.max(np.abs(ref), axis=0)
    np.testing.assert_allclose(native_out, ref, rtol=1e-12, atol=1e-12 * float(scale.max()))
    if profile == "imu500" and fs == 100.0:
        python_out = _imu_samples(py, tmp_path, 300, fs, **params)
        np.testing.assert_allclose(native_out[:300], python_out, rtol=1e-12, atol=1e-12 * float(scale.max()))


@pytest.mark.parametrize("overrides", [
    dict(arw_deg_sqrt_h=0.05), dict(bias_instability_deg_h=0.2, rrw_deg_h_sqrt_h=0.3),
    dict(turn_on_bias_sigma_deg_h=0.5), dict(override_theta=True, ma1_theta=-0.4)])
def test_native_fogimu_overrides_equal_the_model(nat, tmp_path, overrides):
    n, fs = 2000, 100.0
    native_out = _imu_samples(nat, tmp_path, n, fs, noise_profile="imu500", seed=5, **overrides)
    kw = {k: v for k, v in overrides.items() if k != "override_theta"}
    prof = get_profile("imu500").with_gyro(**kw)
    truth = ideal_imu(math.radians(LAT), math.radians(-0.3), math.radians(0.5), math.radians(30.0))
    rec = ImuModel(prof, fs, 5).generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))
    ref = np.column_stack([rec.gyro / units.DEG_PER_H, rec.accel])
    np.testing.assert_allclose(native_out, ref, rtol=1e-12, atol=1e-12 * float(np.abs(ref).max()))


def test_any_step_sequence_gives_the_samples_of_one_sample_steps(nat, tmp_path):
    """Steps 0.013, 1.7, 0.25, 0.004, 0.5 s ... : each step's mean x count is the sum of the samples the
    0.01 s run produced in that interval (the sensor clock runs from power-on, whatever the master does)."""
    fs, total_s = 100.0, 12.0
    ref = _imu_samples(nat, tmp_path, int(total_s * fs), fs, noise_profile="imu500", seed=3)
    cum = np.vstack([np.zeros(6), np.cumsum(ref, axis=0)])
    s = Slave(nat, "FogImu", tmp_path).start(sample_rate_hz=fs, heading_deg=30.0, pitch_deg=0.5, roll_deg=-0.3,
                                             noise_profile="imu500", seed=3)
    rng = np.random.default_rng(8)
    steps = [0.013, 1.7, 0.25, 0.004, 0.5] + list(rng.uniform(0.0005, 0.9, 40))
    t, done = 0.0, 0
    for h in steps:
        if t + h > total_s:
            break
        s.fmu.doStep(t, h)
        t += h
        n = s.integer("samples_in_step")[0]
        total = int(math.floor(t * fs + 1e-7))
        assert done + n == total
        assert s.real("time_since_power_on_s")[0] == pytest.approx(total / fs, abs=1e-12)
        if n:
            np.testing.assert_allclose(np.array(s.real(*_IMU_OUT)) * n, cum[total] - cum[done], rtol=1e-12,
                                       atol=1e-9)
        done = total
    assert done > 800
    s.free()


def _native_gyro_x(nat, tmp, seconds, **params):
    """The FogImu's x gyro through the native FMU at 100 Hz in 1 s steps (exact 1 s averages) [rad/s]."""
    s = Slave(nat, "FogImu", tmp).start(sample_rate_hz=100.0, heading_deg=0.0, **params)
    vr = [s.vr["gyro_x_deg_h"]]
    x = np.empty(int(seconds))
    get, do = s.fmu.getReal, s.fmu.doStep
    for k in range(x.size):
        do(float(k), 1.0)
        x[k] = get(vr)[0]
    s.free()
    return (x - x.mean()) * units.DEG_PER_H


@pytest.mark.parametrize("profile", ["imu500", "kvh1750"])
def test_native_fogimu_arw_read_off_matches_the_profile(nat, tmp_path, profile):
    """4 h of the profile as it is: the Allan ARW read-off within 5 % (the flicker floor lifts the white
    line by ~3 %; measured +3.2..4.2 % over three seeds)."""
    terms = read_noise_terms(overlapping_adev(_native_gyro_x(nat, tmp_path, 4 * 3600, noise_profile=profile, seed=2), 1.0,
                                              taus="octave"))
    assert terms.arw.value / units.DEG_PER_SQRT_H == pytest.approx(get_profile(profile).gyro[0].arw_deg_sqrt_h,
                                                                   rel=0.05)


@pytest.mark.slow
def test_native_fogimu_bias_instability_and_rrw_read_offs_match_the_profiles(nat, tmp_path):
    """Each term alone (the others overridden to 0), 2e5 s: kvh1750's flicker floor gives B within 10 % (the
    minimum of a noisy flat curve reads a few per cent low; measured -4..-5 % over five seeds) over a flat
    region inside its 10..1e4 s range; imu500's rate random walk gives K within 15 % (measured -1..+2 %)."""
    b = read_noise_terms(overlapping_adev(_native_gyro_x(nat, tmp_path, 2e5, noise_profile="kvh1750", seed=3,
                                                         arw_deg_sqrt_h=0.0), 1.0, taus="octave"))
    assert b.bias_instability.value / units.DEG_PER_H == pytest.approx(0.05, rel=0.10)
    assert b.bias_instability.tau_min_s >= 5.0 and b.bias_instability.tau_max_s <= 2e4
    k = read_noise_terms(overlapping_adev(_native_gyro_x(nat, tmp_path, 2e5, noise_profile="imu500", seed=3,
                                                         arw_deg_sqrt_h=0.0, bias_instability_deg_h=0.0), 1.0,
                                          taus="octave"))
    assert k.rrw.value / units.DEG_PER_H_PER_SQRT_H == pytest.approx(get_profile("imu500").gyro[0].rrw_deg_h_sqrt_h,
                                                                    rel=0.15)


# --- clean in every host: errors, call order, state ----------------------------------------------------------
@pytest.mark.parametrize("name,setting,pattern", [
    ("Gyrocompass", {"latitude_deg": 95.0}, "latitude_deg = 95 is outside -90..90"),
    ("Gyrocompass", {"latitude_deg": 85.0}, "latitude_deg = 85 is outside the usable range |lat| <= 80 deg"),
    ("FogImu", {"latitude_deg": 95.0}, "latitude_deg = 95 is outside -90..90"),
    ("FogImu", {"sample_rate_hz": 0.0}, "sample_rate_hz = 0 is outside 1e-06..1e+06"),
    ("FogImu", {"sample_rate_hz": 1e9}, "sample_rate_hz = 1e+09 is outside 1e-06..1e+06"),
    ("FogImu", {"height_m": 1e9}, "height_m = 1e+09 is outside -10000..100000"),
    ("FogImu", {"noise_profile": "nope"}, "noise_profile = 'nope' is not one of ideal, imu500, imu500-white, kvh1750"),
    ("FogImu", {"arw_deg_sqrt_h": -0.5}, "arw_deg_sqrt_h = -0.5 must be >= 0 (or -1 for the profile value)"),
    ("FogImu", {"source": "serial:/dev/ttyUSB0"}, "the native FogImu has the simulated source only"),
    ("FogImu", {"roll_deg": float("nan")}, "input roll_deg = nan at initialisation is not finite"),
    ("Gyrocompass", {"method": "mean"}, "method = 'mean' is not one of raw, okf, swakf, best"),
    ("Gyrocompass", {"noise_profile": "none", "method": "okf"}, "method = 'okf' needs a noise prior"),
    ("Gyrocompass", {"swakf_window_s": 1e4, "method": "swakf", "sample_rate_hz": 1000.0},
     "swakf_window_s = 10000 s at sample_rate_hz = 1000 Hz is a window of 10000000 samples"),
    ("Swakf", {"method": "kalman"}, "method = 'kalman' is not one of okf, swakf"),
    ("Swakf", {"window_s": 0.01}, "window_s = 0.01 s is less than 2 samples at sample_rate_hz = 100"),
    ("Platform", {"pitch_deg": 95.0}, "pitch_deg = 95 must satisfy |pitch| < 90"),
    ("Platform", {"positions": 0}, "positions = 0 is outside 1..1000000"),
])
def test_bad_parameters_fail_exit_initialisation_with_the_variable_and_value(nat, py, tmp_path, name, setting,
                                                                            pattern):
    native_only = "native" in pattern  # the Python FogImu opens the port (and retries it: a live source)
    for fmu_dir in (nat,) if native_only else (nat, py):
        s = Slave(fmu_dir, name, tmp_path)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(**setting)
        with pytest.raises(FMICallException, match=r"status 3"):
            s.fmu.exitInitializationMode()
        assert any(st == 3 and pattern in m for st, m in s.messages), (fmu_dir.name, s.messages)
        s.free()


def test_nan_input_and_call_order_misuse_are_errors_never_crashes(nat, tmp_path):
    s = Slave(nat, "FogImu", tmp_path)
    with pytest.raises(FMICallException):
        s.fmu.doStep(0.0, 0.1)  # before initialisation
    assert "fmi2DoStep is not allowed in instantiated" in s.messages[-1][1]
    s.start()
    with pytest.raises(FMICallException):
        s.fmu.doStep(0.0, -0.1)
    assert "communication step -0.1 s" in s.messages[-1][1]
    with pytest.raises(FMICallException):
        s.set(seed=4)  # a fixed parameter after initialisation
    assert "seed is a fixed parameter and cannot be set after initialisation" in s.messages[-1][1]
    with pytest.raises(FMICallException):
        s.set(gyro_x_deg_h=1.0)  # an output
    s.fmu.doStep(0.0, 0.1)
    s.set(roll_deg=float("nan"))
    with pytest.raises(FMICallException, match="status 3"):
        s.fmu.doStep(0.1, 0.1)
    assert "input roll_deg = nan at t = 0.1 s is not finite" in s.messages[-1][1]
    assert s.fmu.getBoolean([s.vr["sensor_ok"]]) == [False]
    with pytest.raises(FMICallException):
        s.fmu.getReal([9999])
    s.free()
    g = Slave(nat, "Gyrocompass", tmp_path).start()
    g.set(gyro_y_deg_h=float("inf"))
    with pytest.raises(FMICallException):
        g.fmu.doStep(0.0, 0.01)
    assert "input gyro_y_deg_h = inf at t = 0 s is not finite; aligned = false" in g.messages[-1][1]
    assert g.fmu.getBoolean([g.vr["status_ok"], g.vr["aligned"]]) == [False, False]
    g.free()


@pytest.mark.parametrize("name,values,inputs", [
    ("FogImu", {"noise_profile": "imu500", "seed": 3}, {"heading_deg": 40.0}),
    ("Gyrocompass", {"method": "best"}, None),
    ("Gyrocompass", {"method": "swakf", "settling_s": 2.0, "swakf_window_s": 0.5}, None),
    ("Gyrocompass", {"method": "swaying"}, None),
    ("Gyrocompass", {"method": "auto"}, None),
    ("Swakf", {"method": "swakf", "start_s": 2.0, "window_s": 0.5}, None),
    ("Platform", {"mode": "sway", "heading_deg": 30.0}, None),
])
@pytest.mark.parametrize("serialize", [False, True])
def test_fmu_state_continues_bit_for_bit(nat, tmp_path, name, values, inputs, serialize):
    s = Slave(nat, name, tmp_path).start(**values)
    rng = np.random.default_rng(4)
    reals = [v.name for v in s.md.modelVariables if v.causality == "output" and v.type == "Real"]
    in_real = [v.name for v in s.md.modelVariables if v.causality == "input" and v.type == "Real"]

    def run(k0, k1):
        out = []
        for k in range(k0, k1):
            if name in ("Gyrocompass", "Swakf"):
                base = {"gyro_x_deg_h": 12.15, "gyro_y_deg_h": -7.0, "gyro_z_deg_h": -5.4, "accel_z_m_s2": -9.787,
                        "delta_velocity_z_m_s": -0.09787}
                s.set(**{n: base.get(n, 0.0) + rng_vals[k, i] for i, n in enumerate(in_real)})
            elif inputs:
                s.set(**inputs)
            s.fmu.doStep(0.01 * k, 0.01)
            out.append(s.real(*reals))
        return np.array(out)

    rng_vals = rng.standard_normal((800, len(in_real))) * 0.5
    run(0, 400)
    state = s.fmu.getFMUstate()
    if serialize:
        blob = s.fmu.serializeFMUstate(state)
        s.fmu.freeFMUstate(state)
        state = s.fmu.deSerializeFMUstate(blob)
    first = run(400, 800)
    s.fmu.setFMUstate(state)
    again = run(400, 800)
    assert np.array_equal(first, again)
    s.fmu.freeFMUstate(state)
    s.free()


def test_deserialising_garbage_is_an_error_and_leaves_the_instance_working(nat, tmp_path):
    """Random bytes, cut and extended images, every single-byte flip region, another FMU's state: fmi2Error
    with a reason, no crash, and the instance goes on as if nothing had happened."""
    s = Slave(nat, "Gyrocompass", tmp_path).start(method="okf", settling_s=1.0, swakf_window_s=0.2)
    for k in range(150):
        s.fmu.doStep(0.01 * k, 0.01)
    good = s.fmu.serializeFMUstate(s.fmu.getFMUstate())
    reference = Slave(nat, "Gyrocompass", tmp_path, instance="r").start(method="okf", settling_s=1.0,
                                                                       swakf_window_s=0.2)
    for k in range(150):
        reference.fmu.doStep(0.01 * k, 0.01)
    imu = Slave(nat, "FogImu", tmp_path).start()
    other = imu.fmu.serializeFMUstate(imu.fmu.getFMUstate())
    rng = np.random.default_rng(12)
    blobs = [bytes(rng.integers(0, 256, n, dtype=np.uint8)) for n in (0, 1, 7, 64, 5000)]
    blobs += [good[:-1], good[:len(good) // 2], good + b"\0", b"FCST" + good[4:40], other]
    for _ in range(300):
        b = bytearray(good)
        i = int(rng.integers(0, len(b)))
        b[i] ^= 1 << int(rng.integers(0, 8))
        blobs.append(bytes(b))
    for blob in blobs:
        with pytest.raises(FMICallException, match="status 3"):
            s.fmu.deSerializeFMUstate(blob)
        assert "fmi2DeSerializeFMUstate" in s.messages[-1][1]
    reasons = {" ".join(m.split(": ", 1)[1].split()[:4]) for _, m in s.messages if "fmi2DeSerializeFMUstate" in m}
    assert len(reasons) >= 4, reasons  # different checks caught different damage
    for k in range(150, 300):
        s.fmu.doStep(0.01 * k, 0.01)
        reference.fmu.doStep(0.01 * k, 0.01)
    names = ("heading_deg", "heading_sigma_deg")
    assert s.real(*names) == reference.real(*names)
    for x in (s, reference, imu):
        x.free()


def _harness(tmp_path_factory):
    d = tmp_path_factory.mktemp("harness")
    exe = d / "fmi_harness"
    inc = Path(fmpy.__file__).parent / "c-code"
    cc = shutil.which("cc") or shutil.which("gcc")
    subprocess.run([cc, "-std=c99", "-O1", "-D_POSIX_C_SOURCE=200809L", "-I", str(inc),
                    str(HERE / "native" / "fmi_harness.c"), "-o", str(exe), "-ldl", "-lpthread"], check=True)
    return exe


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    return _harness(tmp_path_factory)


def _lib(fmu_dir, name, tmp):
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    unzip = Path(extract(str(fmu_dir / f"{name}.fmu"), unzipdir=str(tmp / name)))
    return unzip / "binaries" / "linux64" / f"{name}.so", md


@pytest.mark.parametrize("name", FMU_NAMES)
def test_a_thousand_instantiate_free_cycles_keep_the_memory_flat(nat, harness, tmp_path, name):
    lib, md = _lib(nat, name, tmp_path)
    proc = subprocess.run([str(harness), str(lib), md.guid, "cycles", "1100"], capture_output=True, text=True,
                          env={}, timeout=300)
    assert proc.returncode == 0, proc.stderr
    before, after = (int(v) for v in proc.stdout.split()[1:3])
    assert after - before < 1024, f"RSS grew by {after - before} KiB over 1000 cycles"


def test_instances_in_different_threads_are_independent(nat, harness, tmp_path):
    lib, md = _lib(nat, "FogImu", tmp_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    proc = subprocess.run([str(harness), str(lib), md.guid, "threads", "8", "3000", str(vr["seed"]),
                           str(vr["gyro_x_deg_h"])], capture_output=True, text=True, env={}, timeout=300)
    assert proc.returncode == 0 and "MATCH" in proc.stdout, proc.stdout + proc.stderr
    values = {ln.split()[2] for ln in proc.stdout.splitlines() if ln.startswith("THREAD")}
    assert len(values) == 8  # eight seeds, eight different outputs


def test_compliance_checker_reports_no_warning_and_no_error(nat, tmp_path):
    """modelica-tools' FMI Compliance Checker (fmuCheck.linux64), when one is available on this machine."""
    checker = compliance_checker()
    require_tool("fmuCheck", checker is not None, "FMI Compliance Checker not found (not in any package registry; "
                 "build it from modelica-tools/FMUComplianceChecker and set FMUCHECK)")
    for name in FMU_NAMES:
        assert_compliant(checker, nat / f"{name}.fmu", tmp_path)


@pytest.mark.slow
def test_8_simulated_hours_at_100_hz_run_with_flat_memory(nat, tmp_path):
    """The C master runs Platform -> FogImu -> Gyrocompass (best, and okf) and Swakf at 100 Hz, one sample
    per step, for 8 simulated hours: the resident set grows by less than 1 MiB between hour 2 and hour 8
    (2.16 million steps, so a leak of half a byte per step would show; every method is recursive, the okf
    accumulators are allocated at initialisation), and the okf heading still follows the data at hour 8 (no
    duration cap).  Days are measured by ``benchmarks/bench_soak.py``."""
    from fogcompass.fmu.native.host import compile_host, host_script

    host = compile_host(tmp_path / "host")
    spec = chain_spec(nat, sample_rate_hz=100.0, step=0.01, stop=28800.0, seed=5, method="best")
    spec.fmus["okf"] = nat / "Gyrocompass.fmu"
    spec.parameters += [("okf", "method", "okf")]
    spec.connections += [(s, sv, "okf", dv) for s, sv, d, dv in list(spec.connections) if d == "compass"]
    spec.fmus["filter"] = nat / "Swakf.fmu"
    spec.connections += [("imu", f"gyro_{a}_deg_h", "filter", f"gyro_{a}_deg_h") for a in "xyz"]
    spec.connections.append(("imu", "samples_in_step", "filter", "samples_in_step"))
    spec.records = [("compass", "heading_deg"), ("compass", "heading_sigma_deg"), ("okf", "heading_deg"),
                    ("okf", "heading_sigma_deg")]
    script = tmp_path / "soak.txt"
    script.write_text(host_script(spec, tmp_path) + "rss 7200\nrss 28800\n", encoding="utf-8")
    proc = subprocess.run([str(host), str(script)], capture_output=True, text=True, env={}, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rss = {float(ln.split()[1]): int(ln.split()[2]) for ln in proc.stdout.splitlines() if ln.startswith("RSS")}
    assert set(rss) == {7200.0, 28800.0}
    assert rss[28800.0] - rss[7200.0] < 1024, rss
    results = {ln.split()[1]: float(ln.split()[2]) for ln in proc.stdout.splitlines() if ln.startswith("RESULT")}
    err = wrap_deg(results["compass.heading_deg"] - 30.0)
    assert abs(err) < 4.0 * results["compass.heading_sigma_deg"]
    err = wrap_deg(results["okf.heading_deg"] - 30.0)
    assert abs(err) < 4.0 * results["okf.heading_sigma_deg"]

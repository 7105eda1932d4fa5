"""FMU integration: build into tmp_path, validate with fmpy, simulate the chain, errors, state, instances."""

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.util import read_csv, validate_result
from fmpy.validation import validate_fmu

from fogcompass.fmu.build import FMU_NAMES
from fogcompass.fmu.cosim import CosimError, SystemSpec, chain_spec, run_system
from fogcompass.model import site
from fogcompass.model.angles import wrap_deg
from fmi_logging import logging_callbacks

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module", params=["native", "shim"])
def fmu_dir(request, fmu_builds):
    """Every test of this module runs on both builds of the one contract."""
    return fmu_builds(request.param)


@pytest.fixture(scope="module")
def python_fmu_dir(fmu_builds):
    return fmu_builds("shim")


@pytest.mark.parametrize("name", FMU_NAMES)
def test_every_fmu_validates_with_zero_problems(fmu_dir, name):
    assert validate_fmu(str(fmu_dir / f"{name}.fmu")) == []


def test_model_description_carries_units_types_and_structure(fmu_dir):
    md = read_model_description(str(fmu_dir / "Gyrocompass.fmu"))
    units = {u.name for u in md.unitDefinitions}
    assert {"deg", "deg/h", "m/s2", "s"} <= units
    v = {x.name: x for x in md.modelVariables}
    assert v["heading_deg"].unit == "deg" and v["heading_deg"].declaredType is not None
    assert v["gyro_x_deg_h"].unit == "deg/h" and v["gyro_x_deg_h"].causality == "input"
    assert float(v["latitude_deg"].min) == -90.0 and v["latitude_deg"].description
    assert all(o.dependencies == [] for o in md.outputs)
    assert {u.variable.name for u in md.initialUnknowns} >= {"heading_deg", "aligned"}
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    deg_h = next(u for u in md.unitDefinitions if u.name == "deg/h")
    assert deg_h.baseUnit.rad == 1 and deg_h.baseUnit.s == -1
    assert deg_h.baseUnit.factor == pytest.approx(math.pi / 180 / 3600)


def test_static_chain_heading_against_truth_and_sigma(fmu_dir):
    """Platform -> FogImu -> Gyrocompass, imu500, true heading 30 deg: error within 4 reported sigma."""
    res = run_system(chain_spec(fmu_dir, heading_deg=30.0, seed=4, step=1.0, stop=300.0))
    heading = res["compass.heading_deg"]
    sigma = res["compass.heading_sigma_deg"]
    assert res.time[-1] == pytest.approx(300.0)
    err = wrap_deg(heading[-1] - 30.0)
    assert abs(err) < 4.0 * sigma[-1]
    # the GLS bound of imu500 at 5 min is 21.3 arcmin; the data-based sigma scatters around it
    assert 0.25 < sigma[-1] < 0.5
    assert np.all(res["imu.samples_in_step"][1:] == 100)
    assert np.all(res["imu.sensor_ok"][1:] == 1)


def test_noise_free_chain_matches_reference_csv(fmu_dir):
    """Noise-free ('ideal' profile) static, tilted chain against tests/data/chain_ideal_reference.csv.

    Provenance of the reference: the closed form -- a noise-free gyrocompass returns the true
    attitude (heading 123.4 deg, pitch 2 deg, roll -1 deg) once it has 4 samples (t >= 5 s at 1 s steps).
    """
    spec = chain_spec(fmu_dir, heading_deg=123.4, pitch_deg=2.0, roll_deg=-1.0, noise_profile="ideal", step=1.0, stop=60.0)
    res = run_system(spec).to_structured()
    res = res[res["time"] >= 5.0]
    ref = read_csv(str(DATA / "chain_ideal_reference.csv"))
    assert validate_result(res, ref) == 0
    assert np.max(np.abs(res["compass.heading_deg"] - 123.4)) < 1e-9


def _slave(fmu_dir, name, tmp, instance="a"):
    from fmpy import extract

    path = str(fmu_dir / f"{name}.fmu")
    md = read_model_description(path)
    unzip = extract(path, unzipdir=str(tmp / f"{name}_{instance}"))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=instance)
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


@pytest.mark.parametrize("name,setting,pattern", [
    ("Gyrocompass", ("latitude_deg", 85.0), "latitude_deg = 85 is outside the usable range"),
    ("FogImu", ("sample_rate_hz", 0.0), "sample_rate_hz = 0 is outside 1e-06..1e+06"),
    ("FogImu", ("noise_profile", "nope"), "noise_profile = 'nope' is not one of ideal, imu500, imu500-white, kvh1750"),
    ("Gyrocompass", ("method", "mean"), "method = 'mean' is not one of raw, okf, swakf, best"),
    ("Swakf", ("method", "kalman"), "method = 'kalman' is not one of okf, swakf"),
])
def test_bad_parameters_fail_initialisation_with_fmi2error_and_a_log(fmu_dir, tmp_path, name, setting, pattern):
    fmu, vr = _slave(fmu_dir, name, tmp_path)
    messages = []
    cb = logging_callbacks(messages)
    fmu.instantiate(callbacks=cb)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    var, value = setting
    if isinstance(value, str):
        fmu.setString([vr[var]], [value])
    else:
        fmu.setReal([vr[var]], [value])
    with pytest.raises(FMICallException, match=r"status 3 \(error\)"):
        fmu.exitInitializationMode()
    assert any(s == 3 and pattern in m for s, m in messages), messages
    fmu.freeInstance()


def test_nan_input_sets_error_status_and_flags(fmu_dir, tmp_path):
    imu, vr = _slave(fmu_dir, "FogImu", tmp_path)
    messages = []
    cb = logging_callbacks(messages)
    imu.instantiate(callbacks=cb)
    imu.setupExperiment(startTime=0.0)
    imu.enterInitializationMode()
    imu.exitInitializationMode()
    imu.doStep(0.0, 1.0)
    imu.setReal([vr["roll_deg"]], [float("nan")])
    with pytest.raises(FMICallException, match=r"status 3"):
        imu.doStep(1.0, 1.0)
    assert imu.getBoolean([vr["sensor_ok"]]) == [False]
    assert any("input roll_deg = nan" in m for _, m in messages)
    imu.freeInstance()

    gc, vr = _slave(fmu_dir, "Gyrocompass", tmp_path)
    gc.instantiate(callbacks=cb)
    gc.setupExperiment(startTime=0.0)
    gc.enterInitializationMode()
    gc.exitInitializationMode()
    gc.setReal([vr["gyro_x_deg_h"]], [float("nan")])
    with pytest.raises(FMICallException, match=r"status 3"):
        gc.doStep(0.0, 1.0)
    assert gc.getBoolean([vr["aligned"], vr["status_ok"]]) == [False, False]
    gc.freeInstance()


def test_errors_leave_no_traceback_on_stderr(fmu_dir, tmp_path):
    script = textwrap.dedent(f"""
        import fmpy
        try:
            fmpy.simulate_fmu({str(fmu_dir / 'Gyrocompass.fmu')!r}, stop_time=3, output_interval=1,
                              start_values={{'latitude_deg': 85.0}})
        except Exception as exc:
            print('failed as expected:', exc)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert "failed as expected" in proc.stdout
    assert "Traceback" not in proc.stderr
    assert "latitude_deg = 85" in proc.stdout + proc.stderr


def _run_steps(fmu, vr, t0, n, h, inputs=None):
    out = []
    for k in range(n):
        if inputs:
            fmu.setReal(list(inputs[0]), list(inputs[1]))
        fmu.doStep(t0 + k * h, h)
        out.append(fmu.getReal([vr["gyro_x_deg_h"], vr["gyro_y_deg_h"], vr["accel_z_m_s2"]]))
    return np.array(out)


@pytest.mark.parametrize("serialize", [False, True])
def test_fmu_state_restore_repeats_outputs_bit_for_bit(fmu_dir, tmp_path, serialize):
    imu, vr = _slave(fmu_dir, "FogImu", tmp_path)
    imu.instantiate()
    imu.setupExperiment(startTime=0.0)
    imu.enterInitializationMode()
    imu.setString([vr["noise_profile"]], ["imu500"])
    imu.exitInitializationMode()
    _run_steps(imu, vr, 0.0, 5, 0.5)
    state = imu.getFMUstate()
    if serialize:
        blob = imu.serializeFMUstate(state)
        imu.freeFMUstate(state)
        state = imu.deSerializeFMUstate(blob)
    first = _run_steps(imu, vr, 2.5, 10, 0.5)
    imu.setFMUstate(state)
    again = _run_steps(imu, vr, 2.5, 10, 0.5)
    assert np.array_equal(first, again)
    imu.freeFMUstate(state)
    imu.freeInstance()


def test_gyrocompass_state_restore_bit_for_bit(fmu_dir, tmp_path):
    gc, vr = _slave(fmu_dir, "Gyrocompass", tmp_path)
    gc.instantiate()
    gc.setupExperiment(startTime=0.0)
    gc.enterInitializationMode()
    gc.exitInitializationMode()
    rng = np.random.default_rng(9)
    ins = [vr[n] for n in ("gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")]
    base = np.array([12.15, -7.02, -5.40, 0.0, 0.0, -9.787])
    noise = rng.standard_normal((40, 6)) * np.array([0.85, 0.85, 0.85, 5e-4, 5e-4, 5e-4])

    def run(k0, k1):
        out = []
        for k in range(k0, k1):
            gc.setReal(ins, list(base + noise[k]))
            gc.doStep(float(k), 1.0)
            out.append(gc.getReal([vr["heading_deg"], vr["heading_sigma_deg"]]))
        return np.array(out)

    run(0, 20)
    state = gc.getFMUstate()
    first = run(20, 40)
    gc.setFMUstate(state)
    assert np.array_equal(first, run(20, 40))
    gc.freeInstance()


def test_two_instances_and_all_four_fmus_in_one_process(fmu_dir, tmp_path):
    units = {}
    for name in FMU_NAMES:
        fmu, vr = _slave(fmu_dir, name, tmp_path, instance="x")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        units[name] = (fmu, vr)
    b, vrb = _slave(fmu_dir, "FogImu", tmp_path, instance="y")
    b.instantiate()
    b.setupExperiment(startTime=0.0)
    b.enterInitializationMode()
    b.setInteger([vrb["seed"]], [99])
    b.exitInitializationMode()
    a, vra = units["FogImu"]
    out_a = _run_steps(a, vra, 0.0, 3, 1.0)
    out_b = _run_steps(b, vrb, 0.0, 3, 1.0)
    assert not np.array_equal(out_a, out_b)  # different seeds, independent generators
    for name in ("Platform", "Swakf", "Gyrocompass"):
        fmu, _ = units[name]
        fmu.doStep(0.0, 1.0)
    for fmu, _ in units.values():
        fmu.terminate()
        fmu.freeInstance()
    b.terminate()
    b.freeInstance()


def test_system_file_round_trip_and_errors(fmu_dir, tmp_path):
    spec = chain_spec(fmu_dir, stop=5.0)
    spec.scaling[("imu", "heading_deg")] = (1.0, 10.0)
    text = spec.to_text()
    assert "connect platform.heading_deg -> imu.heading_deg scale 1.0 10.0\n" in text
    again = SystemSpec.parse(text)
    assert again.connections == spec.connections and again.stop == 5.0 and again.scaling == spec.scaling
    with pytest.raises(CosimError, match=r"line 1: expected 'scale FACTOR OFFSET'"):
        SystemSpec.parse("connect a.y -> b.u scale 2\n")
    with pytest.raises(CosimError, match=r"line 1: unknown statement 'fmux'"):
        SystemSpec.parse("fmux a b.fmu\n")
    with pytest.raises(CosimError, match=r"unknown FMU alias 'b'"):
        SystemSpec.parse("fmu a x.fmu\nconnect a.y -> b.u\n")
    cyc = f"fmu a {fmu_dir / 'Swakf.fmu'}\nfmu b {fmu_dir / 'Swakf.fmu'}\n" \
          "connect a.filtered_x_deg_h -> b.gyro_x_deg_h\nconnect b.filtered_x_deg_h -> a.gyro_x_deg_h\nstop 2\n"
    with pytest.raises(CosimError, match="cycle among a, b"):
        run_system(SystemSpec.parse(cyc))
    bad = chain_spec(fmu_dir, stop=3.0, compass={"latitude_deg": 85.0})
    with pytest.raises(CosimError, match=r"compass: exitInitializationMode .* latitude_deg = 85"):
        run_system(bad)


@pytest.mark.slow
def test_fmus_run_in_a_fresh_venv_without_fogcompass(python_fmu_dir, tmp_path):
    """The Python FMUs carry the fogcompass.model code: a venv with numpy/scipy/fmpy but no fogcompass runs them."""
    fmu_dir = python_fmu_dir
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", "--no-compile", "numpy", "scipy",
                    "fmpy"],
                   check=True, timeout=600)
    probe = subprocess.run([str(py), "-c", "import fogcompass"], capture_output=True, text=True, cwd=tmp_path)
    assert probe.returncode != 0  # really not installed there
    script = textwrap.dedent(f"""
        import fmpy
        r = fmpy.simulate_fmu({str(fmu_dir / 'FogImu.fmu')!r}, stop_time=3, output_interval=1,
                              start_values={{'heading_deg': 30.0, 'noise_profile': 'ideal'}})
        print('gyro_x', r['gyro_x_deg_h'][-1])
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    proc = subprocess.run([str(py), "-c", script], capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    expected = 7.292115e-5 * math.cos(site.latitude()) * math.cos(math.radians(30.0)) * 180 / math.pi * 3600
    value = float(proc.stdout.split("gyro_x")[1])
    assert value == pytest.approx(expected, rel=1e-9)


def test_platform_attitude_parameters_set_the_outputs_start_values(fmu_dir, tmp_path):
    """``heading0_deg`` (and pitch0/roll0) set the start value of ``heading_deg``: the output reads it already in
    initialisation mode (what a Jacobi master's initial transfer takes), and the last one set wins."""
    from fmu_slave import Slave

    p = Slave(fmu_dir, "Platform", tmp_path)
    p.set(heading0_deg=123.0, pitch0_deg=1.5, roll0_deg=-2.0)
    p.fmu.setupExperiment(startTime=0.0)
    p.fmu.enterInitializationMode()
    assert p.real("heading_deg", "pitch_deg", "roll_deg") == [123.0, 1.5, -2.0]
    p.fmu.exitInitializationMode()
    p.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1.0)
    assert p.real("heading_deg", "pitch_deg", "roll_deg") == pytest.approx([123.0, 1.5, -2.0], abs=1e-12)
    p.free()
    q = Slave(fmu_dir, "Platform", tmp_path, instance="j")
    q.set(heading0_deg=123.0)
    q.set(heading_deg=45.0)  # the older way, set last: it wins
    q.start()
    assert q.real("heading_deg") == pytest.approx([45.0], abs=1e-12)
    q.free()


@pytest.mark.parametrize("heading,a_ned,want", [
    (0.0, (1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),     # accelerating north, facing north: +x
    (90.0, (1.0, 0.0, 0.0), (0.0, -1.0, 0.0)),   # facing east: north is to the left, -y
    (0.0, (0.0, 0.0, 0.5), (0.0, 0.0, 0.5)),     # heaving down at 0.5 m/s^2: the -g reading is 0.5 less
])
def test_the_imu_acceleration_input_adds_to_the_specific_force_in_body_axes(fmu_dir, tmp_path, heading, a_ned, want):
    """f = C_n^b (a - g): the noise-free FogImu at rest, then with the IMU's acceleration (NED) connected."""
    from fmu_slave import Slave

    readings = []
    for acc in ((0.0, 0.0, 0.0), a_ned):
        s = Slave(fmu_dir, "FogImu", tmp_path, instance=f"a{len(readings)}").start(
            noise_profile="ideal", heading_deg=heading, accel_n_m_s2=acc[0], accel_e_m_s2=acc[1],
            accel_d_m_s2=acc[2])
        s.fmu.doStep(0.0, 0.01)
        readings.append(np.array(s.real("accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")))
        s.free()
    assert readings[0][2] == pytest.approx(-9.78, abs=0.01)
    np.testing.assert_allclose(readings[1] - readings[0], want, atol=1e-12)

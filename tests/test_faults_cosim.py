"""Faults of the system level: the co-simulation master's checks and the Python FMUs' bounded long steps.

* a system that connects one input twice, a non-finite or absurd step, a recording beyond the memory
  budget, a file that is not an FMU: CosimError naming the problem, before anything runs;
* a step that does not divide the run: the last step is shorter and the run ends at ``stop`` exactly;
* one communication step of 1e5 s at 100 Hz (1e7 samples) in the Python FogImu and Swakf: done in
  chunks, so the peak memory stays far below what the samples would take at once (4 GB).
"""

import subprocess
import sys
import textwrap

import pytest

from fogcompass.fmu.cosim import CosimError, SystemSpec, chain_spec, run_system


def test_an_input_connected_twice_is_refused_naming_both_sources(nat):
    spec = chain_spec(nat, stop=10.0)
    spec.connections.append(("platform", "pitch_deg", "imu", "roll_deg"))
    with pytest.raises(CosimError, match=r"input imu\.roll_deg is connected twice: from platform\.roll_deg and "
                                         r"from platform\.pitch_deg"):
        spec.validate()


@pytest.mark.parametrize("change,pattern", [
    ({"step": float("nan")}, r"step = nan is not finite"),
    ({"stop": float("inf")}, r"stop = inf is not finite"),
    ({"step": -1.0}, r"step must be > 0"),
    ({"stop": -5.0}, r"stop must be > start"),
    ({"step": 1e-9}, r"is 6e\+10 communication steps; recording \d+ variable\(s\) at every step needs .* GiB, more "
                     r"than the 2 GiB budget"),
])
def test_a_bad_run_length_is_refused_before_anything_runs(nat, change, pattern):
    spec = chain_spec(nat, stop=60.0)
    for k, v in change.items():
        setattr(spec, k, v)
    with pytest.raises(CosimError, match=pattern):
        spec.validate()


def test_a_file_that_is_not_an_fmu_is_a_cosim_error(nat, tmp_path):
    fake = tmp_path / "Platform.fmu"
    fake.write_bytes(b"this is not a zip archive\n")
    spec = chain_spec(nat, stop=1.0)
    spec.fmus["platform"] = fake
    with pytest.raises(CosimError, match=r"FMU 'platform': .*Platform\.fmu is not a readable FMU"):
        run_system(spec)


@pytest.mark.parametrize("binary", ["native", "shim"])
def test_a_step_that_does_not_divide_the_run_ends_exactly_at_stop(fmu_builds, binary):
    spec = chain_spec(fmu_builds(binary), step=7.0, stop=60.0)
    res = run_system(spec)
    assert len(res.time) == 10 and res.time[-1] == 60.0 and res.time[-2] == 56.0
    # the FogImu sampled up to 60 s, not 63 s: 400 samples in the last (4 s) step at 100 Hz
    assert res["imu.samples_in_step"][-1] == 400


def test_systemspec_counts_its_steps():
    spec = SystemSpec(fmus={}, step=7.0, stop=60.0)
    assert spec.steps() == 9
    spec.step = 6.0
    assert spec.steps() == 10


_LONG_STEP = textwrap.dedent("""
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path, name = sys.argv[1], sys.argv[2]
    md = read_model_description(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="x")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s.instantiate(); s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.exitInitializationMode()
    if name == "Swakf":
        s.setReal([vr["gyro_x_deg_h"]], [14.0]); s.setInteger([vr["samples_in_step"]], [10_000_000])
    s.doStep(0.0, 1e5)
    n = s.getInteger([vr["samples_in_step" if name == "FogImu" else "samples_out"]])[0]
    s.terminate(); s.freeInstance()
    hwm = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM")][0]
    print(n, hwm)
""")


@pytest.mark.parametrize("name", ["FogImu", "Swakf"])
@pytest.mark.slow
def test_one_step_of_a_day_and_more_runs_in_bounded_memory(py, tmp_path, name):
    """1e7 samples in one doStep (1e5 s at 100 Hz): 424 bytes per sample at once would be 4.2 GB; in chunks
    of 64k samples the peak resident set stays under 1 GiB (measured ~0.3 GB, most of it the interpreter,
    numpy, numba)."""
    script = tmp_path / "long_step.py"
    script.write_text(_LONG_STEP, encoding="utf-8")
    proc = subprocess.run([sys.executable, str(script), str(py / f"{name}.fmu"), name], capture_output=True,
                          text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    n, hwm_kb = (int(v) for v in proc.stdout.split())
    assert n == 10_000_000
    assert hwm_kb < 1024 * 1024, f"peak RSS {hwm_kb / 1024:.0f} MiB for one 1e5 s step"


def test_cosim_warns_on_stderr_for_every_unconnected_input_and_not_for_a_standard_chain(nat, tmp_path):
    """A vehicle FMU of one's own that forgets to connect the body rates and the accelerometers: each input that
    keeps its start value is named on stderr with that value and unit; the run still completes."""
    system = tmp_path / "own.txt"
    system.write_text(textwrap.dedent(f"""\
        fmu imu {nat / 'FogImu.fmu'}
        fmu compass {nat / 'Gyrocompass.fmu'}
        set imu.heading_deg = 30
        connect imu.gyro_x_deg_h -> compass.gyro_x_deg_h
        connect imu.gyro_y_deg_h -> compass.gyro_y_deg_h
        connect imu.gyro_z_deg_h -> compass.gyro_z_deg_h
        connect imu.samples_in_step -> compass.samples_in_step
        step 1
        stop 2
        """), encoding="utf-8")
    out = tmp_path / "own.csv"
    proc = subprocess.run([sys.executable, "-m", "fogcompass", "cosim", str(system), "-o", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    warned = [line for line in proc.stderr.splitlines() if "is an input that nothing connects or sets" in line]
    names = [line.split("warning: ")[1].split(" ")[0] for line in warned]
    assert names == ["imu.roll_deg", "imu.pitch_deg", "imu.rate_x_deg_s", "imu.rate_y_deg_s", "imu.rate_z_deg_s",
                     "imu.accel_n_m_s2", "imu.accel_e_m_s2", "imu.accel_d_m_s2",
                     "imu.table_encoder_deg", "compass.accel_x_m_s2", "compass.accel_y_m_s2", "compass.accel_z_m_s2",
                     "compass.table_angle_deg", "compass.delta_angle_x_rad", "compass.delta_angle_y_rad",
                     "compass.delta_angle_z_rad", "compass.delta_velocity_x_m_s", "compass.delta_velocity_y_m_s",
                     "compass.delta_velocity_z_m_s"]
    assert "compass.accel_z_m_s2 is an input that nothing connects or sets: it keeps its start value -9.78 m/s2" \
        in proc.stderr
    assert out.is_file()
    spec = chain_spec(nat, stop=1.0)  # the standard chain connects every input
    warnings = []
    run_system(spec, warn=warnings.append)
    assert warnings == []

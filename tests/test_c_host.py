"""All four fogcompass FMUs in a non-Python C host (issue: FMUs that run in any FMI 2.0 host).

A small C master (fmu/native/host/chain_host.c, compiled here, linked only with libdl) loads
Platform, FogImu, Gyrocompass and Swakf through the FMI 2.0 C API, runs a static 60 s
scenario with a clean environment (no LD_PRELOAD, PYTHONPATH or PYTHONHOME), checks every
status, prints the heading and unloads; it must exit 0 and agree with the same system run
in fmpy by fogcompass.fmu.cosim.
"""

import subprocess
from pathlib import Path

import pytest

from fogcompass.fmu.cosim import chain_spec, run_system
from fogcompass.fmu.native.host import compile_host, host_script
from fogcompass.model.angles import wrap_deg

HERE = Path(__file__).parent


@pytest.fixture(scope="module", params=["native", "shim"])
def built(request, fmu_builds, tmp_path_factory):
    """(the session's FMU folder of that binary, the C host compiled into a folder of this module)."""
    return fmu_builds(request.param), compile_host(tmp_path_factory.mktemp(f"chost_{request.param}"))


def _spec(fmu_dir):
    spec = chain_spec(fmu_dir, heading_deg=57.0, pitch_deg=1.0, roll_deg=-0.5, seed=12, step=1.0, stop=60.0,
                      compass={"update_interval_s": 1.0})
    spec.fmus["filter"] = fmu_dir / "Swakf.fmu"
    spec.connections += [("imu", f"gyro_{a}_deg_h", "filter", f"gyro_{a}_deg_h") for a in "xyz"]
    spec.connections.append(("imu", "samples_in_step", "filter", "samples_in_step"))
    spec.parameters.append(("filter", "method", "swakf"))
    spec.parameters.append(("filter", "start_s", 20.0))
    spec.records = [("compass", "heading_deg"), ("compass", "heading_sigma_deg"), ("compass", "pitch_deg"),
                    ("filter", "filtered_x_deg_h"), ("imu", "gyro_x_deg_h"), ("platform", "heading_deg")]
    return spec


def _script(spec, root):
    return host_script(spec, root)


@pytest.mark.slow
def test_all_four_fmus_in_a_c_host_exit_0_and_match_fmpy(built, tmp_path):
    d, exe = built
    spec = _spec(d)
    script = tmp_path / "system.txt"
    script.write_text(_script(spec, tmp_path), encoding="utf-8")
    proc = subprocess.run([str(exe), str(script)], capture_output=True, text=True, env={}, timeout=300)  # env -i
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert proc.stderr == ""
    results = {ln.split()[1]: float(ln.split()[2]) for ln in proc.stdout.splitlines() if ln.startswith("RESULT")}
    assert 0.0 <= results["compass.heading_deg"] < 360.0
    ref = run_system(spec)
    for name, value in results.items():
        assert value == pytest.approx(ref[name][-1], rel=1e-12, abs=1e-12), name
    err = wrap_deg(results["compass.heading_deg"] - 57.0)
    assert abs(err) < 4.0 * results["compass.heading_sigma_deg"]


def test_c_host_sees_fmi2error_for_a_bad_latitude(built, tmp_path):
    d, exe = built
    spec = chain_spec(d, stop=5.0, compass={"latitude_deg": 85.0})
    script = tmp_path / "bad.txt"
    script.write_text(_script(spec, tmp_path), encoding="utf-8")
    proc = subprocess.run([str(exe), str(script)], capture_output=True, text=True, env={}, timeout=300)
    assert proc.returncode == 3
    assert "fmus[k].exit_init(fmus[k].c) returned status 3" in proc.stderr
    assert "latitude_deg = 85 is outside the usable range" in proc.stdout

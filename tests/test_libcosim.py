"""libcosim (Open Simulation Platform) runs the chain like our master, one step later per connection.

libcosim's fixed-step algorithm is Jacobi: every connection delays its signal by
one communication step h relative to our Gauss-Seidel master.  At the first step
the Gyrocompass receives FogImu's initial outputs, marked ``samples_in_step = 0``
and skipped, so both engines feed it the same samples and libcosim's outputs are
ours one step later, exactly.
"""

import numpy as np
import pytest

from fogcompass.fmu.cosim import CosimError, SystemSpec, chain_spec, run_system
from fogcompass.model import estimators

try:
    import libcosimpy  # noqa: F401

    LIBCOSIM_SKIP_REASON = None
except ImportError as exc:  # the only reason to skip: the engine is not available on this platform
    LIBCOSIM_SKIP_REASON = f"libcosimpy cannot be imported on this platform ({exc}); pip install 'fogcompass[cosim]'"

IMU_OUT = ("gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")
STATIC = dict(heading_deg=30.0, noise_profile="imu500", seed=3, step=1.0, stop=300.0)
RECORDS = ([("compass", "heading_deg"), ("compass", "heading_sigma_deg"), ("compass", "pitch_deg"),
            ("compass", "roll_deg"), ("compass", "aligned"), ("imu", "samples_in_step")]
           + [("imu", n) for n in IMU_OUT])


@pytest.fixture(scope="module", params=["native", "pythonfmu"])
def fmu_dir(request, fmu_builds):
    """The native FMUs and the pythonfmu slaves with pythonfmu's stock binary."""
    if LIBCOSIM_SKIP_REASON:
        pytest.skip(LIBCOSIM_SKIP_REASON)
    return fmu_builds(request.param)


def _libcosim():
    from fogcompass.fmu.libcosim_runner import run_system_libcosim

    return run_system_libcosim


def _imu(res):
    return np.column_stack([res[f"imu.{n}"] for n in IMU_OUT])


@pytest.mark.parametrize("method", estimators.names(fmu=True))
def test_static_chain_heading_equals_master_one_step_later(fmu_dir, method):
    """Static chain (heading 30 deg, imu500, seed 3, h = 1 s, method ...) in libcosim and in our master.

    libcosim steps Jacobi-style: the FogImu -> Gyrocompass connection delays the samples by one
    step, and at the first step the Gyrocompass receives FogImu's initial outputs with
    ``samples_in_step = 0``, which it skips.  So libcosim's Gyrocompass sees exactly our master's
    samples one step later: its heading, sigma, pitch and roll at t equal ours at t - h (to 1e-12;
    measured: bit for bit), for every method.  FogImu's own outputs are identical at the same t
    (static platform: the platform -> IMU delay changes nothing).
    """
    spec = chain_spec(fmu_dir, method=method, records=RECORDS, **dict(STATIC, stop=150.0))
    ours = run_system(spec)
    lc = _libcosim()(spec, isolate=False)  # in this process: the FMUs' binaries share this interpreter
    np.testing.assert_array_equal(lc.time, ours.time)
    np.testing.assert_array_equal(_imu(lc)[1:], _imu(ours)[1:])
    assert np.all(lc["imu.samples_in_step"][1:] == 100)
    for name in ("compass.heading_deg", "compass.heading_sigma_deg", "compass.pitch_deg", "compass.roll_deg"):
        np.testing.assert_allclose(lc[name][2:], ours[name][1:-1], rtol=1e-12, atol=1e-12, err_msg=name)
    assert lc["compass.heading_deg"][-1] != ours["compass.heading_deg"][-1]  # really shifted, not equal


def test_every_connection_adds_exactly_one_step(fmu_dir):
    """Swaying platform, noise-free IMU, h = 0.5 s: libcosim's IMU output at t equals ours at t - h.

    Rows from t = 3 h on (the first two steps differ: each engine's IMU starts its interpolation
    from a different platform sample); shift 0 and shift 2 h do not match, so the delay is
    exactly one step on the Platform -> FogImu connection.  (The FogImu -> Gyrocompass
    connection's one step is the exact replay in the test above: 2 h from platform to heading.)
    """
    rec = [("platform", "roll_deg"), ("platform", "heading_deg")] + [("imu", n) for n in IMU_OUT]
    spec = chain_spec(fmu_dir, noise_profile="ideal", seed=3, step=0.5, stop=60.0, platform={"mode": "sway"}, records=rec)
    ours = run_system(spec)
    lc = _libcosim()(spec, isolate=False)
    np.testing.assert_array_equal(lc["platform.roll_deg"], ours["platform.roll_deg"])  # the source itself: no delay
    a, b = _imu(ours), _imu(lc)
    scale = np.abs(a).max(axis=0)
    for shift in (0, 1, 2):
        err = np.abs(b[3:] - a[3 - shift:len(a) - shift]).max(axis=0) / scale
        if shift == 1:
            assert err.max() < 1e-12, err
        else:
            assert err.max() > 1e-3, (shift, err)


def test_isolated_run_is_the_same_and_turns_an_init_abort_into_an_error(fmu_dir):
    """isolate=True (default) gives the in-process numbers bit for bit, and survives libcosim's abort.

    A parameter an FMU rejects in exitInitializationMode makes libcosim throw from a worker
    thread (fixed_step_algorithm::initialize has no try/catch): std::terminate, SIGABRT.  In the
    child process that becomes a CosimError quoting the FMU's message.
    """
    run = _libcosim()
    spec = chain_spec(fmu_dir, heading_deg=30.0, seed=3, step=1.0, stop=20.0)
    here = run(spec, isolate=False)
    child = run(spec)
    np.testing.assert_array_equal(child.time, here.time)
    for name in here.values:
        np.testing.assert_array_equal(child[name], here[name])
    with pytest.raises(CosimError, match=r"SIGABRT(.|\n)*method = 'bogus' is not one of raw, okf, swakf, best"):
        run(chain_spec(fmu_dir, method="bogus", step=1.0, stop=5.0))


def test_step_failure_and_bad_spec_are_errors_naming_the_cause(fmu_dir):
    """A failing doStep comes back as CosimError (isolated: the stock pythonfmu binary's error path
    releases the slave object twice, which would corrupt this test process); spec errors in-process."""
    run = _libcosim()
    imu = {"imu": fmu_dir / "FogImu.fmu"}
    bad_input = SystemSpec(fmus=imu, parameters=[("imu", "roll_deg", "nan")], records=[("imu", "gyro_x_deg_h")],
                           step=1.0, stop=3.0)
    with pytest.raises(CosimError, match=r"SIGABRT(.|\n)*input roll_deg = nan at initialisation is not finite"):
        run(bad_input)
    # a doStep failure: the Gyrocompass's sample clock (100 Hz) cannot hold a 1 kHz IMU's samples
    wrong_rate = chain_spec(fmu_dir, step=1.0, stop=5.0, imu={"sample_rate_hz": 1000.0},
                            compass={"sample_rate_hz": 100.0})
    with pytest.raises(CosimError, match=r"step from t = 1 s failed(.|\n)*more than sample_rate_hz = 100 allows"):
        run(wrong_rate)
    with pytest.raises(CosimError, match="FMU 'compass' has no variable 'nosuch'"):
        run(chain_spec(fmu_dir, stop=5.0, compass={"nosuch": 1}), isolate=False)
    with pytest.raises(CosimError, match=r"step = 1.5e-10 s is not a whole number of nanoseconds"):
        run(SystemSpec(fmus=imu, step=1.5e-10, stop=1e-9), isolate=False)
    with pytest.raises(CosimError, match=r"start = 1.0 s: the libcosim runner starts at 0 s"):
        run(SystemSpec(fmus=imu, step=1.0, stop=3.0, start=1.0), isolate=False)
    with pytest.raises(CosimError, match="log_level = 'loud' is not one of"):
        run(SystemSpec(fmus=imu, step=1.0, stop=3.0), log_level="loud")

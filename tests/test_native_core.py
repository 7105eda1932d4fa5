"""The native C core against the Python model, function by function.

A test build of the core (fc_rng, fc_noise and the tables generated from the Python model, plus
tests/native/fc_test_api.c) is loaded with ctypes; its deviates and IMU samples are compared with
fogcompass.model.rng and ImuModel for error models that the FMUs' parameters cannot reach (every
deterministic term, quantisation, scale factor, misalignment, accelerometer errors).
"""

import ctypes
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fogcompass.fmu import native
from fogcompass.model import rng, site, units
from fogcompass.model.earth import ideal_imu
from fogcompass.model.noise import AccelNoise, GyroNoise, ImuModel, ImuProfile, flicker_components, get_profile

HERE = Path(__file__).parent
_D = ctypes.POINTER(ctypes.c_double)


@pytest.fixture(scope="module")
def core(tmp_path_factory):
    d = tmp_path_factory.mktemp("core")
    h, c = native._tables()
    (d / "fc_tables.h").write_text(h, encoding="utf-8")
    (d / "fc_tables.c").write_text(c, encoding="utf-8")
    flags = [f for f in native.CFLAGS if f != "-fvisibility=hidden"]
    srcs = [native.SRC / "fc_rng.c", native.SRC / "fc_noise.c", d / "fc_tables.c", HERE / "native" / "fc_test_api.c"]
    lib = d / "libfctest.so"
    subprocess.run([native.find_c_compiler(), *flags, "-shared", "-I", str(d), "-I", str(native.SRC),
                    *map(str, srcs), "-o", str(lib), "-lm"], check=True)
    so = ctypes.CDLL(str(lib))
    so.fc_test_normals.argtypes = [ctypes.c_uint64, ctypes.c_uint32, ctypes.c_uint64, ctypes.c_int64, ctypes.c_int,
                                   ctypes.c_int, _D]
    so.fc_test_imu.argtypes = [_D, ctypes.POINTER(ctypes.c_int), _D, _D, _D, _D, _D, ctypes.c_double,
                               ctypes.c_uint64, ctypes.c_int64, _D, _D, _D, _D]
    so.fc_test_max_gm_axis.restype = ctypes.c_int
    return so


def _p(a):
    return a.ctypes.data_as(_D)


@pytest.mark.parametrize("seed,domain,k0,s_lo,s_hi", [(0, rng.SAMPLE, 0, 0, 33), (123, rng.SAMPLE, 10**9, 5, 17),
                                                      (2**64 - 1, rng.POWER_ON, 0, 0, 40), (7, rng.SAMPLE, 3, 9, 10)])
def test_c_deviates_equal_the_python_generator_bit_for_bit(core, seed, domain, k0, s_lo, s_hi):
    count = 20000  # ~1.5 % wedge draws and several tail draws in each block
    out = np.empty((count, s_hi - s_lo))
    core.fc_test_normals(seed, domain, k0, count, s_lo, s_hi, _p(out))
    ref = rng.normals(seed, domain, k0, count, np.arange(s_lo, s_hi))
    assert np.array_equal(out, ref)
    assert np.any(np.abs(ref) > rng.ZIGGURAT_R) or ref.size < 100000


def _terms(profile: ImuProfile, max_axis: int):
    gyro = np.zeros(33)
    count = np.zeros(3, dtype=np.int32)
    factor = np.zeros(3 * max_axis)
    times = np.zeros(3 * max_axis)
    for ax, g in enumerate(profile.gyro):
        gyro[11 * ax:11 * ax + 11] = (g.arw_deg_sqrt_h, g.ma1_theta, g.bias_instability_deg_h, g.rrw_deg_h_sqrt_h,
                                      g.rate_ramp_deg_h_h, g.quantization_arcsec, g.bias_deg_h,
                                      g.turn_on_bias_sigma_deg_h, g.warmup_drift_deg_h, g.warmup_time_constant_s,
                                      g.scale_factor_ppm)
        comps = flicker_components(1.0, g.flicker_tau_min_s, g.flicker_tau_max_s)
        assert len(comps.correlation_times_s) <= max_axis
        count[ax] = len(comps.correlation_times_s)
        factor[ax * max_axis:ax * max_axis + count[ax]] = comps.sigma
        times[ax * max_axis:ax * max_axis + count[ax]] = comps.correlation_times_s
    accel = np.array([[a.vrw_m_s_sqrt_h, a.bias_m_s2, a.bias_sigma_m_s2, a.scale_factor_ppm] for a in profile.accel])
    return (gyro, count, factor, times, accel.ravel(), np.array(profile.gyro_misalignment_mrad, dtype=float).ravel(),
            np.array(profile.accel_misalignment_mrad, dtype=float).ravel())


_EVERY_TERM = ImuProfile(
    name="every-term", description="every error term at once",
    gyro=(GyroNoise(arw_deg_sqrt_h=0.02, ma1_theta=-0.3, bias_instability_deg_h=0.1, flicker_tau_min_s=5.0,
                    flicker_tau_max_s=500.0, rrw_deg_h_sqrt_h=0.05, rate_ramp_deg_h_h=3.0, quantization_arcsec=0.5,
                    bias_deg_h=1.0, turn_on_bias_sigma_deg_h=0.3, warmup_drift_deg_h=2.0,
                    warmup_time_constant_s=20.0, scale_factor_ppm=300.0),
          GyroNoise(arw_deg_sqrt_h=0.01, ma1_theta=0.0576, quantization_arcsec=2.0, scale_factor_ppm=-150.0),
          GyroNoise(bias_instability_deg_h=0.05, flicker_tau_min_s=10.0, flicker_tau_max_s=1e4, bias_deg_h=-0.5)),
    accel=(AccelNoise(vrw_m_s_sqrt_h=0.01, bias_m_s2=0.002, bias_sigma_m_s2=0.001, scale_factor_ppm=50.0),
           AccelNoise(vrw_m_s_sqrt_h=0.02), AccelNoise(bias_sigma_m_s2=0.003, scale_factor_ppm=-80.0)),
    gyro_misalignment_mrad=((0, 1.0, -0.5), (0.2, 0, 0.3), (-0.1, 0.4, 0)),
    accel_misalignment_mrad=((0, 0.5, 0), (0, 0, -0.2), (0.3, 0, 0)),
)


@pytest.mark.parametrize("profile", [_EVERY_TERM, get_profile("imu500"), get_profile("kvh1750"),
                                     get_profile("imu500-white"), get_profile("ideal")], ids=lambda p: p.name)
@pytest.mark.parametrize("fs", [100.0, 1000.0])
def test_c_imu_model_equals_imu_model_for_every_error_term(core, profile, fs):
    """A rotating, tilted unit (so scale factor and misalignment couple every axis), 3000 samples."""
    n, seed = 3000, 77
    t = (np.arange(n) + 0.5) / fs
    heading = 0.3 + 0.2 * np.sin(0.5 * t)
    rate = np.column_stack([0.001 * np.cos(t), -0.002 * np.sin(2 * t), 0.1 * np.cos(0.5 * t)])
    truth = ideal_imu(site.latitude(), 0.02 + 0 * t, -0.01 + 0 * t, heading, rate)
    ref = ImuModel(profile, fs, seed).generate(truth.gyro, truth.accel)
    gyro = np.empty((n, 3))
    accel = np.empty((n, 3))
    terms = _terms(profile, core.fc_test_max_gm_axis())
    tg, ta = np.ascontiguousarray(truth.gyro), np.ascontiguousarray(truth.accel)
    core.fc_test_imu(_p(terms[0]), terms[1].ctypes.data_as(ctypes.POINTER(ctypes.c_int)), _p(terms[2]),
                     _p(terms[3]), _p(terms[4]), _p(terms[5]), _p(terms[6]), fs, seed, n, _p(tg), _p(ta), _p(gyro),
                     _p(accel))
    scale_g = np.max(np.abs(ref.gyro), axis=0)
    scale_a = np.max(np.abs(ref.accel), axis=0)
    np.testing.assert_allclose(gyro, ref.gyro, rtol=1e-12, atol=1e-12 * float(scale_g.max()))
    np.testing.assert_allclose(accel, ref.accel, rtol=1e-12, atol=1e-12 * float(scale_a.max()))
    if profile.name == "every-term":
        assert float(scale_g.min()) > 10 * units.DEG_PER_H  # the comparison covers non-trivial values

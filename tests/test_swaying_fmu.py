"""Methods swaying and auto in the Gyrocompass FMU, and the FogImu's increments, in both builds.

The chain Platform -> FogImu -> Gyrocompass on the IMO dynamic motion (with and without the turning table):
both builds give the same numbers (1e-9); the FMU gives what the model (fogcompass.model.moving_base) gives on
the FogImu's increments at steps of 0.01, 0.1 and 1 s; auto is best, bit for bit, on a static base and the
swaying method once the base moves; unconnected increments are reported.
"""

import math

import numpy as np
import pytest

from fogcompass.fmu.cosim import chain_spec, run_system
from fogcompass.model import moving_base as mb
from fogcompass.model.noise import get_profile
from fogcompass.model.signals import DELTA_ANGLE, DELTA_VELOCITY, INCREMENT_NAMES

LAT_DEG = 21.0278
FS = 100.0
IMO = {"mode": "sway", "sway_roll_amplitude_deg": 5.0, "sway_roll_period_s": 6.0, "sway_pitch_amplitude_deg": 3.0,
       "sway_pitch_period_s": 7.5, "sway_yaw_amplitude_deg": 1.0, "sway_yaw_period_s": 20.0,
       "heave_amplitude_m": 0.5, "heave_period_s": 8.0, "surge_amplitude_m": 0.3, "surge_period_s": 12.0,
       "lever_arm_z_m": -2.3}
TABLE = {"table_mode": "continuous", "table_rate_deg_s": 6.0}
OUT = ("heading_deg", "heading_sigma_deg", "pitch_deg", "roll_deg", "aligned", "alignment_time_s", "static")


def _run(d, method, step, stop, platform, compass=None, connections=None, seed=0):
    spec = chain_spec(d, method=method, step=step, stop=stop, platform=platform, seed=seed,
                      compass={"update_interval_s": 0.0, **(compass or {})})
    spec.records = ([("platform", "heading_deg"), ("platform", "table_angle_deg"), ("imu", "samples_in_step"),
                     ("imu", "table_angle_deg")] + [("imu", n) for n in INCREMENT_NAMES]
                    + [("compass", n) for n in OUT + ("status_ok",)])
    if connections is not None:
        spec.connections = connections(spec.connections)
    return run_system(spec)


@pytest.mark.parametrize("platform", [IMO, {**IMO, **TABLE}], ids=["sway", "sway+table"])
def test_both_builds_give_the_same_numbers(nat, py, platform):
    a = _run(nat, "swaying", 0.1, 60.0, platform).to_structured()
    b = _run(py, "swaying", 0.1, 60.0, platform).to_structured()
    for k in a.dtype.names:
        assert np.allclose(a[k], b[k], rtol=0, atol=1e-9), (k, np.nanmax(np.abs(a[k] - b[k])))


@pytest.mark.parametrize("step,stop", [(0.01, 40.0), (0.1, 120.0), (1.0, 300.0)])
def test_the_fmu_gives_the_model_on_its_increments(nat, step, stop):
    res = _run(nat, "swaying", step, stop, {**IMO, **TABLE}).to_structured()
    model = mb.SwayingGyrocompass(math.radians(LAT_DEG), get_profile("imu500"), FS, position_sigma_m=0.5)
    checked = 0
    for row in res:
        m = int(row["imu.samples_in_step"])
        if m <= 0:
            continue
        model.push_block([row[f"imu.{s.name}"] for s in DELTA_ANGLE], [row[f"imu.{s.name}"] for s in DELTA_VELOCITY],
                         m)
        r = model.result(math.radians(row["imu.table_angle_deg"]))
        if r is None:
            continue
        assert abs(((row["compass.heading_deg"] - math.degrees(r.heading)) + 180) % 360 - 180) < 1e-9
        sigma = min(math.degrees(r.heading_sigma), 180.0)
        assert row["compass.heading_sigma_deg"] == pytest.approx(sigma, abs=1e-9)
        assert bool(row["compass.aligned"]) == r.aligned and bool(row["compass.static"]) == r.valid
        checked += 1
    assert checked > 0.9 * stop / step - 2
    final = res[-1]
    if stop >= 300:
        err = ((final["compass.heading_deg"] - final["platform.heading_deg"]) + 180) % 360 - 180
        assert final["compass.static"] == 1 and abs(err) < 3 * final["compass.heading_sigma_deg"]


def test_auto_is_best_on_a_static_base(nat):
    a = _run(nat, "auto", 1.0, 400.0, {}).to_structured()
    b = _run(nat, "best", 1.0, 400.0, {}).to_structured()
    for n in OUT:
        assert np.array_equal(a[f"compass.{n}"], b[f"compass.{n}"]), n
    assert a["compass.aligned"][-1] == 1


def test_auto_switches_to_swaying_on_a_moving_base(nat, py):
    for d in (nat, py):
        a = _run(d, "auto", 0.1, 200.0, IMO).to_structured()
        s = _run(d, "swaying", 0.1, 200.0, IMO).to_structured()
        # from the motion test's decision on, auto is the swaying method
        moved = np.flatnonzero(a["compass.heading_sigma_deg"] == s["compass.heading_sigma_deg"])
        assert moved.size and a["time"][moved[0]] < 10.0
        tail = a["time"] >= 40.0
        assert np.array_equal(a["compass.heading_deg"][tail], s["compass.heading_deg"][tail])
        assert a["compass.static"][-1] == 1  # the swaying model holds


def test_unconnected_increments_are_reported(nat, py):
    def drop(conns):
        return [c for c in conns if c[3] not in INCREMENT_NAMES]

    for d in (nat, py):
        res = _run(d, "swaying", 1.0, 60.0, IMO, connections=drop)
        assert any("delta_angle_*_rad" in msg for msg in map(str, res.logs["compass"])), res.logs["compass"]
        assert np.all(res["compass.heading_sigma_deg"] == 180.0) and not np.any(res["compass.aligned"])


def test_swaying_needs_a_noise_prior(nat, py):
    from fogcompass.fmu.cosim import CosimError

    for d in (nat, py):
        with pytest.raises(CosimError, match="noise prior"):
            _run(d, "swaying", 1.0, 5.0, IMO, compass={"noise_profile": "none"})


@pytest.mark.parametrize("method", ["swaying", "auto"])
def test_the_state_of_both_builds_continues_bit_for_bit(nat, py, tmp_path, method):
    from fmu_slave import Slave

    for d in (nat, py):
        s = Slave(d, "Gyrocompass", tmp_path, instance=f"{method}{d.name}").start(method=method,
                                                                                   update_interval_s=0.0)
        rng = np.random.default_rng(12)
        noise = rng.standard_normal((120, 6)) * np.array([1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3])

        def run(k0, k1):
            out = []
            for k in range(k0, k1):
                w = 0.05 * math.sin(k / 6.0)  # a roll sway [rad/s], one 1 s step at a time
                s.set(samples_in_step=100, accel_z_m_s2=-9.787, gyro_x_deg_h=math.degrees(w) * 3600.0,
                      delta_angle_x_rad=w + noise[k, 0], delta_angle_y_rad=noise[k, 1], delta_angle_z_rad=noise[k, 2],
                      delta_velocity_x_m_s=noise[k, 3], delta_velocity_y_m_s=noise[k, 4],
                      delta_velocity_z_m_s=-9.787 + noise[k, 5])
                s.fmu.doStep(float(k), 1.0)
                out.append(s.real("heading_deg", "heading_sigma_deg", "pitch_deg", "roll_deg"))
            return np.array(out)

        run(0, 60)
        state = s.fmu.getFMUstate()
        blob = s.fmu.serializeFMUstate(state)
        first = run(60, 120)
        s.fmu.setFMUstate(s.fmu.deSerializeFMUstate(blob))
        assert np.array_equal(first, run(60, 120))
        s.fmu.freeFMUstate(state)
        s.free()

"""fogcompass.model.signals: the signal contract, and that the CSV files, the FMU tables and the chain use it."""

import pytest

from fogcompass import datafile
from fogcompass.fmu import contract, cosim, swakf_fmu
from fogcompass.fmu.model_description import unit_type
from fogcompass.model import signals, units


def test_every_name_ends_with_its_unit_suffix():
    for s in (signals.TIME, *signals.IMU, *signals.PLATFORM):
        assert s.unit in units.UNITS, s
        assert s.name.endswith(signals.UNIT_SUFFIX[s.unit]), s
    assert signals.SAMPLES_IN_STEP.unit is None
    assert set(signals.UNIT_SUFFIX) <= set(units.UNITS)


def test_by_name_and_its_error():
    assert signals.by_name("gyro_x_deg_h") is signals.GYRO[0]
    with pytest.raises(KeyError, match="no signal 'gyro_w_deg_h'; known signals: time_s, gyro_x_deg_h"):
        signals.by_name("gyro_w_deg_h")


def test_the_csv_columns_are_the_signals():
    assert datafile.IMU_COLUMNS is signals.IMU_COLUMNS
    assert datafile.IMU_COLUMNS == ("time_s", "gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h",
                                    "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")
    # the rate suffixes a CSV column may carry, with their factors, from the unit table
    assert datafile._RATE_SUFFIXES == {"_deg_h": units.DEG_PER_H, "_deg_s": units.DEG_PER_S, "_rad_s": 1.0}
    assert datafile.column_scale_to_si("gyro_x_deg_h") == units.UNITS["deg/h"].factor
    with pytest.raises(datafile.DataFileError, match="expected a suffix of _deg_h, _deg_s, _rad_s"):
        datafile.column_scale_to_si("gyro_x_mrad_s")


def _ports(fmu, causality):
    return {v.name: v for v in contract.CONTRACTS[fmu] if v.causality == causality}


def test_the_fmu_ports_are_the_signals_with_their_units():
    plat_out, imu_in, imu_out = _ports("Platform", "output"), _ports("FogImu", "input"), _ports("FogImu", "output")
    gc_in, swakf_in = _ports("Gyrocompass", "input"), _ports("Swakf", "input")
    for s in signals.PLATFORM:
        assert plat_out[s.name].unit == s.unit and imu_in[s.name].unit == s.unit, s
    for s in signals.IMU:
        assert imu_out[s.name].unit == s.unit and gc_in[s.name].unit == s.unit, s
    for s in signals.GYRO:
        assert swakf_in[s.name].unit == s.unit, s
    assert list(imu_in) == list(signals.PLATFORM_NAMES) + [contract.TABLE_ENCODER]
    t = signals.TABLE_ANGLE
    assert plat_out[t.name].unit == imu_out[t.name].unit == gc_in[t.name].unit == imu_in[contract.TABLE_ENCODER].unit
    assert [n for n in imu_out if n in signals.IMU_NAMES] == list(signals.IMU_NAMES)
    assert signals.SAMPLES_IN_STEP.name in imu_out and signals.SAMPLES_IN_STEP.name in gc_in
    assert swakf_fmu._IN == signals.GYRO_NAMES


def test_the_contract_units_are_the_unit_table():
    assert contract.UNITS is units.UNITS
    for table in contract.CONTRACTS.values():
        for v in table:
            if v.unit is not None:
                assert v.unit in units.UNITS, v
                assert unit_type(v.unit).startswith("type_")


def test_the_chain_connects_the_signals():
    conns = cosim.CHAIN_CONNECTIONS
    assert [c for c in conns if c[0] == "platform"] == (
        [("platform", n, "imu", n) for n in signals.PLATFORM_NAMES]
        + [("platform", signals.TABLE_ANGLE.name, "imu", contract.TABLE_ENCODER)])
    assert [c for c in conns if c[0] == "imu"] == (
        [("imu", n, "compass", n) for n in signals.IMU_NAMES + signals.INCREMENT_NAMES
         + (signals.SAMPLES_IN_STEP.name, signals.TABLE_ANGLE.name)])
    for src, out, dst, inp in conns:  # every connection joins an output to an input (of the same name, but the
        # FogImu's encoder input, which it passes on as table_angle_deg with its samples)
        fmu = {"platform": "Platform", "imu": "FogImu", "compass": "Gyrocompass"}
        assert out in _ports(fmu[src], "output") and inp in _ports(fmu[dst], "input")

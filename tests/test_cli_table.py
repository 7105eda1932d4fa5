"""The command line of the turning table (issue 14): ``simulate --table`` writes ``table_angle_deg`` and the vehicle
truth, ``align --method indexed`` reads it; the static default is unchanged."""

import json
import math
import re

import numpy as np
import pytest

from fogcompass.cli import main
from fogcompass.datafile import IMU_COLUMNS, read_csv
from fogcompass.model import site, units
from fogcompass.model.gyrocompass import GyrocompassConfig, align
from fogcompass.model.noise import get_profile
from fogcompass.model.table import TableKind, TableSchedule

LAT = str(site.LATITUDE_DEG)
HEADING = 30.0
#: 150 s at 10 Hz: the indexed sigma is ARW-limited, 17.3-17.8' continuous and 18.1-18.7' four positions over
#: 200 seeds (error / sigma RMS 0.96 and 1.04 there); 10 Hz keeps a record at 1500 rows
RECORD = ["--noise-profile", "imu500", "--duration", "150", "--rate", "10", "--latitude", LAT,
          "--heading", str(HEADING)]
TABLES = {"continuous": ["--table", "continuous", "--table-rate", "6"],
          "positions": ["--table", "positions", "--table-positions", "4", "--dwell", "30", "--slew-rate", "10"]}
SEEDS = (0, 1, 2)
#: the bound on |error| of each seeded run, in its own sigma (the seeds above give at most 1.1 sigma)
K_SIGMA = 3.0


def _simulate(path, *extra, record=RECORD):
    assert main(["simulate", *record, *extra, "-o", str(path)]) == 0
    return path


def _align_json(capsys, path, *extra):
    capsys.readouterr()
    assert main(["align", str(path), "--latitude", LAT, "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def _error(capsys, argv):
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    """{(table, seed): path} of the seeded 150 s records on each table."""
    folder = tmp_path_factory.mktemp("table")
    return {(name, seed): _simulate(folder / f"{name}{seed}.csv", *argv, "--seed", str(seed))
            for name, argv in TABLES.items() for seed in SEEDS}


@pytest.mark.parametrize("table", sorted(TABLES))
def test_indexed_alignment_gives_the_vehicle_heading_within_its_sigma(records, capsys, table):
    for seed in SEEDS:
        out = _align_json(capsys, records[table, seed], "--method", "indexed")
        assert out["method"] == "indexed" and out["noise_prior"] == "imu500" and out["bias_prior_deg_h"] == 1.0
        assert out["true_heading_deg"] == HEADING  # the sidecar's truth is the vehicle's
        assert 15.0 < out["heading_sigma_deg"] * 60 < 21.0
        assert abs(out["heading_error_deg"]) < K_SIGMA * out["heading_sigma_deg"], (seed, out)


def test_the_column_is_the_encoder_reading_at_each_rows_time(records):
    for (name, _seed), path in records.items():
        data = read_csv(path)
        assert tuple(data.columns) == (*IMU_COLUMNS, "table_angle_deg")
        angle = data.column("table_angle_deg")
        assert np.all((angle >= 0.0) & (angle < 360.0))
        if name == "continuous":
            schedule = TableSchedule(TableKind.CONTINUOUS, rate=math.radians(6.0))
        else:
            schedule = TableSchedule(TableKind.POSITIONS, positions=4, dwell_s=30.0, slew_rate=math.radians(10.0))
        expected = np.degrees(schedule.angle(data.time_s)) % 360.0
        assert np.allclose(angle, expected, rtol=0, atol=1e-9)
        meta = json.loads(path.with_suffix(".json").read_text())
        assert meta["true_attitude_deg"]["heading"] == meta["true_vehicle_heading_deg"] == HEADING
        assert meta["table"]["mode"] == name and "table_angle_deg" in meta["columns"]
    assert set(np.unique(read_csv(records["positions", 0]).column("table_angle_deg")[:300])) == {0.0}


def test_the_cli_indexed_run_is_aligns_indexed_path(records, capsys):
    """With the default bias prior the command's result is :func:`align`'s with ``table_angle`` bit for bit."""
    path = records["continuous", 0]
    out = _align_json(capsys, path, "--method", "indexed")
    data = read_csv(path)
    gyro = np.column_stack([data.column(f"gyro_{a}_deg_h") for a in "xyz"]) * units.DEG_PER_H
    accel = np.column_stack([data.column(f"accel_{a}_m_s2") for a in "xyz"])
    cfg = GyrocompassConfig(latitude=site.latitude(), method="indexed", noise=get_profile("imu500").gyro[0])
    res = align(gyro, accel, data.sample_rate_hz, cfg, table_angle=np.radians(data.column("table_angle_deg")))
    assert out["heading_deg"] == math.degrees(res.heading)
    assert out["heading_sigma_deg"] == math.degrees(res.heading_sigma)
    tight = _align_json(capsys, path, "--method", "indexed", "--bias-prior", "0.01")
    assert tight["bias_prior_deg_h"] == 0.01 and tight["heading_sigma_deg"] != out["heading_sigma_deg"]


def test_align_json_keeps_its_keys(records, tmp_path, capsys):
    static = _align_json(capsys, _simulate(tmp_path / "s.csv", "--seed", "5"), "--method", "raw")
    indexed = _align_json(capsys, records["positions", 0], "--method", "indexed")
    assert set(static) <= set(indexed) and set(indexed) - set(static) == {"bias_prior_deg_h"}


@pytest.mark.parametrize("rate", ["20", "-20"])
def test_a_noise_free_fast_table_is_exact(tmp_path, capsys, rate):
    """20 deg/s at 10 Hz turns 2 deg per row: an angle read half a row off would be a 1 deg heading error."""
    ideal = ["--noise-profile", "ideal", "--duration", "120", "--rate", "10", "--latitude", LAT, "--heading", "123"]
    path = _simulate(tmp_path / "ideal.csv", "--table", "continuous", "--table-rate", rate, record=ideal)
    out = _align_json(capsys, path, "--method", "indexed", "--noise-profile", "imu500")
    assert abs(out["heading_error_deg"]) < 1e-6


def test_a_noise_free_tilted_vehicle_on_a_turning_table_is_exact(tmp_path, capsys):
    """The vehicle's vertical rate comes from the known vertical Earth rate, not from the z gyro minus the table
    rate (which a first sample without a rate, or a z scale-factor error, would bias by a fraction of 6 deg/s,
    -91' here through the 2 deg tilt before that was fixed)."""
    ideal = ["--noise-profile", "ideal", "--duration", "120", "--rate", "10", "--latitude", LAT, "--heading", "123",
             "--pitch", "2", "--roll", "-1"]
    path = _simulate(tmp_path / "tilt.csv", "--table", "continuous", "--table-rate", "6", record=ideal)
    out = _align_json(capsys, path, "--method", "indexed", "--noise-profile", "imu500")
    assert abs(out["heading_error_deg"]) < 1e-6


def _with_table_column(src, dst, cells):
    """``src``'s rows with a table_angle_deg column of ``cells`` (a function of the data row index)."""
    lines = src.read_text().splitlines()
    rows = [f"{line},{cells(i)}" for i, line in enumerate(lines[1:])]
    dst.write_text("\n".join([lines[0] + ",table_angle_deg", *rows]) + "\n")
    return dst


def test_the_missing_and_the_bad_table_angle_are_named(tmp_path, capsys):
    static = _simulate(tmp_path / "s.csv", "--seed", "5")
    err = _error(capsys, ["align", str(static), "--latitude", LAT, "--method", "indexed"])
    assert f"{static}: --method indexed needs the column table_angle_deg" in err
    nan = _with_table_column(static, tmp_path / "nan.csv", lambda i: "nan" if i == 7 else "0")
    err = _error(capsys, ["align", str(nan), "--latitude", LAT, "--method", "indexed", "--noise-profile", "imu500"])
    assert re.search(r"nan\.csv: row 9, column 'table_angle_deg': value 'nan' is not finite", err), err
    bad = _with_table_column(static, tmp_path / "bad.csv", lambda i: "9o" if i == 3 else "0")
    err = _error(capsys, ["align", str(bad), "--latitude", LAT, "--method", "indexed", "--noise-profile", "imu500"])
    assert "row 5, column 'table_angle_deg': '9o' is not a number" in err
    zero = _with_table_column(static, tmp_path / "zero.csv", lambda i: "0")
    err = _error(capsys, ["align", str(zero), "--latitude", LAT, "--method", "indexed", "--noise-profile", "none"])
    assert "--method indexed needs a noise prior" in err


def test_the_static_methods_take_a_constant_table_angle_and_refuse_a_turning_one(records, tmp_path, capsys):
    static = _simulate(tmp_path / "s.csv", "--seed", "5")
    turned = _with_table_column(static, tmp_path / "t.csv", lambda i: "90")
    imu = _align_json(capsys, static, "--method", "best")
    vehicle = _align_json(capsys, turned, "--method", "best", "--noise-profile", "imu500")
    assert vehicle["heading_deg"] == pytest.approx((imu["heading_deg"] - 90.0) % 360.0, abs=1e-9)
    assert vehicle["heading_sigma_deg"] == imu["heading_sigma_deg"]
    err = _error(capsys, ["align", str(records["continuous", 0]), "--latitude", LAT, "--method", "best"])
    assert "the table turns" in err and "use method indexed" in err
    err = _error(capsys, ["align", str(static), "--latitude", LAT, "--bias-prior", "0.1"])
    assert "--bias-prior is an option of --method indexed, not of --method best" in err


@pytest.mark.parametrize("extra,pattern", [
    (["--table", "positions", "--table-rate", "3"], "--table-rate 3 is an option of --table continuous, not of "
                                                    "--table positions"),
    (["--table", "continuous", "--dwell", "20"], "--dwell 20 is an option of --table positions, not of --table "
                                                 "continuous"),
    (["--slew-rate", "5"], "--slew-rate 5 is an option of --table positions, not of --table static"),
    (["--table", "positions", "--table-positions", "1"], "--table-positions 1: expected 2..360 positions"),
])
def test_table_options_that_do_not_fit_are_errors(tmp_path, capsys, extra, pattern):
    assert pattern in _error(capsys, ["simulate", *RECORD, *extra, "-o", str(tmp_path / "x.csv")])
    assert not (tmp_path / "x.csv").exists()


def test_the_help_lists_the_table_options_with_units(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for needle in ("--table {static,positions,continuous}", "--table-positions N", "--dwell S", "--slew-rate DEG_S",
                   "--table-rate DEG_S", "[deg/s]", "table_angle_deg"):
        assert needle in text, needle
    with pytest.raises(SystemExit):
        main(["align", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "indexed" in text and "--bias-prior DEG_H" in text and "[deg/h]" in text and "table_angle_deg" in text


def test_the_static_default_is_unchanged(tmp_path, capsys):
    args = ["--noise-profile", "imu500", "--duration", "20", "--rate", "100", "--latitude", LAT, "--heading", "10",
            "--pitch", "1", "--seed", "4"]
    a = _simulate(tmp_path / "a.csv", record=args)
    b = _simulate(tmp_path / "b.csv", "--table", "static", record=args)
    assert a.read_bytes() == b.read_bytes()
    assert a.with_suffix(".json").read_bytes() == b.with_suffix(".json").read_bytes()
    assert tuple(read_csv(a).columns) == IMU_COLUMNS
    assert "table" not in json.loads(a.with_suffix(".json").read_text())

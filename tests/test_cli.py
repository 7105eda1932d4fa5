"""Command-line tests on generated files, including the bad-input cases."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fogcompass.cli import main
from fogcompass.datafile import IMU_COLUMNS, read_csv
from fogcompass.model import earth, site, units


@pytest.fixture(scope="module")
def sim_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("sim") / "rec.csv"
    rc = main(["simulate", "--noise-profile", "imu500", "--duration", "600", "--rate", "100", "--latitude", str(site.LATITUDE_DEG),
               "--heading", "30", "--pitch", "1.5", "--roll", "-0.5", "--seed", "3", "-o", str(path)])
    assert rc == 0
    return path


def test_simulate_writes_columns_and_sidecar(sim_file):
    data = read_csv(sim_file)
    assert tuple(data.columns) == IMU_COLUMNS
    assert len(data) == 60_000
    assert data.sample_rate_hz == pytest.approx(100.0)
    meta = json.loads(sim_file.with_suffix(".json").read_text())
    assert meta["profile"] == "imu500" and meta["seed"] == 3
    assert meta["true_attitude_deg"] == {"heading": 30.0, "pitch": 1.5, "roll": -0.5}
    # the mean x gyro is the true Earth-rate component within the noise of a 10-min mean
    truth = earth.ideal_imu(site.latitude(), math.radians(-0.5), math.radians(1.5), math.radians(30.0))
    assert data.column("gyro_x_deg_h").mean() == pytest.approx(truth.gyro[0] / units.DEG_PER_H, abs=0.3)
    assert data.column("accel_z_m_s2").mean() == pytest.approx(truth.accel[2], abs=1e-3)


def test_simulate_ideal_is_exact_and_seeded(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    args = ["simulate", "--noise-profile", "ideal", "--duration", "2", "--rate", "10", "--latitude", "45",
            "--heading", "0"]
    assert main(args + ["-o", str(a)]) == 0
    assert main(args + ["-o", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    gx = read_csv(a).column("gyro_x_deg_h")
    assert gx == pytest.approx(np.full(20, earth.EARTH_RATE * math.cos(math.radians(45)) / units.DEG_PER_H), rel=1e-15)


def test_identify_json(sim_file, capsys, tmp_path):
    png = tmp_path / "acf.png"
    assert main(["identify", str(sim_file), "--column", "gyro_y_deg_h", "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("acf1", "ma1_theta", "ar_coefficients", "ar_constant", "suggested_model"):
        assert key in out
    assert len(out["ar_coefficients"]) == 5
    assert out["ma1_theta"] == pytest.approx(0.0576, abs=0.02)
    assert png.stat().st_size > 10_000


def test_identify_text_and_order(sim_file, capsys):
    assert main(["identify", str(sim_file), "--column", "gyro_x_deg_h", "--order", "3"]) == 0
    text = capsys.readouterr().out
    assert "ma1_theta" in text and "suggested_model" in text and "AR(3)" in text


def test_allan_json(sim_file, capsys, tmp_path):
    png = tmp_path / "allan.png"
    assert main(["allan", str(sim_file), "--column", "gyro_x_deg_h", "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("taus_s", "adev_deg_h", "arw_deg_sqrt_h", "bias_instability_deg_h", "rrw_deg_h_sqrt_h"):
        assert key in out
    assert len(out["taus_s"]) == len(out["adev_deg_h"]) > 5
    assert out["arw_deg_sqrt_h"] == pytest.approx(0.8523 / 60, rel=0.1)
    assert png.stat().st_size > 10_000


def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize("content,pattern", [
    ("time_s,gyro_x_deg_h\n0,1\n0.1,2\n0.2,abc\n", r"row 4, column 'gyro_x_deg_h': 'abc' is not a number"),
    ("time_s,gyro_x_deg_h\n0,1\n0.1,nan\n0.2,3\n", r"row 3, column 'gyro_x_deg_h': value 'nan' is not finite"),
    ("time_s,gyro_x_deg_h\n0,1\n0.2,2\n0.1,3\n", r"time_s must increase strictly; row 4"),
    ("time_s,gyro_y_deg_h\n0,1\n0.1,2\n0.2,3\n", r"missing column 'gyro_x_deg_h'"),
    ("time_s,gyro_x_deg_h\n0,1\n0.1\n", r"row 3 has 1 cells, header has 2"),
    ("", r"empty file"),
])
@pytest.mark.parametrize("command", ["identify", "allan"])
def test_bad_csv_is_one_line_exit_2(tmp_path, capsys, content, pattern, command):
    path = _write(tmp_path / "bad.csv", content)
    rc = main([command, str(path), "--column", "gyro_x_deg_h"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith(f"fogcompass {command}: error:")
    import re
    assert re.search(pattern, err), err


def test_missing_file_and_unitless_column(tmp_path, capsys):
    assert main(["allan", str(tmp_path / "none.csv"), "--column", "gyro_x_deg_h"]) == 2
    assert "no such file" in capsys.readouterr().err
    rows = "\n".join(f"{i * 0.1},{math.sin(i)}" for i in range(50))
    path = _write(tmp_path / "u.csv", "time_s,signal\n" + rows + "\n")
    assert main(["allan", str(path), "--column", "signal"]) == 2
    assert "does not name a rate unit" in capsys.readouterr().err


@pytest.mark.parametrize("argv,pattern", [
    (["simulate", "--noise-profile", "imu500", "--duration", "10", "--rate", "-1", "--latitude", "0", "--heading", "0",
      "-o", "x.csv"], r"argument --rate: '-1' must be > 0"),
    (["simulate", "--noise-profile", "nope", "--duration", "10", "--rate", "1", "--latitude", "0", "--heading", "0",
      "-o", "x.csv"], r"profile must be one of"),
    (["simulate", "--noise-profile", "imu500", "--duration", "10", "--rate", "1", "--latitude", "95", "--heading", "0",
      "-o", "x.csv"], r"outside \[-90, 90\]"),
    (["allan", "f.csv"], r"the following arguments are required: --column"),
    (["bogus"], r"invalid choice"),
])
def test_bad_arguments_exit_2_one_line_no_traceback(argv, pattern, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "fogcompass", *argv], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1, proc.stderr
    import re
    assert re.search(pattern, proc.stderr), proc.stderr


def test_every_subcommand_has_help(capsys):
    for cmd in ("simulate", "identify", "allan", "filter", "align", "evaluate", "demo"):
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        assert "usage: fogcompass " + cmd in capsys.readouterr().out


def test_filter_writes_filtered_columns(sim_file, tmp_path, capsys):
    out = tmp_path / "f.csv"
    assert main(["filter", str(sim_file), "--method", "swakf", "--window", "500", "--start", "60",
                 "--diagnostics", "-o", str(out)]) == 0
    data = read_csv(out)
    raw = read_csv(sim_file)
    for ax in "xyz":
        col = f"gyro_{ax}_deg_h"
        assert data.column(col).std() < 0.05 * raw.column(col).std()  # the filter smooths strongly
        assert f"{col}_r_hat" in data.columns and f"{col}_R_hat" in data.columns
    assert np.array_equal(data.column("accel_z_m_s2"), raw.column("accel_z_m_s2"))
    assert "SWAKF" in capsys.readouterr().out


def test_align_text_and_json(sim_file, capsys):
    assert main(["align", str(sim_file), "--latitude", str(site.LATITUDE_DEG), "--duration", "300"]) == 0
    text = capsys.readouterr().out
    for key in ("heading_deg", "heading_sigma_deg", "pitch_deg", "roll_deg", "aligned", "method", "formula"):
        assert key in text
    assert main(["align", str(sim_file), "--latitude", str(site.LATITUDE_DEG), "--method", "raw", "--formula", "acos", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "raw" and out["formula"] == "acos" and out["noise_prior"] == "imu500"
    assert abs(out["heading_error_deg"]) < 4 * out["heading_sigma_deg"]
    assert out["pitch_deg"] == pytest.approx(1.5, abs=0.01) and out["roll_deg"] == pytest.approx(-0.5, abs=0.01)
    assert len(out["acos_candidates_deg"]) == 2


def test_align_refuses_polar_latitude_and_too_long_duration(sim_file, capsys):
    assert main(["align", str(sim_file), "--latitude", "85"]) == 2
    assert "outside the usable range" in capsys.readouterr().err
    assert main(["align", str(sim_file), "--latitude", "21", "--duration", "9999"]) == 2
    assert "longer than the record" in capsys.readouterr().err


def test_evaluate_json(capsys):
    assert main(["evaluate", "--noise-profile", "imu500-white", "--headings", "10", "200", "--runs", "2",
                 "--durations", "30", "60", "--rate", "10", "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert cap.err.splitlines()[-1].startswith("runs [" + "#" * 30 + "] 4/4 ")  # the console progress bar
    assert [m["method"] for m in out["methods"]] == ["raw", "okf", "swakf", "best"]
    assert len(out["bound_deg"]) == 2 and out["bound_deg"][1] < out["bound_deg"][0]


# --- --noise-profile / --frame-profile, and --profile as their deprecated alias -----------------------------
@pytest.mark.parametrize("argv,dest,flag", [
    (["simulate", "--profile", "ideal", "--duration", "1", "--rate", "1", "--latitude", "0", "--heading", "0",
      "-o", "x.csv"], "noise_profile", "--noise-profile"),
    (["align", "f.csv", "--latitude", "0", "--profile", "ideal"], "noise_profile", "--noise-profile"),
    (["evaluate", "--profile=ideal"], "noise_profile", "--noise-profile"),
    (["record", "--port", "loop://", "--profile", "ideal", "-o", "x.fcrec"], "frame_profile", "--frame-profile"),
    (["replay", "x.fcrec", "--profile", "ideal", "-o", "x.csv"], "frame_profile", "--frame-profile"),
    (["emulate", "--profile", "ideal", "--pty"], "frame_profile", "--frame-profile"),
])
def test_the_deprecated_profile_alias_keeps_its_meaning_and_warns(capsys, argv, dest, flag):
    """--profile was the noise profile in simulate/align/evaluate and the frame profile in record/replay/emulate:
    it still is, with one warning line naming the new flag; the required flag is satisfied by it."""
    from fogcompass.cli import build_parser

    args = build_parser().parse_args(argv)
    assert getattr(args, dest) == "ideal"
    assert capsys.readouterr().err == f"fogcompass: --profile is deprecated here, use {flag}\n"
    new = [a.replace("--profile", flag) for a in argv]
    assert getattr(build_parser().parse_args(new), dest) == "ideal"
    assert capsys.readouterr().err == ""


def test_emulate_takes_both_profiles_and_help_hides_the_alias(capsys):
    from fogcompass.cli import build_parser

    args = build_parser().parse_args(["emulate", "--frame-profile", "kvh1750-a", "--noise-profile", "ideal", "--pty"])
    assert (args.frame_profile, args.noise_profile) == ("kvh1750-a", "ideal")
    for cmd, flag in (("simulate", "--noise-profile"), ("align", "--noise-profile"), ("evaluate", "--noise-profile"),
                      ("record", "--frame-profile"), ("replay", "--frame-profile"), ("emulate", "--frame-profile")):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = capsys.readouterr().out
        assert flag in text and "--profile" not in text, cmd


def test_a_missing_required_profile_names_the_new_flag(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--duration", "1", "--rate", "1", "--latitude", "0", "--heading", "0", "-o", "x.csv"])
    assert exc.value.code == 2
    assert "the following arguments are required: --noise-profile" in capsys.readouterr().err


def test_simulate_with_the_alias_writes_the_same_record(tmp_path, capsys):
    args = ["--duration", "2", "--rate", "10", "--latitude", "45", "--heading", "10", "--seed", "4"]
    assert main(["simulate", "--noise-profile", "imu500", *args, "-o", str(tmp_path / "a.csv")]) == 0
    assert main(["simulate", "--profile", "imu500", *args, "-o", str(tmp_path / "b.csv")]) == 0
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert capsys.readouterr().err == "fogcompass: --profile is deprecated here, use --noise-profile\n"


def test_cli_defaults_come_from_the_site_and_the_estimator_registry():
    from fogcompass.cli import build_parser
    from fogcompass.model import estimators, site

    ev = build_parser().parse_args(["evaluate"])
    assert (ev.noise_profile, ev.latitude, ev.rate) == (site.NOISE_PROFILE, site.LATITUDE_DEG, site.SAMPLE_RATE_HZ)
    assert ev.methods == list(estimators.names())
    em = build_parser().parse_args(["emulate", "--frame-profile", "kvh1750-a", "--pty"])
    assert (em.noise_profile, em.latitude) == (site.NOISE_PROFILE, site.LATITUDE_DEG)
    fi = build_parser().parse_args(["filter", "f.csv", "--method", "okf", "-o", "o.csv"])
    assert (fi.start, fi.window) == (site.SETTLING_S, round(site.SWAKF_WINDOW_S * site.SAMPLE_RATE_HZ))
    for argv in (["align", "f.csv", "--latitude", "0", "--method", "nope"], ["filter", "f.csv", "--method", "raw"]):
        with pytest.raises(SystemExit):
            build_parser().parse_args(argv)

"""Fault matrix of the command line: hostile values and files give exit 2, one line naming the problem, no data lost.

Every command of ``fogcompass --help`` is run in-process (``fogcompass.cli.main``) inside a scratch folder that
holds a simulated record with its sidecar, an older output file, a recording and its damaged variants, a folder,
an empty file and binary garbage.  Each error case checks

* the exit status (2) and that stderr is exactly one line ``fogcompass CMD: error: ...`` without a traceback;
* that the line names the problem (a regex: the parameter and the bound or budget, the file and the key);
* that nothing was lost or left behind: every file of the folder is byte-identical afterwards, no file appeared
  (no ``.part`` temporary, no half output).

The second half holds the regression tests of issue 12 items 4 and 5 (atomic outputs under an interrupted or
failing writer, the cut-file check, replay of a recording with a corrupt length field, record's refusal to
overwrite) and the library checks behind the command line (FilterConfig, the Swakf FMU, the Monte Carlo budget).
"""

import io
import json
import math
import re
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from fogcompass.cli import main
from fogcompass.datafile import DataFileError, read_csv
from fogcompass.hw.profiles import encode_frame, load_profile
from fogcompass.hw.recorder import Recorder, read_recording

KVH = load_profile("kvh1750-a")
#: one record of the test recording: 10 frames of 36 bytes behind a 12-byte record header
RECORD_BYTES = 12 + 10 * 36
PREVIOUS_OUTPUT = b"time_s,gyro_x_deg_h\n0,1\n0.1,2\n"


# --- the scratch folder -------------------------------------------------------------------------------------
def _frames(n):
    return [encode_frame(KVH, [1e-7, 2e-7, 3e-7], [0.0, 0.0, -1.0], sequence=k, temperature=25.0) for k in range(n)]


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """Bytes of every file of the scratch folder, made once: a 300 s record at 10 Hz and a 20-record recording."""
    d = tmp_path_factory.mktemp("faults_src")
    assert main(["simulate", "--noise-profile", "imu500", "--duration", "300", "--rate", "10", "--latitude", "21",
                 "--heading", "30", "--seed", "7", "-o", str(d / "rec.csv")]) == 0
    frames = _frames(200)
    with Recorder(d / "good.fcrec", KVH.name, start_time=1000.0) as rec:
        for k in range(20):
            rec.write(1000.0 + 0.01 * k, b"".join(frames[10 * k:10 * k + 10]))
    with Recorder(d / "head.fcrec", KVH.name, start_time=1000.0):
        pass
    good = (d / "good.fcrec").read_bytes()
    off = read_recording(d / "good.fcrec")._data_offset
    csv_bytes = (d / "rec.csv").read_bytes()
    lines = csv_bytes.split(b"\n")
    rng = np.random.default_rng(12)
    files = {
        "in.csv": csv_bytes,
        "in.json": (d / "rec.json").read_bytes(),
        "out.csv": PREVIOUS_OUTPUT,
        "cut.csv": b"\n".join(lines[:60]) + b"\n" + lines[60][:25],  # the last row has no line end
        "empty.csv": b"",
        "garbage.csv": rng.bytes(4000),
        "nul.csv": b"time_s,gyro_x_deg_h\n0,\x001\n0.1,2\n",
        "nan.csv": b"time_s,gyro_x_deg_h\n" + b"".join(b"%g,%s\n" % (0.1 * i, b"nan" if i == 7 else b"1")
                                                      for i in range(20)),
        "inf.csv": b"time_s,gyro_x_deg_h\n" + b"".join(b"%g,%s\n" % (0.1 * i, b"-inf" if i == 9 else b"1")
                                                      for i in range(20)),
        "gyro_only.csv": b"time_s,gyro_x_deg_h\n" + b"".join(b"%g,%g\n" % (0.1 * i, math.sin(i)) for i in range(50)),
        "no_gyro.csv": b"time_s,temp_degc\n" + b"".join(b"%g,%g\n" % (0.1 * i, 20 + math.sin(i)) for i in range(50)),
        "good.fcrec": good,
        "old.fcrec": good,
        "head.fcrec": (d / "head.fcrec").read_bytes(),
        "empty.fcrec": b"",
        "garbage.fcrec": rng.bytes(3000),
        "corrupt_len.fcrec": _patch(good, off + 5 * RECORD_BYTES, "<I", 0xFFFFFF),
        "trunc.fcrec": good[:-100],
        "hdrcut.fcrec": good[:15],
        "version.fcrec": _patch(good, 8, "<H", 7),
        "nanstart.fcrec": _patch(good, 12, "<d", float("nan")),
        "sys.txt": b"fmu a in.csv\nstop 10\nstep 1\n",
        "garbage.toml": rng.bytes(500),
    }
    return files


def _patch(data, offset, fmt, value):
    b = bytearray(data)
    struct.pack_into(fmt, b, offset, value)
    return bytes(b)


@pytest.fixture
def ws(tmp_path, sources, monkeypatch):
    """The scratch folder, as the current directory (relative outputs land in it too)."""
    for name, content in sources.items():
        (tmp_path / name).write_bytes(content)
    (tmp_path / "adir").mkdir()
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _snapshot(folder):
    """Every path under ``folder`` with its bytes (None for a folder)."""
    return {str(p.relative_to(folder)): (None if p.is_dir() else p.read_bytes()) for p in sorted(folder.rglob("*"))}


def _run(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse errors exit from inside main
        return exc.code


def _check_one_line_error(err, command, pattern):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"fogcompass {command}: error: "), err
    assert "Traceback" not in err
    assert re.search(pattern, lines[0]), lines[0]


# --- the error matrix ---------------------------------------------------------------------------------------
SIM = ["simulate", "--noise-profile", "imu500", "--latitude", "21", "--heading", "0"]
EVAL = ["evaluate", "--noise-profile", "imu500-white", "--headings", "0", "--runs", "1", "--methods", "raw"]
EMU = ["emulate", "--frame-profile", "kvh1750-a", "--pty", "--duration", "0.1"]
REC = ["record", "--frame-profile", "kvh1750-a", "--duration", "0.2"]
NOPE = "/dev/ttyNOPE"

#: (id, argv, regex on the error line, files written over the scratch folder's before the run)
CASES = [
    # simulate: sizes, bounds, sidecar and output folder
    ("sim-duration-1e15", SIM + ["--duration", "1e15", "--rate", "100", "-o", "out.csv"],
     r"--duration 1e\+15 s at --rate 100 Hz is 1e\+17 rows, about [\d.e+]+ GB of CSV; .* GB free", {}),
    ("sim-overflow", SIM + ["--duration", "1e300", "--rate", "1e300", "-o", "out.csv"],
     r"duration_s \* sample_rate_hz = 1e\+300 s x 1e\+300 Hz is not a finite number of samples", {}),
    ("sim-duration-nan", SIM + ["--duration", "nan", "--rate", "10", "-o", "out.csv"],
     r"argument --duration: 'nan' is not a finite number", {}),
    ("sim-duration-inf", SIM + ["--duration", "inf", "--rate", "10", "-o", "out.csv"],
     r"argument --duration: 'inf' is not a finite number", {}),
    ("sim-duration-negative", SIM + ["--duration", "-1", "--rate", "10", "-o", "out.csv"],
     r"argument --duration: '-1' must be > 0", {}),
    ("sim-duration-zero", SIM + ["--duration", "0", "--rate", "10", "-o", "out.csv"],
     r"argument --duration: '0' must be > 0", {}),
    ("sim-rate-tiny", SIM + ["--duration", "10", "--rate", "1e-300", "-o", "out.csv"],
     r"must give at least one sample, got 10\.0 s at 1e-300 Hz", {}),
    ("sim-heading-huge", ["simulate", "--noise-profile", "imu500", "--latitude", "21", "--heading", "1e300",
                          "--duration", "10", "--rate", "10", "-o", "out.csv"],
     r"argument --heading: '1e300' is outside \[-360, 360\] deg", {}),
    ("sim-seed-2**64", SIM + ["--duration", "10", "--rate", "10", "--seed", str(2**64), "-o", "out.csv"],
     r"argument --seed: '18446744073709551616' is not a seed in 0 \.\. 2\*\*64-1", {}),
    ("sim-profile", ["simulate", "--noise-profile", "nope", "--latitude", "21", "--heading", "0", "--duration", "10",
                     "--rate", "10", "-o", "out.csv"], r"profile must be one of .*got 'nope'", {}),
    ("sim-output-is-sidecar", SIM + ["--duration", "10", "--rate", "10", "-o", "in.json"],
     r"in\.json: the output would be overwritten by its own JSON sidecar", {}),
    ("sim-output-folder", SIM + ["--duration", "10", "--rate", "10", "-o", "adir"],
     r"adir: cannot write \(is a directory, not a file to write\); nothing was replaced", {}),
    ("sim-output-under-file", SIM + ["--duration", "10", "--rate", "10", "-o", "in.csv/x.csv"],
     r"in\.csv/x\.csv: cannot write \(in\.csv is a file, not a folder\)", {}),
    # identify / allan: unusable files and arguments
    ("identify-empty", ["identify", "empty.csv", "--column", "gyro_x_deg_h"], r"empty\.csv: empty file", {}),
    ("identify-garbage", ["identify", "garbage.csv", "--column", "gyro_x_deg_h"],
     r"garbage\.csv: not a readable CSV file", {}),
    ("identify-folder", ["identify", "adir", "--column", "gyro_x_deg_h"], r"adir: is a directory, expected a CSV", {}),
    ("identify-missing", ["identify", "none.csv", "--column", "gyro_x_deg_h"], r"none\.csv: no such file", {}),
    ("identify-cut", ["identify", "cut.csv", "--column", "gyro_x_deg_h"],
     r"cut\.csv: row 61 has no line end, so the file may be cut short", {}),
    ("identify-column", ["identify", "in.csv", "--column", "nope"], r"in\.csv: missing column 'nope'", {}),
    ("identify-order-huge", ["identify", "in.csv", "--column", "gyro_x_deg_h", "--order", "99999999999"],
     r"order must be < len\(x\).*order=99999999999 with len\(x\)=3000", {}),
    ("identify-nlags-huge", ["identify", "in.csv", "--column", "gyro_x_deg_h", "--nlags", "99999999999"],
     r"x must be longer than nlags.*nlags=99999999999", {}),
    ("identify-nlags-zero", ["identify", "in.csv", "--column", "gyro_x_deg_h", "--nlags", "0"],
     r"argument --nlags: '0' must be >= 1", {}),
    ("identify-plot-is-input", ["identify", "in.csv", "--column", "gyro_x_deg_h", "--plot", "in.csv"],
     r"--plot in\.csv: is the input file in\.csv", {}),
    ("identify-plot-format", ["identify", "in.csv", "--column", "gyro_x_deg_h", "--plot", "fig.csv"],
     r"--plot fig\.csv: Format 'csv' is not supported", {}),
    ("allan-unitless", ["allan", "in.csv", "--column", "accel_z_m_s2"],
     r"column 'accel_z_m_s2' does not name a rate unit", {}),
    ("allan-nul", ["allan", "nul.csv", "--column", "gyro_x_deg_h"],
     r"nul\.csv: row 2, column 'gyro_x_deg_h': '\\x001' is not a number", {}),
    ("allan-nan-cell", ["allan", "nan.csv", "--column", "gyro_x_deg_h"],
     r"nan\.csv: row 9, column 'gyro_x_deg_h': value 'nan' is not finite", {}),
    ("allan-inf-cell", ["allan", "inf.csv", "--column", "gyro_x_deg_h"],
     r"inf\.csv: row 11, column 'gyro_x_deg_h': value '-inf' is not finite", {}),
    ("allan-plot-is-input", ["allan", "in.csv", "--column", "gyro_x_deg_h", "--plot", "./in.csv"],
     r"--plot \./in\.csv: is the input file in\.csv", {}),
    # filter: N_start and N_window against the record, the output against the input
    ("filter-start-1e18", ["filter", "in.csv", "--method", "swakf", "--start", "1e18", "-o", "out.csv"],
     r"--start 1e\+18 s is not shorter than the record \(300 s\): the SWAKF would never adapt", {}),
    ("filter-start-nan", ["filter", "in.csv", "--method", "swakf", "--start", "nan", "-o", "out.csv"],
     r"argument --start: 'nan' is not a finite number", {}),
    ("filter-start-negative", ["filter", "in.csv", "--method", "swakf", "--start", "-5", "-o", "out.csv"],
     r"argument --start: '-5' must be > 0", {}),
    ("filter-window-huge", ["filter", "in.csv", "--method", "swakf", "--start", "60", "--window",
                            "99999999999999999999", "-o", "out.csv"],
     r"--window 99999999999999999999 samples is not shorter than the record \(3000 samples\)", {}),
    ("filter-window-one", ["filter", "in.csv", "--method", "okf", "--window", "1", "-o", "out.csv"],
     r"--window 1: the Sage window needs at least 2 samples", {}),
    ("filter-window-negative", ["filter", "in.csv", "--method", "swakf", "--window", "-5", "-o", "out.csv"],
     r"argument --window: '-5' must be >= 1", {}),
    ("filter-window-nan", ["filter", "in.csv", "--method", "swakf", "--window", "nan", "-o", "out.csv"],
     r"argument --window: 'nan' is not an integer", {}),
    ("filter-output-is-input", ["filter", "in.csv", "--method", "okf", "-o", "in.csv"],
     r"-o in\.csv: is the input file in\.csv; writing it would destroy the input", {}),
    ("filter-output-is-sidecar", ["filter", "in.csv", "--method", "okf", "-o", "./in.json"],
     r"-o \./in\.json: is the sidecar of the input in\.json", {}),
    ("filter-output-folder", ["filter", "in.csv", "--method", "okf", "-o", "adir"],
     r"adir: is a directory, not a file to write", {}),
    ("filter-column", ["filter", "in.csv", "--method", "okf", "--column", "gyro_q_deg_h", "-o", "out.csv"],
     r"in\.csv: no column 'gyro_q_deg_h'", {}),
    ("filter-no-gyro", ["filter", "no_gyro.csv", "--method", "okf", "-o", "out.csv"],
     r"no_gyro\.csv: no gyro_\* column to filter", {}),
    ("filter-cut", ["filter", "cut.csv", "--method", "okf", "-o", "out.csv"], r"cut\.csv: row 61 has no line end", {}),
    # align: settling, the cut file, the sidecar next to the CSV
    ("align-settling-1e18-okf", ["align", "in.csv", "--latitude", "21", "--method", "okf", "--settling", "1e18"],
     r"--settling 1e\+18 s is longer than the alignment time \(300 s\)", {}),
    ("align-settling-1e18-swakf", ["align", "in.csv", "--latitude", "21", "--method", "swakf", "--settling",
                                   "1e18"], r"--settling 1e\+18 s is longer than the alignment time", {}),
    ("align-settling-beyond-duration", ["align", "in.csv", "--latitude", "21", "--duration", "100", "--settling",
                                        "150"], r"--settling 150 s is longer than the alignment time \(100 s\)", {}),
    ("align-settling-nan", ["align", "in.csv", "--latitude", "21", "--settling", "nan"],
     r"argument --settling: 'nan' is not a finite number", {}),
    ("align-settling-negative", ["align", "in.csv", "--latitude", "21", "--settling", "-1"],
     r"argument --settling: '-1' must be > 0", {}),
    ("align-cut", ["align", "cut.csv", "--latitude", "21"], r"cut\.csv: row 61 has no line end", {}),
    ("align-duration", ["align", "in.csv", "--latitude", "21", "--duration", "9999"],
     r"--duration 9999 s is longer than the record", {}),
    ("align-polar", ["align", "in.csv", "--latitude", "85"], r"outside the usable range", {}),
    ("align-no-accel", ["align", "gyro_only.csv", "--latitude", "21"],
     r"gyro_only\.csv: missing column\(s\) gyro_y_deg_h, gyro_z_deg_h, accel_x_m_s2", {}),
    ("align-profile", ["align", "in.csv", "--latitude", "21", "--noise-profile", "nope"], r"profile must be one of", {}),
    ("sidecar-list", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: the sidecar must be a JSON object, got a JSON array", {"in.json": b"[1, 2]\n"}),
    ("sidecar-string", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: the sidecar must be a JSON object, got a JSON string", {"in.json": b'"abc"\n'}),
    ("sidecar-heading-string", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: key 'true_attitude_deg\.heading' must be a finite number of degrees .*got string \"north\"",
     {"in.json": b'{"true_attitude_deg": {"heading": "north"}}'}),
    ("sidecar-heading-nan", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: key 'true_attitude_deg\.heading' must be a finite number .*got nan",
     {"in.json": b'{"true_attitude_deg": {"heading": NaN}}'}),
    ("sidecar-heading-inf", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: key 'true_attitude_deg\.heading' must be a finite number .*got inf",
     {"in.json": b'{"true_attitude_deg": {"heading": 1e400}}'}),
    ("sidecar-heading-null", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: key 'true_attitude_deg\.heading' must be a finite number .*got null",
     {"in.json": b'{"true_attitude_deg": {"heading": null}}'}),
    ("sidecar-heading-missing", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: key 'true_attitude_deg\.heading' is missing", {"in.json": b'{"true_attitude_deg": {"pitch": 0}}'}),
    ("sidecar-pitch-nan", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: key 'true_attitude_deg\.pitch' must be a finite number .*got -inf",
     {"in.json": b'{"true_attitude_deg": {"heading": 30, "pitch": -Infinity}}'}),
    ("sidecar-attitude-number", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: key 'true_attitude_deg' must be an object", {"in.json": b'{"true_attitude_deg": 5}'}),
    ("sidecar-profile-number", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: key 'profile' must be a profile name \(a string\), got 5", {"in.json": b'{"profile": 5}'}),
    ("sidecar-not-json", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: unreadable sidecar, not JSON", {"in.json": b"{'profile': imu500"}),
    ("sidecar-binary", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: unreadable sidecar, not UTF-8 text", {"in.json": b"\xff\xfe\x00\x01"}),
    ("sidecar-folder", ["align", "in.csv", "--latitude", "21"],
     r"in\.json: the sidecar of in\.csv is not a regular file", {"in.json": None}),
    # evaluate: the memory budget computed before anything is allocated
    ("evaluate-rate-1e9", EVAL + ["--rate", "1e9", "--durations", "60"],
     r"of 6e\+10 samples \(--rate 1e\+09 Hz x the longest --durations 60 s\) on 1 worker\(s\) need about "
     r"[\d.e+]+ GiB, more than the 2 GiB budget", {}),
    ("evaluate-durations-huge", EVAL + ["--rate", "10", "--durations", "1e300"],
     r"--rate 10 Hz x --durations up to 1e\+300 s is 1e\+301 samples per run, not a countable record", {}),
    ("evaluate-durations-short", EVAL + ["--rate", "10", "--durations", "1e-6"],
     r"--durations 1e-06 s at --rate 10 Hz is 0 sample\(s\); an alignment needs at least 4", {}),
    ("evaluate-runs-huge", EVAL[:-4] + ["--methods", "raw", "--runs", "99999999999999", "--rate", "10",
                                        "--durations", "10"],
     r"99999999999999 run\(s\) .* need about [\d.e+]+ GiB, more than the 2 GiB budget", {}),
    ("evaluate-workers-huge", EVAL + ["--rate", "10", "--durations", "10", "--workers", "99999"],
     r"--workers 99999 is more than \d+ \(4 per CPU of this machine, at least 8\)", {}),
    ("evaluate-headings-huge", EVAL[:3] + ["--headings", "1e300", "--runs", "1"],
     r"argument --headings: '1e300' is outside \[-360, 360\] deg", {}),
    ("evaluate-rate-nan", EVAL + ["--rate", "nan"], r"argument --rate: 'nan' is not a finite number", {}),
    ("evaluate-latitude", EVAL + ["--latitude", "89", "--rate", "10", "--durations", "10"],
     r"latitude_deg = 89 is outside the usable range", {}),
    ("evaluate-profile", ["evaluate", "--noise-profile", "nope", "--runs", "1"], r"profile must be one of", {}),
    # emulate: the rate bound and the ports
    ("emulate-rate-1e9", EMU + ["--rate", "1e9"], r"argument --rate: '1e9' is above the emulator's 100000 Hz limit",
     {}),
    ("emulate-rate-1e300", EMU + ["--rate", "1e300"], r"argument --rate: '1e300' is above the emulator's", {}),
    ("emulate-rate-nan", EMU + ["--rate", "nan"], r"argument --rate: 'nan' is not a finite number", {}),
    ("emulate-rate-negative", EMU + ["--rate=-5"], r"argument --rate: '-5' must be > 0", {}),
    ("emulate-rate-zero", EMU + ["--rate", "0"], r"argument --rate: '0' must be > 0", {}),
    ("emulate-rate-inf", EMU + ["--rate", "inf"], r"argument --rate: 'inf' is not a finite number", {}),
    ("emulate-heading", EMU + ["--heading", "1e300"], r"argument --heading: '1e300' is outside \[-360, 360\]", {}),
    ("emulate-noise-profile", EMU + ["--noise-profile", "nope"], r"profile must be one of .*got 'nope'", {}),
    ("emulate-frame-profile", ["emulate", "--frame-profile", "nope", "--pty", "--duration", "0.1"],
     r"profile 'nope' is neither a built-in profile", {}),
    ("emulate-profile-garbage", ["emulate", "--frame-profile", "garbage.toml", "--pty", "--duration", "0.1"],
     r"garbage\.toml: cannot read the profile file", {}),
    ("emulate-missing-port", ["emulate", "--frame-profile", "kvh1750-a", "--port", NOPE, "--duration", "0.1"],
     r"cannot open '/dev/ttyNOPE'", {}),
    ("emulate-pause", EMU + ["--pause-every", "1", "--pause-s", "2"], r"pause_s = 2\.0 must be shorter than", {}),
    ("emulate-probability", EMU + ["--bit-flip-rate", "2"], r"'2' is not a probability in \[0, 1\]", {}),
    # replay: damaged recordings are refused (naming the loss) unless --allow-partial; the input is never overwritten
    ("replay-corrupt-length", ["replay", "corrupt_len.fcrec", "-o", "out.csv"],
     r"corrupt_len\.fcrec: partial recording: 372 corrupt bytes skipped at 1 place\(s\); its 19 valid records "
     r"\(6840 bytes\) replay with --allow-partial", {}),
    ("replay-truncated", ["replay", "trunc.fcrec", "-o", "out.csv"],
     r"trunc\.fcrec: partial recording: a cut final record of 272 bytes", {}),
    ("replay-empty", ["replay", "empty.fcrec", "-o", "out.csv"], r"empty\.fcrec: not a fogcompass recording", {}),
    ("replay-garbage", ["replay", "garbage.fcrec", "-o", "out.csv"], r"garbage\.fcrec: not a fogcompass recording",
     {}),
    ("replay-header-cut", ["replay", "hdrcut.fcrec", "-o", "out.csv"], r"hdrcut\.fcrec: header cut short", {}),
    ("replay-version", ["replay", "version.fcrec", "-o", "out.csv"], r"version\.fcrec: format version 7", {}),
    ("replay-nan-start", ["replay", "nanstart.fcrec", "-o", "out.csv"],
     r"nanstart\.fcrec: corrupt header: start time nan is not finite", {}),
    ("replay-header-only", ["replay", "head.fcrec", "-o", "out.csv"],
     r"head\.fcrec: no frame decoded with profile kvh1750-a \(0 bytes", {}),
    ("replay-wrong-profile", ["replay", "good.fcrec", "--frame-profile", "stim300-93", "-o", "out.csv"],
     r"good\.fcrec: no frame decoded with profile stim300-93 \(7200 bytes, \d+ checksum failures", {}),
    ("replay-output-is-input", ["replay", "good.fcrec", "-o", "good.fcrec"],
     r"-o good\.fcrec: is the recording good\.fcrec", {}),
    ("replay-folder", ["replay", "adir", "-o", "out.csv"], r"adir: cannot open \(Is a directory\)", {}),
    ("replay-missing", ["replay", "none.fcrec", "-o", "out.csv"], r"none\.fcrec: cannot open", {}),
    ("replay-rate", ["replay", "good.fcrec", "--rate", "1e300", "-o", "out.csv"],
     r"argument --rate: '1e300' is outside 0\.001 \.\. 1e6 Hz", {}),
    ("replay-output-folder", ["replay", "good.fcrec", "-o", "adir"], r"adir: is a directory, not a file to write",
     {}),
    # record: an existing recording is never replaced by a failed run
    ("record-exists", REC + ["--port", NOPE, "-o", "old.fcrec"],
     r"old\.fcrec: exists; choose another file, or --overwrite it", {}),
    ("record-overwrite-missing-port", REC + ["--port", NOPE, "-o", "old.fcrec", "--overwrite"],
     r"cannot open /dev/ttyNOPE.*; old\.fcrec left as it was", {}),
    ("record-append-missing-port", REC + ["--port", NOPE, "-o", "old.fcrec", "--append"],
     r"cannot open /dev/ttyNOPE.*; old\.fcrec left as it was", {}),
    ("record-new-missing-port", REC + ["--port", NOPE, "-o", "new.fcrec"], r"cannot open /dev/ttyNOPE", {}),
    ("record-both-modes", REC + ["--port", NOPE, "-o", "old.fcrec", "--overwrite", "--append"],
     r"--overwrite and --append exclude each other", {}),
    ("record-append-none", REC + ["--port", NOPE, "-o", "none.fcrec", "--append"],
     r"none\.fcrec: --append needs an existing recording", {}),
    ("record-output-folder", REC + ["--port", "loop://", "-o", "adir", "--overwrite"],
     r"adir: is a directory, not a recording file", {}),
    ("record-append-other-profile", ["record", "--frame-profile", "stim300-93", "--duration", "0.2", "--port", "loop://",
                                     "-o", "old.fcrec", "--append"],
     r"old\.fcrec: is a recording of profile 'kvh1750-a'; cannot append 'stim300-93'", {}),
    ("record-duration-nan", REC[:3] + ["--duration", "nan", "--port", NOPE, "-o", "new.fcrec"],
     r"argument --duration: 'nan' is not a finite number", {}),
    # cosim, scenario, demo, build-fmus
    ("cosim-garbage", ["cosim", "garbage.csv"], r"garbage\.csv: not a text system file", {}),
    ("cosim-csv", ["cosim", "in.csv"], r"in\.csv: line 1: unknown statement", {}),
    ("cosim-missing", ["cosim", "none.txt"], r"none\.txt: cannot read", {}),
    ("cosim-output-is-input", ["cosim", "sys.txt", "-o", "sys.txt"], r"-o sys\.txt: is the system file sys\.txt", {}),
    ("cosim-steps", ["cosim", "sys.txt", "--stop", "1e300", "--step", "1e-300"],
     r"1e\+300 s at step 1e-300 s is inf communication steps, not a countable run", {}),
    ("cosim-ssp-not-zip", ["cosim", "x.ssp"], r"x\.ssp: not an SSP archive", {"x.ssp": b"PK\x03\x04 broken"}),
    # export-ssp: everything that needs no FMU is checked before any FMU is built (nothing appears)
    ("export-ssp-chain", ["export-ssp", "nope", "-o", "x.ssp"], r"nope: neither a chain \(static, turntable", {}),
    ("export-ssp-suffix", ["export-ssp", "static", "-o", "x.zip"], r"-o x\.zip: an SSP archive ends in \.ssp", {}),
    ("export-ssp-set-form", ["export-ssp", "static", "-o", "x.ssp", "--set", "platform.heading0_deg"],
     r"--set platform\.heading0_deg: expected ALIAS\.VARIABLE=VALUE", {}),
    ("export-ssp-set-alias", ["export-ssp", "static", "-o", "x.ssp", "--set", "plat.heading0_deg=1"],
     r"the system has no FMU 'plat' \(it has platform, imu, compass\)", {}),
    ("export-ssp-set-variable", ["export-ssp", "static", "-o", "x.ssp", "--set", "platform.headng0_deg=1"],
     r"Platform has no variable 'headng0_deg'", {}),
    ("export-ssp-set-output", ["export-ssp", "static", "-o", "x.ssp", "--set", "platform.heading_deg=120"],
     r"Platform\.heading_deg is an output; a parameter set of the file sets parameters and inputs only "
     r"\(libcosim's SSP loader refuses others\); its start value follows the parameter platform\.heading0_deg", {}),
    ("export-ssp-set-range", ["export-ssp", "static", "-o", "x.ssp", "--set", "imu.latitude_deg=100"],
     r"--set imu\.latitude_deg=100: out of range \[-90\.0, 90\.0\] deg", {}),
    ("export-ssp-set-type", ["export-ssp", "static", "-o", "x.ssp", "--set", "imu.seed=1.5"],
     r"--set imu\.seed: value '1\.5' is not a valid Integer", {}),
    ("export-ssp-set-nan", ["export-ssp", "static", "-o", "x.ssp", "--set", "platform.heading0_deg=nan"],
     r"platform\.heading0_deg=nan: not a finite number", {}),
    ("export-ssp-set-choice", ["export-ssp", "static", "-o", "x.ssp", "--set", "imu.noise_profile=imu2000"],
     r"expected one of ideal, imu500", {}),
    ("export-ssp-step", ["export-ssp", "static", "-o", "x.ssp", "--stop", "1e300", "--step", "1e-300"],
     r"not a countable run", {}),
    ("export-ssp-system", ["export-ssp", "garbage.csv", "-o", "x.ssp"], r"garbage\.csv: not a text system file", {}),
    ("export-ssp-fmu-dir", ["export-ssp", "static", "-o", "x.ssp", "--fmu-dir", "in.csv"],
     r"--fmu-dir in\.csv: exists and is not a folder", {}),
    ("scenario-name", ["scenario", "run", "nope", "-o", "sc"], r"scenario must be one of", {}),
    ("scenario-output-file", ["scenario", "run", "noise_table", "--quick", "-o", "in.csv"],
     r"-o in\.csv: exists and is not a folder", {}),
    ("scenario-workers", ["scenario", "run", "noise_table", "--quick", "--workers", "99999", "-o", "sc"],
     r"workers = 99999 is more than \d+", {}),
    ("demo-output-file", ["demo", "-o", "in.csv"], r"-o in\.csv: exists and is not a folder", {}),
    ("build-fmus-output-file", ["build-fmus", "-o", "in.csv", "--no-validate"],
     r"-o in\.csv: exists and is not a folder", {}),
]


@pytest.mark.parametrize("argv,pattern,files", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_hostile_input_exits_2_with_one_line_and_loses_nothing(ws, capsys, argv, pattern, files):
    for name, content in files.items():
        path = ws / name
        if content is None:
            path.unlink()
            path.mkdir()
        else:
            path.write_bytes(content)
    before = _snapshot(ws)
    rc = _run(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    _check_one_line_error(err, argv[0], pattern)
    assert _snapshot(ws) == before  # every file byte-identical, nothing new (no .part, no half output)


def test_the_matrix_is_large_and_covers_every_command(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    listing = text[text.index("COMMAND\n", text.index("positional arguments")):text.index("options:")]
    commands = set(re.findall(r"^    (\S+)", listing, flags=re.M))
    assert {"simulate", "filter", "align", "evaluate", "record", "replay", "emulate"} <= commands
    assert len(CASES) >= 60
    assert {c[1][0] for c in CASES} == commands
    assert len({c[0] for c in CASES}) == len(CASES)


# --- values that used to end in a traceback and are valid ----------------------------------------------------
@pytest.mark.parametrize("argv,rows", [
    (["filter", "in.csv", "--method", "okf", "--start", "1e300", "-o", "f.csv"], 3000),  # numba int overflow
    (["filter", "in.csv", "--method", "okf", "--window", "99999999999999999999", "-o", "f.csv"], 3000),
    (["filter", "in.csv", "--method", "swakf", "--start", "299", "--window", "2999", "-o", "f.csv"], 3000),
], ids=["okf-start-1e300", "okf-window-huge", "swakf-at-the-bounds"])
def test_filter_bounds_that_are_valid(ws, capsys, argv, rows):
    assert _run(argv) == 0, capsys.readouterr().err
    out = read_csv(ws / "f.csv")
    assert len(out) == rows and np.all(np.isfinite(out.column("gyro_x_deg_h")))
    assert not list(ws.glob(".*.part"))


@pytest.mark.parametrize("sidecar,truth", [
    (b"{}", None),
    (b'{"profile": "imu500", "true_attitude_deg": {"heading": 30}}', 30.0),
    (b'{"true_attitude_deg": {"heading": -330.0, "pitch": 0, "roll": 0}, "notes": [1, "x"]}', -330.0),
], ids=["empty", "heading-only", "extra-keys"])
def test_align_takes_any_valid_sidecar(ws, capsys, sidecar, truth):
    (ws / "in.json").write_bytes(sidecar)
    assert _run(["align", "in.csv", "--latitude", "21", "--settling", "300", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out.get("true_heading_deg") == truth
    if truth is not None:
        assert abs(out["heading_error_deg"]) < 5.0  # the heading is compared with the sidecar's truth, wrapped


# --- items 4 and 5: outputs are atomic, cut files are refused, damaged recordings are named ---------------------
def test_interrupted_simulate_keeps_the_previous_output_and_its_sidecar(ws, capsys, monkeypatch):
    import fogcompass.model.noise as noise

    assert _run(SIM + ["--duration", "5", "--rate", "10", "-o", "sim.csv"]) == 0
    before = _snapshot(ws)
    real = noise.simulate_static_chunks

    def interrupted(*args, **kwargs):
        it = real(*args, **kwargs)
        yield next(it)  # one chunk reaches the temporary file, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(noise, "simulate_static_chunks", interrupted)
    rc = _run(SIM + ["--duration", "100000", "--rate", "10", "--seed", "3", "-o", "sim.csv"])
    assert rc == 130
    assert "interrupted" in capsys.readouterr().err
    assert _snapshot(ws) == before  # sim.csv and sim.json as they were, no temporary left


@pytest.mark.parametrize("argv", [
    ["filter", "in.csv", "--method", "okf", "-o", "out.csv"],
    ["replay", "good.fcrec", "-o", "out.csv"],
    ["simulate", "--noise-profile", "ideal", "--latitude", "0", "--heading", "0", "--duration", "10", "--rate", "10",
     "-o", "out.csv"],
], ids=["filter", "replay", "simulate"])
def test_a_writer_failing_mid_way_leaves_the_previous_output(ws, capsys, monkeypatch, argv):
    import errno

    from fogcompass import datafile

    real = datafile.CsvWriter.write
    calls = []

    def failing(self, block):
        calls.append(len(block))
        real(self, block[: len(block) // 2])  # half a block reaches the temporary file, then the disk is full
        raise OSError(errno.ENOSPC, "No space left on device", str(self.path))

    monkeypatch.setattr(datafile.CsvWriter, "write", failing)
    before = _snapshot(ws)
    rc = _run(argv)
    err = capsys.readouterr().err
    assert calls and rc == 2
    _check_one_line_error(err, argv[0], r"No space left on device")
    assert _snapshot(ws) == before


def test_atomic_output_raising_inside_the_block_leaves_nothing(ws):
    from fogcompass.atomic import atomic_output, write_bytes

    write_bytes(ws / "a.bin", b"old")
    with pytest.raises(RuntimeError):
        with atomic_output(ws / "a.bin", "wb") as fh:
            fh.write(b"new but incomplete")
            raise RuntimeError("writer failed")
    assert (ws / "a.bin").read_bytes() == b"old"
    assert not list(ws.glob(".a.bin.*"))


@pytest.mark.parametrize("tail", [b"0.3,1", b"0.3", b"0."], ids=["row", "cell", "number"])
def test_the_csv_reader_refuses_a_last_row_without_line_end(ws, tail):
    (ws / "c.csv").write_bytes(b"time_s,gyro_x_deg_h\n0,1\n0.1,2\n0.2,3\n" + tail)
    with pytest.raises(DataFileError, match=r"c\.csv: row 5 has no line end, so the file may be cut short"):
        read_csv(ws / "c.csv")
    (ws / "c.csv").write_bytes(b"time_s,gyro_x_deg_h\n0,1\n0.1,2\n0.2,3\n0.3,4\n")
    assert len(read_csv(ws / "c.csv")) == 4  # with its line end the same file reads


def test_replay_of_a_corrupt_length_field_resynchronises_and_allow_partial_replays_the_rest(ws, capsys):
    rec = read_recording("corrupt_len.fcrec")
    assert (rec.records, rec.resyncs, rec.corrupt_bytes, rec.partial) == (19, 1, RECORD_BYTES, True)
    assert rec.describe_loss() == "372 corrupt bytes skipped at 1 place(s)"
    assert rec.data() == b"".join(_frames(200)[:50] + _frames(200)[60:])  # only the corrupt record is left out
    assert _run(["replay", "corrupt_len.fcrec", "-o", "r.csv"]) == 2
    assert "372 corrupt bytes skipped" in capsys.readouterr().err and not (ws / "r.csv").exists()
    assert _run(["replay", "corrupt_len.fcrec", "-o", "r.csv", "--allow-partial"]) == 0
    assert "left out: 372 corrupt bytes skipped at 1 place(s)" in capsys.readouterr().out
    data = read_csv(ws / "r.csv")
    assert len(data) == 190
    # the 10 frames of the corrupt record keep their slots: time_s jumps by 11 frame periods there
    assert np.count_nonzero(np.diff(data.time_s) > 1.5e-3) == 1


def test_record_refuses_an_existing_file_and_a_missing_port_changes_nothing(ws, capsys):
    old = (ws / "old.fcrec").read_bytes()
    for extra in ([], ["--overwrite"], ["--append"]):
        assert _run(REC + ["--port", NOPE, "-o", "old.fcrec", *extra]) == 2
        assert (ws / "old.fcrec").read_bytes() == old
    assert not list(ws.glob(".old.fcrec.*"))
    assert "exists" in capsys.readouterr().err


# --- the library checks the command line relies on -----------------------------------------------------------
def _from_noise(**kw):
    from fogcompass.model.kalman import FilterConfig

    args = dict(arw_rad_sqrt_s=1e-5, sample_rate_hz=100.0, theta=0.05, method="swakf")
    args.update(kw)
    return FilterConfig.from_noise(args.pop("arw_rad_sqrt_s"), args.pop("sample_rate_hz"), args.pop("theta"),
                                   args.pop("method"), **args)


def _config(**kw):
    from fogcompass.model.kalman import FilterConfig

    args = dict(phi=(0.05, -0.0025), r=1e-12, q=1e-14)
    args.update(kw)
    return FilterConfig(**args)


@pytest.mark.parametrize("make,message", [
    (lambda: _from_noise(start_s=1e30), r"start_s = 1e\+30 s at sample_rate_hz = 100 is 1e\+32 samples, beyond"),
    (lambda: _from_noise(window_s=1e30), r"window_s = 1e\+30 s .* beyond the largest step index"),
    (lambda: _from_noise(window_s=1e8), r"n_window = 10000000000 samples needs a window ring of 74\.5 GiB"),
    (lambda: _from_noise(start_s=float("nan")), r"start_s must be a finite real number >= 0, got start_s=nan"),
    (lambda: _from_noise(start_s=-1.0), r"start_s must be a finite real number >= 0"),
    (lambda: _from_noise(order=10**9), r"order must be an integer in 1\.\.100"),
    (lambda: _from_noise(sample_rate_hz=float("inf")), r"sample_rate_hz must be a finite real number > 0"),
    (lambda: _config(n_start=2**63), r"n_start = 9\.22e\+18 samples is beyond the largest step index"),
    (lambda: _config(n_window=2**40), r"n_window = 1099511627776 samples needs a window ring of 8\.19e\+03 GiB"),
    (lambda: _config(r=1e-310), r"r = 1e-310 \(rad/s\)\^2 is outside \[1e-200, 1e\+100\]"),
    (lambda: _config(q=1e200), r"q = 1e\+200 \(rad/s\)\^2 is outside"),
    (lambda: _config(r_floor=1e200), r"r_floor = 1e\+200 \(rad/s\)\^2 is outside"),
    (lambda: _config(r=1.0, p0_scale=1e300), r"P_0 = p0_scale \* r = 1e\+300 \* 1\.0 = 1e\+300"),
    (lambda: _config(phi=(1.5,)), r"not a stationary AR model .* modulus 1\.5, must be < 1"),
    (lambda: _config(phi=(2.0, -1.0)), r"not a stationary AR model .* modulus 1, must be < 1"),
    (lambda: _config(phi=(0.1,) * 101), r"phi has 101 AR coefficients, at most MAX_ORDER = 100"),
], ids=["start-1e30", "window-1e30", "window-budget", "start-nan", "start-negative", "order", "rate-inf",
        "n_start-int64", "n_window-budget", "r-subnormal", "q-huge", "r_floor-huge", "p0", "phi-explosive",
        "phi-unit-root", "phi-order"])
def test_filter_config_checks_every_number(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_kalman_stream_budget_and_restored_step():
    from fogcompass.model.kalman import KalmanStream

    cfg = _config(n_window=1000)
    with pytest.raises(ValueError, match=r"a filter of 1000000 channel\(s\) with n_window = 1000 .* GiB of state"):
        KalmanStream(cfg, channels=1_000_000)
    s = KalmanStream(cfg, channels=1)
    s.process(np.zeros((20, 1)))
    state = dict(s.get_state(), step=2**63)
    with pytest.raises(ValueError, match=r"state\['step'\] = 9\.22e\+18 samples is beyond"):
        s.set_state(state)
    assert s.step == 20  # refused: unchanged


def test_swakf_fmu_refuses_start_s_1e30_with_a_value_error():
    from fogcompass.fmu import swakf_fmu

    slave = swakf_fmu.Swakf(instance_name="s", resources=None)
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.start_s = 1e30
    with pytest.raises(ValueError, match=r"start_s = 1e\+30 is outside 0\.\.1e\+07"):
        slave.exit_initialization_mode()  # the shim reports this ValueError as fmi2Error
    # inside the declared range the model itself refuses a start beyond what it can count
    p = SimpleNamespace(sample_rate_hz=1e15, window_s=10.0, arw_deg_sqrt_h=0.01, ma1_theta=0.05, method="swakf",
                        start_s=1e7, q_scaling="allan_1s", residual="posterior")
    with pytest.raises(ValueError, match=r"start_s = 1e\+07 s at sample_rate_hz = 1e\+15 is 1e\+22 samples"):
        swakf_fmu._stream(p)


@pytest.mark.parametrize("change,message", [
    (dict(sample_rate_hz=1e9), r"need about [\d.e+]+ GiB, more than the 2 GiB budget"),
    (dict(headings=(float("nan"),)), r"headings must be finite \[rad\], got nan"),
    (dict(durations_s=(0.1,)), r"durations_s 0\.1 s at sample_rate_hz 10 Hz is 1 sample\(s\)"),
    (dict(durations_s=()), r"durations_s must not be empty"),
    (dict(latitude=float("inf")), r"latitude must be a finite number"),
    (dict(runs=0), r"runs must be an integer >= 1"),
    (dict(seed=-1), r"seed must be an integer >= 0"),
], ids=["rate", "heading-nan", "duration-short", "no-durations", "latitude", "runs", "seed"])
def test_monte_carlo_spec_is_validated_before_any_run(change, message):
    from dataclasses import replace

    from fogcompass.model.evaluation import MonteCarloSpec, run_monte_carlo

    spec = replace(MonteCarloSpec(profile="imu500-white", latitude=0.37, headings=(0.0,), runs=1,
                                  durations_s=(60.0,), sample_rate_hz=10.0, methods=("raw",)), **change)
    with pytest.raises(ValueError, match=message):
        run_monte_carlo(spec)


def test_emulator_and_sample_count_bounds():
    from fogcompass.hw.emulator import Emulator
    from fogcompass.model.noise import static_samples

    with pytest.raises(ValueError, match=r"rate_hz = 1000000000\.0 Hz is above the emulator's 100000 Hz limit .*"
                                         r"kvh1750-a at 921600 baud carries at most 2560 frames/s"):
        Emulator(KVH, rate_hz=1e9)
    em = Emulator(KVH, noise_profile="ideal", port=io.BytesIO())
    with pytest.raises(ValueError, match=r"duration_s = nan must be a finite number >= 0"):
        em.run(duration_s=float("nan"))
    assert em.counters.frames_generated == 0
    with pytest.raises(ValueError, match=r"is not a finite number of samples"):
        static_samples(1e300, 1e300)


# --- strict JSON ----------------------------------------------------------------------------------------------
def _strict(text):
    def refuse(token):
        raise AssertionError(f"{token} is not JSON")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("argv", [
    ["allan", "in.csv", "--column", "gyro_x_deg_h", "--json"],
    ["allan", "gyro_only.csv", "--column", "gyro_x_deg_h", "--json", "--taus", "all"],
    ["identify", "in.csv", "--column", "gyro_x_deg_h", "--json"],
    ["align", "in.csv", "--latitude", "21", "--json"],
])
def test_json_output_is_strict_json_without_nan_or_infinity(ws, capsys, argv):
    """A read-off without its slope region (a short record has no RRW or rate-ramp line) is null, not
    Infinity or NaN, which no strict JSON reader takes."""
    assert main(argv) == 0
    out = _strict(capsys.readouterr().out)
    assert isinstance(out, dict) and out
    if argv[0] == "allan":
        assert out["rrw_deg_h_sqrt_h"] is None or math.isfinite(out["rrw_deg_h_sqrt_h"])


def test_simulate_streams_its_csv_in_bounded_memory(tmp_path):
    """Peak resident memory of simulate for 30 s and 300 s at 1 kHz: holding the record (424 B per sample)
    would add ~114 MB for the 270,000 more samples; streamed in chunks it adds one chunk's worth (measured
    +16 MB)."""
    import subprocess
    import sys

    code = ("import sys\nfrom fogcompass.cli import main\n"
            "rc = main(['simulate', '--profile', 'imu500', '--duration', sys.argv[1], '--rate', '1000', "
            "'--latitude', '21', '--heading', '30', '-o', sys.argv[2]])\n"
            "print(rc, [l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')][0])\n")
    peaks = {}
    for dur in (30, 300):
        out = tmp_path / f"r{dur}.csv"
        proc = subprocess.run([sys.executable, "-c", code, str(dur), str(out)], capture_output=True, text=True,
                              timeout=300)
        rc, hwm = proc.stdout.split()[-2:]
        assert rc == "0", proc.stderr
        with open(out, "rb") as f:
            assert sum(1 for _ in f) == dur * 1000 + 1
        peaks[dur] = int(hwm)
    assert peaks[300] - peaks[30] < 60 * 1024, f"peak RSS {peaks[30] / 1024:.0f} -> {peaks[300] / 1024:.0f} MiB"

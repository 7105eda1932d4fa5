"""Hostile input, round 3 (issue 23): component names are names, the CLI never writes over an FMU it runs, the
FogImu's sample clock refuses what it cannot count, published FMUs have a plain file's mode, a system has a
component cap, and CSV headers are checked in linear time with messages that quote a bounded part."""

import os
import shutil
import subprocess
import sys
import tempfile
import textwrap

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from fogcompass.datafile import DataFileError, quote_names, read_csv
from fogcompass.fmu.cosim import MAX_COMPONENTS, CosimError, SystemSpec, check_alias
from fmu_slave import Slave

BUILDS = ("native", "shim")


@pytest.mark.parametrize("alias", ["../../x", "/tmp/evil", "a/b", "", "1st", "a b", "x" * 65, "é", "a.b"])
def test_a_component_name_that_is_not_a_plain_name_is_refused(alias):
    with pytest.raises(CosimError, match="is not a plain name"):
        check_alias(alias)


def test_a_system_file_with_a_path_for_a_name_runs_nothing_and_writes_nothing(nat, tmp_path):
    victim = tmp_path / "outside"
    victim.mkdir()
    (victim / "notes.txt").write_text("mine", encoding="utf-8")
    shutil.copy(nat / "FogImu.fmu", tmp_path / "FogImu.fmu")
    system = tmp_path / "sys.txt"
    system.write_text(f"fmu ../outside FogImu.fmu\nstep 1\nstop 2\n", encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "fogcompass", "cosim", str(system)], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "component name '../outside' is not a plain name" in proc.stderr
    assert sorted(p.name for p in victim.iterdir()) == ["notes.txt"]
    assert (victim / "notes.txt").read_text(encoding="utf-8") == "mine"
    for ok in ("imu", "_imu2", "Imu_3"):
        check_alias(ok)


def test_a_system_has_at_most_the_component_cap(tmp_path):
    lines = [f"fmu c{i} X.fmu" for i in range(MAX_COMPONENTS + 1)] + ["step 1", "stop 2"]
    (tmp_path / "many.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(CosimError, match=f"{MAX_COMPONENTS + 1} components, more than the {MAX_COMPONENTS}"):
        SystemSpec.load(tmp_path / "many.txt")


def test_cosim_refuses_to_write_its_csv_over_an_fmu_the_system_runs(nat, tmp_path):
    for name in ("Platform", "FogImu", "Gyrocompass"):
        shutil.copy(nat / f"{name}.fmu", tmp_path / f"{name}.fmu")
    system = tmp_path / "sys.txt"
    system.write_text(textwrap.dedent("""\
        fmu platform Platform.fmu
        fmu imu FogImu.fmu
        connect platform.heading_deg -> imu.heading_deg
        record imu.gyro_x_deg_h
        step 1
        stop 2
        """), encoding="utf-8")
    before = (tmp_path / "FogImu.fmu").read_bytes()
    os.symlink(tmp_path / "FogImu.fmu", tmp_path / "link.csv")
    for out in ("FogImu.fmu", "link.csv"):
        proc = subprocess.run([sys.executable, "-m", "fogcompass", "cosim", str(system), "-o", out],
                              capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert proc.returncode == 2, proc.stderr
        assert "is the FMU of component 'imu' that the system runs" in proc.stderr
    assert (tmp_path / "FogImu.fmu").read_bytes() == before


@pytest.mark.parametrize("build", BUILDS)
def test_the_fogimu_refuses_a_step_its_sample_clock_cannot_count(fmu_builds, tmp_path, build):
    d = fmu_builds(build)
    s = Slave(d, "FogImu", tmp_path, instance="a").start()
    with pytest.raises(FMICallException):
        s.fmu.doStep(-1e300, 1.0)
    assert "is before the start time 0 s" in s.messages[-1][1]
    with pytest.raises(FMICallException):
        s.fmu.doStep(0.0, 1e300)
    assert "beyond the sample clock's range" in s.messages[-1][1]
    with pytest.raises(FMICallException):
        s.fmu.doStep(0.0, 1e9)  # 1e11 samples at 100 Hz: hours inside one call before
    assert "more than the 10000000 one step may produce" in s.messages[-1][1]
    assert s.fmu.getBoolean([s.vr["sensor_ok"]]) == [False]
    s.fmu.doStep(0.0, 0.5)  # the IMU goes on from where it was
    assert s.integer("samples_in_step") == [50]
    s.free()
    g = Slave(d, "Gyrocompass", tmp_path, instance="b").start()
    g.set(samples_in_step=1)
    with pytest.raises(FMICallException):
        g.fmu.doStep(0.0, 1e300)
    assert "beyond the sample clock's range" in g.messages[-1][1]
    assert "-9223372036854775808" not in " ".join(m[1] for m in g.messages)
    g.free()


def test_published_fmus_have_the_mode_of_a_plain_write(nat):
    mask = os.umask(0)
    os.umask(mask)
    for name in ("Platform", "FogImu", "Gyrocompass", "Swakf"):
        assert os.stat(nat / f"{name}.fmu").st_mode & 0o777 == 0o666 & ~mask, name


def test_a_huge_header_is_checked_in_linear_time_and_quoted_in_part(tmp_path):
    names = ["time_s"] + [f"c{i}" for i in range(80_000)] + ["c7", "c9"]
    path = tmp_path / "wide.csv"
    path.write_text(",".join(names) + "\n" + ",".join("0" for _ in names) + "\n" + ",".join("1" for _ in names)
                    + "\n", encoding="utf-8")
    with pytest.raises(DataFileError) as err:
        read_csv(path)
    assert "duplicate column name(s) c7, c9" in str(err.value) and len(str(err.value)) < 400
    assert quote_names([f"x{i}" for i in range(100)]).endswith("... (88 more)")


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes("\ufefftime_s,a\n0,1\n1,2\n".encode("utf-8"))
    data = read_csv(path, required=("a",))
    assert np.array_equal(data.columns["a"], [1.0, 2.0])


def test_outputs_write_through_devices_and_fifos_and_follow_links(tmp_path):
    import stat
    import threading

    from fogcompass.atomic import write_text

    write_text("/dev/null", "x\n")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    with pytest.raises(OSError) as err:
        write_text("/dev/full", "x" * 100000 + "\n")
    assert err.value.errno == 28  # ENOSPC, not a silent success
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)
    target = tmp_path / "real.csv"
    target.write_text("old\n", encoding="utf-8")
    link = tmp_path / "link.csv"
    os.symlink(target, link)
    write_text(link, "new\n")
    assert link.is_symlink() and target.read_text(encoding="utf-8") == "new\n"
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo, encoding="utf-8").read()))
    reader.start()
    write_text(fifo, "through the pipe\n")
    reader.join(10)
    assert got == ["through the pipe\n"] and stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_simulate_to_dev_null_leaves_the_device_a_device(tmp_path):
    import stat

    proc = subprocess.run([sys.executable, "-m", "fogcompass", "simulate", "--duration", "2", "--noise-profile", "imu500", "--rate", "100",
                           "--latitude", "21", "--heading", "30", "-o", "/dev/null"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert not os.path.exists("/dev/null.json")  # no sidecar beside a device


@pytest.mark.parametrize("what", ["resources", "fmu"])
def test_a_link_in_an_ssp_folder_cannot_lead_outside_it(nat, tmp_path, what):
    """A system folder whose resources/ (or one .fmu) is a symbolic link to elsewhere: refused by the real path (the
    normalised path is inside the folder; the shared library it would load is not)."""
    import zipfile

    from fogcompass.fmu import ssp
    from fogcompass.fmu.cosim import chain_spec

    archive = ssp.write_ssp(chain_spec(nat, stop=2.0), tmp_path / "c.ssp")
    folder = tmp_path / "sys"
    with zipfile.ZipFile(archive) as zf:
        zf.extractall(folder)
    elsewhere = tmp_path / "elsewhere"
    if what == "resources":
        shutil.move(folder / "resources", elsewhere)
        os.symlink(elsewhere, folder / "resources")
    else:
        elsewhere.mkdir()
        fmu = next((folder / "resources").glob("*FogImu*.fmu"))
        shutil.move(fmu, elsewhere / fmu.name)
        os.symlink(elsewhere / fmu.name, fmu)
    with pytest.raises(ssp.SspError, match="a link that leads outside the system's folder"):
        with ssp.open_system(folder):
            pass
    with ssp.open_system(archive) as spec:  # the archive itself still opens
        assert set(spec.fmus) == {"platform", "imu", "compass"}


def test_a_compressed_bomb_inside_a_system_is_refused_before_unpacking(nat, tmp_path):
    import zipfile

    from fogcompass.fmu.cosim import MAX_FMU_UNPACKED_BYTES, CosimError, SystemSpec, run_system

    bomb = tmp_path / "Bomb.fmu"
    with zipfile.ZipFile(nat / "FogImu.fmu") as src, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            dst.writestr(item, src.read(item))
        with dst.open("resources/zeros.bin", "w", force_zip64=True) as fh:
            block = bytes(1 << 20)
            for _ in range(MAX_FMU_UNPACKED_BYTES // len(block) + 1):
                fh.write(block)
    assert bomb.stat().st_size < 8 * 2**20
    system = tmp_path / "s.txt"
    system.write_text(f"fmu imu {bomb}\nstep 1\nstop 2\n", encoding="utf-8")
    private = tmp_path / "tmp"
    private.mkdir()
    old, tempfile.tempdir = tempfile.tempdir, str(private)  # this run's temporary folders only
    try:
        with pytest.raises(CosimError, match="refused before unpacking"):
            run_system(SystemSpec.load(system))
    finally:
        tempfile.tempdir = old
    assert not list(private.iterdir())


def test_a_live_chain_with_no_port_says_so_and_exits_non_zero(py, nat, tmp_path):
    """The FogImu's log (the port cannot be opened) reaches stderr, once with its count; a run whose IMU delivered
    nothing exits 1 saying so; the Gyrocompass's status_ok is never 1 without a sample."""
    import csv

    system = tmp_path / "live.txt"
    system.write_text(textwrap.dedent(f"""\
        fmu imu {py / 'FogImu.fmu'}
        fmu compass {nat / 'Gyrocompass.fmu'}
        set imu.source = serial:/dev/ttyNOSUCHPORT?frame_profile=kvh1750-a&baud=921600
        set compass.sample_rate_hz = 1000
        connect imu.gyro_x_deg_h -> compass.gyro_x_deg_h
        connect imu.samples_in_step -> compass.samples_in_step
        step 1
        stop 3
        """), encoding="utf-8")
    out = tmp_path / "live.csv"
    proc = subprocess.run([sys.executable, "-m", "fogcompass", "cosim", str(system), "-o", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert "fogcompass cosim: imu: warning:" in proc.stderr and "ttyNOSUCHPORT" in proc.stderr
    assert "imu delivered no IMU sample in the whole run" in proc.stderr
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert rows and all(float(r["compass.status_ok"]) == 0 for r in rows)


@pytest.mark.parametrize("rate", [1000.0, 5000.0, 1e5])
def test_the_frame_indexer_loses_no_frame_at_the_end_at_any_nominal_rate(rate):
    """3000 counted frames at 1 kHz read at a nominal rate of 5 kHz (or 100 kHz) looked like a counter wrap at every
    chunk; the end-of-stream flush resolved the held chunks once and dropped the last 80-100 frames silently."""
    from collections import namedtuple

    from fogcompass.hw.source import FrameIndexer

    F = namedtuple("F", "sequence")
    ix = FrameIndexer(rate, modulo=256)
    got = []
    for k in range(3000):
        got += ix.push(k / 1000.0, [F(k % 256)])
    got += ix.flush()
    assert len(got) == 3000 and ix.holding == 0
    assert [i for i, _, _ in got] == sorted(i for i, _, _ in got)


def _builtin(name):
    import tomllib

    from fogcompass.hw.profiles import _builtin_files

    return tomllib.loads(_builtin_files()[name].read_text(encoding="utf-8"))


@pytest.mark.parametrize("key,value,match", [
    ("data_rate_hz", 5e-324, r"outside 0.001 .. 1e\+06 Hz"), ("data_rate_hz", 1e308, r"outside 0.001 .. 1e\+06 Hz"),
    ("length", 2**40, "is above 65536"), ("baud", 2**31, "is above 100000000"),
])
def test_frame_profile_sizes_and_rates_are_bounded(key, value, match):
    """A profile's rate, frame length and baud are bounded like --rate (5e-324 Hz gave nan times, 1e308 a 309-digit
    count; length 2**40 buffered every byte; baud 2**31 an OverflowError in the reader thread)."""
    from fogcompass.hw.profiles import ProfileError, parse_profile

    data = _builtin("kvh1750-a")
    data[key] = value
    with pytest.raises(ProfileError, match=match):
        parse_profile(data)


def test_frame_profile_padding_and_line_length_are_bounded():
    from fogcompass.hw.profiles import ProfileError, parse_profile

    data = _builtin("kvh1750-a")
    data["checksum"]["pad_to"] = 2**40
    with pytest.raises(ProfileError, match="checksum.pad_to = 1099511627776 is above 65536"):
        parse_profile(data)
    text = _builtin("ascii-csv")
    text["max_line_bytes"] = 2**27
    with pytest.raises(ProfileError, match="max_line_bytes = 134217728 is above 65536"):
        parse_profile(text)


def test_deeply_nested_headers_and_profiles_are_named_not_tracebacks(tmp_path):
    from fogcompass.hw.profiles import ProfileError, load_profile

    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
    with pytest.raises(ProfileError, match="nested too deeply"):
        load_profile(deep)
    proc = subprocess.run([sys.executable, "-m", "fogcompass", "replay", str(tmp_path / "none.fcrec"), "--frame-profile",
                           str(deep), "-o", str(tmp_path / "o.csv")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr


def test_sigterm_ends_a_cosim_run_cleanly(nat, tmp_path):
    """SIGTERM (a timeout, CI, docker stop) during a run: exit 143, the temporary folders removed (the run gets
    a private TMPDIR, so other runs on the machine do not count)."""
    import signal
    import time

    private = tmp_path / "tmp"
    private.mkdir()
    system = tmp_path / "long.txt"
    system.write_text(f"fmu imu {nat / 'FogImu.fmu'}\nrecord imu.gyro_x_deg_h\nstep 0.01\nstop 100000\n",
                      encoding="utf-8")
    env = dict(os.environ, TMPDIR=str(private))
    proc = subprocess.Popen([sys.executable, "-m", "fogcompass", "cosim", str(system), "-o", str(tmp_path / "o.csv")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 60
    made = "fogcompass_run_*/fogcompass_cosim_*"  # the supervised child's private folder, and the FMUs' inside it
    while time.monotonic() < deadline and not list(private.glob(made)):
        time.sleep(0.1)
    assert list(private.glob(made)), "the run made no temporary folder"
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "terminated (SIGTERM)" in err
    assert not list(private.glob("fogcompass_*"))
    assert not (tmp_path / "o.csv").exists()


def test_messages_name_the_problem_plainly(nat, tmp_path):
    """An output folder that does not exist is named before the run (not by a hidden temp file after it); a run with
    nothing recorded names the time column, not '0 variable(s)'; times are printed as numbers, not numpy reprs;
    the emulator names the profile's rate when --rate is not given."""
    from fogcompass.hw.emulator import MAX_RATE_HZ, Emulator
    from fogcompass.hw.profiles import parse_profile

    system = tmp_path / "s.txt"
    system.write_text(f"fmu imu {nat / 'FogImu.fmu'}\nstep 1e-9\nstop 1e9\n", encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "fogcompass", "cosim", str(system), "-o",
                           str(tmp_path / "no" / "such" / "o.csv")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "the folder" in proc.stderr and "does not exist" in proc.stderr, proc.stderr
    assert ".part" not in proc.stderr
    with pytest.raises(CosimError, match="the time column alone needs"):
        SystemSpec.load(system)
    bad = tmp_path / "t.csv"
    bad.write_text("time_s,a\n0,1\n0,2\n1,3\n", encoding="utf-8")
    with pytest.raises(DataFileError) as err:
        read_csv(bad, required=("a",))
    assert "has 0.0 after 0.0" in str(err.value) and "np." not in str(err.value)
    fast = _builtin("ascii-csv")
    fast["data_rate_hz"] = min(1e6, MAX_RATE_HZ * 10)
    with pytest.raises(ValueError) as err:
        Emulator(parse_profile(fast), port=None)
    assert "data_rate_hz" in str(err.value) and "None" not in str(err.value)


def test_the_record_budget_counts_what_a_row_really_costs(tmp_path):
    """8 bytes per step per variable admitted runs that peaked near 4x the budget: one recorded value and the time
    column, 16 bytes each, is what a run holds at its peak."""
    from fogcompass.fmu.cosim import RECORD_BUDGET_BYTES, RECORD_BYTES_PER_VALUE

    steps = RECORD_BUDGET_BYTES // (2 * RECORD_BYTES_PER_VALUE) + 1000  # one variable: just over the budget
    system = tmp_path / "s.txt"
    system.write_text(f"fmu imu X.fmu\nrecord imu.gyro_x_deg_h\nstep 1\nstop {steps}\n", encoding="utf-8")
    with pytest.raises(CosimError, match="more than the 2 GiB budget"):
        SystemSpec.load(system)
    assert steps * 8 < RECORD_BUDGET_BYTES  # the old count admitted it


def test_a_recording_header_with_one_flipped_bit_is_refused_and_version_1_still_reads(tmp_path):
    """One flipped bit in the start time shifted every receive time by 1.7e9 s, exit 0: the header has a CRC-32."""
    import struct

    from fogcompass.hw.recorder import Recorder, RecordingError, read_recording

    path = tmp_path / "r.fcrec"
    with Recorder(path, "kvh1750-a", metadata={"port": "/dev/x"}, start_time=1.7e9) as rec:
        rec.write(1.7e9 + 0.1, b"\x01\x02\x03")
    raw = bytearray(path.read_bytes())
    assert read_recording(path).records == 1
    for byte in (12, 19):  # in the start time
        bad = bytearray(raw)
        bad[byte] ^= 0x40
        (tmp_path / "bad.fcrec").write_bytes(bytes(bad))
        with pytest.raises(RecordingError, match="header damaged: its CRC-32"):
            read_recording(tmp_path / "bad.fcrec")
    # a version-1 file (no CRC): header without the CRC field, read as before
    n_name = struct.unpack_from("<H", raw, 20)[0]
    v1 = raw[:8] + struct.pack("<H", 1) + raw[10:26 + n_name] + raw[30 + n_name:]
    (tmp_path / "v1.fcrec").write_bytes(bytes(v1))
    old = read_recording(tmp_path / "v1.fcrec")
    assert old.version == 1 and old.records == 1 and old.start_time == 1.7e9


def test_a_recording_header_nested_too_deeply_is_a_named_error(tmp_path):
    import struct
    import zlib

    from fogcompass.hw.recorder import MAGIC, RecordingError, read_recording

    meta = b"[" * 100000 + b"]" * 100000
    head = MAGIC + struct.pack("<HHdH", 2, 0, 1.7e9, 9) + b"kvh1750-a" + struct.pack("<I", len(meta))
    (tmp_path / "deep.fcrec").write_bytes(head + struct.pack("<I", zlib.crc32(head + meta)) + meta)
    with pytest.raises(RecordingError, match="nested too deeply"):
        read_recording(tmp_path / "deep.fcrec")
    proc = subprocess.run([sys.executable, "-m", "fogcompass", "replay", str(tmp_path / "deep.fcrec"), "-o",
                           str(tmp_path / "o.csv")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "nested too deeply" in proc.stderr and "Traceback" not in proc.stderr


def test_align_names_the_option_of_an_absurd_settling_time(tmp_path):
    """--settling 1e308 gave 'a number out of range (cannot convert float infinity to integer)', naming no option."""
    csv = tmp_path / "r.csv"
    sim = subprocess.run([sys.executable, "-m", "fogcompass", "simulate", "--duration", "20", "--noise-profile",
                          "imu500", "--rate", "100", "--latitude", "21", "--heading", "30", "-o", str(csv)],
                         capture_output=True, text=True, timeout=120)
    assert sim.returncode == 0, sim.stderr
    proc = subprocess.run([sys.executable, "-m", "fogcompass", "align", str(csv), "--latitude", "21", "--settling",
                           "1e308"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--settling 1e+308 s is longer than the alignment time (20 s)" in proc.stderr


@pytest.mark.slow
def test_ctrl_c_ends_a_run_of_the_longest_steps_after_the_current_step(nat, tmp_path):
    """Steps of 1e5 s (1e7 samples each, the most one step may produce, ~4 s of C each): SIGINT ends the run with
    exit 130 within the supervisor's grace (fogcompass.supervisor: the child is stopped mid-call; 0.6 s measured)
    -- a step of 1e11 samples ran ~17 h inside one C call before."""
    import signal
    import time

    system = tmp_path / "long.txt"
    system.write_text(f"fmu imu {nat / 'FogImu.fmu'}\nrecord imu.gyro_x_deg_h\nstep 100000\nstop 100000000\n",
                      encoding="utf-8")
    private = tmp_path / "tmp"
    private.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "fogcompass", "cosim", str(system), "-o", str(tmp_path / "o.csv")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, TMPDIR=str(private)))
    from supervised import wait_for_call

    assert wait_for_call(private, "fmi2DoStep", 1), "the run never reached its second step"  # imports, loading
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    latency = time.monotonic() - t0
    print(f"SIGINT to exit: {latency:.2f} s")
    assert proc.returncode == 130, err
    assert latency < 60.0  # a hang guard, not a speed figure
    assert "interrupted: the run was stopped in fmi2DoStep of component 'imu'" in err


@pytest.mark.parametrize("value, column, limit", [("1e300", "gyro_x_deg_h", "beyond any IMU's range (1e+07 deg/h)"),
                                                  ("-3e7", "gyro_y_deg_h", "beyond any IMU's range (1e+07 deg/h)"),
                                                  ("2e4", "accel_z_m_s2", "beyond any IMU's range (10000 m/s2)"),
                                                  ("1e200", "extra", "beyond 1e+100: no reading is that large")])
def test_a_cell_too_large_to_be_a_reading_is_named_before_any_statistic_overflows(tmp_path, value, column, limit):
    """Cells of 1e300 made the statistics overflow: numpy RuntimeWarnings, then another error or a result (align
    gave pitch 35.26 deg from accelerometers of 1e300 m/s^2, exit 0).  Every command that reads a data file now
    names the cell, with no warning."""
    rng = np.random.default_rng(23)
    n = 2000
    cols = {"time_s": np.arange(n) / 100.0, "gyro_x_deg_h": rng.normal(5, 1, n), "gyro_y_deg_h": rng.normal(0, 1, n),
            "gyro_z_deg_h": rng.normal(-6, 1, n), "accel_x_m_s2": rng.normal(0, 1e-3, n),
            "accel_y_m_s2": rng.normal(0, 1e-3, n), "accel_z_m_s2": rng.normal(-9.78, 1e-3, n),
            "extra": rng.normal(0, 1, n)}
    lines = [",".join(cols)] + [",".join(f"{cols[c][i]:.10g}" for c in cols) for i in range(n)]
    row = 1 + 700
    cells = lines[row].split(",")
    cells[list(cols).index(column)] = value
    lines[row] = ",".join(cells)
    path = tmp_path / "rec.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    for cmd in (["align", str(path), "--latitude", "21"], ["allan", str(path), "--column", column],
                ["identify", str(path), "--column", column],
                ["filter", str(path), "--method", "okf", "--column", column, "-o", str(tmp_path / "f.csv")]):
        proc = subprocess.run([sys.executable, "-m", "fogcompass", *cmd], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, (cmd, proc.stdout, proc.stderr)
        assert proc.stderr.startswith(f"fogcompass {cmd[0]}: error: {path}: row {row + 1}, column {column!r}: value "
                                      f"{float(value):g} is {limit}"), proc.stderr
        assert "Warning" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    assert not (tmp_path / "f.csv").exists()


def test_align_says_why_accelerometers_that_do_not_see_gravity_give_no_estimate():
    """All-zero accelerometer columns gave heading 0, sigma inf and no word why; now a note names the cause."""
    from fogcompass.model.gyrocompass import GyrocompassConfig, align

    rng = np.random.default_rng(5)
    gyro = rng.normal(0, 1e-6, (3000, 3)) + np.array([5e-5, 0.0, -2e-5])
    for accel in (np.zeros((3000, 3)), np.full((3000, 3), 40.0)):
        res = align(gyro, accel, 100.0, GyrocompassConfig(latitude=0.37), 30.0)
        assert not res.aligned and res.heading_sigma == np.inf
        assert any("not gravity" in n and "cannot level" in n for n in res.warnings), res.warnings
    good = align(gyro, np.tile([0.0, 0.0, -9.78], (3000, 1)), 100.0, GyrocompassConfig(latitude=0.37), 30.0)
    assert not any("not gravity" in n for n in good.warnings)

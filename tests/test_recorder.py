"""Recorder: lossless capture, the file format, crash safety (SIGKILL), replay and the record/replay CLI."""

import json
import signal
import struct
import subprocess
import sys
import time
import zlib

import numpy as np
import pytest

from fogcompass.cli import main
from fogcompass.datafile import read_csv
from fogcompass.hw.decoder import decode_all
from fogcompass.hw.emulator import Emulator, FaultConfig
from fogcompass.hw.profiles import load_profile
from fogcompass.hw.reader import PortStatus, SerialReader, receive_clock
from fogcompass.hw.recorder import (MAGIC, Recorder, RecordingError, read_recording, record_port, replay_frames,
                                    replay_record)
from fogcompass.model import earth, units

KVH = load_profile("kvh1750-a")
#: safety net of every wait on a live stream or a child process [s] (ends as soon as the condition holds)
WAIT_S = 60.0
#: the port is open: CONNECTED, or SILENT when no byte came for longer than the timeout (the test thread was held up)
OPEN = (PortStatus.CONNECTED, PortStatus.SILENT)


def _record(path, em, seconds):
    """Stream ``seconds`` from ``em`` through a pty into a Recorder; returns the live frames, reader stats and the
    receive clock just before the stream started."""
    pty = em.open()
    try:
        with Recorder(path, KVH.name, metadata={"port": pty}) as rec:
            with SerialReader(pty, KVH, raw_sink=rec.write) as reader:
                assert reader.wait_status(OPEN, WAIT_S)
                start = receive_clock()
                em.start(duration_s=seconds)
                assert em.wait(seconds + WAIT_S)
                deadline = time.monotonic() + WAIT_S
                while reader.stats.bytes_read < em.counters.bytes_written and time.monotonic() < deadline:
                    time.sleep(0.01)
                frames = reader.frames()
                stats = reader.stats
    finally:
        em.close()
    return frames, stats, start


@pytest.mark.parametrize("faults", [None, FaultConfig(bit_flip_rate=0.02, drop_rate=0.02, truncate_rate=0.02,
                                                      pause_every_s=0.5, pause_s=0.1)])
@pytest.mark.pty
def test_record_then_replay_gives_exactly_the_bytes_and_frames_sent(tmp_path, faults):
    path = tmp_path / "run.fcrec"
    em = Emulator(KVH, noise_profile="imu500", seed=2, faults=faults, log_frames=True, write_timeout_s=WAIT_S)
    live, stats, start = _record(path, em, 1.5)
    rec = read_recording(path)
    sent_bytes = b"".join(s.wire for s in em.sent)
    assert rec.data() == sent_bytes  # lossless, corrupted bytes included
    assert rec.profile_name == "kvh1750-a" and rec.truncated_bytes == 0
    assert rec.data_bytes == stats.bytes_read and rec.records >= 10 and rec.metadata["port"].startswith("/dev/pts/")
    chunk_times = [c.time for c in rec.chunks()]
    # real time: the last chunk holds frame 1499 or a piece of it, sent 1.499 s after the start at the earliest
    assert chunk_times == sorted(chunk_times) and chunk_times[-1] - start >= 1.499 - 1e-6
    replayed = list(replay_frames(path))
    intact = [s.frame for s in em.sent if s.intact]
    assert [f.raw for _, f in replayed] == [f.raw for _, f in live] == intact
    assert [t for t, _ in replayed] == [t for t, _ in live]  # receive times survive the file


def test_file_layout_is_the_documented_one(tmp_path):
    path = tmp_path / "a.fcrec"
    with Recorder(path, "kvh1750-a", start_time=1000.5, metadata={"k": 1}) as rec:
        rec.write(1001.0, b"abc")
        rec.write(1002.0, b"")  # empty chunks are not recorded
        rec.write(1003.25, bytearray(b"\x00\xff"))
    raw = path.read_bytes()
    meta = json.dumps({"k": 1}).encode()
    head = MAGIC + struct.pack("<HHdH", 2, 0, 1000.5, 9) + b"kvh1750-a" + struct.pack("<I", len(meta))
    header = head + struct.pack("<I", zlib.crc32(head + meta)) + meta  # version 2: the header's CRC-32
    assert raw == header + struct.pack("<Id", 3, 1001.0) + b"abc" + struct.pack("<Id", 2, 1003.25) + b"\x00\xff"
    r = read_recording(path)
    assert (r.profile_name, r.start_time, r.metadata, r.records, r.data_bytes) == ("kvh1750-a", 1000.5, {"k": 1}, 2, 5)
    assert [tuple(c) for c in r.chunks()] == [(1001.0, b"abc"), (1003.25, b"\x00\xff")]


def test_a_cut_final_record_is_ignored_and_counted(tmp_path):
    path = tmp_path / "a.fcrec"
    with Recorder(path, "kvh1750-a") as rec:
        for k in range(5):
            rec.write(float(k), bytes([k]) * 10)
    full = path.read_bytes()
    header_len = len(full) - 5 * 22
    for cut in (1, 4, 11, 12, 21):  # inside the length, the time, the data
        path.write_bytes(full[:-cut])
        r = read_recording(path)
        assert r.records == 4 and r.truncated_bytes == 22 - cut
        assert [c.data for c in r.chunks()] == [bytes([k]) * 10 for k in range(4)]
    path.write_bytes(full[:header_len])
    assert read_recording(path).records == 0


@pytest.mark.parametrize("content,pattern", [
    (b"hello world, not a recording", "not a fogcompass recording"),
    (MAGIC + struct.pack("<HHdH", 9, 0, 0.0, 0) + struct.pack("<I", 0), "format version 9"),
    (MAGIC + b"\x01\x00", "header cut short"),
])
def test_bad_files_raise_recording_error_naming_the_file(tmp_path, content, pattern):
    path = tmp_path / "bad.fcrec"
    path.write_bytes(content)
    with pytest.raises(RecordingError, match=pattern) as err:
        read_recording(path)
    assert str(path) in str(err.value)
    with pytest.raises(RecordingError, match="cannot open"):
        read_recording(tmp_path / "missing.fcrec")


_WRITER = r"""
import sys, time
from fogcompass.hw.recorder import Recorder
rec = Recorder(sys.argv[1], "kvh1750-a", flush_interval_s=0.0)
print("ready", flush=True)
k = 0
while True:
    rec.write(float(k), bytes([k % 256]) * (1000 + k % 5000))
    k += 1
"""


def test_a_recording_killed_mid_write_is_readable_up_to_the_last_complete_record(tmp_path):
    """SIGKILL a process that appends records as fast as it can: the file reads cleanly up to its last whole record."""
    path = tmp_path / "killed.fcrec"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + WAIT_S  # ~300 records of 1 to 1.3 kB, however slow the machine
        while path.stat().st_size < 400_000 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        proc.kill()  # SIGKILL, mid-write
        proc.communicate(timeout=WAIT_S)
    r = read_recording(path)
    assert r.records > 50
    size = path.stat().st_size
    assert r.truncated_bytes == size - r._end_offset
    for k, c in enumerate(r.chunks()):
        assert c.time == float(k) and c.data == bytes([k % 256]) * (1000 + k % 5000)


@pytest.mark.pty
def test_cli_record_killed_by_sigkill_leaves_a_readable_file(tmp_path):
    """`fogcompass record` from a live pty stream, killed with SIGKILL: what is in the file decodes."""
    path = tmp_path / "live.fcrec"
    em = Emulator(KVH, noise_profile="ideal", log_frames=True)
    pty = em.open()
    em.start()
    proc = subprocess.Popen([sys.executable, "-m", "fogcompass", "record", "--port", pty, "--frame-profile",
                             "kvh1750-a",
                             "-o", str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and proc.poll() is None:
            if path.exists() and path.stat().st_size > 20_000:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=WAIT_S)
        em.close()
    r = read_recording(path)
    assert r.records > 0 and r.data_bytes > 10_000
    data = r.data()
    assert data in b"".join(s.wire for s in em.sent)  # a contiguous piece of what was sent
    frames, st = decode_all(KVH, data)
    assert len(frames) > 250 and st.checksum_failures == 0 and st.frames_dropped == 0


class _FakeClock:
    """Stands in for the ``time`` module of fogcompass.hw.recorder: a clock that moves only when slept on."""

    def __init__(self):
        self.now = 50.0
        self.sleeps = []

    def monotonic(self):
        return self.now

    def sleep(self, seconds):
        self.sleeps.append(seconds)
        self.now += seconds


def test_replay_realtime_is_paced_by_the_receive_times(tmp_path, monkeypatch):
    """Chunks 0.1 s apart: real time sleeps until each is due (0.5 s in all, half at speed 2), fast never sleeps."""
    from fogcompass.hw import recorder
    from fogcompass.hw.profiles import encode_frame

    path = tmp_path / "paced.fcrec"
    frame = encode_frame(KVH, (0.0, 0.0, 0.0), (0.0, 0.0, -9.8))
    with Recorder(path, "kvh1750-a") as rec:
        for k in range(6):
            rec.write(100.0 + 0.1 * k, frame)
    t0 = time.monotonic()
    assert len(list(replay_frames(path, realtime=True))) == 6
    assert time.monotonic() - t0 >= 0.5  # the real clock: paced, never early
    for kw, total in (({}, None), ({"realtime": True}, 0.5), ({"realtime": True, "speed": 2.0}, 0.25)):
        clock = _FakeClock()
        monkeypatch.setattr(recorder, "time", clock)
        replay = recorder.FrameReplay(path, **kw)
        due = []
        for t, _ in replay:
            due.append((t, clock.now - 50.0))
        monkeypatch.undo()
        assert len(due) == 6
        if total is None:
            assert clock.sleeps == []
        else:  # each frame is handed out when its receive time is due, relative to the first
            assert sum(clock.sleeps) == pytest.approx(total, abs=1e-9)
            speed = kw.get("speed", 1.0)
            assert [d for _, d in due] == pytest.approx([(t - 100.0) / speed for t, _ in due], abs=1e-9)


@pytest.mark.pty
def test_cli_record_and_replay_round_trip(tmp_path, capsys):
    """record 1.5 s of an ideal unit at heading 60 deg, replay to CSV, align: the heading comes back."""
    rec_path, csv_path = tmp_path / "r.fcrec", tmp_path / "r.csv"
    em = Emulator(KVH, heading_deg=60.0, latitude_deg=30.0, noise_profile="ideal")
    pty = em.open()
    em.start()
    try:
        assert main(["record", "--port", pty, "--frame-profile", "kvh1750-a", "--duration", "1.5",
                     "-o", str(rec_path)]) == 0
    finally:
        em.close()
    cap = capsys.readouterr()
    progress = [ln for ln in cap.err.splitlines() if ln.startswith("recording r.fcrec:")]
    assert progress and "frames/s" in progress[-1] and "errors: 0 checksum" in progress[-1]  # every <= 0.5 s
    assert "\r" not in cap.err  # not a terminal: plain lines
    assert f"wrote {rec_path}:" in cap.out and "checksum failures 0" in cap.out
    assert main(["replay", str(rec_path), "-o", str(csv_path)]) == 0
    out = capsys.readouterr().out
    assert "frames of kvh1750-a at a nominal 1000 Hz" in out and "checksum failures 0" in out
    data = read_csv(csv_path)
    assert list(data.columns) == ["time_s", "gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h", "accel_x_m_s2",
                                  "accel_y_m_s2", "accel_z_m_s2", "receive_time_s"]
    n = len(data)
    assert n > 0  # ~1500 frames; how many arrive in 1.5 s of wall time depends on the machine, not on the code
    np.testing.assert_allclose(data.time_s, np.arange(n) / 1000.0, atol=1e-12)
    truth = earth.ideal_imu(np.radians(30.0), 0.0, 0.0, np.radians(60.0))
    np.testing.assert_allclose(data.column("gyro_x_deg_h"), truth.gyro[0] / units.DEG_PER_H, rtol=1e-6)
    np.testing.assert_allclose(data.column("accel_z_m_s2"), truth.accel[2], rtol=1e-6)
    assert np.all(np.diff(data.column("receive_time_s")) >= 0)
    assert main(["align", str(csv_path), "--latitude", "30", "--json"]) == 0
    heading = json.loads(capsys.readouterr().out)["heading_deg"]
    assert heading == pytest.approx(60.0, abs=1e-3)


@pytest.mark.parametrize("argv,pattern", [
    (["replay", "{tmp}/missing.fcrec", "-o", "{tmp}/x.csv"], "cannot open"),
    (["replay", "{tmp}/empty.fcrec", "-o", "{tmp}/x.csv"], "no frame decoded with profile kvh1750-a"),
    (["replay", "{tmp}/empty.fcrec", "--frame-profile", "nope", "-o", "{tmp}/x.csv"], "neither a built-in profile"),
    (["record", "--port", "/dev/does-not-exist-fogcompass", "--frame-profile", "kvh1750-a", "-o", "{tmp}/y.fcrec"],
     "cannot open /dev/does-not-exist-fogcompass"),
    (["record", "--port", "loop://", "--frame-profile", "nope", "-o", "{tmp}/y.fcrec"], "neither a built-in profile"),
    (["record", "--port", "loop://", "--frame-profile", "kvh1750-a", "--duration", "-1", "-o", "{tmp}/y.fcrec"],
     "argument --duration: '-1' must be > 0"),
])
def test_cli_errors_are_one_line_exit_2(tmp_path, capsys, argv, pattern):
    with Recorder(tmp_path / "empty.fcrec", "kvh1750-a") as rec:
        rec.write(1.0, b"no frames in here")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse errors
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and pattern in err[0], err
    assert "Traceback" not in err[0]
    assert not (tmp_path / "y.fcrec").exists()


def test_hw_subcommands_have_help(capsys):
    for cmd in ("record", "replay", "emulate"):
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        assert "usage: fogcompass " + cmd in capsys.readouterr().out


# --- the library functions behind `fogcompass record` and `fogcompass replay` --------------------------------
@pytest.mark.pty
def test_record_port_records_a_live_pty_stream_and_reports_progress(tmp_path):
    """record_port on a real pseudo-terminal: every byte the emulator sent is in the file, the result names it,
    progress comes every <= 0.5 s, the metadata holds the port and the caller's fields; replay_record decodes it."""
    path, csv_path = tmp_path / "lib.fcrec", tmp_path / "lib.csv"
    em = Emulator(KVH, heading_deg=30.0, latitude_deg=45.0, noise_profile="ideal", log_frames=True)
    pty = em.open()
    em.start()
    seen = []
    try:
        res = record_port(pty, "kvh1750-a", path, duration_s=1.2, metadata={"generator": "test"},
                          progress=seen.append)
    finally:
        em.close()
    assert res.path == path and not res.port_lost
    assert res.recording.records > 0 and not res.recording.partial
    assert res.recording.data() in b"".join(s.wire for s in em.sent)  # a contiguous piece of what was sent
    assert res.stats.frames > 0 and res.stats.checksum_failures == 0 and 1.2 <= res.elapsed_s < 1.2 + WAIT_S
    assert len(seen) >= 2 and seen[-1].frames > 0 and seen[-1].stats.status in OPEN
    assert all(b.elapsed_s > a.elapsed_s for a, b in zip(seen, seen[1:]))
    meta = res.recording.metadata
    assert meta == {"generator": "test", "port": pty, "profile": "kvh1750-a", "baud": KVH.baud,
                    "data_rate_hz": KVH.data_rate_hz}
    out = replay_record(path, csv_path)
    assert out.path == csv_path and out.profile.name == "kvh1750-a" and out.rate_hz == KVH.data_rate_hz
    assert out.recording.records == res.recording.records and out.stats.checksum_failures == 0
    assert out.bad_status == 0 and out.frames_lost == 0
    data = read_csv(csv_path)
    assert len(data) == out.frames > 0
    truth = earth.ideal_imu(np.radians(45.0), 0.0, 0.0, np.radians(30.0))
    np.testing.assert_allclose(data.column("gyro_x_deg_h"), truth.gyro[0] / units.DEG_PER_H, rtol=1e-6)


@pytest.mark.pty
def test_record_port_stops_when_told_and_keeps_modes(tmp_path):
    """A set stop event ends the recording at once (an empty, valid file); mode "x" refuses the existing file,
    "a" needs one and appends a segment, "w" replaces it; nothing is touched when the port does not open."""
    import threading

    path = tmp_path / "s.fcrec"
    stop = threading.Event()
    stop.set()
    em = Emulator(KVH, noise_profile="ideal")
    pty = em.open()
    em.start()
    try:
        res = record_port(pty, KVH, path, stop=stop)
        assert res.elapsed_s < 1.0 and not res.recording.partial and not res.port_lost
        with pytest.raises(RecordingError, match=r"s\.fcrec: exists; choose another file, or --overwrite it"):
            record_port(pty, KVH, path, stop=stop)
        before = path.read_bytes()
        record_port(pty, KVH, path, mode="a", duration_s=0.3)
        assert path.read_bytes().startswith(before) and read_recording(path).start_time == res.recording.start_time
        record_port(pty, KVH, path, mode="w", duration_s=0.3)
        assert read_recording(path).start_time > res.recording.start_time
    finally:
        em.close()
    with pytest.raises(RecordingError, match=r"none\.fcrec: --append needs an existing recording"):
        record_port(pty, KVH, tmp_path / "none.fcrec", mode="a")
    kept = path.read_bytes()
    with pytest.raises(RecordingError, match=r"cannot open .*; .*s\.fcrec left as it was"):
        record_port("/dev/does-not-exist-fogcompass", KVH, path, mode="w")
    assert path.read_bytes() == kept and not list(tmp_path.glob(".*.part"))
    with pytest.raises(ValueError, match=r"mode must be 'x', 'w' or 'a', got 'r'"):
        record_port(pty, KVH, tmp_path / "m.fcrec", mode="r")


def test_replay_record_refuses_partial_and_frameless_recordings(tmp_path):
    from fogcompass.hw.profiles import encode_frame

    frames = [encode_frame(KVH, (1e-7, 0.0, 0.0), (0.0, 0.0, -9.8), sequence=k) for k in range(20)]
    good = tmp_path / "g.fcrec"
    with Recorder(good, KVH.name, start_time=500.0) as rec:
        for k in range(4):
            rec.write(500.0 + 0.01 * k, b"".join(frames[5 * k:5 * k + 5]))
    cut = tmp_path / "cut.fcrec"
    cut.write_bytes(good.read_bytes()[:-50])
    with pytest.raises(RecordingError, match=r"cut\.fcrec: partial recording: a cut final record of \d+ bytes; its "
                                             r"3 valid records \(\d+ bytes\) replay with --allow-partial"):
        replay_record(cut, tmp_path / "x.csv")
    assert not (tmp_path / "x.csv").exists()
    res = replay_record(cut, tmp_path / "x.csv", allow_partial=True, rate_hz=100.0)
    assert res.frames == 15 and res.rate_hz == 100.0 and res.recording.partial
    np.testing.assert_allclose(read_csv(tmp_path / "x.csv").time_s, np.arange(15) / 100.0, atol=1e-12)
    with pytest.raises(RecordingError, match=r"g\.fcrec: no frame decoded with profile stim300-93"):
        replay_record(good, tmp_path / "y.csv", profile="stim300-93")
    assert not (tmp_path / "y.csv").exists()



@pytest.mark.pty
def test_cli_record_onto_a_full_disk_keeps_and_counts_what_it_recorded(tmp_path):
    """A 64 KiB filesystem fills after ~1.8 s of kvh1750-a at 1 kHz: `record` said 'nothing recorded' (exit 2)
    although the file held 64 KB; now exit 1 with the records the file holds, and the file reads."""
    small = tmp_path / "small"
    small.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(small)], capture_output=True,
                             text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a 64 KiB tmpfs here ({mounted.stderr.strip() or 'mount failed'}): the full-disk "
                    "case needs root and mount")
    em = Emulator(KVH, noise_profile="ideal")
    try:
        pty = em.open()
        em.start()
        path = small / "run.fcrec"
        proc = subprocess.run([sys.executable, "-m", "fogcompass", "record", "--port", pty, "--frame-profile",
                               "kvh1750-a", "--duration", "6", "-o", str(path)], capture_output=True, text=True,
                              timeout=60)
        assert proc.returncode == 1, proc.stderr
        assert "No space left on device" in proc.stderr and "nothing recorded" not in proc.stderr
        r = read_recording(path)
        assert r.records > 10 and f"holds {r.records} records, {r.data_bytes} bytes" in proc.stderr
    finally:
        em.close()
        subprocess.run(["umount", str(small)], capture_output=True)

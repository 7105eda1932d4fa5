"""Emulator: frames equal the noise model's output, streaming through a real pty, fault injection, CLI.

No test here times the machine: waits on a live stream are safety nets that end as soon as their condition
holds, and the pacing accuracy (lag against the 1 kHz clock, CPU) is a benchmark, ``benchmarks/bench_emulator.py``.
"""

import io
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fogcompass.hw.decoder import Decoder, decode_all
from fogcompass.hw.emulator import Emulator, Fault, FaultConfig
from fogcompass.hw.profiles import encode_frame, load_profile
from fogcompass.hw.reader import PortStatus, SerialReader, receive_clock
from fogcompass.hw.source import FrameIndexer
from fogcompass.model import earth, site
from fogcompass.model.noise import ImuModel, get_profile
from streams import reader_chunks

KVH = load_profile("kvh1750-a")
#: the port is open: CONNECTED, or SILENT when no byte came for longer than the timeout (the test thread was held up)
OPEN = (PortStatus.CONNECTED, PortStatus.SILENT)
#: safety net of every wait on a live stream [s]: it ends as soon as the condition holds, so on a healthy machine the
#: tests never sit through it; only a broken stream waits this long
WAIT_S = 60.0


def _run_on_pty(em, seconds, reader_kw=None):
    """Stream ``seconds`` of frames from ``em`` to a reader on its pty.

    Returns (frames, reader stats, start): ``start`` is the receive clock just before the stream started, so
    frame k cannot have been received before ``start + k / rate``.
    """
    path = em.open()
    with SerialReader(path, em.profile, **(reader_kw or {})) as reader:
        assert reader.wait_status(OPEN, WAIT_S), reader.stats.last_error
        start = receive_clock()
        em.start(duration_s=seconds)
        assert em.wait(seconds + WAIT_S)
        deadline = time.monotonic() + WAIT_S
        while reader.stats.bytes_read < em.counters.bytes_written and time.monotonic() < deadline:
            time.sleep(0.01)
        frames = reader.frames()
        stats = reader.stats
    return frames, stats, start


def test_frames_are_the_noise_model_output_byte_for_byte():
    """Same seed: the emulator's frames are encode_frame of ImuModel.generate on the static truth (delta angles)."""
    em = Emulator(KVH, heading_deg=40.0, pitch_deg=1.0, roll_deg=-2.0, latitude_deg=45.0, noise_profile="kvh1750",
                  seed=7, port=io.BytesIO(), log_frames=True)
    em.open()
    em.run(max_frames=300)
    truth = earth.ideal_imu(math.radians(45.0), math.radians(-2.0), math.radians(1.0), math.radians(40.0))
    model = ImuModel(get_profile("kvh1750"), 1000.0, 7)
    rec = model.generate(np.tile(truth.gyro, (300, 1)), np.tile(truth.accel, (300, 1)))
    expected = [encode_frame(KVH, rec.gyro[k] / 1000.0, rec.accel[k], sequence=k, temperature=25.0) for k in range(300)]
    assert [s.frame for s in em.sent] == expected
    assert em._port.getvalue() == b"".join(expected)
    assert [s.index for s in em.sent] == list(range(300))
    frames, stats = decode_all(KVH, em._port.getvalue())
    assert stats.frames == 300 and stats.checksum_failures == 0 and stats.frames_dropped == 0
    assert [f.sequence for f in frames] == [k % 128 for k in range(300)]


def test_ideal_frames_carry_the_true_earth_rate_and_gravity():
    em = Emulator(KVH, heading_deg=123.4, latitude_deg=site.LATITUDE_DEG, noise_profile="ideal", port=io.BytesIO())
    em.open()
    em.run(max_frames=50)
    frames, _ = decode_all(KVH, em._port.getvalue())
    truth = earth.ideal_imu(site.latitude(), 0.0, 0.0, math.radians(123.4))
    g = np.array([f.gyro for f in frames]) * 1000.0  # delta angle [rad] -> rate [rad/s] at 1 kHz
    a = np.array([f.accel for f in frames])
    np.testing.assert_allclose(g, np.tile(truth.gyro, (50, 1)), rtol=1e-6, atol=1e-12)  # float32 frames
    np.testing.assert_allclose(a, np.tile(truth.accel, (50, 1)), rtol=1e-6, atol=1e-6)
    assert all(f.status == 0x77 and f.temperature == 25.0 for f in frames)


@pytest.mark.pty
def test_streams_1khz_kvh_through_a_pty_frame_for_frame():
    """2 s at 1 kHz through a real pseudo-terminal: every frame arrives, intact, in order, and none early.

    Nothing here depends on the load of the machine: the emulator is given a long write timeout, so a reader
    that is held up delays frames instead of losing them, and the only timing checked is a lower bound (frame k
    leaves the emulator when the clock has reached k / 1000 s: paced, not dumped).  How closely the arrivals
    follow the clock, and the CPU it takes, is measured by ``benchmarks/bench_emulator.py``.
    """
    with Emulator(KVH, noise_profile="imu500", seed=3, log_frames=True, write_timeout_s=WAIT_S) as em:
        frames, stats, start = _run_on_pty(em, 2.0)
    c = em.counters
    assert c.frames_generated == 2000 == len(frames) == stats.frames
    assert c.bytes_written == 72_000 == stats.bytes_read and c.bytes_discarded == 0 and c.frames_discarded == 0
    assert stats.checksum_failures == 0 and stats.bytes_skipped == 0 and stats.overruns == 0
    assert stats.sequence_gaps == 0 and stats.frames_dropped == 0
    assert [f.raw for _, f in frames] == [s.frame for s in em.sent]
    assert [f.sequence for _, f in frames] == [k % 128 for k in range(2000)]
    assert [s.index for s in em.sent] == list(range(2000)) and all(s.intact for s in em.sent)
    t = np.array([tr for tr, _ in frames])
    assert np.all(np.diff(t) >= 0.0)
    # the receive clock has a resolution of ~0.2 us at today's epoch; frame k is sent when k / 1000 s have passed
    assert np.all(t - start >= np.arange(2000) / 1000.0 - 1e-6)
    assert c.elapsed_s >= 1.999 - 1e-9  # frame 1999 left when 1.999 s had passed


FAULTS = FaultConfig(bit_flip_rate=0.03, drop_rate=0.02, truncate_rate=0.02, pause_every_s=1.0, pause_s=0.15, seed=11)


def _faulty_run(n=3000, port=None):
    """``n`` frames of a faulty unit written as fast as possible into ``port`` (default a new BytesIO; the faults,
    pauses included, are per frame, not per second)."""
    em = Emulator(KVH, noise_profile="imu500", seed=5, faults=FAULTS, port=port if port is not None else io.BytesIO(),
                  log_frames=True)
    em.open()
    em.run(max_frames=n)
    return em


def test_fault_injection_counters_match_the_log_and_no_intact_frame_is_lost():
    """Bit flips, dropped bytes, truncations and pauses at known rates: every intact frame is decoded, no bad one."""
    port = io.BytesIO()
    em = _faulty_run(port=port)
    c = em.counters
    labels = [s.fault for s in em.sent]
    assert c.frames_generated == 3000 == len(labels)
    assert c.bit_flips == labels.count(Fault.BIT_FLIP) > 30
    assert c.dropped_bytes == labels.count(Fault.DROP) > 20
    assert c.truncated_frames == labels.count(Fault.TRUNCATE) > 20
    assert c.pauses == 2 and c.frames_paused == labels.count(Fault.PAUSE) == 300
    assert c.frames_intact == labels.count(Fault.NONE) == 3000 - c.frames_faulty - c.frames_paused
    assert [s.index for s in em.sent if s.fault == Fault.PAUSE] == list(range(1000, 1150)) + list(range(2000, 2150))
    wire = port.getvalue()
    assert wire == b"".join(s.wire for s in em.sent) and c.bytes_written == len(wire)
    frames, st = decode_all(KVH, wire)
    assert [f.raw for f in frames] == [s.frame for s in em.sent if s.intact]
    assert st.checksum_failures > 0 and st.frames_dropped > 0


@pytest.mark.pty
def test_faulty_stream_through_a_pty_delivers_exactly_the_intact_frames():
    """The same faults over a real pseudo-terminal and the threaded reader: the bytes read are the bytes written."""
    with Emulator(KVH, noise_profile="imu500", seed=5, faults=FAULTS, log_frames=True, write_timeout_s=WAIT_S) as em:
        frames, stats, _ = _run_on_pty(em, 3.0)
    c = em.counters
    assert c.frames_generated == 3000 and c.bytes_discarded == 0 and c.pauses == 2
    assert stats.bytes_read == c.bytes_written == sum(len(s.wire) for s in em.sent)
    assert [f.raw for _, f in frames] == [s.frame for s in em.sent if s.intact]
    assert stats.checksum_failures > 0 and stats.frames_dropped > 0


def _index(em, stall=None):
    """Decode and index the reader chunks of ``em``'s log; returns (indexed frames, indexer, intact indices)."""
    dec = Decoder(KVH)
    ix = FrameIndexer(em.rate_hz, 128, KVH.timeout_s)
    indexed = []
    for t, data in reader_chunks(em.sent, em.rate_hz, stall=stall):
        indexed += ix.push(t, dec.feed(data))
    indexed += ix.flush()
    assert [f.raw for _, _, f in indexed] == [s.frame for s in em.sent if s.intact]
    return indexed, ix, [s.index for s in em.sent if s.intact]


@pytest.mark.parametrize("stall", [None, (1.3, 0.3), (2.3, 0.6)], ids=["idle", "stall-0.3s", "stall-0.6s"])
def test_frame_indexer_counts_every_frame_lost_to_faults_and_pauses(stall):
    """Frames indexed from the counter and the receive clock, on synthetic receive times (no machine load).

    The decoder's counter-only loss count is modulo 128 across a 150-frame pause; the FrameIndexer (counter +
    receive clock) counts every lost frame between the first and the last intact one, also when the reader is
    held up for longer than the counter period (0.128 s) and reads the backlog late in one chunk.
    """
    indexed, ix, ks = _index(_faulty_run(), stall)
    assert [i for i, _, _ in indexed] == [k - ks[0] for k in ks]
    assert ix.frames_lost == ks[-1] - ks[0] + 1 - len(ks)


def test_frame_indexer_places_a_silence_hidden_in_a_backlog_at_the_backlog_start():
    """A limit, stated: the reader is held up from 0.95 s to 1.35 s, across the pause of frames 1000..1149.

    The backlog read at 1.35 s holds frames ..999 and 1150.. with no receive time between them, so the silence
    inside it is seen only through the counter, modulo 128.  The clock still shows that one more counter period
    was lost: the loss count and every frame after the backlog's silence are right; the frames of the backlog
    before it are placed one counter period late.
    """
    em = _faulty_run()
    indexed, ix, ks = _index(em, (0.95, 0.4))
    assert ix.frames_lost == ks[-1] - ks[0] + 1 - len(ks)
    wrong = [k for (i, _, _), k in zip(indexed, ks) if i != k - ks[0]]
    assert wrong and all(950 - 5 <= k < 1000 for k in wrong)  # the backlog starts with the 5-ms burst before 0.95 s
    assert all(i == k - ks[0] + 128 for (i, _, _), k in zip(indexed, ks) if k in wrong)


def test_bit_flips_alone_are_each_one_bit():
    em = Emulator(KVH, noise_profile="ideal", faults=FaultConfig(bit_flip_rate=1.0), port=io.BytesIO(), log_frames=True)
    em.open()
    em.run(max_frames=40)
    for s in em.sent:
        diff = int.from_bytes(s.frame, "big") ^ int.from_bytes(s.wire, "big")
        assert s.fault == Fault.BIT_FLIP and bin(diff).count("1") == 1
    assert decode_all(KVH, em._port.getvalue())[1].frames == 0


def test_ascii_profile_and_rate_override():
    prof = load_profile("ascii-csv")
    em = Emulator(prof, rate_hz=200.0, noise_profile="ideal", heading_deg=10.0, port=io.BytesIO())
    em.open()
    em.run(max_frames=20)
    frames, st = decode_all(prof, em._port.getvalue())
    assert len(frames) == 20 and st.ascii_errors == 0
    truth = earth.ideal_imu(site.latitude(), 0.0, 0.0, math.radians(10.0))
    np.testing.assert_allclose(frames[0].gyro, truth.gyro, rtol=1e-12)  # a rate profile: no /rate_hz
    assert em.rate_hz == 200.0


@pytest.mark.parametrize("kwargs,pattern", [
    ({"bit_flip_rate": 1.5}, "bit_flip_rate = 1.5 must be a probability"),
    ({"drop_rate": 0.6, "truncate_rate": 0.6}, "must be <= 1"),
    ({"pause_every_s": 1.0, "pause_s": 2.0}, "pause_s = 2.0 must be shorter than pause_every_s"),
])
def test_fault_config_errors(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        FaultConfig(**kwargs)


def test_emulator_argument_errors():
    with pytest.raises(ValueError, match="rate_hz = -5"):
        Emulator(KVH, rate_hz=-5)
    with pytest.raises(ValueError, match="latitude_deg = 95"):
        Emulator(KVH, latitude_deg=95)
    with pytest.raises(ValueError, match="profile must be one of"):
        Emulator(KVH, noise_profile="nope")


def _spawn_emulator(*extra):
    cmd = [sys.executable, "-m", "fogcompass", "emulate", "--frame-profile", "kvh1750-a", "--pty", "--noise-profile",
           "ideal", "--heading", "45", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
@pytest.mark.pty
def test_cli_emulate_prints_the_pty_first_and_stops_cleanly_on_a_signal(sig):
    proc = _spawn_emulator("--json")
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/") and os.path.exists(path)
        with SerialReader(path, KVH) as reader:
            frames = reader.wait_frames(300, timeout=WAIT_S)
        assert len(frames) == 300 and frames[-1][1].status == 0x77
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "fogcompass emulate:" in err and "Traceback" not in err
    import json

    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["port"] == path and summary["frames_generated"] >= 300 and summary["bit_flips"] == 0


@pytest.mark.pty
def test_cli_emulate_duration_ends_by_itself():
    proc = _spawn_emulator("--duration", "0.5", "--bit-flip-rate", "0.1")
    try:
        out, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert out.splitlines()[0].startswith("/dev/pts/")
    assert "500 frames of kvh1750-a at 1000 Hz" in err


@pytest.mark.parametrize("args,pattern", [
    (["--pty", "--bit-flip-rate", "2"], "argument --bit-flip-rate: '2' is not a probability"),
    (["--pty", "--noise-profile", "nope"], "profile must be one of"),
    (["--pty", "--pause-every", "1", "--pause-s", "3"], "pause_s = 3.0 must be shorter"),
    (["--frame-profile", "nope.toml", "--pty"], "neither a built-in profile"),
    ([], "one of the arguments --pty --port is required"),
])
def test_cli_emulate_errors_are_one_line_exit_2(args, pattern):
    cmd = [sys.executable, "-m", "fogcompass", "emulate"] + (["--frame-profile", "kvh1750-a"] if "--frame-profile" not in args else []) + args
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=WAIT_S)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and pattern in lines[0], proc.stderr

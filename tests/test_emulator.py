"""Emulator: frames equal the noise model's output, real-time pacing on a real pty, fault injection, CLI."""

import io
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fogcompass.hw.decoder import decode_all
from fogcompass.hw.emulator import Emulator, Fault, FaultConfig
from fogcompass.hw.profiles import encode_frame, load_profile
from fogcompass.hw.reader import PortStatus, SerialReader
from fogcompass.model import earth
from fogcompass.model.noise import ImuModel, get_profile

KVH = load_profile("kvh1750-a")


def _run_on_pty(em, seconds, reader_kw=None):
    """Stream ``seconds`` of frames from ``em`` to a reader on its pty; returns (frames, reader stats)."""
    path = em.open()
    with SerialReader(path, em.profile, **(reader_kw or {})) as reader:
        assert reader.wait_status(PortStatus.CONNECTED, 5.0)
        em.start(duration_s=seconds)
        assert em.wait(seconds + 10.0)
        deadline = time.monotonic() + 5.0
        while reader.stats.bytes_read < em.counters.bytes_written and time.monotonic() < deadline:
            time.sleep(0.01)
        frames = reader.frames()
        stats = reader.stats
    return frames, stats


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
    em = Emulator(KVH, heading_deg=123.4, latitude_deg=21.0278, noise_profile="ideal", port=io.BytesIO())
    em.open()
    em.run(max_frames=50)
    frames, _ = decode_all(KVH, em._port.getvalue())
    truth = earth.ideal_imu(math.radians(21.0278), 0.0, 0.0, math.radians(123.4))
    g = np.array([f.gyro for f in frames]) * 1000.0  # delta angle [rad] -> rate [rad/s] at 1 kHz
    a = np.array([f.accel for f in frames])
    np.testing.assert_allclose(g, np.tile(truth.gyro, (50, 1)), rtol=1e-6, atol=1e-12)  # float32 frames
    np.testing.assert_allclose(a, np.tile(truth.accel, (50, 1)), rtol=1e-6, atol=1e-6)
    assert all(f.status == 0x77 and f.temperature == 25.0 for f in frames)


def test_sustains_1khz_kvh_in_real_time_on_a_pty():
    """2 s at 1 kHz through a real pseudo-terminal: every frame arrives, paced by the clock (not dumped)."""
    em = Emulator(KVH, noise_profile="imu500", seed=3, log_frames=True)
    try:
        t0 = time.monotonic()
        frames, stats = _run_on_pty(em, 2.0)
        wall = time.monotonic() - t0
    finally:
        em.close()
    c = em.counters
    assert c.frames_generated == 2000 == len(frames) == stats.frames
    assert c.bytes_written == 72_000 == stats.bytes_read and c.bytes_discarded == 0
    assert stats.checksum_failures == 0 and stats.frames_dropped == 0 and stats.overruns == 0
    assert [f.raw for _, f in frames] == [s.frame for s in em.sent]
    assert 1.9 < c.elapsed_s < 2.5 and wall < 6.0
    # paced, not dumped: the receive time of frame k follows k / 1000 s (bursts of ~5 ms, reads of <= 20 ms;
    # on a loaded machine the scheduler adds its own delays, hence the 90th percentile)
    t = np.array([tr for tr, _ in frames])
    lag = (t - t[0]) - np.arange(2000) / 1000.0
    lag -= np.median(lag)
    assert np.percentile(np.abs(lag), 90) < 0.05 and np.max(np.abs(lag)) < 0.5
    assert c.cpu_time_s < 0.5 * c.elapsed_s


def test_fault_injection_counters_and_no_intact_frame_lost():
    """Bit flips, dropped bytes, truncations and pauses at known rates: every intact frame is decoded, no bad one."""
    faults = FaultConfig(bit_flip_rate=0.03, drop_rate=0.02, truncate_rate=0.02, pause_every_s=1.0, pause_s=0.15,
                         seed=11)
    em = Emulator(KVH, noise_profile="imu500", seed=5, faults=faults, log_frames=True)
    try:
        frames, stats = _run_on_pty(em, 3.0)
    finally:
        em.close()
    c = em.counters
    labels = [s.fault for s in em.sent]
    assert c.frames_generated == 3000 == len(labels)
    assert c.bit_flips == labels.count(Fault.BIT_FLIP) > 30
    assert c.dropped_bytes == labels.count(Fault.DROP) > 20
    assert c.truncated_frames == labels.count(Fault.TRUNCATE) > 20
    assert c.pauses == 2 and c.frames_paused == labels.count(Fault.PAUSE) == 300
    assert c.frames_intact == labels.count(Fault.NONE) == 3000 - c.frames_faulty - c.frames_paused
    # the wire bytes are exactly what the reader read
    assert stats.bytes_read == c.bytes_written == sum(len(s.wire) for s in em.sent)
    # no good frame lost, no corrupted frame accepted
    intact = [s.frame for s in em.sent if s.intact]
    assert [f.raw for _, f in frames] == intact
    assert stats.checksum_failures > 0 and stats.frames_dropped > 0
    # the decoder's counter-only loss count is modulo 128 across a 150-frame pause; the FrameIndexer (counter +
    # receive clock) counts every lost frame between the first and the last intact one
    from fogcompass.hw.source import FrameIndexer, group_chunks

    ix = FrameIndexer(1000.0, 128, KVH.timeout_s)
    indexed = []
    for t, chunk in group_chunks(frames):
        indexed += ix.push(t, chunk)
    indexed += ix.flush()
    ks = [s.index for s in em.sent if s.intact]
    assert [i for i, _, _ in indexed] == [k - ks[0] for k in ks]
    assert ix.frames_lost == ks[-1] - ks[0] + 1 - len(ks)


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
    truth = earth.ideal_imu(math.radians(21.0278), 0.0, 0.0, math.radians(10.0))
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
    cmd = [sys.executable, "-m", "fogcompass", "emulate", "--profile", "kvh1750-a", "--pty", "--noise-profile",
           "ideal", "--heading", "45", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_cli_emulate_prints_the_pty_first_and_stops_cleanly_on_a_signal(sig):
    proc = _spawn_emulator("--json")
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/") and os.path.exists(path)
        with SerialReader(path, KVH) as reader:
            frames = reader.wait_frames(300, timeout=10.0)
        assert len(frames) == 300 and frames[-1][1].status == 0x77
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "fogcompass emulate:" in err and "Traceback" not in err
    import json

    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["port"] == path and summary["frames_generated"] >= 300 and summary["bit_flips"] == 0


def test_cli_emulate_duration_ends_by_itself():
    proc = _spawn_emulator("--duration", "0.5", "--bit-flip-rate", "0.1")
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert out.splitlines()[0].startswith("/dev/pts/")
    assert "500 frames of kvh1750-a at 1000 Hz" in err


@pytest.mark.parametrize("args,pattern", [
    (["--pty", "--bit-flip-rate", "2"], "argument --bit-flip-rate: '2' is not a probability"),
    (["--pty", "--noise-profile", "nope"], "profile must be one of"),
    (["--pty", "--pause-every", "1", "--pause-s", "3"], "pause_s = 3.0 must be shorter"),
    (["--profile", "nope.toml", "--pty"], "neither a built-in profile"),
    ([], "one of the arguments --pty --port is required"),
])
def test_cli_emulate_errors_are_one_line_exit_2(args, pattern):
    cmd = [sys.executable, "-m", "fogcompass", "emulate"] + (["--profile", "kvh1750-a"] if "--profile" not in args else []) + args
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and pattern in lines[0], proc.stderr

"""End to end: emulator on a pty -> FogImu FMU (serial: / replay: source) -> Gyrocompass FMU in fmpy.

Also the source-string grammar, the frame indexer and LiveSource's step accounting.  The FMUs are built into
tmp_path; the co-simulation runs in real time, paced by the emulated hardware.  No assertion times the machine:
the live sources get a long silence timeout (``LIVE``), so a test thread that is held up waits for its frames
instead of giving up on them, and durations are checked only from below (paced, never early).
"""

import io

import math
import time
import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from fogcompass.fmu.cosim import CosimError, SystemSpec, run_system
from fogcompass.hw.emulator import Emulator, FaultConfig
from fogcompass.hw.profiles import encode_frame, load_profile
from fogcompass.hw.reader import PortStatus, SerialReader
from fogcompass.hw.recorder import Recorder
from fogcompass.hw.source import FrameIndexer, LiveSource, SourceSpec, parse_source, status_ok
from fogcompass.model import earth, site, units
from fogcompass.model.angles import wrap_deg
from streams import reader_chunks, start_when_reader_opens

KVH = load_profile("kvh1750-a")
#: the port is open: CONNECTED, or SILENT when no byte came for longer than the timeout (the test thread was held up)
OPEN = (PortStatus.CONNECTED, PortStatus.SILENT)
LAT = site.LATITUDE_DEG
#: query of a live test source: the step gives up after 30 s without a frame (the port's own 0.5 s is tested on a
#: silent port below)
LIVE = "frame_profile=kvh1750-a&timeout=30"
SIGNALS = ("gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")


@pytest.fixture(scope="module")
def fmu_dir(fmu_builds):
    return fmu_builds("shim")  # serial/replay: the Python build


# --- the FMU build ----------------------------------------------------------------------------
def test_fogimu_bundles_the_hardware_adapter_and_validates(fmu_dir):
    fmu = fmu_dir / "FogImu.fmu"
    assert validate_fmu(str(fmu)) == []
    names = set(zipfile.ZipFile(fmu).namelist())
    for f in ("reader.py", "recorder.py", "emulator.py", "source.py", "decoder.py", "codec.py", "profiles.py",
              "checksums.py", "__init__.py", "profiles/kvh1750-a.toml", "profiles/stim300-93.toml", "profiles/ascii-csv.toml"):
        assert f"resources/fogcompass/hw/{f}" in names


# --- source strings ---------------------------------------------------------------------------
@pytest.mark.parametrize("text,expected", [
    ("simulated", SourceSpec("simulated")),
    ("serial:/dev/ttyUSB0?frame_profile=kvh1750-a&baud=921600", SourceSpec("serial", "/dev/ttyUSB0", "kvh1750-a", 921600)),
    ("serial:/dev/pts/3", SourceSpec("serial", "/dev/pts/3")),
    ("serial:socket://10.0.0.2:4001?frame_profile=stim300-93&rate=500&timeout=0.2&queue=50",
     SourceSpec("serial", "socket://10.0.0.2:4001", "stim300-93", None, 500.0, 0.2, 50)),
    ("serial:loop://?logging=debug&frame_profile=ascii-csv", SourceSpec("serial", "loop://?logging=debug", "ascii-csv")),
    ("replay:runs/a%20b.fcrec?frame_profile=my%20imu.toml", SourceSpec("replay", "runs/a%20b.fcrec", "my imu.toml")),
    ("replay:/tmp/x.fcrec", SourceSpec("replay", "/tmp/x.fcrec")),
])
def test_source_strings_parse(text, expected):
    assert parse_source(text) == expected


@pytest.mark.parametrize("text,pattern", [
    ("serial", "unknown source kind 'serial'"),
    ("usb:/dev/ttyUSB0", "unknown source kind 'usb'"),
    ("serial:", "no port after 'serial:'"),
    ("replay:?frame_profile=kvh1750-a", "no recording path after 'replay:'"),
    ("serial:/dev/ttyUSB0?bud=9600", "unknown key 'bud' (expected frame_profile, baud, rate, timeout, queue)"),
    ("replay:x.fcrec?baud=9600", "unknown key 'baud' (expected frame_profile, rate, timeout)"),
    ("serial:/dev/ttyUSB0?baud=fast", "baud = 'fast' must be a positive integer"),
    ("serial:/dev/ttyUSB0?rate=0", "rate = '0' must be a number > 0 [Hz]"),
    ("serial:/dev/ttyUSB0?timeout=-1", "timeout = '-1' must be a number > 0 [s]"),
    ("serial:/dev/ttyUSB0?baud=1&baud=2", "key 'baud' given twice"),
    ("serial:/dev/ttyUSB0?frame_profile=", "frame_profile is empty"),
    ("serial:/dev/ttyUSB0?frame_profile", "is not key=value pairs"),
])
def test_bad_source_strings_name_the_source(text, pattern):
    with pytest.raises(ValueError) as err:
        parse_source(text)
    msg = str(err.value)
    assert msg.startswith(f"source = {text!r}: ") and pattern in msg


def test_status_rule():
    assert status_ok(KVH, 0x77) and status_ok(KVH, 0xFF) and not status_ok(KVH, 0x73) and status_ok(KVH, None)
    stim = load_profile("stim300-93")  # no named bits: the whole word must equal the default (0)
    assert status_ok(stim, 0) and not status_ok(stim, 0x01)


# --- frame index: sequence counter + receive clock --------------------------------------------
class _F:
    def __init__(self, seq):
        self.sequence = seq


def _chunks(indices, rate, t0=100.0, latency=0.001, window=0.005, modulo=128):
    """Frames with the given indices as a reader sees them: the frames sent in each ``window`` make one chunk,
    received ``latency`` after the window's end."""
    out = []
    for k in indices:
        w = int(k / rate // window)
        seq = None if modulo is None else k % modulo
        if out and out[-1][0] == w:
            out[-1][1].append(_F(seq))
        else:
            out.append((w, [_F(seq)]))
    return [(t0 + (w + 1) * window + latency, frames) for w, frames in out]


def _index_all(ix, chunks):
    got = []
    for t, frames in chunks:
        got += [i for i, _, _ in ix.push(t, frames)]
    return got + [i for i, _, _ in ix.flush()]


def test_indexer_counts_losses_longer_than_the_counter_period():
    rate = 1000.0
    kept = [k for k in range(5000) if not (1000 <= k < 1300 or 2500 <= k < 3000 or k in (40, 41, 777))]
    ix = FrameIndexer(rate, 128, silence_s=0.5)
    got = _index_all(ix, _chunks(kept, rate))
    assert got == kept and ix.frames_lost == 5000 - len(kept) and ix.gaps == 4


def test_indexer_does_not_take_a_delivery_stall_for_a_loss():
    """Frames 1000..1599 held up in the OS for 0.6 s and then read in three big stale pieces: no loss."""
    rate = 1000.0
    normal = _chunks(range(3000), rate, t0=50.0)
    held = [f for t, fr in normal if 51.0 < t <= 51.6 for f in fr]
    third = len(held) // 3
    backlog = [(51.6 + 0.001 * j, held[j * third:(j + 1) * third if j < 2 else None]) for j in range(3)]
    chunks = [c for c in normal if c[0] <= 51.0] + backlog + [c for c in normal if c[0] > 51.6]
    assert sum(len(f) for _, f in chunks) == 3000
    ix = FrameIndexer(rate, 128)
    assert _index_all(ix, chunks) == list(range(3000)) and ix.frames_lost == 0


def test_indexer_without_a_counter_uses_the_clock_for_silences():
    rate = 100.0
    kept = [k for k in range(500) if not 200 <= k < 300]  # a 1 s silence
    ix = FrameIndexer(rate, None, silence_s=0.5)
    got = _index_all(ix, _chunks(kept, rate, window=0.02, modulo=None))
    assert got[:200] == kept[:200] and abs(got[200] - 300) <= 2 and ix.frames_lost == got[200] - 200
    assert got[200:] == list(range(got[200], got[200] + 200))


# --- LiveSource step accounting (no FMU) ------------------------------------------------------
@pytest.mark.pty
def test_live_source_consumes_exactly_the_frames_due_and_keeps_the_surplus():
    em = Emulator(KVH, noise_profile="kvh1750", seed=9, log_frames=True)
    path = em.open()
    src = LiveSource(f"serial:{path}?{LIVE}", start_time=10.0)
    try:
        with start_when_reader_opens(em, path), src:
            steps = [(10.0, 0.25), (10.25, 0.0004), (10.2504, 0.0996), (10.35, 0.65)]
            res = [src.step(t, h) for t, h in steps]
            time.sleep(0.3)  # surplus frames pile up in the reader's queue ...
            res.append(src.step(11.0, 0.5))  # ... and the next step takes exactly its share
    finally:
        em.close()
    assert [r.expected for r in res] == [250, 0, 100, 650, 500]
    assert [r.frames for r in res] == [250, 0, 100, 650, 500]
    assert all(r.sensor_ok for r in res) and res[-1].frames_dropped == 0 and res[-1].time_s == 1.5
    assert res[1].gyro_deg_h is None  # nothing due: hold
    # the means are those of the emulator's frames 0..249, 250..349, ... (delta angle / nominal 1 ms)
    sent = [KVH_decode(s.frame) for s in em.sent]
    g = np.array([f.gyro for f in sent]) * 1000.0 / units.DEG_PER_H
    a = np.array([f.accel for f in sent])
    for r, (lo, hi) in zip([res[0], res[2], res[3], res[4]], [(0, 250), (250, 350), (350, 1000), (1000, 1500)]):
        np.testing.assert_allclose(r.gyro_deg_h, g[lo:hi].mean(axis=0), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(r.accel_m_s2, a[lo:hi].mean(axis=0), rtol=1e-12)


def KVH_decode(raw):
    from fogcompass.hw.decoder import decode_all

    return decode_all(KVH, raw)[0][0]


@pytest.mark.pty
def test_live_source_on_a_silent_port_gives_up_after_the_timeout():
    em = Emulator(KVH, noise_profile="ideal")
    path = em.open()  # never streams
    try:
        with LiveSource(f"serial:{path}?timeout=0.2") as src:
            t0 = time.monotonic()
            r = src.step(0.0, 1.0)
            waited = time.monotonic() - t0
            r2 = src.step(1.0, 1.0)
    finally:
        em.close()
    assert waited >= 0.2  # it waited the timeout out (how much longer depends on the machine)
    assert (r.frames, r.expected, r.missing, r.sensor_ok, r.gyro_deg_h) == (0, 1000, 1000, False, None)
    assert r2.frames_dropped == 2000 and src.port_status is None  # closed


# --- the FMU chain ----------------------------------------------------------------------------
def _system(fmu_dir, source, stop, compass_profile="none", step=1.0):
    spec = SystemSpec(fmus={"imu": fmu_dir / "FogImu.fmu", "compass": fmu_dir / "Gyrocompass.fmu"},
                      step=step, stop=stop)
    spec.parameters = [("imu", "source", source), ("compass", "latitude_deg", LAT),
                       ("compass", "noise_profile", compass_profile)]
    spec.connections = [("imu", n, "compass", n) for n in SIGNALS]
    spec.records = [("compass", "heading_deg"), ("compass", "heading_sigma_deg"), ("compass", "pitch_deg"),
                    ("compass", "roll_deg"), ("imu", "sensor_ok"), ("imu", "frames_dropped"),
                    ("imu", "samples_in_step"), ("imu", "gyro_x_deg_h"), ("imu", "time_since_power_on_s")]
    return spec


def _live_run(fmu_dir, em, stop, **kw):
    path = em.open()
    t0 = time.monotonic()
    try:
        with start_when_reader_opens(em, path):
            res = run_system(_system(fmu_dir, f"serial:{path}?{LIVE}", stop, **kw))
    finally:
        em.close()
    return res, time.monotonic() - t0


def _err(a, b):
    return wrap_deg(a - b)


@pytest.mark.slow
@pytest.mark.pty
def test_ideal_live_stream_gives_the_true_heading(fmu_dir):
    """Noise-free unit at heading 123.4, pitch 2, roll -1: the chain returns it to float32 precision, in real time."""
    em = Emulator(KVH, heading_deg=123.4, pitch_deg=2.0, roll_deg=-1.0, latitude_deg=LAT, noise_profile="ideal")
    res, wall = _live_run(fmu_dir, em, 6.0)
    assert wall >= 5.999  # paced by the hardware: frame 5999 leaves 5.999 s after the emulator starts
    assert np.all(res["imu.samples_in_step"][1:] == 1000) and np.all(res["imu.sensor_ok"] == 1)
    assert np.all(res["imu.frames_dropped"] == 0)
    assert res["imu.time_since_power_on_s"][-1] == 6.0
    truth = earth.ideal_imu(math.radians(LAT), math.radians(-1.0), math.radians(2.0), math.radians(123.4))
    assert res["imu.gyro_x_deg_h"][-1] == pytest.approx(truth.gyro[0] / units.DEG_PER_H, rel=1e-6)
    ok = res.time >= 5.0
    assert np.max(np.abs(_err(res["compass.heading_deg"][ok], 123.4))) < 2e-4  # float32 frames
    assert np.max(np.abs(res["compass.pitch_deg"][ok] - 2.0)) < 2e-5
    assert np.max(np.abs(res["compass.roll_deg"][ok] + 1.0)) < 2e-5


@pytest.mark.slow
@pytest.mark.pty
def test_noisy_live_stream_heading_within_the_reported_sigma(fmu_dir):
    """kvh1750 noise (ARW 0.012 deg/sqrt(h), BI 0.05 deg/h), 40 s at 1 kHz, true heading 30 deg.

    The white-noise limit for a two-axis estimate is N / (U cos(lat) sqrt(T)) = 0.47 deg at T = 40 s; the
    Gyrocompass's data-based sigma must be of that size and the error within 4 of its sigmas.  (At 1 s steps
    it has a sigma only from 32 step means on: MIN_DECISION_BLOCKS.)
    """
    em = Emulator(KVH, heading_deg=30.0, latitude_deg=LAT, noise_profile="kvh1750", seed=21)
    res, _ = _live_run(fmu_dir, em, 40.0, compass_profile="kvh1750")
    assert np.all(res["imu.sensor_ok"] == 1) and res["imu.frames_dropped"][-1] == 0
    bound = math.degrees(0.012 * units.DEG_PER_SQRT_H / (earth.EARTH_RATE * math.cos(math.radians(LAT))
                                                           * math.sqrt(40.0)))
    assert bound == pytest.approx(0.47, abs=0.01)
    sigma = res["compass.heading_sigma_deg"][-1]
    err = _err(res["compass.heading_deg"][-1], 30.0)
    assert 0.6 * bound < sigma < 3.0 * bound
    assert abs(err) < 4.0 * sigma


FAULTS = FaultConfig(bit_flip_rate=0.01, drop_rate=0.005, truncate_rate=0.005, pause_every_s=6.0, pause_s=0.3, seed=4)


@pytest.mark.slow
def test_faulty_stream_counts_every_lost_frame_and_keeps_the_heading(fmu_dir, tmp_path):
    """Bit flips, dropped bytes, truncations and 0.3 s pauses (more than the 128-frame counter period), exactly.

    The stream is the emulator's, its receive times those of an idle machine (``streams.reader_chunks``),
    recorded and run through the chain as a replay: the FogImu FMU indexes and accounts the frames with the
    same code as a live source, and nothing depends on how the machine schedules a real-time stream.
    """
    em = Emulator(KVH, heading_deg=250.0, latitude_deg=LAT, noise_profile="ideal", faults=FAULTS, port=io.BytesIO(),
                  log_frames=True)
    em.open()
    em.run(max_frames=21_000)
    rec_path = tmp_path / "faulty.fcrec"
    with Recorder(rec_path, KVH.name) as rec:
        for t, data in reader_chunks(em.sent, em.rate_hz):
            rec.write(t, data)
    res = run_system(_system(fmu_dir, f"replay:{rec_path}", 20.0))
    lost = np.array([not s.intact for s in em.sent])
    k0 = int(np.argmin(lost))  # frame 0 of the FMU: the first intact frame
    per_step = lost[k0:k0 + 20000].reshape(20, 1000)
    c = em.counters
    assert c.pauses == 3 and c.frames_faulty > 300
    # exact accounting: frames_dropped, samples and sensor_ok per step follow the emulator's log
    np.testing.assert_array_equal(res["imu.frames_dropped"][1:], np.cumsum(per_step.sum(axis=1)))
    np.testing.assert_array_equal(res["imu.samples_in_step"][1:], 1000 - per_step.sum(axis=1))
    np.testing.assert_array_equal(res["imu.sensor_ok"][1:], per_step.sum(axis=1) == 0)
    assert res["imu.frames_dropped"][-1] > 1000
    ok = res.time >= 5.0
    assert np.max(np.abs(_err(res["compass.heading_deg"][ok], 250.0))) < 2e-4  # no corrupted frame got through


@pytest.mark.slow
@pytest.mark.pty
def test_faulty_live_stream_flags_its_losses_and_keeps_the_heading(fmu_dir):
    """The same faults live through a pty.  What holds however the machine schedules the stream: no corrupted frame
    reaches the compass, the pauses are flagged and counted.  (Exact per-step accounting is the test above: a reader
    held up across a pause sees the silence only through the wrapping counter, see
    ``test_emulator.py::test_frame_indexer_places_a_silence_hidden_in_a_backlog_at_the_backlog_start``.)
    """
    em = Emulator(KVH, heading_deg=250.0, latitude_deg=LAT, noise_profile="ideal", faults=FAULTS, log_frames=True)
    res, _ = _live_run(fmu_dir, em, 20.0)
    c = em.counters
    assert c.pauses >= 3 and c.frames_faulty > 300
    assert np.count_nonzero(res["imu.sensor_ok"][1:] == 0) >= 3  # at least the three steps with a pause
    assert res["imu.frames_dropped"][-1] >= 3 * (300 - 128)  # each pause counted, at worst modulo one period
    ok = res.time >= 5.0
    assert np.max(np.abs(_err(res["compass.heading_deg"][ok], 250.0))) < 2e-4  # no corrupted frame got through


@pytest.mark.slow
@pytest.mark.pty
def test_replay_source_runs_the_recording_as_fast_as_possible(fmu_dir, tmp_path, monkeypatch):
    rec_path = tmp_path / "r.fcrec"
    em = Emulator(KVH, heading_deg=77.0, latitude_deg=LAT, noise_profile="ideal")
    path = em.open()
    try:
        with Recorder(rec_path, KVH.name) as rec, SerialReader(path, KVH, raw_sink=rec.write) as reader:
            assert reader.wait_status(OPEN, 60.0)
            em.start(max_frames=5500)
            assert em.wait(60.0)
            deadline = time.monotonic() + 60.0
            while reader.stats.bytes_read < em.counters.bytes_written and time.monotonic() < deadline:
                time.sleep(0.01)
    finally:
        em.close()
    res = run_system(_system(fmu_dir, f"replay:{rec_path}", 7.0))
    np.testing.assert_array_equal(res["imu.samples_in_step"], [0, 1000, 1000, 1000, 1000, 1000, 500, 0])
    # not paced: the replay source never sleeps on the recorded receive times (checked on the source itself)
    from fogcompass.hw import recorder

    class _NoSleep:
        monotonic = staticmethod(time.monotonic)

        @staticmethod
        def sleep(seconds):
            raise AssertionError(f"a replay source slept {seconds} s: it must run as fast as possible")

    with monkeypatch.context() as m:
        m.setattr(recorder, "time", _NoSleep)
        with LiveSource(f"replay:{rec_path}") as src:
            frames = [src.step(float(k), 1.0).frames for k in range(7)]
    assert frames == [1000, 1000, 1000, 1000, 1000, 500, 0]
    np.testing.assert_array_equal(res["imu.sensor_ok"], [1, 1, 1, 1, 1, 1, 0, 0])  # the recording ends at 5.5 s
    np.testing.assert_array_equal(res["imu.frames_dropped"][-2:], [500, 1500])
    assert abs(_err(res["compass.heading_deg"][5], 77.0)) < 2e-4


@pytest.mark.parametrize("source,pattern", [
    ("serial:/dev/ttyUSB0?bud=9600", "source = 'serial:/dev/ttyUSB0?bud=9600': unknown key 'bud'"),
    ("replay:/nonexistent/x.fcrec", "/nonexistent/x.fcrec: cannot open"),
    ("serial:/dev/ttyUSB0?frame_profile=nope", "neither a built-in profile"),
    ("usb:/dev/ttyUSB0", "is not 'simulated', 'serial:<url>?...' or 'replay:<path>?...'"),
])
def test_bad_sources_fail_initialisation_with_a_message(fmu_dir, source, pattern):
    with pytest.raises(CosimError) as err:
        run_system(_system(fmu_dir, source, 1.0))
    assert "exitInitializationMode" in str(err.value) and pattern in str(err.value)


def test_frames_of_a_profile_with_bad_status_make_sensor_ok_false(fmu_dir, tmp_path):
    """A recording in which the unit flags its gyro z invalid for one second."""
    rec_path = tmp_path / "status.fcrec"
    truth = earth.ideal_imu(math.radians(LAT), 0.0, 0.0, math.radians(10.0))
    with Recorder(rec_path, KVH.name) as rec:
        for k in range(3000):
            status = 0x73 if 1000 <= k < 2000 else 0x77
            rec.write(1000.0 + k / 1000.0, encode_frame(KVH, truth.gyro / 1000.0, truth.accel, sequence=k,
                                                        status=status))
    res = run_system(_system(fmu_dir, f"replay:{rec_path}", 3.0))
    np.testing.assert_array_equal(res["imu.sensor_ok"], [1, 1, 0, 1])
    np.testing.assert_array_equal(res["imu.samples_in_step"], [0, 1000, 0, 1000])  # flagged frames not averaged
    assert res["imu.frames_dropped"][-1] == 0

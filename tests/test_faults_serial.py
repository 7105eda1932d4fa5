"""Fault matrix of the serial side: real pseudo-terminals, damaged streams, damaged recordings, record and replay.

* Byte streams with faults (garbage, truncated frames, CRC errors, a corrupt header byte, a sequence gap, the wrong
  frame profile) are written into the master of a real pseudo-terminal (``os.openpty``) and read from its slave
  path by :class:`SerialReader`: the frames that come out are exactly the intact ones, and the counters are those
  of the offline decoder on the same bytes (``decode_all``) and the stated numbers.
* Port faults: an unplugged port, a port that goes silent and comes back, a pty that closes mid-stream (the
  bytes before the close all arrive; a recording of them is lossless).
* Recording faults (corrupt length fields, length 0, NaN and jumping receive times, cut files, appended garbage,
  corrupt headers): :func:`read_recording` resynchronises and names the loss; ``fogcompass replay`` exits 2
  naming it (the previous output byte-identical, no temporary left) and replays exactly the valid records with
  ``--allow-partial``.

Waits on a live port end as soon as their condition holds (``WAIT_S`` is only a safety net); no assertion times
the machine.
"""

import math
import os
import re
import struct
import termios
import threading
import time
import tty

import numpy as np
import pytest

from fogcompass.cli import main
from fogcompass.datafile import read_csv
from fogcompass.hw.decoder import decode_all
from fogcompass.hw.profiles import encode_frame, load_profile
from fogcompass.hw.reader import PortStatus, SerialReader
from fogcompass.hw.recorder import Recorder, RecordingError, read_recording
from streams import wait_until

KVH = load_profile("kvh1750-a")
WAIT_S = 30.0
FRAMES = [encode_frame(KVH, [1e-7 * (k + 1), 2e-7, 3e-7], [0.0, 0.0, -1.0], sequence=k, temperature=25.0)
          for k in range(60)]
_RNG_BYTES = np.random.default_rng(2025).bytes(4000)


def _flip(frame, pos):
    b = bytearray(frame)
    b[pos] ^= 0x10
    return bytes(b)


def _wait_until(cond, timeout=WAIT_S):
    return wait_until(cond, timeout)


@pytest.fixture
def pty_pair():
    """A raw pseudo-terminal: ``{"master": fd, "slave": fd, "path": slave path}``; whatever is open is closed after."""
    master, slave = os.openpty()
    tty.setraw(slave, termios.TCSANOW)
    pair = {"master": master, "slave": slave, "path": os.ttyname(slave)}
    yield pair
    for key in ("master", "slave"):
        if pair[key] is not None:
            try:
                os.close(pair[key])
            except OSError:
                pass


def _write_all(fd, data, piece=None):
    """Write ``data`` into a pty master (``piece`` bytes per write, default all at once)."""
    step = piece or len(data) or 1
    for lo in range(0, len(data), step):
        view = memoryview(data[lo:lo + step])
        while view:
            view = view[os.write(fd, view):]


def _close_master(pair):
    os.close(pair["master"])
    pair["master"] = None


# --- byte-stream faults through a real pty ---------------------------------------------------------------------
F = FRAMES
STREAMS = [
    # id, bytes on the wire, indices of the frames that must come out, profile, counters that must hold
    ("clean", b"".join(F), list(range(60)), "kvh1750-a", dict(checksum_failures=0, bytes_skipped=0)),
    ("garbage-between", b"".join(F[:30]) + _RNG_BYTES[:100] + b"".join(F[30:]), list(range(60)), "kvh1750-a",
     dict(bytes_skipped=100, checksum_failures=0, frames_dropped=0)),
    ("garbage-leading", _RNG_BYTES[:500] + b"".join(F), list(range(60)), "kvh1750-a",
     dict(bytes_skipped=500, frames_dropped=0)),
    ("fake-headers-in-garbage", b"".join(F[:10]) + (KVH.header + _RNG_BYTES[:40]) * 3 + b"".join(F[10:]),
     list(range(60)), "kvh1750-a", dict(checksum_failures=3, bytes_skipped=132, frames_dropped=0)),
    ("truncated-frame", b"".join(F[:20]) + F[20][:17] + b"".join(F[21:]), [k for k in range(60) if k != 20],
     "kvh1750-a", dict(checksum_failures=1, bytes_skipped=17, sequence_gaps=1, frames_dropped=1)),
    ("crc-errors", b"".join(_flip(f, 10) if k in (5, 15, 25) else f for k, f in enumerate(F)),
     [k for k in range(60) if k not in (5, 15, 25)], "kvh1750-a",
     dict(checksum_failures=3, sequence_gaps=3, frames_dropped=3)),
    ("corrupt-header-byte", b"".join(_flip(f, 1) if k == 10 else f for k, f in enumerate(F)),
     [k for k in range(60) if k != 10], "kvh1750-a", dict(checksum_failures=0, bytes_skipped=36, frames_dropped=1)),
    ("sequence-gap", b"".join(F[:10] + F[40:]), list(range(10)) + list(range(40, 60)), "kvh1750-a",
     dict(sequence_gaps=1, frames_dropped=30, checksum_failures=0)),
    ("byte-by-byte", b"".join(F[:20]), list(range(20)), "kvh1750-a", dict(checksum_failures=0, bytes_skipped=0)),
    ("only-garbage", _RNG_BYTES[:2000], [], "kvh1750-a", dict(checksum_failures=0)),
    ("wrong-profile-binary", b"".join(F), [], "stim300-93", dict()),
    ("wrong-profile-ascii", b"".join(F), [], "ascii-csv", dict()),
]


@pytest.mark.parametrize("data,expected,profile,counters", [s[1:] for s in STREAMS], ids=[s[0] for s in STREAMS])
@pytest.mark.pty
def test_a_faulty_stream_on_a_pty_gives_exactly_the_intact_frames(pty_pair, data, expected, profile, counters):
    ref_frames, ref = decode_all(load_profile(profile), data)
    with SerialReader(pty_pair["path"], profile, timeout=5.0, reconnect=False) as reader:
        assert reader.wait_status(PortStatus.CONNECTED, WAIT_S)
        _write_all(pty_pair["master"], data, piece=1 if len(data) < 1000 else None)
        assert _wait_until(lambda: reader.stats.bytes_read == len(data))
        got = reader.wait_frames(len(expected), timeout=WAIT_S) if expected else reader.frames()
        st = reader.stats
    assert [f.raw for _, f in got] == [F[k] for k in expected]  # intact frames, in order, nothing made up
    assert [f.raw for f in ref_frames] == [F[k] for k in expected]
    assert st.frames == len(expected) and st.overruns == 0
    for name, value in counters.items():
        assert getattr(st, name) == value, (name, st)
    for name in ("checksum_failures", "sequence_gaps", "frames_dropped"):
        assert getattr(st, name) == getattr(ref, name), (name, st, ref)  # the live reader counts as the decoder
    if not expected:
        assert st.checksum_failures + st.bytes_skipped + st.ascii_errors > 0  # a wrong profile is never silent


# --- port faults ---------------------------------------------------------------------------------------------
def test_an_unplugged_port_is_disconnected_and_named():
    with SerialReader("/dev/ttyNOPE", KVH, reconnect=False) as reader:
        assert reader.wait_status(PortStatus.DISCONNECTED, WAIT_S)
        assert "/dev/ttyNOPE" in reader.stats.last_error and reader.stats.bytes_read == 0
        assert reader.frames() == []


@pytest.mark.pty
def test_a_port_that_goes_silent_is_reported_and_recovers(pty_pair):
    t0 = time.monotonic()
    with SerialReader(pty_pair["path"], KVH, timeout=0.2) as reader:
        assert reader.wait_status(PortStatus.CONNECTED, WAIT_S)
        _write_all(pty_pair["master"], b"".join(F[:30]))
        first = reader.wait_frames(30, timeout=WAIT_S)
        assert reader.wait_status(PortStatus.SILENT, WAIT_S)
        assert time.monotonic() - t0 >= 0.2  # never called silent before its timeout
        assert re.search(r"no data from .* for more than 0\.2 s", reader.stats.last_error)
        _write_all(pty_pair["master"], b"".join(F[30:]))
        assert reader.wait_status(PortStatus.CONNECTED, WAIT_S)
        second = reader.wait_frames(30, timeout=WAIT_S)
        st = reader.stats
    assert [f.raw for _, f in first + second] == F
    assert (st.frames, st.frames_dropped, st.checksum_failures) == (60, 0, 0)


@pytest.mark.pty
def test_a_pty_that_closes_mid_stream_delivers_every_byte_before_the_close(pty_pair):
    chunks = []
    half = F[30][:20]
    with SerialReader(pty_pair["path"], KVH, timeout=5.0, reconnect=False,
                      raw_sink=lambda t, data: chunks.append(bytes(data))) as reader:
        assert reader.wait_status(PortStatus.CONNECTED, WAIT_S)
        _write_all(pty_pair["master"], b"".join(F[:30]) + half)
        frames = reader.wait_frames(30, timeout=WAIT_S)
        assert _wait_until(lambda: reader.stats.bytes_read == 30 * 36 + 20)
        _close_master(pty_pair)  # unplugged mid-frame
        assert reader.wait_status(PortStatus.DISCONNECTED, WAIT_S)
        st = reader.stats
    assert [f.raw for _, f in frames] == F[:30]  # the half frame is not decoded into a frame
    assert b"".join(chunks) == b"".join(F[:30]) + half  # but the raw sink (a recorder) has every byte
    assert pty_pair["path"] in st.last_error and st.frames == 30


@pytest.mark.pty
def test_record_from_a_pty_that_closes_mid_stream_is_lossless(pty_pair, tmp_path, capsys):
    out = tmp_path / "live.fcrec"
    data = b"".join(F) + F[0][:11]

    def feed():
        _wait_until(out.exists)  # the recorder opens its file once the port is opened
        time.sleep(0.2)
        _write_all(pty_pair["master"], data, piece=360)
        time.sleep(0.2)
        _close_master(pty_pair)

    th = threading.Thread(target=feed, name="pty-feed")
    th.start()
    try:
        rc = main(["record", "--port", pty_pair["path"], "--profile", "kvh1750-a", "--duration", "1.5",
                   "-o", str(out)])
    finally:
        th.join(WAIT_S)
    cap = capsys.readouterr()
    assert rc == 1, cap.err  # complete as far as it goes, but the stream has a gap: exit 1 and a warning
    rec = read_recording(out)
    assert rec.data() == data and not rec.partial  # every byte, the cut frame included
    assert "frames 60" in cap.out and "last port error" in cap.out  # the loss of the port is reported
    assert "warning: the port was lost" in cap.err and "holds every byte received, with a gap" in cap.err
    assert not list(tmp_path.glob(".*.part"))


# --- recording faults ------------------------------------------------------------------------------------------
N_REC = 20
REC_SIZE = 12 + 3 * 36


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A recording of 20 records of 3 frames each, receive times 1000 + 0.01 k; (bytes, data offset)."""
    path = tmp_path_factory.mktemp("rec") / "good.fcrec"
    with Recorder(path, KVH.name, start_time=999.0, metadata={"port": "test"}) as rec:
        for k in range(N_REC):
            rec.write(1000.0 + 0.01 * k, b"".join(F[3 * k:3 * k + 3]))
    return path.read_bytes(), read_recording(path)._data_offset


def _at(k, field=0):
    """Offset of record k's length (field 0) or time (field 4) from the data start."""
    return k * REC_SIZE + field


def _damage(kind):
    """(function of (bytes, data offset) -> damaged bytes, records left, corrupt bytes, truncated bytes, resyncs)."""
    def patch(k, field, fmt, value):
        def f(raw, off):
            b = bytearray(raw)
            struct.pack_into(fmt, b, off + _at(k, field), value)
            return bytes(b)
        return f

    return {
        "length-first": (patch(0, 0, "<I", 0xFFFFFF), 19, REC_SIZE, 0, 1),
        "length-middle": (patch(7, 0, "<I", 0x7FFFFFFF), 19, REC_SIZE, 0, 1),
        "length-last": (patch(19, 0, "<I", 0xFFFFFF), 19, REC_SIZE, 0, 1),
        "length-zero": (patch(4, 0, "<I", 0), 19, REC_SIZE, 0, 1),
        "time-nan": (patch(12, 4, "<d", math.nan), 19, REC_SIZE, 0, 1),
        "time-jump-2h": (patch(12, 4, "<d", 1000.12 + 7200.0), 19, REC_SIZE, 0, 1),
        "time-step-back": (patch(12, 4, "<d", 1000.12 - 120.0), 19, REC_SIZE, 0, 1),
        "two-corruptions": (lambda raw, off: patch(15, 0, "<I", 0)(patch(3, 4, "<d", math.inf)(raw, off), off),
                            18, 2 * REC_SIZE, 0, 2),
        "cut-in-record-header": (lambda raw, off: raw[:off + _at(19) + 7], 19, 0, 7, 0),
        "cut-in-record-data": (lambda raw, off: raw[:-50], 19, 0, REC_SIZE - 50, 0),
        "garbage-appended": (lambda raw, off: raw + _RNG_BYTES[:300], 20, 300, 0, 1),
    }[kind]


DAMAGES = ["length-first", "length-middle", "length-last", "length-zero", "time-nan",
           "time-jump-2h", "time-step-back", "two-corruptions", "cut-in-record-header", "cut-in-record-data",
           "garbage-appended"]


@pytest.mark.parametrize("kind", DAMAGES)
def test_a_damaged_recording_resyncs_names_the_loss_and_replays_only_with_allow_partial(
        tmp_path, capsys, recording, kind):
    raw, off = recording
    damage, records, corrupt, truncated, resyncs = _damage(kind)
    path = tmp_path / "d.fcrec"
    path.write_bytes(damage(raw, off))
    rec = read_recording(path)
    assert (rec.records, rec.corrupt_bytes, rec.truncated_bytes, rec.resyncs) == (records, corrupt, truncated,
                                                                                 resyncs)
    assert rec.partial
    kept = [c.data for c in rec.chunks()]
    whole = [b"".join(F[3 * k:3 * k + 3]) for k in range(N_REC)]
    assert all(c in whole for c in kept) and len(kept) == records  # no record is made up or cut
    loss = rec.describe_loss()
    if corrupt:
        assert f"{corrupt} corrupt bytes skipped at {resyncs} place(s)" in loss
    if truncated:
        assert f"a cut final record of {truncated} bytes" in loss

    out = tmp_path / "out.csv"
    out.write_bytes(b"time_s,x\n0,1\n")
    assert main(["replay", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"partial recording: {loss}" in err[0] and "--allow-partial" in err[0]
    assert out.read_bytes() == b"time_s,x\n0,1\n" and not list(tmp_path.glob(".*.part"))
    assert main(["replay", str(path), "-o", str(out), "--allow-partial"]) == 0
    assert f"left out: {loss}" in capsys.readouterr().out
    assert len(read_csv(out)) == 3 * sum(1 for c in kept)  # exactly the frames of the valid records


def test_a_length_field_corrupted_to_a_plausible_value_is_caught_by_the_frame_checksum(tmp_path, capsys, recording):
    """The record format has no per-record checksum: a length one byte short still reads as a record (and the
    byte after it as corrupt); the frame it cuts then fails its CRC in the replay, which counts it."""
    raw, off = recording
    b = bytearray(raw)
    struct.pack_into("<I", b, off + _at(9), 3 * 36 - 1)
    path = tmp_path / "short.fcrec"
    path.write_bytes(bytes(b))
    rec = read_recording(path)
    assert (rec.records, rec.corrupt_bytes, rec.resyncs) == (N_REC, 1, 1)
    assert main(["replay", str(path), "-o", str(tmp_path / "o.csv")]) == 2
    assert "1 corrupt bytes skipped at 1 place(s)" in capsys.readouterr().err
    assert main(["replay", str(path), "-o", str(tmp_path / "o.csv"), "--allow-partial"]) == 0
    out = capsys.readouterr().out
    assert len(read_csv(tmp_path / "o.csv")) == 3 * N_REC - 1  # the cut frame is lost, and counted
    assert "checksum failures 1" in out and "frames dropped 1" in out


@pytest.mark.parametrize("make,pattern", [
    (lambda raw, off: b"", "not a fogcompass recording"),
    (lambda raw, off: b"PK\x03\x04" + raw[4:], "not a fogcompass recording"),
    (lambda raw, off: raw[:10], "header cut short"),
    (lambda raw, off: raw[:8 + 14 + 3], "header cut short"),
    (lambda raw, off: raw[:8] + struct.pack("<H", 7) + raw[10:], "format version 7, this reader knows 1, 2"),
    (lambda raw, off: raw[:12] + struct.pack("<d", math.inf) + raw[20:], "corrupt header: start time inf"),
    (lambda raw, off: raw[:20] + struct.pack("<H", 0xFFFF) + raw[22:], "header cut short"),
    (lambda raw, off: raw[:off - 16] + b"{not json!}!!!!!" + raw[off:], "header metadata is not JSON"),
    (lambda raw, off: raw[:off - 16] + b'["a list", 1234]' + raw[off:], "header metadata is a JSON list"),
], ids=["empty", "zip-magic", "fixed-cut", "name-cut", "version", "start-inf", "name-length", "meta-not-json",
        "meta-list"])
def test_a_recording_with_a_corrupt_header_is_refused_naming_the_file(tmp_path, capsys, recording, make, pattern):
    raw, off = recording
    path = tmp_path / "bad.fcrec"
    path.write_bytes(make(raw, off))
    with pytest.raises(RecordingError, match=re.escape(pattern)) as err:
        read_recording(path)
    assert str(path) in str(err.value)
    out = tmp_path / "out.csv"
    assert main(["replay", str(path), "-o", str(out), "--allow-partial"]) == 2  # no flag makes a header readable
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and pattern in line and not out.exists()


def test_replay_of_an_empty_or_frameless_recording_writes_nothing(tmp_path, capsys):
    for name, content in (("empty.fcrec", b""), ("head.fcrec", None), ("noise.fcrec", _RNG_BYTES[:500])):
        path = tmp_path / name
        if content is None:
            with Recorder(path, KVH.name, start_time=1.0):
                pass
        elif name == "noise.fcrec":
            with Recorder(path, KVH.name, start_time=1.0) as rec:
                rec.write(2.0, content)
        else:
            path.write_bytes(content)
        assert main(["replay", str(path), "-o", str(tmp_path / "x.csv")]) == 2
        err = capsys.readouterr().err
        assert ("not a fogcompass recording" if content == b"" else "no frame decoded with profile kvh1750-a") in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.fcrec", "head.fcrec", "noise.fcrec"]


def test_appending_to_a_damaged_recording_is_refused_and_changes_nothing(tmp_path, recording):
    raw, off = recording
    path = tmp_path / "cut.fcrec"
    path.write_bytes(raw[:-5])
    with pytest.raises(RecordingError, match=r"ends in a cut record \(\d+ bytes\).*record into a new file"):
        Recorder(path, KVH.name, mode="a")
    assert path.read_bytes() == raw[:-5]

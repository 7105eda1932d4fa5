"""Lossless recording of a serial stream and its replay.

A recording keeps every byte read from the port, in the chunks it was read,
with the receive time of each chunk -- not decoded frames -- so a replay can
decode it again with another profile or a fixed decoder, and nothing the
decoder rejected is lost.

File format (``.fcrec``; all integers little-endian, times IEEE-754 float64)
----------------------------------------------------------------------------
Header::

    offset  size  field
    0       8     magic  89 46 43 52 0D 0A 1A 0A   ("\\x89FCR\\r\\n\\x1a\\n")
    8       2     u16 format version (2; 1 has no header CRC)
    10      2     u16 flags (0; reserved)
    12      8     f64 start time [s since the Unix epoch]
    20      2     u16 N: length of the profile name
    22      N     profile name, UTF-8
    22+N    4     u32 M: length of the metadata
    26+N    4     u32 CRC-32 (zlib) of the header without this field: bytes 0 .. 26+N and the metadata
    30+N    M     metadata: a JSON object, UTF-8 (port, baud, generator, ...)

A version-2 header whose CRC does not match is refused ("header damaged"): one flipped bit in the
start time would shift every receive time by years.  Version-1 files (no CRC) are still read.

then records, appended one after the other::

    4     u32 L: data length (>= 1)
    8     f64 receive time of the chunk [s since the Unix epoch]
    L     the bytes, exactly as read

The file is only ever appended to, and the writer flushes it to the operating
system every ``flush_interval_s`` (and on close), so after the writing
process is killed the file is readable up to the last complete record: a
final record cut short (fewer than 12 + L bytes) is ignored by the reader and
its size reported as ``truncated_bytes``.  The writer splits chunks into
records of at most ``MAX_RECORD_BYTES`` (1 MiB).

A record whose header is impossible (length 0 or over ``MAX_RECORD_BYTES``,
a non-finite time, a time more than an hour after or a minute before the
previous record's, or a
length that runs past the end of the file while more records follow) is
corrupt: the reader skips forward to the next position where a chain of
valid records starts (or the file ends exactly), and counts the skipped bytes
(``corrupt_bytes``) and the skips (``resyncs``).  A recording with corrupt or
truncated bytes is *partial*; ``fogcompass replay`` refuses it unless told
``--allow-partial``.

Examples
--------
>>> with Recorder("run.fcrec", "kvh1750-a") as rec:          # doctest: +SKIP
...     rec.write(receive_clock(), chunk)
>>> r = read_recording("run.fcrec")                          # doctest: +SKIP
>>> for t, frame in replay_frames("run.fcrec"):              # doctest: +SKIP
...     ...
>>> record_port("/dev/ttyUSB0", "kvh1750-a", "run.fcrec", duration_s=60.0)   # doctest: +SKIP
>>> replay_record("run.fcrec", "run.csv")                    # doctest: +SKIP

:func:`record_port` and :func:`replay_record` are what ``fogcompass record`` and
``fogcompass replay`` do: record a serial port into a recording file, and decode a
recording into an IMU data file.
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from fogcompass.hw.decoder import Decoder
from fogcompass.hw.reader import HardwareError, PortStatus, SerialReader, as_profile

__all__ = [
    "MAGIC",
    "FORMAT_VERSION",
    "MAX_RECORD_BYTES",
    "RecordingError",
    "Recorder",
    "Recording",
    "Chunk",
    "read_recording",
    "FrameReplay",
    "replay_frames",
    "RecordProgress",
    "RecordResult",
    "record_port",
    "ReplayResult",
    "replay_record",
]

MAGIC = b"\x89FCR\r\n\x1a\n"
FORMAT_VERSION = 2
#: the versions this reader reads (1: no header CRC)
READ_VERSIONS = (1, 2)
_FIXED = struct.Struct("<8sHHdH")
_U32 = struct.Struct("<I")
_RECORD = struct.Struct("<Id")
_MAX_NAME = 0xFFFF
#: the longest record the writer makes (longer chunks are split) and the reader accepts
MAX_RECORD_BYTES = 1 << 20
#: largest plausible jumps of the receive time between consecutive records [s]: forward (a pause),
#: backward (the system clock stepped back)
_MAX_TIME_JUMP_S = 3600.0
_MAX_TIME_STEP_BACK_S = 60.0
#: consecutive valid records that confirm a resynchronisation point
_RESYNC_CHAIN = 3


class RecordingError(HardwareError):
    """A recording that cannot be written or read; the message names the file and the offset."""


class Chunk(NamedTuple):
    """One record: ``time`` receive time [s since the epoch], ``data`` the bytes read."""

    time: float
    data: bytes


class Recorder:
    """Append raw chunks with their receive times to a recording file.

    Parameters
    ----------
    path : str or Path
        Output file.
    profile_name : str
        Name of the frame profile the stream follows (stored in the header).
    start_time : float, optional
        Start time [s since the epoch] (default: now).
    metadata : dict, optional
        JSON-able description (port, baud, ...), stored in the header.
    flush_interval_s : float
        Longest time between flushes to the operating system [s] (0: every write).
    fsync : bool
        Also ``os.fsync`` at every flush (survives a power cut, not only a
        killed process; slower).
    mode : {"x", "w", "a"}
        ``"x"`` (default): a new file, an error if ``path`` exists -- written in
        place, so a killed recorder leaves a readable file; ``"w"``: replace
        an existing file -- the recording goes to a temporary file beside it,
        renamed over ``path`` by :meth:`close` (a killed recorder leaves the old
        file whole and the new one as ``.NAME.*.part``); ``"a"``: append to an
        existing recording of the same profile (the header is kept; refused
        if the file ends in a cut record).
    """

    def __init__(self, path, profile_name: str, *, start_time=None, metadata=None, flush_interval_s: float = 0.2,
                 fsync: bool = False, mode: str = "x"):
        if mode not in ("x", "w", "a"):
            raise ValueError(f"mode must be 'x', 'w' or 'a', got {mode!r}")
        self.path = Path(path)
        name = str(profile_name).encode("utf-8")
        if len(name) > _MAX_NAME:
            raise RecordingError(f"{self.path}: profile name is {len(name)} bytes, at most {_MAX_NAME}")
        meta = json.dumps(metadata or {}, sort_keys=True).encode("utf-8")
        self.start_time = float(time.time() if start_time is None else start_time)
        self.profile_name = str(profile_name)
        self.flush_interval_s = float(flush_interval_s)
        self.mode = mode
        self._fsync = bool(fsync)
        self._lock = threading.Lock()
        self._partial = None  # the temporary file of mode "w"
        self.records = 0
        self.data_bytes = 0
        head = _FIXED.pack(MAGIC, FORMAT_VERSION, 0, self.start_time, len(name)) + name + _U32.pack(len(meta))
        header = head + _U32.pack(zlib.crc32(head + meta)) + meta
        if self.path.is_dir():
            raise RecordingError(f"{self.path}: is a directory, not a recording file")
        for parent in self.path.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise RecordingError(f"{self.path}: cannot write ({parent} is a file, not a folder)")
                break
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if mode == "x":
                try:
                    self._fh = open(self.path, "xb")  # noqa: SIM115 - closed in close()
                except FileExistsError:
                    raise RecordingError(f"{self.path}: exists; choose another file, or overwrite or append to it "
                                         f"explicitly (fogcompass record --overwrite / --append)") from None
                self._fh.write(header)
            elif mode == "w":
                import tempfile

                fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".part", dir=self.path.parent)
                self._partial = Path(tmp)
                self._fh = os.fdopen(fd, "wb")
                self._fh.write(header)
            else:
                old = read_recording(self.path)
                if old.profile_name != self.profile_name:
                    raise RecordingError(f"{self.path}: is a recording of profile {old.profile_name!r}; cannot append "
                                         f"{self.profile_name!r} frames to it")
                if old.truncated_bytes or old.corrupt_bytes:
                    raise RecordingError(f"{self.path}: ends in a cut record ({old.truncated_bytes} bytes) or has "
                                         f"corrupt bytes ({old.corrupt_bytes}); appending would bury them -- record "
                                         f"into a new file")
                self._fh = open(self.path, "ab")  # noqa: SIM115
                self.start_time = old.start_time
            self._fh.flush()
        except OSError as exc:
            if self._partial is not None:
                self._partial.unlink(missing_ok=True)
            raise RecordingError(f"{self.path}: cannot write ({exc.strerror or exc})") from None
        self._last_flush = time.monotonic()

    def write(self, t: float, data) -> None:
        """Append one chunk ``data`` received at ``t`` [s since the epoch] (empty chunks are skipped)."""
        if not data:
            return
        data = bytes(data)
        with self._lock:
            if self._fh is None:
                raise RecordingError(f"{self.path}: write after close")
            if not math.isfinite(t):
                raise RecordingError(f"{self.path}: receive time {t!r} is not finite")
            try:
                for lo in range(0, len(data), MAX_RECORD_BYTES):
                    piece = data[lo:lo + MAX_RECORD_BYTES]
                    self._fh.write(_RECORD.pack(len(piece), float(t)) + piece)
                    self.records += 1
                self.data_bytes += len(data)
                now = time.monotonic()
                if now - self._last_flush >= self.flush_interval_s:
                    self._flush()
                    self._last_flush = now
            except OSError as exc:
                raise RecordingError(f"{self.path}: cannot write ({exc.strerror or exc})") from None

    def _flush(self):
        self._fh.flush()
        if self._fsync:
            os.fsync(self._fh.fileno())

    def flush(self) -> None:
        """Flush to the operating system now."""
        with self._lock:
            if self._fh is not None:
                self._flush()

    def close(self) -> None:
        """Flush and close (idempotent); in mode ``"w"`` the recording then replaces the old file."""
        with self._lock:
            if self._fh is None:
                return
            try:
                self._fh.flush()
                os.fsync(self._fh.fileno())
            finally:
                self._fh.close()
                self._fh = None
            if self._partial is not None:
                os.replace(self._partial, self.path)
                self._partial = None

    def abandon(self):
        """Close after a failure, keeping what was recorded: mode ``"w"`` leaves the old file as it was and the
        new recording in its temporary file (returned); the other modes keep the file itself (None returned)."""
        with self._lock:
            if self._fh is not None:
                try:
                    self._fh.flush()
                except OSError:
                    pass
                try:
                    self._fh.close()  # flushes what is still buffered once more: a full disk fails again
                except OSError:
                    pass
                self._fh = None
            kept, self._partial = self._partial, None
            return kept

    def discard(self) -> None:
        """Close without publishing: in mode ``"w"`` the old file stays and the new one is deleted; in mode
        ``"x"`` the new file is deleted (only if nothing was recorded); in mode ``"a"`` nothing is removed."""
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None
            if self._partial is not None:
                self._partial.unlink(missing_ok=True)
                self._partial = None
            elif self.mode == "x" and self.records == 0:
                self.path.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass(frozen=True)
class Recording:
    """A recording file, scanned (see the module docstring for the format).

    Attributes
    ----------
    path : Path
    profile_name : str
    start_time : float
        [s since the Unix epoch]
    metadata : dict
    records : int
        Complete, valid records.
    data_bytes : int
        Bytes in those records.
    truncated_bytes : int
        Bytes of an incomplete final record (ignored), 0 for a cleanly closed file.
    corrupt_bytes : int
        Bytes skipped as corrupt (a record header that cannot be right, and what follows it up to the
        next valid chain of records).
    resyncs : int
        Places where the reader skipped corrupt bytes.
    version : int
    """

    path: Path
    profile_name: str
    start_time: float
    metadata: dict = field(default_factory=dict)
    records: int = 0
    data_bytes: int = 0
    truncated_bytes: int = 0
    corrupt_bytes: int = 0
    resyncs: int = 0
    version: int = FORMAT_VERSION
    _data_offset: int = field(default=0, repr=False)
    _end_offset: int = field(default=0, repr=False)
    #: (start, end) byte ranges of the runs of valid records
    _segments: tuple = field(default=(), repr=False)

    @property
    def partial(self) -> bool:
        """True if bytes were skipped (corrupt) or cut off (truncated)."""
        return bool(self.truncated_bytes or self.corrupt_bytes)

    def describe_loss(self) -> str:
        """One phrase naming what a replay of this file leaves out."""
        parts = []
        if self.corrupt_bytes:
            parts.append(f"{self.corrupt_bytes} corrupt bytes skipped at {self.resyncs} place(s)")
        if self.truncated_bytes:
            parts.append(f"a cut final record of {self.truncated_bytes} bytes")
        return "; ".join(parts) or "nothing"

    def chunks(self):
        """Iterator of :class:`Chunk` over the valid records, in file order (a new one each call)."""
        segments = self._segments or ((self._data_offset, self._end_offset),)
        with open(self.path, "rb") as fh:
            for start, end in segments:
                fh.seek(start)
                pos = start
                while pos < end:
                    length, t = _RECORD.unpack(fh.read(_RECORD.size))
                    data = fh.read(length)
                    pos += _RECORD.size + length
                    yield Chunk(t, data)

    def data(self) -> bytes:
        """All recorded bytes, concatenated."""
        return b"".join(c.data for c in self.chunks())


class _Scanner:
    """Record headers of a recording's bytes, checked for plausibility."""

    def __init__(self, buf, size):
        self.buf, self.size = buf, size

    def header(self, pos, prev_t):
        """(length, time, 'ok' | 'cut' | 'bad') of the record at ``pos``."""
        if pos + _RECORD.size > self.size:
            return 0, 0.0, "cut"
        length, t = _RECORD.unpack_from(self.buf, pos)
        if not (1 <= length <= MAX_RECORD_BYTES) or not math.isfinite(t) or \
                (prev_t is not None and not -_MAX_TIME_STEP_BACK_S <= t - prev_t <= _MAX_TIME_JUMP_S):
            return length, t, "bad"
        if pos + _RECORD.size + length > self.size:
            return length, t, "cut"
        return length, t, "ok"

    def chain_at(self, pos, prev_t) -> bool:
        """A valid record at ``pos`` followed by valid ones (_RESYNC_CHAIN in all, or up to the exact end)."""
        for _ in range(_RESYNC_CHAIN):
            length, t, state = self.header(pos, prev_t)
            if state != "ok":
                return False
            pos += _RECORD.size + length
            prev_t = t
            if pos == self.size:
                return True
        return True


def read_recording(path) -> Recording:
    """Open and scan a recording (resynchronising past corrupt records, see the module docstring).

    Raises
    ------
    RecordingError
        No such file, not a recording (bad magic), an unknown version, a cut or corrupt header.
    """
    path = Path(path)
    try:
        fh = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open ({exc.strerror or exc})") from None
    with fh:
        size = os.fstat(fh.fileno()).st_size
        head = fh.read(_FIXED.size)
        if len(head) < 8 or head[:8] != MAGIC:
            raise RecordingError(f"{path}: not a fogcompass recording (magic {head[:8].hex()!r}, "
                                 f"expected {MAGIC.hex()!r})")
        if len(head) < _FIXED.size:
            raise RecordingError(f"{path}: header cut short ({size} bytes)")
        _, version, _flags, start, n_name = _FIXED.unpack(head)
        if version not in READ_VERSIONS:
            raise RecordingError(f"{path}: format version {version}, this reader knows "
                                 f"{', '.join(str(v) for v in READ_VERSIONS)}")
        if not math.isfinite(start):
            raise RecordingError(f"{path}: corrupt header: start time {start!r} is not finite")
        name = fh.read(n_name)
        m = fh.read(_U32.size)
        if len(name) < n_name or len(m) < _U32.size:
            raise RecordingError(f"{path}: header cut short ({size} bytes)")
        (n_meta,) = _U32.unpack(m)
        crc = None
        if version >= 2:
            c = fh.read(_U32.size)
            if len(c) < _U32.size:
                raise RecordingError(f"{path}: header cut short ({size} bytes)")
            (crc,) = _U32.unpack(c)
        meta_bytes = fh.read(n_meta)
        if len(meta_bytes) < n_meta:
            raise RecordingError(f"{path}: header cut short ({size} bytes)")
        try:
            meta = json.loads(meta_bytes.decode("utf-8")) if n_meta else {}
        except ValueError as exc:
            raise RecordingError(f"{path}: header metadata is not JSON ({exc})") from None
        except RecursionError:
            raise RecordingError(f"{path}: header metadata is nested too deeply to be a recording's (a damaged or "
                                 "crafted file)") from None
        if not isinstance(meta, dict):
            raise RecordingError(f"{path}: header metadata is a JSON {type(meta).__name__}, not an object")
        if crc is not None:
            got = zlib.crc32(head + name + m + meta_bytes)
            if got != crc:
                raise RecordingError(f"{path}: header damaged: its CRC-32 is {crc:08X}, its bytes give {got:08X} (the "
                                     "start time, profile name or metadata changed since it was written; receive "
                                     "times would be wrong)")
        data_offset = _FIXED.size + n_name + _U32.size + (_U32.size if crc is not None else 0) + n_meta
        import mmap

        buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
        try:
            scan = _Scanner(buf, size)
            pos = seg_start = data_offset
            records = data_bytes = truncated = corrupt = resyncs = 0
            segments = []
            prev_t = None
            while pos < size:
                length, t, state = scan.header(pos, prev_t)
                if state == "ok":
                    pos += _RECORD.size + length
                    records += 1
                    data_bytes += length
                    prev_t = t
                    continue
                # a record that cannot be right: look for the next chain of valid records
                q = next((q for q in range(pos + 1, size - _RECORD.size + 1) if scan.chain_at(q, prev_t)), None)
                if pos > seg_start:
                    segments.append((seg_start, pos))
                if q is None:
                    if state == "cut":
                        truncated = size - pos
                    else:
                        corrupt += size - pos
                        resyncs += 1
                    break
                corrupt += q - pos
                resyncs += 1
                pos = seg_start = q
            else:
                if pos > seg_start:
                    segments.append((seg_start, pos))
        finally:
            if size:
                buf.close()
        end = segments[-1][1] if segments else data_offset
        return Recording(path, name.decode("utf-8", errors="replace"), float(start), meta, records, data_bytes,
                         truncated, corrupt, resyncs, version, data_offset, end, tuple(segments))


class FrameReplay:
    """Iterate over the frames of a recording: ``(receive_time, Frame)``.

    Parameters
    ----------
    path : str or Path
        Recording file.
    profile : FrameProfile or str, optional
        Decode with this profile (default: the one named in the recording).
    realtime : bool
        Pace the output by the recorded receive times (default: as fast as
        possible).
    speed : float
        Pacing factor when ``realtime`` (2.0: twice as fast).

    Attributes
    ----------
    recording : Recording
    profile : FrameProfile
    decoder : Decoder
        Its ``stats`` are the counters of the replay so far.
    """

    def __init__(self, path, profile=None, realtime: bool = False, speed: float = 1.0):
        self.recording = read_recording(path)
        try:
            self.profile = as_profile(profile if profile is not None else self.recording.profile_name)
        except ValueError as exc:
            raise RecordingError(f"{path}: profile {profile or self.recording.profile_name!r}: {exc}") from None
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed = {speed} must be > 0")
        self.realtime = bool(realtime)
        self.speed = float(speed)
        self.decoder = Decoder(self.profile)
        self._it = self._generate()

    @property
    def stats(self):
        """The decoder's counters so far."""
        return self.decoder.stats

    def iter_chunks(self):
        """Iterator of ``(receive_time, [Frame, ...])``, one item per record (paced when ``realtime``).

        Shares the decoder (and its counters) with the frame iterator; use one or the other.
        """
        t_first = None
        mono0 = time.monotonic()
        last_t = None
        for chunk in self.recording.chunks():
            if self.realtime:
                if t_first is None:
                    t_first = chunk.time
                delay = mono0 + (chunk.time - t_first) / self.speed - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            last_t = chunk.time
            yield chunk.time, self.decoder.feed(chunk.data)
        tail = self.decoder.flush()  # a final unterminated ASCII line; counts what is left over
        if tail:
            yield last_t, tail

    def _generate(self):
        for t, frames in self.iter_chunks():
            for frame in frames:
                yield t, frame

    def __iter__(self):
        return self

    def __next__(self):
        return next(self._it)


def replay_frames(path, profile=None, realtime: bool = False) -> FrameReplay:
    """Frames of a recording as ``(receive_time, Frame)``; see :class:`FrameReplay`."""
    return FrameReplay(path, profile=profile, realtime=realtime)


# --- recording a port, replaying a recording ---------------------------------------------------------------
#: how long :func:`record_port` waits for the port to open [s]
OPEN_TIMEOUT_S = 10.0
#: longest time between two progress reports of :func:`record_port` [s]
PROGRESS_INTERVAL_S = 0.5
#: rows :func:`replay_record` collects before it writes them (its memory does not grow with the recording)
_REPLAY_BLOCK_ROWS = 65536


class RecordProgress(NamedTuple):
    """What :func:`record_port` reports every ``PROGRESS_INTERVAL_S``.

    elapsed_s : time since the port opened [s]
    frames : frames decoded so far
    frames_per_s : decode rate since the previous report [frames/s]
    stats : the reader's counters (:class:`fogcompass.hw.reader.ReaderStats`)
    """

    elapsed_s: float
    frames: int
    frames_per_s: float
    stats: object


@dataclass(frozen=True)
class RecordResult:
    """Outcome of :func:`record_port`.

    Attributes
    ----------
    path : Path
        The recording file.
    recording : Recording
        It, read back after closing.
    stats : ReaderStats
        The reader's final counters (frames decoded on the way, checksum failures, reconnects, ...).
    elapsed_s : float
        Time from the port opening to the end of the recording [s].
    port_lost : bool
        The port was seen disconnected (or re-opened) during the recording: the file holds every byte
        received, but the stream has a gap.
    """

    path: Path
    recording: Recording
    stats: object
    elapsed_s: float
    port_lost: bool


def record_port(port, profile, path, *, mode: str = "x", duration_s=None, baud=None, timeout_s=None,
                metadata=None, stop=None, progress=None) -> RecordResult:
    """Record every byte read from a serial port, with its receive time, into a recording file.

    The port is opened first; the file is created only once it answers (a port that fails touches no
    file).  Recording ends after ``duration_s``, when ``stop`` is set, or on an exception (Ctrl-C):
    what was recorded is kept (see ``mode``) and the exception raised.

    Parameters
    ----------
    port : str
        A device path, a pty, or a pyserial URL (``socket://host:port``).
    profile : FrameProfile or str
        The frame profile of the stream (a built-in name or a TOML file), to decode it on the way.
    path : str or Path
        The recording file.
    mode : {"x", "w", "a"}
        ``"x"``: a new file (an error if ``path`` exists); ``"w"``: replace ``path`` when the recording
        ends (written beside it until then; a failure leaves the old file as it was); ``"a"``: append a
        segment to an existing recording of the same profile.  See :class:`Recorder`.
    duration_s : float, optional
        Record length [s] (default: until ``stop`` is set).
    baud : int, optional
        Baud rate (default: the profile's).
    timeout_s : float, optional
        Silence after which the port counts as silent [s] (default: the profile's).
    metadata : dict, optional
        Extra header fields (generator, ...) beside ``port``, ``profile``, ``baud`` and ``data_rate_hz``.
    stop : threading.Event, optional
        Ends the recording when set (a signal handler sets it, say).
    progress : callable(RecordProgress), optional
        Called every ``PROGRESS_INTERVAL_S`` while recording.

    Returns
    -------
    RecordResult

    Raises
    ------
    RecordingError
        ``path`` exists in mode ``"x"`` or is missing in mode ``"a"``; the file cannot be written; the port
        does not open within ``OPEN_TIMEOUT_S``; writing stopped on the way.  Nothing is replaced then, and
        the message says where the bytes recorded so far are.
    HardwareError, ValueError
        The port or its settings are unusable (before any file is touched).
    """
    profile = as_profile(profile)
    out = Path(path)
    if mode not in ("x", "w", "a"):
        raise ValueError(f"mode must be 'x', 'w' or 'a', got {mode!r}")
    if mode == "x" and out.exists():
        raise RecordingError(f"{out}: exists; choose another file, or --overwrite it (the old file stays until the "
                             f"new recording is complete) or --append to it")
    if mode == "a" and not out.exists():
        raise RecordingError(f"{out}: --append needs an existing recording; there is none")
    stop = stop if stop is not None else threading.Event()
    sink = []  # the recorder, created once the port is open (a port that fails touches no file)
    reader = SerialReader(port, profile, baud=baud, timeout=timeout_s,
                          raw_sink=lambda t, data: sink[0].write(t, data))
    try:
        rec = Recorder(out, profile.name, mode=mode, metadata={
            "port": port, "profile": profile.name, "baud": baud or profile.baud,
            "data_rate_hz": profile.data_rate_hz, **(metadata or {})})
    except RecordingError:
        reader.close()
        raise
    sink.append(rec)
    frames = 0
    reader.start()
    if not reader.wait_status((PortStatus.CONNECTED, PortStatus.DISCONNECTED), OPEN_TIMEOUT_S) or \
            reader.status is PortStatus.DISCONNECTED:
        why = reader.stats.last_error or f"{port}: no answer within {OPEN_TIMEOUT_S:g} s"
        reader.close()
        rec.discard()
        raise RecordingError(why + (f"; {out} left as it was" if mode != "x" else ""))
    t0 = time.monotonic()
    last_t, last_frames = t0, 0
    lost = False  # the port was seen disconnected at some time
    end = None if duration_s is None else t0 + duration_s
    try:
        while not stop.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                break
            wait = PROGRESS_INTERVAL_S if end is None else max(0.0, min(PROGRESS_INTERVAL_S, end - now))
            stop.wait(wait)
            frames += len(reader.frames())
            now = time.monotonic()
            st = reader.stats
            lost = lost or st.status is PortStatus.DISCONNECTED
            if st.last_error.startswith("raw sink failed"):
                raise RecordingError(f"{out}: recording stopped: {st.last_error}")
            rate = (frames - last_frames) / max(now - last_t, 1e-9)
            last_t, last_frames = now, frames
            if progress is not None:
                progress(RecordProgress(now - t0, frames, rate, st))
    except BaseException as exc:
        reader.close()
        kept = rec.abandon()
        if isinstance(exc, RecordingError):
            note = f"; what was recorded is in {kept}" if kept else ""
            msg = f"{exc}{note}" + (f"; {out} left as it was" if mode == "w" else "")
            held = _readable(kept if kept else (out if mode != "w" else None))
            if held is not None and held.records > 0:
                raise RecordingStopped(msg, held) from None
            raise RecordingError(msg) from None
        raise
    lost = lost or reader.stats.status is PortStatus.DISCONNECTED
    reader.close()
    rec.close()
    st = reader.stats
    elapsed = time.monotonic() - t0
    return RecordResult(out, read_recording(out), st, elapsed, bool(lost or st.reconnects))


class RecordingStopped(RecordingError):
    """The recording stopped early (a full disk, a write error) with records already in a file: ``recording`` is
    that file as it reads now (a cut last record is not counted)."""

    def __init__(self, message: str, recording):
        super().__init__(message)
        self.recording = recording


def _readable(path):
    """The recording at ``path`` as it reads now, or None (no file, or not readable)."""
    if path is None:
        return None
    try:
        return read_recording(path)
    except (RecordingError, OSError):
        return None


@dataclass(frozen=True)
class ReplayResult:
    """Outcome of :func:`replay_record`.

    Attributes
    ----------
    path : Path
        The CSV file written.
    frames : int
        Rows written (one per decoded frame).
    profile : FrameProfile
        The profile the recording was decoded with.
    rate_hz : float
        The nominal data rate the rows are timed by [Hz].
    recording : Recording
        The recording replayed.
    stats : DecoderStats
        The decoder's counters (checksum failures, bytes skipped, sequence gaps, ...).
    frames_lost : int
        Frames missing by the sequence counter and the receive clock (they keep their time slot).
    bad_status : int
        Frames whose status word says their data are not valid.
    """

    path: Path
    frames: int
    profile: object
    rate_hz: float
    recording: Recording
    stats: object
    frames_lost: int
    bad_status: int


def replay_record(path, output, *, profile=None, rate_hz=None, allow_partial: bool = False) -> ReplayResult:
    """Decode a recording into an IMU data file (CSV), in memory bounded whatever its length.

    The columns are :data:`fogcompass.model.signals.IMU_COLUMNS` and ``receive_time_s``: delta angles and
    velocities become rates by the nominal data rate; ``time_s`` is the frame index (lost frames keep their
    slot) over the nominal rate; ``receive_time_s`` counts from the recording start [s].  The file appears
    whole when every frame is written (:class:`fogcompass.datafile.CsvWriter`).

    Parameters
    ----------
    path : str or Path
        The recording (:func:`record_port`, :class:`Recorder`).
    output : str or Path
        The CSV file to write.
    profile : FrameProfile or str, optional
        Decode with this frame profile (default: the one named in the recording).
    rate_hz : float, optional
        Nominal data rate [Hz] (default: the profile's).
    allow_partial : bool
        Replay a recording with corrupt or cut-off bytes (skipped, and reported in the result's
        ``recording``) instead of refusing it.

    Returns
    -------
    ReplayResult

    Raises
    ------
    RecordingError
        The recording cannot be read, is partial (without ``allow_partial``), or no frame decodes with
        the profile; no output is written then.
    """
    from fogcompass.datafile import CsvWriter
    from fogcompass.hw.source import FrameIndexer, frame_rates, status_ok
    from fogcompass.model.signals import IMU_COLUMNS
    from fogcompass.model.units import DEG_PER_H

    replay = FrameReplay(path, profile=profile)
    rec = replay.recording
    if rec.partial and not allow_partial:
        raise RecordingError(f"{path}: partial recording: {rec.describe_loss()}; its {rec.records} valid records "
                             f"({rec.data_bytes} bytes) replay with --allow-partial")
    profile = replay.profile
    rate = float(rate_hz or profile.data_rate_hz)
    dt = 1.0 / rate
    modulo = profile.sequence.modulo if profile.sequence is not None else None
    indexer = FrameIndexer(rate, modulo, profile.timeout_s)
    t_start = rec.start_time
    rows = []  # rows not yet written: the CSV is written in blocks
    written = 0
    invalid = 0

    def take(items, out):
        nonlocal invalid, written
        for idx, t, frame in items:
            g, a = frame_rates(frame, dt)
            invalid += not status_ok(profile, frame.status)
            rows.append((idx * dt, g[0] / DEG_PER_H, g[1] / DEG_PER_H, g[2] / DEG_PER_H, a[0], a[1], a[2],
                         t - t_start))
        if len(rows) >= _REPLAY_BLOCK_ROWS:
            out.write(rows)
            written += len(rows)
            rows.clear()

    with CsvWriter(output, IMU_COLUMNS + ("receive_time_s",)) as out:  # published only when every frame is written
        for t, frames in replay.iter_chunks():
            take(indexer.push(t, frames), out)
        take(indexer.flush(), out)
        if rows:
            out.write(rows)
            written += len(rows)
        if not written:
            st = replay.stats
            raise RecordingError(f"{path}: no frame decoded with profile {profile.name} ({rec.data_bytes} bytes, "
                                 f"{st.checksum_failures} checksum failures, {st.ascii_errors} ascii errors)")
    return ReplayResult(Path(output), written, profile, rate, rec, replay.stats, indexer.frames_lost, invalid)

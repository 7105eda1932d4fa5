"""Sources of IMU data for the FogImu FMU: the source string and the live/replay source.

Source string grammar
---------------------
::

    source  = "simulated"
            | "serial:" PORT [ "?" QUERY ]
            | "replay:" PATH [ "?" QUERY ]
    QUERY   = KEY "=" VALUE { "&" KEY "=" VALUE }      (URL query syntax, %XX escapes)

``PORT`` is anything :class:`fogcompass.hw.reader.SerialReader` opens: a
device or pseudo-terminal path (``/dev/ttyUSB0``, ``/dev/pts/3``) or a pyserial
URL (``socket://10.0.0.2:4001``, ``loop://``, ``rfc2217://...``).  ``PATH`` is
a recording written by :class:`fogcompass.hw.recorder.Recorder` (``fogcompass
record``).  The first ``?`` starts the query, so neither may contain ``?``.

Keys (all optional):

=========== ===================================================================
``profile`` frame profile: a built-in name or a ``.toml`` path (serial
            default ``kvh1750-a``; replay default: the profile named in the
            recording)
``baud``    serial: baud rate (default the profile's)
``rate``    nominal frame rate the unit is configured for [Hz] (default
            ``profile.data_rate_hz``)
``timeout`` [s]: the longest silence a step waits through before it gives up
            (default ``profile.timeout_s``)
``queue``   serial: reader queue capacity [frames] (default 100000)
=========== ===================================================================

For a pyserial URL (``scheme://``) any other key is left in the URL for
pyserial (``loop://?logging=debug``); for a device path or a replay an
unknown key is an error.  Examples::

    serial:/dev/ttyUSB0?profile=kvh1750-a&baud=921600
    serial:socket://192.168.1.20:4001?profile=stim300-93&rate=500
    replay:runs/2025-01-05.fcrec

Frame timing of a live source
-----------------------------
A live or replayed stream is timed by its NOMINAL frame rate (``rate``, i.e.
``profile.data_rate_hz`` unless overridden), which replaces the FMU's
``sample_rate_hz``: the first frame received after the source opens is frame
0, covering ``[t0, t0 + 1/rate)``; frame k covers ``[t0 + k/rate, t0 +
(k+1)/rate)``.  Receive timestamps, which jitter with the operating system's
scheduling, are not used for timing -- only to bridge silences (below).
Delta angles/velocities are turned into rates by the nominal frame interval
``1/rate``.

Frame index and lost frames (:class:`FrameIndexer`).  Between two consecutive
received frames the number of frames lost is read from the sequence counter:
``(b - a - 1) mod modulo``.  When the receive times of the two are further
apart than the port timeout (the line was silent), the counter may have
wrapped: the clock estimates the frames the silence spans,
``round(dt * rate) - 1``, and the loss is the value congruent to the counter's
difference (mod ``modulo``) nearest that estimate.  Without a counter, only a
silence longer than the timeout counts as a loss (by the clock).  A
delivery stall longer than the timeout that loses no frame (all frames
buffered and delivered late) is read as a loss -- a limit of a wrapping
counter.
"""

from __future__ import annotations

import collections
import enum
import math
import time
import urllib.parse
from dataclasses import dataclass, field
from typing import NamedTuple

from fogcompass.hw.reader import PortStatus, SerialReader, as_profile
from fogcompass.model import units

__all__ = [
    "SourceKind",
    "SourceSpec",
    "parse_source",
    "FrameIndexer",
    "group_chunks",
    "frame_rates",
    "status_ok",
    "LiveSource",
    "StepResult",
    "DEFAULT_SERIAL_PROFILE",
]

#: frame profile of a serial source without ``profile=`` (the KVH 1750 Format A, see frame-formats.md)
DEFAULT_SERIAL_PROFILE = "kvh1750-a"


class SourceKind(str, enum.Enum):
    """The three source kinds (equal to their strings)."""

    SIMULATED = "simulated"
    SERIAL = "serial"
    REPLAY = "replay"


_KEYS = {
    SourceKind.SERIAL: ("profile", "baud", "rate", "timeout", "queue"),
    SourceKind.REPLAY: ("profile", "rate", "timeout"),
}


@dataclass(frozen=True)
class SourceSpec:
    """A parsed source string.

    Attributes
    ----------
    kind : SourceKind
        ``simulated``, ``serial`` or ``replay``.
    target : str
        Port URL (with pyserial's own query options) or recording path; '' for simulated.
    profile : str or None
        Frame profile name/path (None: the default).
    baud : int or None
    rate_hz : float or None
    timeout_s : float or None
    queue_frames : int or None
    text : str
        The source string as given.
    """

    kind: SourceKind
    target: str = ""
    profile: str | None = None
    baud: int | None = None
    rate_hz: float | None = None
    timeout_s: float | None = None
    queue_frames: int | None = None
    text: str = field(default="", compare=False)


def _bad(text, why):
    return ValueError(f"source = {text!r}: {why}; expected 'simulated', 'serial:<port>?profile=<p>&baud=<b>' "
                      "or 'replay:<path>?profile=<p>'")


def parse_source(text: str) -> SourceSpec:
    """Parse a source string (grammar in the module docstring).

    Raises
    ------
    ValueError
        Naming the source string and what is wrong (unknown kind, empty port
        or path, unknown key, bad number, repeated key).
    """
    if not isinstance(text, str):
        raise ValueError(f"source = {text!r} is not a string")
    s = text.strip()
    if s == SourceKind.SIMULATED.value:
        return SourceSpec(SourceKind.SIMULATED, text=text)
    kind, colon, rest = s.partition(":")
    if not colon or kind not in (SourceKind.SERIAL.value, SourceKind.REPLAY.value):
        raise _bad(text, f"unknown source kind {kind if colon else s!r}")
    kind = SourceKind(kind)
    target, _, query = rest.partition("?")
    if not target:
        raise _bad(text, f"no {'port' if kind == SourceKind.SERIAL else 'recording path'} after '{kind.value}:'")
    try:
        pairs = urllib.parse.parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise _bad(text, f"query {query!r} is not key=value pairs joined by '&'") from None
    values = {}
    passthrough = []
    is_url = "://" in target
    for key, value in pairs:
        if key in _KEYS[kind]:
            if key in values:
                raise _bad(text, f"key {key!r} given twice")
            values[key] = value
        elif kind == SourceKind.SERIAL and is_url:
            passthrough.append((key, value))
        else:
            raise _bad(text, f"unknown key {key!r} (expected {', '.join(_KEYS[kind])})")

    def number(key, conv, what):
        if key not in values:
            return None
        try:
            v = conv(values[key])
        except ValueError:
            v = None
        if v is None or not (math.isfinite(v) and v > 0):
            raise _bad(text, f"{key} = {values[key]!r} must be {what}")
        return v

    baud = number("baud", int, "a positive integer [bit/s]")
    rate = number("rate", float, "a number > 0 [Hz]")
    timeout = number("timeout", float, "a number > 0 [s]")
    queue = number("queue", int, "a positive integer [frames]")
    profile = values.get("profile")
    if profile is not None and not profile:
        raise _bad(text, "profile is empty")
    if passthrough:
        target = target + "?" + urllib.parse.urlencode(passthrough)
    return SourceSpec(kind, target, profile, baud, rate, timeout, queue, text)


# --- per-frame helpers ------------------------------------------------------------------------
def status_ok(profile, status) -> bool:
    """True if a frame's status word says its data are valid.

    The rule: on the profile's named status bits (all bits of the status word
    if none are named) the status equals the profile's ``status.default``, its
    all-good value -- e.g. kvh1750-a: bits 0-2 and 4-6 (gyro/accel x/y/z
    valid) set.  A profile without a status word, or a frame without a status,
    is always valid.
    """
    spec = profile.status
    if spec is None or status is None:
        return True
    if spec.bits:
        mask = 0
        for _, bit in spec.bits:
            mask |= 1 << bit
    else:
        bits = spec.type.bits if spec.type is not None else 32
        mask = (1 << bits) - 1
    return (int(status) & mask) == (spec.default & mask)


def frame_rates(frame, frame_interval_s: float):
    """Angular rate [rad/s] and specific force [m/s^2] of a frame, as two 3-tuples.

    Delta angles [rad] and delta velocities [m/s] are divided by the NOMINAL
    frame interval ``frame_interval_s`` = 1 / data rate.
    """
    g, a = frame.gyro, frame.accel
    if frame.gyro_is_delta:
        g = (g[0] / frame_interval_s, g[1] / frame_interval_s, g[2] / frame_interval_s)
    if frame.accel_is_delta:
        a = (a[0] / frame_interval_s, a[1] / frame_interval_s, a[2] / frame_interval_s)
    return g, a


class FrameIndexer:
    """Index of each received frame in the unit's frame sequence (the first frame received is 0).

    Frames are indexed a read chunk at a time (all frames with one receive
    time): the receive time bounds the index of the NEWEST frame of a chunk,
    which cannot arrive before it was sent.

    Parameters
    ----------
    rate_hz : float
        Nominal frame rate [Hz].
    modulo : int or None
        Sequence counter period (None: no counter).
    silence_s : float
        Without a counter, a chunk whose newest frame is later than the
        clock predicts by more than this is taken to follow lost frames [s].
    lookahead_s : float
        How long a chunk that seems to follow a counter wrap is held for
        later chunks to confirm it [s].
    leak : float
        Rate at which the latency anchor may rise (follows a unit clock up
        to this fraction slower than nominal).

    Notes
    -----
    The latency anchor ``A`` is the smallest ``t - index / rate`` seen (the
    send time of frame 0 plus the least latency), allowed to rise by ``leak``
    per second, so ``index <= (t - A) * rate`` (+ 2 frames slack) for the
    newest frame of every chunk; the "room" of a chunk is how far below that
    bound its newest frame lies.  Between chunks the counter gives the loss
    modulo ``modulo``.  A chunk with a room of a whole counter period or more
    followed a silence in which the counter may have wrapped -- or is a stale
    piece of a backlog that a held-up reader read late.  Such a chunk is held
    for ``lookahead_s`` of later chunks; the smallest room among the chunks of
    normal size (at most ``backlog_frames``, 50 ms of frames; a bigger chunk
    is a backlog whose newest frame may be old) decides how many whole periods
    were lost, none if there is no such chunk.  So a silence of any length is
    counted right, and a delivery stall is not taken for a loss unless the
    freshest frame after it arrives more than ``modulo / rate`` late.
    """

    SLACK_FRAMES = 2.0

    def __init__(self, rate_hz: float, modulo=None, silence_s: float = 0.5, lookahead_s: float = 0.1,
                 leak: float = 1e-3):
        self.rate_hz = float(rate_hz)
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate_hz = {rate_hz!r} must be a finite number > 0 [Hz]")
        self.modulo = int(modulo) if modulo else None
        self.silence_s = float(silence_s)
        self.lookahead_s = float(lookahead_s)
        self.leak = float(leak)
        #: a chunk with more frames than this was read from a backlog (the reader was held up)
        self.backlog_frames = max(8, int(math.ceil(0.05 * self.rate_hz)))
        self.last_index = -1
        self.frames_lost = 0
        self.gaps = 0
        self._last_seq = None
        self._last_t = None
        self._anchor = None
        self._held = []  # [(t, frames, offs, lost_within)]

    @property
    def holding(self) -> int:
        """Frames held for confirmation (not yet indexed)."""
        return sum(len(c[1]) for c in self._held)

    def _offsets(self, frames):
        mod = self.modulo
        seqs = [f.sequence for f in frames]
        counted = mod is not None and all(q is not None for q in seqs)
        offs = [0]
        for j in range(1, len(frames)):
            offs.append(offs[-1] + (1 + ((seqs[j] - seqs[j - 1] - 1) % mod) if counted else 1))
        return offs, counted

    def _first(self, t, frames, offs, counted):
        """(index of the chunk's first frame without extra wraps, room of its newest frame)."""
        base = self.last_index + 1
        anchor = self._anchor + self.leak * max(0.0, t - self._last_t)
        bound = (t - anchor) * self.rate_hz + self.SLACK_FRAMES
        if counted and self._last_seq is not None:
            first = base + (frames[0].sequence - self._last_seq - 1) % self.modulo
        else:
            first = base
        return first, bound - (first + offs[-1])

    def _commit(self, t, frames, offs, first):
        base = self.last_index + 1
        if first > base:
            self.gaps += 1
            self.frames_lost += first - base
        for a, b in zip(offs, offs[1:]):
            if b - a > 1:
                self.gaps += 1
                self.frames_lost += b - a - 1
        idx = [first + o for o in offs]
        a = t - idx[-1] / self.rate_hz
        self._anchor = a if self._anchor is None else min(self._anchor + self.leak * max(0.0, t - self._last_t), a)
        self.last_index = idx[-1]
        self._last_t = t
        self._last_seq = frames[-1].sequence
        return [(i, t, f) for i, f in zip(idx, frames)]

    def push(self, t: float, frames) -> list:
        """Add one read chunk received at ``t`` [s]; returns the frames indexed now as ``(index, t, frame)``."""
        frames = list(frames)
        if not frames:
            return []
        offs, counted = self._offsets(frames)
        if self._held:
            self._held.append((t, frames, offs, counted))
            if t - self._held[0][0] >= self.lookahead_s:
                return self._resolve()
            return []
        if self._last_t is None:
            return self._commit(t, frames, offs, 0)
        first, room = self._first(t, frames, offs, counted)
        if counted and room >= self.modulo:
            self._held.append((t, frames, offs, counted))
            return []
        if not counted and room - self.SLACK_FRAMES > self.silence_s * self.rate_hz:
            first += int(room - self.SLACK_FRAMES)
        return self._commit(t, frames, offs, first)

    def _resolve(self) -> list:
        held, self._held = self._held, []
        t0, frames0, offs0, counted0 = held[0]
        first0, room0 = self._first(t0, frames0, offs0, counted0)
        # rooms of the later chunks, connected to the first by their counters, no further wrap;
        # only chunks of normal size count: a big chunk is a backlog, its newest frame may be old
        fresh = len(frames0) <= self.backlog_frames
        min_room = room0 if fresh else math.inf
        last_idx, last_seq = first0 + offs0[-1], frames0[-1].sequence
        anchor0 = self._anchor
        for t, frames, offs, counted in held[1:]:
            if counted and last_seq is not None:
                first = last_idx + 1 + (frames[0].sequence - last_seq - 1) % self.modulo
            else:
                first = last_idx + 1
            last_idx, last_seq = first + offs[-1], frames[-1].sequence
            bound = (t - (anchor0 + self.leak * max(0.0, t - self._last_t))) * self.rate_hz + self.SLACK_FRAMES
            if len(frames) <= self.backlog_frames:
                min_room = min(min_room, bound - last_idx)
        wraps = 0 if math.isinf(min_room) else max(0, int(min_room // self.modulo))
        out = self._commit(t0, frames0, offs0, first0 + wraps * self.modulo)
        for t, frames, offs, counted in held[1:]:
            out += self.push(t, frames)
        return out

    def flush(self) -> list:
        """Index the held frames now (end of stream, or a silence after them)."""
        return self._resolve() if self._held else []

    def idle(self, now: float) -> list:
        """Index held frames if nothing arrived for ``lookahead_s`` after them (``now`` on the receive clock)."""
        if self._held and now - self._held[0][0] >= self.lookahead_s:
            return self._resolve()
        return []


def group_chunks(items):
    """Split ``[(t, frame), ...]`` into read chunks ``[(t, [frame, ...]), ...]`` (runs of equal t)."""
    out = []
    for t, frame in items:
        if out and out[-1][0] == t:
            out[-1][1].append(frame)
        else:
            out.append((t, [frame]))
    return out


class StepResult(NamedTuple):
    """Outputs of one :meth:`LiveSource.step`.

    gyro_deg_h : (3,) mean angular rate over the step's frames [deg/h] (None: no frame, hold)
    accel_m_s2 : (3,) mean specific force [m/s^2] (None: no frame)
    frames : frames averaged
    expected : frames due in the step by the nominal rate
    missing : frames due in the step that did not arrive (lost or not yet received)
    invalid : frames with a bad status word (not averaged)
    sensor_ok : every due frame arrived with a good status and the port is not silent/disconnected
    frames_dropped : frames due so far that have not arrived (lost by the counter or a silence, or still missing)
    time_s : end of the last due frame since the start [s]
    """

    gyro_deg_h: tuple | None
    accel_m_s2: tuple | None
    frames: int
    expected: int
    missing: int
    invalid: int
    sensor_ok: bool
    frames_dropped: int
    time_s: float


class LiveSource:
    """A serial or replayed frame stream consumed step by step (the FogImu FMU's live source).

    Parameters
    ----------
    spec : SourceSpec or str
        ``serial:...`` or ``replay:...`` (see :func:`parse_source`).
    start_time : float
        Simulation time of the first frame [s].

    Notes
    -----
    :meth:`open` starts the reader (serial) or opens the recording (replay).
    :meth:`step` consumes the frames due in ``(t, t + h]`` by the nominal
    rate -- waiting for them (serial) while frames keep arriving, giving up
    after ``timeout`` s without one -- and returns their mean.  Frames that
    arrive beyond the step stay queued for the next one; frames that arrive
    after their step gave up are averaged into the next step, so no frame that
    arrived is lost.
    """

    def __init__(self, spec, *, start_time: float = 0.0):
        self.spec = parse_source(spec) if isinstance(spec, str) else spec
        if self.spec.kind not in (SourceKind.SERIAL, SourceKind.REPLAY):
            raise ValueError(f"source = {self.spec.text!r}: LiveSource needs a serial: or replay: source")
        self._profile_name = self.spec.profile
        self.profile = None
        self.rate_hz = None
        self.timeout_s = None
        self.start_time = float(start_time)
        self.reader = None
        self.replay = None
        self._replay_it = None
        self._replay_done = False
        self._pending = collections.deque()
        self._indexer = None
        self._due = 0
        self._last_gyro = None
        self._last_accel = None
        self.last_status = None
        self._last_ok = True
        self._taken = 0

    # --- lifecycle ------------------------------------------------------------------------
    def open(self) -> "LiveSource":
        """Open the port (start the reader thread) or the recording."""
        spec = self.spec
        text = spec.text or spec.target
        if spec.kind == SourceKind.SERIAL:
            try:
                self.profile = as_profile(spec.profile or DEFAULT_SERIAL_PROFILE)
            except ValueError as exc:
                raise ValueError(f"source = {text!r}: {exc}") from None
            self._setup_timing(text)
            self.reader = SerialReader(spec.target, self.profile, baud=spec.baud, timeout=self.timeout_s,
                                       queue_frames=spec.queue_frames or 100_000, reconnect=True)
            self.reader.start()
        else:
            from fogcompass.hw.recorder import FrameReplay, RecordingError

            try:
                self.replay = FrameReplay(spec.target, profile=spec.profile)
            except (RecordingError, ValueError) as exc:
                raise ValueError(f"source = {text!r}: {exc}") from None
            self.profile = self.replay.profile
            self._setup_timing(text)
            self._replay_it = self.replay.iter_chunks()
        modulo = self.profile.sequence.modulo if self.profile.sequence is not None else None
        self._indexer = FrameIndexer(self.rate_hz, modulo, self.timeout_s)
        return self

    def _setup_timing(self, text):
        self.rate_hz = float(self.spec.rate_hz or self.profile.data_rate_hz)
        self.timeout_s = float(self.spec.timeout_s or self.profile.timeout_s)
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"source = {text!r}: frame rate {self.rate_hz!r} must be > 0 [Hz]")

    def close(self) -> None:
        """Stop the reader (idempotent)."""
        if self.reader is not None:
            self.reader.close()
            self.reader = None
        self._replay_it = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    def __deepcopy__(self, memo):
        # A live stream cannot be copied or rewound: an FMU state shares the one source.
        return self

    def __reduce__(self):
        raise TypeError(f"the state of a live source ({self.spec.text or self.spec.target}) cannot be serialised: "
                        "hardware cannot be rewound")

    # --- frames ---------------------------------------------------------------------------
    @property
    def port_status(self):
        """The reader's :class:`PortStatus` (serial), or None (replay)."""
        return None if self.reader is None else self.reader.status

    @property
    def frames_lost(self) -> int:
        """Frames lost so far (sequence counter gaps and silences)."""
        return 0 if self._indexer is None else self._indexer.frames_lost

    def _pull(self, need: int, wait_s: float) -> list:
        """Whole read chunks ``[(t, [frames])]`` with at least ``need`` frames if available."""
        if self.reader is not None:
            return group_chunks(self.reader.frames(timeout=wait_s))
        out = []
        n = 0
        while n < need and self._replay_it is not None and not self._replay_done:
            try:
                chunk = next(self._replay_it)
            except StopIteration:
                self._replay_done = True
                break
            if chunk[1]:
                out.append(chunk)
                n += len(chunk[1])
        return out

    def step(self, t: float, h: float) -> StepResult:
        """Consume the frames due in ``(t, t + h]`` (see the class notes)."""
        if self._indexer is None:
            raise RuntimeError("LiveSource.step before open()")
        rate = self.rate_hz
        prev_due = self._due
        due = max(prev_due, int(math.floor((t + h - self.start_time) * rate + 1e-7)))
        taken = []
        ix = self._indexer
        now = time.monotonic()
        idle_deadline = now + self.timeout_s
        hard_deadline = now + 2.0 * max(0, due - (ix.last_index + 1)) / rate + self.timeout_s
        while True:
            while self._pending and self._pending[0][0] < due:
                taken.append(self._pending.popleft())
            if self._pending or ix.last_index + 1 >= due:
                break
            need = due - (ix.last_index + 1)
            got = self._pull(need, 0.05)
            if got:
                for t_r, frames in got:
                    self._pending.extend(ix.push(t_r, frames))
                idle_deadline = time.monotonic() + self.timeout_s
                continue
            if ix.holding:
                # live: only a read that came back after the held chunk shows the line is quiet (a held-up
                # reader has not read the rest of a backlog yet); replay: the recording has ended
                if self.reader is not None:
                    polled = self.reader.last_poll_time
                    self._pending.extend(ix.idle(polled) if polled is not None else [])
                else:
                    self._pending.extend(ix.flush())
                if self._pending:
                    continue
            now = time.monotonic()
            if self.reader is None or now >= idle_deadline or now >= hard_deadline:
                break
        expected = due - prev_due
        in_range = sum(1 for idx, _, _ in taken if idx >= prev_due)
        missing = expected - in_range
        dt = 1.0 / rate
        gs = [0.0, 0.0, 0.0]
        acc = [0.0, 0.0, 0.0]
        used = invalid = 0
        for _, _, frame in taken:
            if not status_ok(self.profile, frame.status):
                invalid += 1
                continue
            g, a = frame_rates(frame, dt)
            for i in range(3):
                gs[i] += g[i]
                acc[i] += a[i]
            used += 1
        if used:
            self._last_gyro = tuple(v / used / units.DEG_PER_H for v in gs)
            self._last_accel = tuple(v / used for v in acc)
            gyro, accel = self._last_gyro, self._last_accel
        else:
            gyro, accel = None, None
        self._due = due
        port = self.port_status
        self.last_status = port
        port_ok = port is None or port is PortStatus.CONNECTED
        self._taken += len(taken)
        if expected == 0 and not taken:
            ok = self._last_ok  # no frame due: like the simulated source, the step holds
        else:
            ok = missing == 0 and invalid == 0 and port_ok
        self._last_ok = ok
        return StepResult(gyro, accel, used, expected, missing, invalid, ok, due - self._taken, due / rate)

"""Sources of IMU data for the FogImu FMU: strategies behind one interface, selected by scheme.

Like pyserial's ``serial_for_url``, the FogImu's ``source`` string names a scheme and the
registry :data:`SOURCES` maps each scheme to one class; every class has the interface of
:class:`Source` (``open``/``close``, ``step(t, h, inputs) -> StepResult``, ``frames_lost``,
``port_status``, ``get_state``/``restore`` for the FMU state), so the FMU asks
:func:`source_for_url` for its source and only marshals variables:

============= ======================== ==========================================================
scheme        class                    data
============= ======================== ==========================================================
``simulated`` :class:`SimulatedSource` the noise model of the FogImu's ``noise_profile``, driven by
                                       the platform inputs interpolated over each step
``serial:``   :class:`SerialSource`    a live IMU on a serial port (a reader thread)
``replay:``   :class:`ReplaySource`    a recording made with ``fogcompass record``
============= ======================== ==========================================================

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

================= =============================================================
``frame_profile`` frame profile (``docs/frame-profiles.md``): a built-in name or a
                  ``.toml`` path (serial default ``kvh1750-a``; replay default: the
                  profile named in the recording).  ``profile`` is a deprecated alias
                  (a :class:`DeprecationWarning`, and one warning in the FMU log)
``baud``          serial: baud rate (default the profile's)
``rate``          nominal frame rate the unit is configured for [Hz] (default
                  ``profile.data_rate_hz``)
``timeout``       [s]: the longest silence a step waits through before it gives up
                  (default ``profile.timeout_s``)
``queue``         serial: reader queue capacity [frames] (default 100000)
================= =============================================================

For a pyserial URL (``scheme://``) any other key is left in the URL for
pyserial (``loop://?logging=debug``); for a device path or a replay an
unknown key is an error.  Examples::

    serial:/dev/ttyUSB0?frame_profile=kvh1750-a&baud=921600
    serial:socket://192.168.1.20:4001?frame_profile=stim300-93&rate=500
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

import abc
import collections
import enum
import math
import time
import urllib.parse
import warnings
from dataclasses import dataclass, field
from typing import Callable, ClassVar, NamedTuple

import numpy as np

from fogcompass.model import units
from fogcompass.model.angles import wrap_deg
from fogcompass.model.earth import ideal_imu_sequential
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.sample_clock import accumulate_rows, samples_due
from fogcompass.model.signals import PLATFORM_NAMES
from fogcompass.model.state_fields import state_array, state_number
from fogcompass.model.strapdown import CARRY_SIZE, Increments

__all__ = [
    "SourceKind",
    "SourceSpec",
    "parse_source",
    "DEPRECATED_KEYS",
    "FrameIndexer",
    "group_chunks",
    "frame_rates",
    "status_ok",
    "StepResult",
    "SourceInputError",
    "Source",
    "SOURCES",
    "register_source",
    "source_class",
    "source_for_url",
    "restore_source",
    "SimulatedSource",
    "noise_model",
    "LiveSource",
    "SerialSource",
    "ReplaySource",
    "DEFAULT_SERIAL_PROFILE",
]

def _reader():
    # the serial reader needs pyserial: it is imported by the frame streams only, so a simulated FogImu FMU runs
    # in a Python without pyserial
    from fogcompass.hw import reader

    return reader


#: frame profile of a serial source without ``frame_profile=`` (the KVH 1750 Format A, see frame-formats.md)
DEFAULT_SERIAL_PROFILE = "kvh1750-a"


class SourceKind(str, enum.Enum):
    """The three source kinds (equal to their strings): the schemes of :data:`SOURCES`."""

    SIMULATED = "simulated"
    SERIAL = "serial"
    REPLAY = "replay"


#: deprecated query key -> the key it is an alias of
DEPRECATED_KEYS = {"profile": "frame_profile"}


@dataclass(frozen=True)
class SourceSpec:
    """A parsed source string.

    Attributes
    ----------
    kind : SourceKind
        ``simulated``, ``serial`` or ``replay``.
    target : str
        Port URL (with pyserial's own query options) or recording path; '' for simulated.
    frame_profile : str or None
        Frame profile name/path (None: the default).
    baud : int or None
    rate_hz : float or None
    timeout_s : float or None
    queue_frames : int or None
    text : str
        The source string as given.
    deprecated : tuple of str
        The deprecated keys the string used (see :data:`DEPRECATED_KEYS`).
    """

    kind: SourceKind
    target: str = ""
    frame_profile: str | None = None
    baud: int | None = None
    rate_hz: float | None = None
    timeout_s: float | None = None
    queue_frames: int | None = None
    text: str = field(default="", compare=False)
    deprecated: tuple = field(default=(), compare=False)


def _bad(text, why):
    return ValueError(f"source = {text!r}: {why}; expected 'simulated', 'serial:<port>?frame_profile=<p>&baud=<b>' "
                      "or 'replay:<path>?frame_profile=<p>'")


def _deprecation(text: str, key: str) -> str:
    return (f"source = {text!r}: key {key!r} is deprecated, use {DEPRECATED_KEYS[key]!r} (the frame profile; the "
            "FogImu's noise profile is its parameter noise_profile)")


def parse_source(text: str) -> SourceSpec:
    """Parse a source string (grammar in the module docstring).

    Raises
    ------
    ValueError
        Naming the source string and what is wrong (unknown kind, empty port
        or path, unknown key, bad number, repeated key).

    Warns
    -----
    DeprecationWarning
        For the key ``profile`` (read as ``frame_profile``).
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
    keys = SOURCES[kind].keys
    values = {}
    passthrough = []
    deprecated = []
    is_url = "://" in target
    for key, value in pairs:
        if key in DEPRECATED_KEYS and DEPRECATED_KEYS[key] in keys:
            warnings.warn(_deprecation(text, key), DeprecationWarning, stacklevel=2)
            deprecated.append(key)
            key = DEPRECATED_KEYS[key]
        if key in keys:
            if key in values:
                raise _bad(text, f"key {key!r} given twice")
            values[key] = value
        elif kind == SourceKind.SERIAL and is_url:
            passthrough.append((key, value))
        else:
            raise _bad(text, f"unknown key {key!r} (expected {', '.join(keys)})")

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
    frame_profile = values.get("frame_profile")
    if frame_profile is not None and not frame_profile:
        raise _bad(text, "frame_profile is empty")
    if passthrough:
        target = target + "?" + urllib.parse.urlencode(passthrough)
    return SourceSpec(kind, target, frame_profile, baud, rate, timeout, queue, text, tuple(deprecated))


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
        """Index every held frame now (end of stream, or a silence after them).  Resolving the held chunks re-pushes
        the later ones, which may be held again (a stream read at a nominal rate above its real one looks like a
        wrap at every chunk): resolve until nothing is held."""
        out = []
        while self._held:
            out += self._resolve()
        return out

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
    """Outputs of one :meth:`Source.step`.

    * ``gyro_deg_h``: (3,) mean angular rate over the step's samples or frames [deg/h] (None: none, hold)
    * ``accel_m_s2``: (3,) mean specific force [m/s^2] (None: none, hold)
    * ``frames``: samples or frames averaged
    * ``expected``: samples or frames due in the step by the sample clock or the nominal frame rate
    * ``missing``: frames due in the step that did not arrive (lost or not yet received; simulated: 0)
    * ``invalid``: frames with a bad status word (not averaged; simulated: 0)
    * ``sensor_ok``: every due frame arrived with a good status and the port is not silent/disconnected
      (simulated: the inputs were finite); a step with nothing due holds the last value
    * ``frames_dropped``: frames due so far that have not arrived (lost by the counter or a silence, or still
      missing; simulated: 0)
    * ``time_s``: end of the last due sample or frame since the start [s]
    * ``increment``: (6,) the step's delta angle [rad] and delta velocity [m/s] (body frame at the step's start,
      coning/sculling-compensated, :mod:`fogcompass.model.strapdown`) of the samples or frames averaged; None:
      none (the outputs are 0)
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
    increment: tuple | None = None


class SourceInputError(ValueError):
    """A platform input of a step is not finite: the step's outputs are held and ``sensor_ok`` is false."""


#: ``log(message, warning)``: where a source reports what the FMU logs (``warning`` False: an ok message)
LogFunction = Callable[[str, bool], None]


# --- the interface and the registry ---------------------------------------------------------
class Source(abc.ABC):
    """The interface of every FogImu source (one class per scheme, see :data:`SOURCES`).

    Parameters
    ----------
    spec : SourceSpec or str
        The source string or its parsed form (its scheme must be the class's).
    start_time : float
        Simulation time at power-on, the first sample or frame [s].
    params : object, optional
        The FogImu parameters as attributes (``params.noise_profile``, ``params.seed``, ...); the
        simulated source builds its noise model from them, the frame streams ignore them.
    log : callable, optional
        ``log(message, warning)`` for what the FMU logs (port state changes, missing frames,
        deprecated keys); None: nothing is logged.

    Notes
    -----
    ``open(inputs)`` starts the source (``inputs``: the platform inputs at initialisation, in
    :data:`fogcompass.model.signals.PLATFORM_NAMES` order); ``step(t, h, inputs)`` returns the
    outputs of the communication step from ``t`` to ``t + h`` [s]; ``close()`` stops it
    (idempotent).  ``get_state()`` is the source's part of the FMU state (plain numbers and
    arrays), ``restore`` rebuilds a source from it.
    """

    #: the scheme (the registry key)
    scheme: ClassVar[SourceKind]
    #: how the scheme is written, for error messages
    usage: ClassVar[str]
    #: the query keys of the source string
    keys: ClassVar[tuple[str, ...]] = ()
    #: True: the scheme is the whole source string (no ``:target?query``)
    bare: ClassVar[bool] = False
    #: the ``source`` tag of its FMU state
    state_tag: ClassVar[str]

    def __init__(self, spec, *, start_time: float = 0.0, params=None, log: LogFunction | None = None):
        self.spec = parse_source(spec) if isinstance(spec, str) else spec
        if self.spec.kind != self.scheme:
            raise ValueError(f"source = {self.spec.text!r}: {type(self).__name__} needs a {self.usage} source")
        self.start_time = float(start_time)
        self.params = params
        self._log = log

    @abc.abstractmethod
    def open(self, inputs=None) -> "Source":
        """Start the source; ``inputs``: the platform inputs at initialisation (used by the simulated source)."""

    def close(self) -> None:
        """Stop the source (idempotent)."""

    @abc.abstractmethod
    def step(self, t: float, h: float, inputs=None) -> StepResult:
        """The outputs of the communication step ``(t, t + h]`` [s]; ``inputs``: the platform inputs at ``t + h``."""

    @property
    def frames_lost(self) -> int:
        """Frames lost so far (0 for a source without frames)."""
        return 0

    @property
    def port_status(self):
        """The :class:`~fogcompass.hw.reader.PortStatus` of the port, or None (no port)."""
        return None

    @abc.abstractmethod
    def get_state(self) -> dict:
        """The source's part of the FMU state: ``{"source": state_tag, ...}`` (plain values and arrays)."""

    @classmethod
    @abc.abstractmethod
    def restore(cls, internal: dict, params, *, current: "Source | None", text: str,
                log: LogFunction | None = None) -> "Source":
        """The source that continues from the FMU state ``internal`` (see :func:`restore_source`)."""

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()


#: scheme -> source class (:func:`register_source`)
SOURCES: dict[SourceKind, type[Source]] = {}


def register_source(cls: type[Source]) -> type[Source]:
    """Add a :class:`Source` class to :data:`SOURCES` under its ``scheme`` (a class decorator)."""
    SOURCES[SourceKind(cls.scheme)] = cls
    return cls


def _known() -> str:
    usages = [f"'{c.usage}'" for c in SOURCES.values()]
    return ", ".join(usages[:-1]) + " or " + usages[-1] if len(usages) > 1 else usages[0]


def source_class(text: str) -> type[Source]:
    """The class of :data:`SOURCES` whose scheme starts ``text`` (``simulated`` exactly, ``serial:...``, ...).

    Raises
    ------
    ValueError
        If no scheme fits; the message names the string and the known schemes.
    """
    if isinstance(text, str):
        for kind, cls in SOURCES.items():
            if (text == kind.value) if cls.bare else text.startswith(kind.value + ":"):
                return cls
    raise ValueError(f"source = {text!r} is not {_known()} (known schemes: {', '.join(k.value for k in SOURCES)})")


def source_for_url(text: str, *, start_time: float = 0.0, params=None, log: LogFunction | None = None) -> Source:
    """The source for the source string ``text``, not yet opened: the class of its scheme (:func:`source_class`).

    Parameters
    ----------
    text : str
        The FogImu ``source`` (grammar in the module docstring).
    start_time, params, log
        As for :class:`Source`.

    Raises
    ------
    ValueError
        Naming the source string: an unknown scheme (with the known ones) or a bad query.
    """
    return source_class(text)(text, start_time=start_time, params=params, log=log)


def restore_source(internal: dict, params, *, current: Source | None, text: str,
                   log: LogFunction | None = None) -> Source:
    """The source that continues from the FMU state ``internal`` (the dict of :meth:`Source.get_state`).

    Parameters
    ----------
    internal : dict
        The state's internal part; its ``"source"`` tag selects the class.
    params : object
        The restored FogImu parameters as attributes (``params.source`` the restored source string).
    current : Source or None
        The source the FMU is using now (a live stream cannot be rewound: it is kept).
    text : str
        The FMU's source string now.
    log : callable, optional

    Raises
    ------
    ValueError
        If the state does not fit the parameters or the source (the message says why).
    """
    tag = internal.get("source")
    for cls in dict.fromkeys(SOURCES.values()):
        if cls.state_tag == tag:
            return cls.restore(internal, params, current=current, text=text, log=log)
    raise ValueError(f"the FMU state's source {tag!r} does not fit source = {params.source!r}")


# --- simulated: the noise model driven by the platform inputs ---------------------------------
#: samples generated per chunk of a long step
_CHUNK = 65536

#: the FogImu noise overrides: parameter -> what it overrides (-1: the noise profile's value)
_OVERRIDES = ("arw_deg_sqrt_h", "bias_instability_deg_h", "rrw_deg_h_sqrt_h", "turn_on_bias_sigma_deg_h")


def noise_model(params) -> ImuModel:
    """The noise model of the FogImu parameters ``params``: ``noise_profile`` with the overrides.

    ``params`` has the attributes ``noise_profile``, ``sample_rate_hz`` [Hz], ``seed``, the
    overrides ``arw_deg_sqrt_h``, ``bias_instability_deg_h``, ``rrw_deg_h_sqrt_h``,
    ``turn_on_bias_sigma_deg_h`` (-1: the profile's value) and ``override_theta`` /
    ``ma1_theta``.

    Raises
    ------
    ValueError
        For an override below 0 other than -1, naming it.
    """
    profile = get_profile(params.noise_profile)
    overrides = {}
    for name in _OVERRIDES:
        v = getattr(params, name)
        if not (v >= 0 or v == -1.0):
            raise ValueError(f"{name} = {v:g} must be >= 0 (or -1 for the profile value)")
        if v >= 0:
            overrides[name] = float(v)
    if params.override_theta:
        overrides["ma1_theta"] = float(params.ma1_theta)
    if overrides:
        profile = profile.with_gyro(**overrides)
    return ImuModel(profile, float(params.sample_rate_hz), int(params.seed))


#: the platform inputs without the IMU acceleration (attitude and body rates): the acceleration is then 0
_ROTATION_INPUTS = 6


def _platform_inputs(inputs, what: str) -> np.ndarray:
    """``inputs`` as a float array of the platform signals (ValueError naming ``what`` otherwise); the six
    attitude and rate inputs alone mean an IMU without acceleration (zeros appended)."""
    arr = np.asarray([] if inputs is None else inputs, dtype=float)
    if arr.shape == (_ROTATION_INPUTS,):
        arr = np.concatenate([arr, np.zeros(len(PLATFORM_NAMES) - _ROTATION_INPUTS)])
    if arr.shape != (len(PLATFORM_NAMES),):
        raise ValueError(f"{what}: inputs = {inputs!r} is not the {len(PLATFORM_NAMES)} platform inputs "
                         f"({', '.join(PLATFORM_NAMES)}) or the first {_ROTATION_INPUTS} of them")
    return arr


@register_source
class SimulatedSource(Source):
    """The FOG IMU noise model on its own sample clock, driven by the platform inputs.

    The inputs (attitude, body rates, the IMU's acceleration relative to the Earth in NED;
    :data:`~fogcompass.model.signals.PLATFORM_NAMES`) are interpolated linearly over each communication step, from the value at the previous
    communication point (at the first step: the value at initialisation) to the current one; the
    heading along the shorter way round.  The sensor samples at ``params.sample_rate_hz`` from
    power-on (``start_time``), whatever steps the master takes: a step from t to t + h produces
    the samples whose intervals end in (t, t + h] -- none skipped, none doubled -- and its outputs
    are the MEAN of those samples, summed in sample order (the native FogImu adds the same way).
    A step with no new sample holds the outputs.  The samples come from
    :class:`fogcompass.model.noise.ImuModel` (:func:`noise_model`) on the true readings of
    :func:`fogcompass.model.earth.ideal_imu_sequential` at ``params.latitude_deg`` [deg] and
    ``params.height_m`` [m].
    """

    scheme = SourceKind.SIMULATED
    usage = "simulated"
    bare = True
    state_tag = "simulated"

    def __init__(self, spec, *, start_time: float = 0.0, params=None, log: LogFunction | None = None):
        super().__init__(spec, start_time=start_time, params=params, log=log)
        if params is None:
            raise ValueError("the simulated source needs the FogImu parameters (params = None)")
        self.model = None
        self._prev = None
        self._generated = 0
        self._last_ok = True

    def _site(self, params) -> None:
        self._latitude_rad = math.radians(params.latitude_deg)
        self._height_m = params.height_m

    def open(self, inputs=None) -> "SimulatedSource":
        """Build the noise model and take the initial platform ``inputs``.

        Raises
        ------
        ValueError
            For a bad noise override, or an initial input that is not finite (naming it).
        """
        model = noise_model(self.params)
        prev = _platform_inputs(inputs, "SimulatedSource.open")
        if not np.all(np.isfinite(prev)):
            i = int(np.flatnonzero(~np.isfinite(prev))[0])
            raise ValueError(f"input {PLATFORM_NAMES[i]} = {prev[i]:g} at initialisation is not finite")
        self._site(self.params)
        self.model, self._generated, self._prev = model, 0, prev
        self._inc = Increments(model.sample_rate_hz)
        return self

    def step(self, t: float, h: float, inputs=None) -> StepResult:
        """The mean of the samples due in ``(t, t + h]`` (see the class notes).

        Raises
        ------
        SourceInputError
            If an input is not finite (the outputs are held).
        """
        if self.model is None:
            raise RuntimeError("SimulatedSource.step before open()")
        now = _platform_inputs(inputs, "SimulatedSource.step")
        if not np.all(np.isfinite(now)):
            self._last_ok = False
            i = int(np.flatnonzero(~np.isfinite(now))[0])
            raise SourceInputError(f"input {PLATFORM_NAMES[i]} = {now[i]:g} at t = {t:g} s is not finite; "
                                   "outputs held, sensor_ok = false")
        prev = self._prev
        fs = self.model.sample_rate_hz
        t_end = t + h - self.start_time
        total = samples_due(t_end, 0.0, fs)
        n = total - self._generated
        self._prev = now
        if n <= 0:
            return StepResult(None, None, 0, 0, 0, 0, self._last_ok, 0, self._generated / fs)
        # sample k covers [k/fs, (k+1)/fs): the inputs are interpolated at its mid-time; generated and summed
        # in chunks, so a step of any length runs in bounded memory
        t_step0 = t - self.start_time
        d_heading = wrap_deg(now[2] - prev[2])
        acc = np.zeros(6)
        inc = self._inc
        inc.begin()
        for lo in range(self._generated, total, _CHUNK):
            k = np.arange(lo, min(lo + _CHUNK, total))
            mid = (k + 0.5) / fs
            frac = np.clip((mid - t_step0) / h, 0.0, 1.0) if h > 0 else np.ones(k.size)
            att = prev[None, :] + frac[:, None] * (now - prev)[None, :]
            att[:, 2] = prev[2] + frac * d_heading
            truth = ideal_imu_sequential(self._latitude_rad, att, self._height_m)
            rec = self.model.generate(truth.gyro, truth.accel)
            accumulate_rows(acc, rec.gyro, rec.accel)  # in sample order: the native FogImu adds the same way
            delta = inc.add(rec.gyro, rec.accel)
            self._generated = int(k[-1]) + 1
        gyro = acc[:3] / n / units.DEG_PER_H
        accel = acc[3:] / n
        self._last_ok = True
        return StepResult(tuple(float(v) for v in gyro), tuple(float(v) for v in accel), int(n), int(n), 0, 0, True,
                          0, float(total / fs), tuple(float(v) for v in delta))

    def get_state(self) -> dict:
        """``{"source": "simulated", "t0", "prev", "generated", "model"}``: the sample clock, the last inputs and
        the noise model's state."""
        m = self.model.get_state()
        return {"source": "simulated", "t0": self.start_time, "prev": np.asarray(self._prev, dtype=float),
                "generated": int(self._generated), "increment_carry": self._inc.state(),
                "model": {k: (np.asarray(v) if isinstance(v, np.ndarray) else v) for k, v in m.items()}}

    @classmethod
    def restore(cls, internal: dict, params, *, current: Source | None, text: str,
                log: LogFunction | None = None) -> "SimulatedSource":
        """A new simulated source at the state ``internal``, its noise model built from ``params``.

        Raises
        ------
        ValueError
            If ``params.source`` is not ``simulated``, or the state is damaged or does not fit the
            parameters (another seed, a sample count that is not the model's).
        """
        if params.source != SourceKind.SIMULATED.value:
            raise ValueError(f"the FMU state's source {internal.get('source')!r} does not fit "
                             f"source = {params.source!r}")
        model = noise_model(params)
        ms = internal.get("model")
        if not isinstance(ms, dict):
            raise ValueError("the FMU state lacks the noise model's state")
        ref = model.get_state()
        clean = {}
        for key, value in ref.items():
            if key in ("k", "seed"):
                clean[key] = state_number(ms, key, int, 0)
            else:
                clean[key] = state_array(ms, key, np.shape(value))
        if clean["seed"] != int(params.seed):
            raise ValueError(f"the FMU state's noise seed {clean['seed']} is not seed = {params.seed}")
        model.set_state(clean)
        generated = state_number(internal, "generated", int, 0)
        if generated != clean["k"]:
            raise ValueError(f"the FMU state has {generated} samples generated but a model at sample {clean['k']}")
        src = cls(SourceKind.SIMULATED.value, start_time=state_number(internal, "t0"), params=params, log=log)
        src._prev = state_array(internal, "prev", (len(PLATFORM_NAMES),))
        src._site(params)
        src.model, src._generated, src._last_ok = model, generated, bool(params.sensor_ok)
        src._inc = Increments(model.sample_rate_hz)
        src._inc.restore(state_array(internal, "increment_carry", (CARRY_SIZE,)))
        return src


# --- frame streams: serial and replay -----------------------------------------------------------
class LiveSource(Source):
    """A serial or replayed frame stream consumed step by step (base of :class:`SerialSource` and
    :class:`ReplaySource`; ``LiveSource(spec)`` gives the one of the spec's scheme).

    Parameters
    ----------
    spec : SourceSpec or str
        ``serial:...`` or ``replay:...`` (see :func:`parse_source`).
    start_time : float
        Simulation time of the first frame [s].
    params, log
        As for :class:`Source` (``params`` is not used).

    Notes
    -----
    :meth:`open` starts the reader (serial) or opens the recording (replay).
    :meth:`step` consumes the frames due in ``(t, t + h]`` by the nominal
    rate -- waiting for them (serial) while frames keep arriving, giving up
    after ``timeout`` s without one -- and returns their mean; the inputs are
    ignored.  Frames that arrive beyond the step stay queued for the next one;
    frames that arrive after their step gave up are averaged into the next
    step, so no frame that arrived is lost.  The state of a stream cannot be
    serialised: a restored FMU state keeps reading it (hardware cannot be rewound).
    """

    state_tag = "live"

    def __new__(cls, spec, **kwargs):
        if cls is LiveSource:
            if isinstance(spec, SourceSpec):
                kind, text = spec.kind, spec.text
            else:
                kind, text = str(spec).strip().partition(":")[0], spec
            sub = SOURCES.get(kind)
            if sub is None:
                parse_source(spec)  # raises, naming what is wrong
            if sub is None or not issubclass(sub, LiveSource):
                raise ValueError(f"source = {text!r}: LiveSource needs a serial: or replay: source")
            cls = sub
        return super().__new__(cls)

    def __init__(self, spec, *, start_time: float = 0.0, params=None, log: LogFunction | None = None):
        super().__init__(spec, start_time=start_time, params=params, log=log)
        self.profile = None
        self.rate_hz = None
        self.timeout_s = None
        self._pending = collections.deque()
        self._indexer = None
        self._due = 0
        self._last_gyro = None
        self._last_accel = None
        self.last_status = None
        self._last_ok = True
        self._taken = 0
        self._port_logged = None
        self._closed = False

    # --- lifecycle ------------------------------------------------------------------------
    def open(self, inputs=None) -> "LiveSource":
        """Open the port (start the reader thread) or the recording; ``inputs`` are ignored."""
        spec = self.spec
        text = spec.text or spec.target
        if self._log is not None:
            for key in spec.deprecated:
                self._log(_deprecation(text, key), True)
        self._open_stream(text)
        modulo = self.profile.sequence.modulo if self.profile.sequence is not None else None
        self._indexer = FrameIndexer(self.rate_hz, modulo, self.timeout_s)
        self._inc = Increments(self.rate_hz)
        return self

    @abc.abstractmethod
    def _open_stream(self, text: str) -> None:
        """Open the stream; set ``profile`` (then :meth:`_setup_timing`)."""

    def close(self) -> None:
        """Stop the reader or stop reading the recording (idempotent)."""
        self._closed = True
        self._close_stream()

    @abc.abstractmethod
    def _close_stream(self) -> None:
        """Close the port or the recording (idempotent)."""

    def _setup_timing(self, text):
        self.rate_hz = float(self.spec.rate_hz or self.profile.data_rate_hz)
        self.timeout_s = float(self.spec.timeout_s or self.profile.timeout_s)
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"source = {text!r}: frame rate {self.rate_hz!r} must be > 0 [Hz]")

    def __deepcopy__(self, memo):
        # A live stream cannot be copied or rewound: an FMU state shares the one source.
        return self

    def __reduce__(self):
        raise TypeError(f"the state of a live source ({self.spec.text or self.spec.target}) cannot be serialised: "
                        "hardware cannot be rewound")

    def get_state(self) -> dict:
        """``{"source": "live"}``: a stream has no state to save (``{"source": "none"}`` once closed)."""
        return {"source": "none" if self._closed else "live"}

    @classmethod
    def restore(cls, internal: dict, params, *, current: Source | None, text: str,
                log: LogFunction | None = None) -> "LiveSource":
        """The ``current`` source itself, if it is the stream the state was saved from."""
        if not isinstance(current, LiveSource) or current._closed or params.source != text:
            raise ValueError("the FMU state of a serial or replay source can only be restored in the instance "
                             "that is reading that source (hardware cannot be rewound)")
        return current

    # --- frames ---------------------------------------------------------------------------
    @property
    def frames_lost(self) -> int:
        """Frames lost so far (sequence counter gaps and silences)."""
        return 0 if self._indexer is None else self._indexer.frames_lost

    @abc.abstractmethod
    def _pull(self, need: int, wait_s: float) -> list:
        """Whole read chunks ``[(t, [frames])]`` with at least ``need`` frames if available."""

    @abc.abstractmethod
    def _release_held(self, ix: FrameIndexer) -> list:
        """The frames ``ix`` holds for confirmation that can be indexed now (nothing new arrived)."""

    @property
    @abc.abstractmethod
    def _waits(self) -> bool:
        """True if a step waits for frames that are due but have not arrived (a live port)."""

    def step(self, t: float, h: float, inputs=None) -> StepResult:
        """Consume the frames due in ``(t, t + h]`` (see the class notes)."""
        if self._indexer is None:
            raise RuntimeError("LiveSource.step before open()")
        rate = self.rate_hz
        prev_due = self._due
        due = max(prev_due, samples_due(t + h, self.start_time, rate))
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
                self._pending.extend(self._release_held(ix))
                if self._pending:
                    continue
            now = time.monotonic()
            if not self._waits or now >= idle_deadline or now >= hard_deadline:
                break
        expected = due - prev_due
        in_range = sum(1 for idx, _, _ in taken if idx >= prev_due)
        missing = expected - in_range
        dt = 1.0 / rate
        gs = [0.0, 0.0, 0.0]
        acc = [0.0, 0.0, 0.0]
        used = invalid = 0
        good_g, good_a = [], []
        for _, _, frame in taken:
            if not status_ok(self.profile, frame.status):
                invalid += 1
                continue
            g, a = frame_rates(frame, dt)
            for i in range(3):
                gs[i] += g[i]
                acc[i] += a[i]
            good_g.append(g)
            good_a.append(a)
            used += 1
        delta = None
        if used:
            self._inc.begin()
            delta = tuple(float(v) for v in self._inc.add(np.array(good_g, dtype=float), np.array(good_a, dtype=float)))
        if used:
            self._last_gyro = tuple(v / used / units.DEG_PER_H for v in gs)
            self._last_accel = tuple(v / used for v in acc)
            gyro, accel = self._last_gyro, self._last_accel
        else:
            gyro, accel = None, None
        self._due = due
        port = self.port_status
        self.last_status = port
        port_ok = port is None or port is _reader().PortStatus.CONNECTED
        self._taken += len(taken)
        if expected == 0 and not taken:
            ok = self._last_ok  # no frame due: like the simulated source, the step holds
        else:
            ok = missing == 0 and invalid == 0 and port_ok
        self._last_ok = ok
        res = StepResult(gyro, accel, used, expected, missing, invalid, ok, due - self._taken, due / rate, delta)
        if self._log is not None:
            self._report(t, res)
        return res

    def _last_error(self) -> str:
        return ""

    def _report(self, t: float, res: StepResult) -> None:
        """Log a change of the port's state and a step with missing or invalid frames."""
        port = self.last_status
        if port is not self._port_logged and port is not None:
            if port is not _reader().PortStatus.CONNECTED:
                why = self._last_error()
                self._log(f"t = {t:g} s: port {port.value}{': ' + why if why else ''}", True)
            elif self._port_logged is not None:
                self._log(f"t = {t:g} s: port connected again", False)
            self._port_logged = port
        if res.missing or res.invalid:
            self._log(f"t = {t:g} s: {res.missing} of {res.expected} frames missing, {res.invalid} with bad "
                      f"status; frames_dropped = {res.frames_dropped}", True)


@register_source
class SerialSource(LiveSource):
    """A live IMU on a serial port: a :class:`~fogcompass.hw.reader.SerialReader` thread (``serial:<port>?...``)."""

    scheme = SourceKind.SERIAL
    usage = "serial:<url>?..."
    keys = ("frame_profile", "baud", "rate", "timeout", "queue")

    def __init__(self, spec, *, start_time: float = 0.0, params=None, log: LogFunction | None = None):
        super().__init__(spec, start_time=start_time, params=params, log=log)
        self.reader = None

    def _open_stream(self, text: str) -> None:
        spec = self.spec
        try:
            self.profile = _reader().as_profile(spec.frame_profile or DEFAULT_SERIAL_PROFILE)
        except ValueError as exc:
            raise ValueError(f"source = {text!r}: {exc}") from None
        self._setup_timing(text)
        self.reader = _reader().SerialReader(spec.target, self.profile, baud=spec.baud, timeout=self.timeout_s,
                                            queue_frames=spec.queue_frames or 100_000, reconnect=True)
        self.reader.start()

    def _close_stream(self) -> None:
        if self.reader is not None:
            self.reader.close()
            self.reader = None

    @property
    def port_status(self):
        """The reader's :class:`~fogcompass.hw.reader.PortStatus`, or None once closed."""
        return None if self.reader is None else self.reader.status

    def _pull(self, need: int, wait_s: float) -> list:
        if self.reader is None:
            return []
        return group_chunks(self.reader.frames(timeout=wait_s))

    def _release_held(self, ix: FrameIndexer) -> list:
        if self.reader is None:
            return ix.flush()
        # only a read that came back after the held chunk shows the line is quiet (a held-up reader has not
        # read the rest of a backlog yet)
        polled = self.reader.last_poll_time
        return ix.idle(polled) if polled is not None else []

    @property
    def _waits(self) -> bool:
        return self.reader is not None

    def _last_error(self) -> str:
        return self.reader.stats.last_error if self.reader is not None else ""


@register_source
class ReplaySource(LiveSource):
    """A recording made with ``fogcompass record``, consumed as fast as the steps ask (``replay:<path>?...``)."""

    scheme = SourceKind.REPLAY
    usage = "replay:<path>?..."
    keys = ("frame_profile", "rate", "timeout")

    def __init__(self, spec, *, start_time: float = 0.0, params=None, log: LogFunction | None = None):
        super().__init__(spec, start_time=start_time, params=params, log=log)
        self.replay = None
        self._replay_it = None
        self._replay_done = False

    def _open_stream(self, text: str) -> None:
        from fogcompass.hw.recorder import FrameReplay, RecordingError

        try:
            self.replay = FrameReplay(self.spec.target, profile=self.spec.frame_profile)
        except (RecordingError, ValueError) as exc:
            raise ValueError(f"source = {text!r}: {exc}") from None
        self.profile = self.replay.profile
        self._setup_timing(text)
        self._replay_it = self.replay.iter_chunks()

    def _close_stream(self) -> None:
        self._replay_it = None

    def _pull(self, need: int, wait_s: float) -> list:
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

    def _release_held(self, ix: FrameIndexer) -> list:
        return ix.flush()  # the recording has ended

    @property
    def _waits(self) -> bool:
        return False

"""IMU emulator: real-time frames from the FOG/IMU noise model on a pseudo-terminal (or any port).

:class:`Emulator` plays a static IMU: the true readings of a unit at rest
(:func:`fogcompass.model.earth.ideal_imu` at the given attitude and latitude)
go through the noise model (:class:`fogcompass.model.noise.ImuModel`, profile
``noise_profile``) at ``rate_hz``, are encoded with the frame profile
(:func:`fogcompass.hw.codec.encode_frame`; delta angle = rate / rate_hz and
delta velocity = specific force / rate_hz when the profile's fields have those
meanings) with a running sequence counter, and are written in real time:
paced by the monotonic clock, in small bursts (every ``burst_s``, 5 ms by
default), so frame k leaves at ``t0 + k / rate_hz`` within one burst.

The port is a pseudo-terminal by default: ``os.openpty()``, the slave set
raw (``tty.setraw``: 8 data bits, no parity, no echo, no line editing, as
pyserial configures a port) and kept open by the emulator so the device path
stays valid while readers come and go; ``Emulator.port_name`` is the slave
path a reader opens.  Any object with ``write`` (a pyserial port such as
``loop://``, a socket file) or a pyserial URL can be given instead.

Like real hardware the emulator does not wait for its receiver: bytes the port
does not take within ``write_timeout_s`` are discarded and counted
(``counters.bytes_discarded``), and the clock keeps running.

Fault injection (:class:`FaultConfig`; per-frame probabilities, drawn from
their own generator so the noise realisation does not depend on them):

* ``bit_flip_rate``: one random bit of the frame inverted;
* ``drop_rate``: one random byte of the frame left out;
* ``truncate_rate``: only the first 1..length-1 bytes of the frame sent;
* ``pause_every_s`` / ``pause_s``: the line goes silent for ``pause_s`` every
  ``pause_every_s`` seconds; the unit keeps sampling, so the frames due in the
  pause are never sent and the sequence counter jumps over them.

:attr:`Emulator.counters` says what was injected; with ``log_frames=True``
:attr:`Emulator.sent` keeps a :class:`SentFrame` per frame generated.
"""

from __future__ import annotations

import enum
import errno
import math
import os
import select
import termios
import threading
import time
import tty
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fogcompass.hw.codec import encode_frame
from fogcompass.hw.reader import HardwareError, PortError, as_profile, receive_clock
from fogcompass.model import units
from fogcompass.model.earth import ideal_imu
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.site import LATITUDE_DEG

__all__ = ["Emulator", "FaultConfig", "EmulatorCounters", "SentFrame", "Fault", "MAX_RATE_HZ"]

#: highest frame rate the emulator takes [Hz]: it generates 50 ms of frames ahead and up to 250 ms per burst in
#: memory, and no IMU streams faster than a few kHz
MAX_RATE_HZ = 100_000.0


@dataclass(frozen=True)
class FaultConfig:
    """Fault injection settings (all off by default).

    Attributes
    ----------
    bit_flip_rate, drop_rate, truncate_rate : float
        Probability per frame of each fault (they exclude each other; the sum
        must be <= 1).
    pause_every_s : float
        Interval between pauses [s] (0: no pauses).
    pause_s : float
        Length of each pause [s].
    seed : int or None
        Seed of the fault generator (default: the emulator's seed + 1).
    """

    bit_flip_rate: float = 0.0
    drop_rate: float = 0.0
    truncate_rate: float = 0.0
    pause_every_s: float = 0.0
    pause_s: float = 0.0
    seed: int | None = None

    def __post_init__(self):
        for name in ("bit_flip_rate", "drop_rate", "truncate_rate"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"FaultConfig.{name} = {v!r} must be a probability in [0, 1]")
        total = self.bit_flip_rate + self.drop_rate + self.truncate_rate
        if total > 1.0 + 1e-12:
            raise ValueError(f"FaultConfig: bit_flip_rate + drop_rate + truncate_rate = {total:g} must be <= 1")
        for name in ("pause_every_s", "pause_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"FaultConfig.{name} = {v!r} must be >= 0 [s]")
        if self.pause_every_s > 0 and not self.pause_s < self.pause_every_s:
            raise ValueError(f"FaultConfig.pause_s = {self.pause_s!r} must be shorter than pause_every_s = "
                             f"{self.pause_every_s!r}")

    @property
    def any(self) -> bool:
        """True if some fault is enabled."""
        return (self.bit_flip_rate + self.drop_rate + self.truncate_rate) > 0 or (
            self.pause_every_s > 0 and self.pause_s > 0)


class Fault(str, enum.Enum):
    """What happened to a frame (:attr:`SentFrame.fault`; equal to its string)."""

    NONE = ""
    BIT_FLIP = "bit_flip"
    DROP = "drop"
    TRUNCATE = "truncate"
    PAUSE = "pause"
    DISCARDED = "discarded"


class SentFrame(NamedTuple):
    """One generated frame (``Emulator.sent`` with ``log_frames=True``).

    * ``index``: frame number since start (the sequence counter before wrapping)
    * ``time``: time it was written [s since the epoch, :func:`fogcompass.hw.reader.receive_clock`]
    * ``frame``: the encoded frame (bytes), before any fault
    * ``wire``: the bytes the port took for it (b'' for a frame lost in a pause; a prefix, possibly empty, for a
      frame the port did not take in full)
    * ``fault``: a :class:`Fault` (``Fault.NONE`` for an intact frame)
    """

    index: int
    time: float
    frame: bytes
    wire: bytes
    fault: Fault

    @property
    def intact(self) -> bool:
        return self.fault == Fault.NONE


@dataclass
class EmulatorCounters:
    """What the emulator did (a snapshot via :attr:`Emulator.counters`).

    frames_generated : frames the unit produced (sent or not)
    frames_intact : frames written unaltered
    bit_flips, dropped_bytes, truncated_frames : frames altered by each fault
    pauses : pauses started
    frames_paused : frames not sent because the line was paused
    bytes_written : bytes the port accepted
    bytes_discarded, frames_discarded : bytes the port did not take within the write timeout
    late_bursts : bursts that started more than one burst interval late
    elapsed_s : time since the stream started [s]
    cpu_time_s : CPU time of the streaming thread [s]
    """

    frames_generated: int = 0
    frames_intact: int = 0
    bit_flips: int = 0
    dropped_bytes: int = 0
    truncated_frames: int = 0
    pauses: int = 0
    frames_paused: int = 0
    bytes_written: int = 0
    bytes_discarded: int = 0
    frames_discarded: int = 0
    late_bursts: int = 0
    elapsed_s: float = 0.0
    cpu_time_s: float = 0.0

    @property
    def frames_faulty(self) -> int:
        """Frames altered by a byte-level fault."""
        return self.bit_flips + self.dropped_bytes + self.truncated_frames

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["frames_faulty"] = self.frames_faulty
        return d


class Emulator:
    """A static IMU streaming frames in real time.

    Parameters
    ----------
    profile : FrameProfile or str
        Frame profile (object, built-in name or TOML path).
    rate_hz : float, optional
        Frame rate [Hz] (default ``profile.data_rate_hz``).
    heading_deg, pitch_deg, roll_deg : float
        True attitude of the unit [deg] (heading clockwise from north, pitch
        nose up, roll right wing down).
    latitude_deg : float
        Site latitude [deg].
    noise_profile : str
        Noise model profile (:func:`fogcompass.model.noise.profile_names`),
        ``"ideal"`` for none.
    seed : int
        Seed of the noise model.
    faults : FaultConfig
        Fault injection (default: none).
    port : None, str or object with write()
        None: open a pseudo-terminal; a pyserial URL; or a writable object.
    temperature_degc : float
        Temperature written in the frames [degC].
    burst_s : float
        Interval between bursts [s].
    write_timeout_s : float
        Longest wait for the port to take a burst before the rest is discarded [s].
    log_frames : bool
        Keep a :class:`SentFrame` per frame in :attr:`sent`.
    """

    def __init__(self, profile, *, rate_hz=None, heading_deg: float = 0.0, pitch_deg: float = 0.0,
                 roll_deg: float = 0.0, latitude_deg: float = LATITUDE_DEG, noise_profile: str = "imu500", seed: int = 0,
                 faults: FaultConfig | None = None, port=None, temperature_degc: float = 25.0,
                 burst_s: float = 0.005, write_timeout_s: float = 0.5, log_frames: bool = False):
        self.profile = as_profile(profile)
        self.rate_hz = float(self.profile.data_rate_hz if rate_hz is None else rate_hz)
        what = (f"rate_hz = {rate_hz!r}" if rate_hz is not None
                else f"the frame profile {self.profile.name}'s data_rate_hz = {self.rate_hz:g}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"{what} must be > 0 [Hz]")
        if self.rate_hz > MAX_RATE_HZ:
            line = (f"; {self.profile.name} at {self.profile.baud} baud carries at most "
                    f"{self.profile.baud / 10 / self.profile.length:.0f} frames/s" if self.profile.length else "")
            raise ValueError(f"{what} Hz is above the emulator's {MAX_RATE_HZ:g} Hz limit (it keeps "
                             f"up to 250 ms of frames in memory{line}): pass --rate")
        for name, v in (("heading_deg", heading_deg), ("pitch_deg", pitch_deg), ("roll_deg", roll_deg)):
            if not math.isfinite(v):
                raise ValueError(f"{name} = {v!r} must be finite")
        if not (math.isfinite(latitude_deg) and abs(latitude_deg) <= 90.0):
            raise ValueError(f"latitude_deg = {latitude_deg!r} is outside -90..90")
        self.noise = get_profile(noise_profile)
        self.seed = int(seed)
        self.faults = faults if faults is not None else FaultConfig()
        self.heading_deg, self.pitch_deg, self.roll_deg = float(heading_deg), float(pitch_deg), float(roll_deg)
        self.latitude_deg = float(latitude_deg)
        self.temperature_degc = float(temperature_degc)
        self.burst_s = max(float(burst_s), 1e-4)
        self.write_timeout_s = float(write_timeout_s)
        self.log_frames = bool(log_frames)
        self.sent: list = []

        truth = ideal_imu(math.radians(latitude_deg), math.radians(roll_deg), math.radians(pitch_deg),
                          math.radians(heading_deg))
        #: true angular rate [rad/s] and specific force [m/s^2], body axes, shape (3,)
        self.true_gyro = np.asarray(truth.gyro, dtype=float)
        self.true_accel = np.asarray(truth.accel, dtype=float)
        self._model = ImuModel(self.noise, self.rate_hz, int(self.seed))
        fseed = self.faults.seed if self.faults.seed is not None else self.seed + 1
        self._fault_rng = np.random.default_rng(fseed)
        self._gyro_div = self.rate_hz if self.profile.gyro_is_delta else 1.0
        self._accel_div = self.rate_hz if self.profile.accel_is_delta else 1.0

        self._port_arg = port
        self._master = None
        self._slave = None
        self._port = None
        self._port_full = False
        self.port_name = None
        self._thread = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._counters = EmulatorCounters()
        self._k = 0
        self._ahead = []
        self._block = max(1, int(math.ceil(self.rate_hz * 0.05)))
        self._t0 = None
        self._error = None
        self._duration = None

    # --- port -----------------------------------------------------------------------------
    def open(self) -> str:
        """Open the port (idempotent); returns its name (the pty slave path for a pty)."""
        if self._master is not None or self._port is not None:
            return self.port_name
        arg = self._port_arg
        if arg is None:
            master, slave = os.openpty()
            tty.setraw(slave, termios.TCSANOW)
            attrs = termios.tcgetattr(slave)
            attrs[2] = (attrs[2] & ~(termios.PARENB | termios.CSTOPB | termios.CSIZE)) | termios.CS8 | termios.CLOCAL | termios.CREAD
            termios.tcsetattr(slave, termios.TCSANOW, attrs)
            os.set_blocking(master, False)
            self._master, self._slave = master, slave
            self.port_name = os.ttyname(slave)
        elif isinstance(arg, str):
            import serial

            try:
                self._port = serial.serial_for_url(arg, baudrate=self.profile.baud, write_timeout=self.write_timeout_s)
            except (serial.SerialException, ValueError) as exc:
                raise PortError(f"emulator: cannot open {arg!r}: {exc}") from None
            self.port_name = arg
        else:
            if not hasattr(arg, "write"):
                raise PortError(f"emulator port must be None, a URL or an object with write(), got {arg!r}")
            self._port = arg
            self.port_name = str(getattr(arg, "port", None) or getattr(arg, "name", None) or repr(arg))
        return self.port_name

    @property
    def master_fd(self):
        """The pty master file descriptor (None when not a pty)."""
        return self._master

    def _write(self, data: bytes) -> int:
        """Write ``data`` within the write timeout; returns the bytes the port took."""
        if self._master is None:
            import queue

            import serial

            try:
                n = self._port.write(data)
            except (serial.SerialTimeoutException, queue.Full):  # the port did not take it in time (loop:// too)
                return 0
            except Exception as exc:  # noqa: BLE001 - a closed port, a broken connection
                raise PortError(f"emulator: write to {self.port_name} failed: {exc}") from exc
            if hasattr(self._port, "flush") and not hasattr(self._port, "in_waiting"):
                self._port.flush()
            return len(data) if n is None else int(n)
        view = memoryview(data)
        done = 0
        # a port that took nothing last time (no reader, buffer full) gets no new wait until it drains
        deadline = time.monotonic() + (0.0 if self._port_full else self.write_timeout_s)
        while done < len(data):
            try:
                done += os.write(self._master, view[done:])
                continue
            except BlockingIOError:
                pass
            except OSError as exc:
                if exc.errno == errno.EIO:  # slave side gone: the bytes go nowhere
                    return done
                raise PortError(f"emulator: write to {self.port_name} failed: {exc}") from exc
            if self._port_full and done:  # it drains again: normal waits
                self._port_full = False
                deadline = time.monotonic() + self.write_timeout_s
            left = deadline - time.monotonic()
            if left <= 0 or self._stop.is_set():
                break
            select.select([], [self._master], [], min(left, 0.05))
        self._port_full = done < len(data)
        return done

    # --- frames ---------------------------------------------------------------------------
    def _generate(self, n: int):
        """The next ``n`` encoded frames (generated ahead in blocks of ~50 ms: the noise model is cheaper per
        frame in blocks, and its output does not depend on the block sizes)."""
        while len(self._ahead) < n:
            m = max(n - len(self._ahead), self._block)
            k0 = self._k + len(self._ahead)
            truth_g = np.broadcast_to(self.true_gyro, (m, 3))
            truth_a = np.broadcast_to(self.true_accel, (m, 3))
            rec = self._model.generate(truth_g, truth_a)
            gyro = (rec.gyro / self._gyro_div).tolist()
            accel = (rec.accel / self._accel_div).tolist()
            self._ahead.extend(encode_frame(self.profile, gyro[i], accel[i], sequence=k0 + i,
                                            temperature=self.temperature_degc) for i in range(m))
        out = self._ahead[:n]
        del self._ahead[:n]
        return out

    def _paused(self, k: int) -> bool:
        f = self.faults
        if not (f.pause_every_s > 0 and f.pause_s > 0):
            return False
        # in whole frames: a pause of round(pause_s * rate) frames every round(pause_every_s * rate) frames,
        # the first pause_every_s after the start
        period = max(1, int(round(f.pause_every_s * self.rate_hz)))
        return k >= period and (k % period) < int(round(f.pause_s * self.rate_hz))

    def _fault(self, frame: bytes):
        f = self.faults
        if not (f.bit_flip_rate or f.drop_rate or f.truncate_rate):
            return frame, Fault.NONE
        rng = self._fault_rng
        u = rng.random()
        pos = int(rng.integers(0, len(frame)))
        bit = int(rng.integers(0, 8))
        if u < f.bit_flip_rate:
            b = bytearray(frame)
            b[pos] ^= 1 << bit
            return bytes(b), Fault.BIT_FLIP
        if u < f.bit_flip_rate + f.drop_rate:
            return frame[:pos] + frame[pos + 1:], Fault.DROP
        if u < f.bit_flip_rate + f.drop_rate + f.truncate_rate and len(frame) > 1:
            cut = 1 + int(rng.integers(0, len(frame) - 1))
            return frame[:cut], Fault.TRUNCATE
        return frame, Fault.NONE

    def _burst(self, n: int) -> None:
        frames = self._generate(n)
        parts = []
        meta = []
        c = self._counters
        paused_before = self._paused(self._k - 1) if self._k > 0 else False
        for i, frame in enumerate(frames):
            k = self._k + i
            if self._paused(k):
                if not paused_before:
                    c.pauses += 1
                paused_before = True
                c.frames_paused += 1
                meta.append((k, frame, b"", Fault.PAUSE))
                continue
            paused_before = False
            wire, fault = self._fault(frame)
            if fault == Fault.BIT_FLIP:
                c.bit_flips += 1
            elif fault == Fault.DROP:
                c.dropped_bytes += 1
            elif fault == Fault.TRUNCATE:
                c.truncated_frames += 1
            parts.append(wire)
            meta.append((k, frame, wire, fault))
        data = b"".join(parts)
        written = self._write(data) if data else 0
        now = receive_clock()
        with self._lock:
            c.frames_generated += n
            c.bytes_written += written
            if written < len(data):
                c.bytes_discarded += len(data) - written
            pos = 0
            for k, frame, wire, fault in meta:
                if wire:
                    end = pos + len(wire)
                    if end > written:  # the port took only part of the burst: the rest is lost
                        fault = Fault.DISCARDED
                        c.frames_discarded += 1
                        wire = wire[:max(0, written - pos)]
                    elif fault == Fault.NONE:
                        c.frames_intact += 1
                    pos = end
                if self.log_frames:
                    self.sent.append(SentFrame(k, now, frame, wire, fault))
        self._k += n

    # --- running --------------------------------------------------------------------------
    def run(self, duration_s=None, max_frames=None) -> EmulatorCounters:
        """Stream in the calling thread until :meth:`stop` / :meth:`request_stop`, ``duration_s`` or ``max_frames``.

        A stop requested before the call makes it return at once; the request is cleared when it returns.
        """
        self.open()
        cpu0 = time.thread_time()
        t0 = time.monotonic()
        self._t0 = t0
        limit = None
        if duration_s is not None:
            if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s >= 0):
                raise ValueError(f"duration_s = {duration_s!r} must be a finite number >= 0 [s] (None: until stopped)")
            limit = int(round(float(duration_s) * self.rate_hz))
        if max_frames is not None:
            limit = int(max_frames) if limit is None else min(limit, int(max_frames))
        k0 = self._k
        max_burst = max(1, int(math.ceil(self.rate_hz * 0.25)))
        next_burst = t0
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                due = int(math.floor((now - t0) * self.rate_hz)) + 1  # frame 0 leaves at t0
                if limit is not None:
                    due = min(due, limit)
                n = due - (self._k - k0)
                if n > 0:
                    if now - next_burst > self.burst_s:
                        self._counters.late_bursts += 1
                    self._burst(min(n, max_burst))
                with self._lock:
                    self._counters.elapsed_s = time.monotonic() - t0
                    self._counters.cpu_time_s = time.thread_time() - cpu0
                if limit is not None and self._k - k0 >= limit:
                    break
                next_burst = max(next_burst + self.burst_s, time.monotonic() - self.burst_s)
                frames_ahead = (self._k - k0) / self.rate_hz + t0
                wake = max(next_burst, frames_ahead)
                delay = wake - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
        except BaseException as exc:
            self._error = exc
            raise
        finally:
            self._stop.clear()
            with self._lock:
                self._counters.elapsed_s = time.monotonic() - t0
                self._counters.cpu_time_s = time.thread_time() - cpu0
        return self.counters

    def start(self, duration_s=None, max_frames=None) -> "Emulator":
        """Stream in a background thread; returns self."""
        if self._thread is not None and self._thread.is_alive():
            return self
        self.open()
        self._stop.clear()

        def target():
            try:
                self.run(duration_s, max_frames)
            except BaseException:  # noqa: BLE001 - kept in self.error
                pass

        self._thread = threading.Thread(target=target, name=f"Emulator({self.port_name})", daemon=True)
        self._thread.start()
        return self

    def wait(self, timeout=None) -> bool:
        """Wait for a background run to end (duration or max_frames); True if it ended."""
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def request_stop(self) -> None:
        """Ask a running stream to end (returns at once; safe in a signal handler)."""
        self._stop.set()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop streaming (the background thread is joined within ``timeout``)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise HardwareError(f"emulator thread on {self.port_name} did not stop within {timeout:g} s")
            self._thread = None

    def close(self) -> None:
        """Stop and close the port (the pty disappears: readers see a disconnection).

        The port is closed even if the thread does not stop in time (the :class:`~fogcompass.hw.reader.HardwareError` of
        :meth:`stop` is raised after it): a stuck thread must not also keep the pty open.
        """
        try:
            self.stop()
        finally:
            self._close_port()

    def _close_port(self) -> None:
        for name in ("_master", "_slave"):
            fd = getattr(self, name)
            if fd is not None:
                setattr(self, name, None)  # first: a thread that is still running writes nowhere, not to a reused fd
                try:
                    os.close(fd)
                except OSError:
                    pass
        if self._port is not None and isinstance(self._port_arg, str):
            try:
                self._port.close()
            except Exception:  # noqa: BLE001
                pass
        self._port = None

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def error(self):
        """The exception that ended a background run, if any."""
        return self._error

    @property
    def counters(self) -> EmulatorCounters:
        """A snapshot of :class:`EmulatorCounters`."""
        with self._lock:
            return EmulatorCounters(**self._counters.__dict__)

    @property
    def frames_generated(self) -> int:
        return self._k

    @property
    def true_gyro_deg_h(self) -> np.ndarray:
        """True angular rate, body axes [deg/h], shape (3,)."""
        return self.true_gyro / units.DEG_PER_H


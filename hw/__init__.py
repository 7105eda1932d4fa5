"""Hardware adapter: serial frame profiles, decoder, reader, recorder/replay, emulator.

Shaped like pyserial: ports are pyserial URLs or serial objects, every stateful
object is a context manager, errors have their own hierarchy, and everything
is tested without hardware through real pseudo-terminals, ``loop://`` and
``socket://`` on 127.0.0.1.

Modules (one concept each)
--------------------------
:mod:`~fogcompass.hw.profiles`
    Declarative frame profiles from TOML (:func:`~fogcompass.hw.profiles.load_profile`,
    :func:`~fogcompass.hw.profiles.builtin_profiles`): ``kvh1750-a`` (default), ``stim300-93``,
    ``ascii-csv``, the ``imu500`` template; the schema is ``docs/frame-profiles.md``.
:mod:`~fogcompass.hw.codec`
    One frame to and from SI values: :func:`~fogcompass.hw.codec.encode_frame`, the generated field
    unpacker and checksum check, the ASCII line parser, :func:`~fogcompass.hw.codec.verify_frame`.
:mod:`~fogcompass.hw.checksums`
    CRC-32/MPEG-2, CRC-8, byte sums.
:mod:`~fogcompass.hw.decoder`
    :class:`~fogcompass.hw.decoder.Decoder`: bytes in, checked :class:`~fogcompass.hw.codec.Frame` s out, with sync, resync and counters.
:mod:`~fogcompass.hw.reader`
    :class:`~fogcompass.hw.reader.SerialReader`: a background thread reading a port into a bounded
    frame queue, with :class:`~fogcompass.hw.reader.PortStatus` (connected / silent / disconnected /
    closed) and reconnection.
:mod:`~fogcompass.hw.recorder`
    :class:`~fogcompass.hw.recorder.Recorder` / :func:`~fogcompass.hw.recorder.read_recording` / :func:`~fogcompass.hw.recorder.replay_frames`: lossless
    raw-byte recordings with receive times, readable after a crash.
:mod:`~fogcompass.hw.emulator`
    :class:`~fogcompass.hw.emulator.Emulator`: a real-time IMU on a pseudo-terminal, driven by the noise
    model, with fault injection (:class:`~fogcompass.hw.emulator.FaultConfig`).
:mod:`~fogcompass.hw.source`
    The FogImu FMU's sources, one class per scheme behind one interface
    (:class:`~fogcompass.hw.source.Source`), selected by :func:`~fogcompass.hw.source.source_for_url` like pyserial's
    ``serial_for_url``: :class:`~fogcompass.hw.source.SimulatedSource` (``simulated``, the noise
    model), :class:`~fogcompass.hw.source.SerialSource` (``serial:``) and :class:`~fogcompass.hw.source.ReplaySource`
    (``replay:``); the ``source`` string grammar (:func:`~fogcompass.hw.source.parse_source`).

Errors
------
``HardwareError`` (base) > ``PortError`` (a port cannot be opened/read/written)
and ``RecordingError`` (a recording cannot be written/read).  A bad profile is
a :class:`~fogcompass.hw.profiles.ProfileError` (a ``ValueError``); a bad source string a ``ValueError``
naming it.

Command line: ``fogcompass record``, ``fogcompass replay``, ``fogcompass emulate``.

Names are imported lazily (``from fogcompass.hw import SerialReader`` loads
only what it needs).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    # profiles / codec / decoder (fogcompass.hw.profiles, fogcompass.hw.codec, fogcompass.hw.decoder)
    "FrameProfile": "profiles",
    "ProfileError": "profiles",
    "load_profile": "profiles",
    "builtin_profiles": "profiles",
    "encode_frame": "codec",
    "Frame": "codec",
    "verify_frame": "codec",
    "Decoder": "decoder",
    "DecoderStats": "decoder",
    # reader
    "HardwareError": "reader",
    "PortError": "reader",
    "PortStatus": "reader",
    "ReaderStats": "reader",
    "SerialReader": "reader",
    "receive_clock": "reader",
    # recorder
    "RecordingError": "recorder",
    "Recorder": "recorder",
    "Recording": "recorder",
    "Chunk": "recorder",
    "read_recording": "recorder",
    "FrameReplay": "recorder",
    "replay_frames": "recorder",
    # emulator
    "Emulator": "emulator",
    "EmulatorCounters": "emulator",
    "FaultConfig": "emulator",
    "SentFrame": "emulator",
    # source
    "SourceSpec": "source",
    "parse_source": "source",
    "Source": "source",
    "SOURCES": "source",
    "source_for_url": "source",
    "SimulatedSource": "source",
    "LiveSource": "source",
    "SerialSource": "source",
    "ReplaySource": "source",
    "FrameIndexer": "source",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'fogcompass.hw' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f"fogcompass.hw.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(list(globals()) + __all__)

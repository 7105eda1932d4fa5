"""Hardware adapter: serial frame profiles, decoder, reader, recorder/replay, emulator.

Shaped like pyserial: ports are pyserial URLs or serial objects, every stateful
object is a context manager, errors have their own hierarchy, and everything
is tested without hardware through real pseudo-terminals, ``loop://`` and
``socket://`` on 127.0.0.1.

Modules (one concept each)
--------------------------
:mod:`~fogcompass.hw.profiles`
    Declarative frame profiles from TOML (:func:`load_profile`,
    :func:`builtin_profiles`): ``kvh1750-a`` (default), ``stim300-93``,
    ``ascii-csv``, the ``imu500`` template; the schema is ``docs/frame-profiles.md``.
:mod:`~fogcompass.hw.codec`
    One frame to and from SI values: :func:`encode_frame`, the generated field
    unpacker and checksum check, the ASCII line parser, :func:`verify_frame`.
:mod:`~fogcompass.hw.checksums`
    CRC-32/MPEG-2, CRC-8, byte sums.
:mod:`~fogcompass.hw.decoder`
    :class:`Decoder`: bytes in, checked :class:`Frame` s out, with sync, resync and counters.
:mod:`~fogcompass.hw.reader`
    :class:`SerialReader`: a background thread reading a port into a bounded
    frame queue, with :class:`PortStatus` (connected / silent / disconnected /
    closed) and reconnection.
:mod:`~fogcompass.hw.recorder`
    :class:`Recorder` / :func:`read_recording` / :func:`replay_frames`: lossless
    raw-byte recordings with receive times, readable after a crash.
:mod:`~fogcompass.hw.emulator`
    :class:`Emulator`: a real-time IMU on a pseudo-terminal, driven by the noise
    model, with fault injection (:class:`FaultConfig`).
:mod:`~fogcompass.hw.source`
    The FogImu FMU's sources, one class per scheme behind one interface
    (:class:`Source`), selected by :func:`source_for_url` like pyserial's
    ``serial_for_url``: :class:`SimulatedSource` (``simulated``, the noise
    model), :class:`SerialSource` (``serial:``) and :class:`ReplaySource`
    (``replay:``); the ``source`` string grammar (:func:`parse_source`).

Errors
------
``HardwareError`` (base) > ``PortError`` (a port cannot be opened/read/written)
and ``RecordingError`` (a recording cannot be written/read).  A bad profile is
a :class:`ProfileError` (a ``ValueError``); a bad source string a ``ValueError``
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

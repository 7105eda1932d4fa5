"""Where a co-simulation is: the FMU call in progress, written to a small shared file the supervising process reads.

``fogcompass cosim`` runs the system's FMUs in a child process (:mod:`fogcompass.supervisor`): an FMU of an untrusted
system may crash the process it runs in (a segfault in ``fmi2Instantiate``) or hold it inside one long call.  The
child marks each FMU call here before making it -- the component, the call and the communication point -- so that
the parent can say which component died, or which step a Ctrl-C abandoned.  The mark is a fixed-size record in a
memory-mapped file: one slice assignment per call (a few hundred nanoseconds), nothing when no trace is set.

Layout (little-endian, :data:`SIZE` bytes): ``magic (8) | step index int64 | t float64 | component (64, NUL padded)
| call (32, NUL padded)``.
"""

from __future__ import annotations

import mmap
import os
import struct

__all__ = ["SIZE", "CallTrace", "read_trace", "create_trace"]

#: the first bytes of a trace file
MAGIC = b"FCTRACE1"
#: the size of the trace file [bytes]
SIZE = 128
_HEAD = struct.Struct("<8sqd")
_NAME = 64
_CALL = 32


def _field(text: str, size: int) -> bytes:
    raw = text.encode("utf-8", errors="replace")[:size]
    return raw + b"\0" * (size - len(raw))


def create_trace(path) -> None:
    """A fresh, empty trace file at ``path``."""
    with open(path, "wb") as fh:
        fh.write(_HEAD.pack(MAGIC, -1, float("nan")) + b"\0" * (SIZE - _HEAD.size))


class CallTrace:
    """The writer: :meth:`call` before each FMU call (``component`` an alias, ``call`` e.g. ``fmi2DoStep``)."""

    def __init__(self, path):
        self._fh = open(path, "r+b")  # noqa: SIM115 - kept open for the mapping's life
        self._mm = mmap.mmap(self._fh.fileno(), SIZE)
        self._names = {}

    def call(self, component: str, call: str, step: int = -1, t: float = float("nan")) -> None:
        key = (component, call)
        rec = self._names.get(key)
        if rec is None:
            rec = self._names[key] = _field(component, _NAME) + _field(call, _CALL)
        self._mm[_HEAD.size:_HEAD.size + _NAME + _CALL] = rec
        struct.pack_into("<qd", self._mm, 8, step, t)

    def close(self) -> None:
        try:
            self._mm.close()
        finally:
            self._fh.close()


def read_trace(path) -> dict | None:
    """``{"component", "call", "step", "t"}`` of the last mark, or None (no file, nothing marked, not a trace)."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(SIZE)
    except OSError:
        return None
    if len(raw) < SIZE:
        return None
    magic, step, t = _HEAD.unpack_from(raw)
    if magic != MAGIC:
        return None
    name = raw[_HEAD.size:_HEAD.size + _NAME].rstrip(b"\0").decode("utf-8", errors="replace")
    call = raw[_HEAD.size + _NAME:_HEAD.size + _NAME + _CALL].rstrip(b"\0").decode("utf-8", errors="replace")
    if not call:
        return None
    return {"component": name, "call": call, "step": int(step), "t": float(t)}


def trace_path_from_env(var: str) -> str | None:
    """The trace file named by environment variable ``var`` when it exists, else None."""
    path = os.environ.get(var)
    return path if path and os.path.isfile(path) else None

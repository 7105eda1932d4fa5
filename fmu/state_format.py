"""The serialised FMU state of the Python build: a versioned, length-checked binary format (no pickle).

``encode(tree)`` / ``decode(data)`` turn a tree of plain values -- None, bool, int (64-bit), float,
str, bytes, list, dict with str keys, and numpy arrays of float64, int64, uint64 or bool (at most
4 dimensions) -- into bytes and back.  Nothing in a blob names code: decoding creates only those
values, so a crafted or corrupted blob can at worst be refused, never run anything.

Layout (little-endian)::

    0   4  magic  b"FCPS"
    4   2  u16 format version (1)
    6   2  u16 flags (0)
    8   4  u32 body length B
    12  4  u32 CRC-32 of the body
    16  B  body: one value

    value := u8 tag, then
      0 None | 1 False | 2 True | 3 int: i64 | 4 float: f64
      5 str: u32 n, n bytes UTF-8 | 6 bytes: u32 n, n bytes
      7 list: u32 n, n values | 8 dict: u32 n, n x (u32 k, k bytes UTF-8 key, value)
      9 array: u8 dtype (0 f64, 1 i64, 2 bool, 3 u64), u8 ndim (0..4), ndim x u32 dims, the elements

Every length is checked against the bytes left before anything is allocated, the nesting depth is
at most 32 and the body must be consumed exactly; :class:`StateFormatError` names the first problem.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

__all__ = ["StateFormatError", "encode", "decode", "MAGIC", "VERSION"]

MAGIC = b"FCPS"
VERSION = 1
_HEAD = struct.Struct("<4sHHII")
_MAX_DEPTH = 32
_DTYPES = {0: np.dtype("<f8"), 1: np.dtype("<i8"), 2: np.dtype("bool"), 3: np.dtype("<u8")}
_CODES = {np.dtype("float64"): 0, np.dtype("int64"): 1, np.dtype("bool"): 2, np.dtype("uint64"): 3}


class StateFormatError(ValueError):
    """A state blob that is not one this format wrote (or is damaged); the message says what is wrong."""


def encode(tree) -> bytes:
    """The blob of ``tree`` (see the module docstring for the value types)."""
    out = bytearray()
    _put(out, tree, 0)
    body = bytes(out)
    return _HEAD.pack(MAGIC, VERSION, 0, len(body), zlib.crc32(body)) + body


def _put(out: bytearray, v, depth: int) -> None:
    if depth > _MAX_DEPTH:
        raise StateFormatError(f"state nests deeper than {_MAX_DEPTH} levels")
    if v is None:
        out.append(0)
    elif v is False or v is True or isinstance(v, np.bool_):
        out.append(2 if v else 1)
    elif isinstance(v, (int, np.integer)):
        if not -(1 << 63) <= int(v) < (1 << 63):
            raise StateFormatError(f"integer {v} does not fit 64 bits")
        out.append(3)
        out += struct.pack("<q", int(v))
    elif isinstance(v, (float, np.floating)):
        out.append(4)
        out += struct.pack("<d", float(v))
    elif isinstance(v, str):
        b = v.encode("utf-8")
        out.append(5)
        out += struct.pack("<I", len(b)) + b
    elif isinstance(v, (bytes, bytearray)):
        out.append(6)
        out += struct.pack("<I", len(v)) + bytes(v)
    elif isinstance(v, (list, tuple)):
        out.append(7)
        out += struct.pack("<I", len(v))
        for item in v:
            _put(out, item, depth + 1)
    elif isinstance(v, dict):
        out.append(8)
        out += struct.pack("<I", len(v))
        for k, item in v.items():
            if not isinstance(k, str):
                raise StateFormatError(f"dict key {k!r} is not a string")
            kb = k.encode("utf-8")
            out += struct.pack("<I", len(kb)) + kb
            _put(out, item, depth + 1)
    elif isinstance(v, np.ndarray):
        if v.dtype not in _CODES:
            raise StateFormatError(f"array dtype {v.dtype} is not float64, int64, uint64 or bool")
        if v.ndim > 4:
            raise StateFormatError(f"array has {v.ndim} dimensions, at most 4")
        out.append(9)
        out += struct.pack("<BB", _CODES[v.dtype], v.ndim)
        out += struct.pack(f"<{v.ndim}I", *v.shape)
        out += np.ascontiguousarray(v, dtype=_DTYPES[_CODES[v.dtype]]).tobytes()
    else:
        raise StateFormatError(f"a {type(v).__name__} cannot be part of an FMU state")


def decode(data) -> object:
    """The tree of a blob made by :func:`encode`; :class:`StateFormatError` for anything else."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise StateFormatError(f"state must be bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) < _HEAD.size:
        raise StateFormatError(f"state is {len(data)} bytes, shorter than its {_HEAD.size}-byte header")
    magic, version, flags, length, crc = _HEAD.unpack_from(data)
    if magic != MAGIC:
        raise StateFormatError(f"not a fogcompass FMU state (magic {magic!r}, expected {MAGIC!r})")
    if version != VERSION:
        raise StateFormatError(f"state format version {version}, this FMU reads version {VERSION}")
    if flags != 0:
        raise StateFormatError(f"state flags {flags:#x} are unknown")
    body = data[_HEAD.size:]
    if len(body) != length:
        raise StateFormatError(f"state body is {len(body)} bytes, its header says {length}")
    if zlib.crc32(body) != crc:
        raise StateFormatError("state checksum mismatch: the bytes were changed")
    value, pos = _get(body, 0, 0)
    if pos != len(body):
        raise StateFormatError(f"{len(body) - pos} bytes left over after the state")
    return value


def _need(body: bytes, pos: int, n: int, what: str) -> None:
    if n < 0 or pos + n > len(body):
        raise StateFormatError(f"{what} at byte {pos} needs {n} bytes, {len(body) - pos} are left")


def _u32(body, pos, what):
    _need(body, pos, 4, what)
    return struct.unpack_from("<I", body, pos)[0], pos + 4


def _text(body, pos, what):
    n, pos = _u32(body, pos, what)
    _need(body, pos, n, what)
    try:
        return body[pos:pos + n].decode("utf-8"), pos + n
    except UnicodeDecodeError:
        raise StateFormatError(f"{what} at byte {pos} is not UTF-8") from None


def _get(body: bytes, pos: int, depth: int):
    if depth > _MAX_DEPTH:
        raise StateFormatError(f"state nests deeper than {_MAX_DEPTH} levels")
    _need(body, pos, 1, "value tag")
    tag = body[pos]
    pos += 1
    if tag == 0:
        return None, pos
    if tag in (1, 2):
        return tag == 2, pos
    if tag == 3:
        _need(body, pos, 8, "integer")
        return struct.unpack_from("<q", body, pos)[0], pos + 8
    if tag == 4:
        _need(body, pos, 8, "float")
        return struct.unpack_from("<d", body, pos)[0], pos + 8
    if tag == 5:
        return _text(body, pos, "string")
    if tag == 6:
        n, pos = _u32(body, pos, "bytes")
        _need(body, pos, n, "bytes")
        return body[pos:pos + n], pos + n
    if tag == 7:
        n, pos = _u32(body, pos, "list")
        _need(body, pos, n, "list")  # every item takes at least one byte
        items = []
        for _ in range(n):
            item, pos = _get(body, pos, depth + 1)
            items.append(item)
        return items, pos
    if tag == 8:
        n, pos = _u32(body, pos, "dict")
        _need(body, pos, 5 * n, "dict")  # every entry takes at least five bytes
        out = {}
        for _ in range(n):
            key, pos = _text(body, pos, "dict key")
            if key in out:
                raise StateFormatError(f"dict key {key!r} appears twice")
            out[key], pos = _get(body, pos, depth + 1)
        return out, pos
    if tag == 9:
        _need(body, pos, 2, "array header")
        code, ndim = body[pos], body[pos + 1]
        pos += 2
        if code not in _DTYPES:
            raise StateFormatError(f"array dtype code {code} is unknown")
        if ndim > 4:
            raise StateFormatError(f"array has {ndim} dimensions, at most 4")
        _need(body, pos, 4 * ndim, "array shape")
        shape = struct.unpack_from(f"<{ndim}I", body, pos)
        pos += 4 * ndim
        dtype = _DTYPES[code]
        count = 1
        for d in shape:
            count *= d
        _need(body, pos, count * dtype.itemsize, "array data")
        raw = body[pos:pos + count * dtype.itemsize]
        if code == 2 and any(b > 1 for b in raw):
            raise StateFormatError("bool array holds bytes other than 0 and 1")
        arr = np.frombuffer(raw, dtype=dtype).copy().reshape(shape)
        return arr.astype(dtype.newbyteorder("="), copy=False), pos + count * dtype.itemsize
    raise StateFormatError(f"unknown value tag {tag} at byte {pos - 1}")

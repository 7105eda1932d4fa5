"""Frame codec: one frame of a frame profile to and from SI values (field packing, scaling, checksums).

:func:`encode_frame` builds a frame from SI values (for the emulator, the recordings of the
scenarios and the tests); :func:`compile_binary` and :class:`AsciiLineCodec` decode one frame
(a binary frame at a position in a buffer, or one text line) into a :class:`Frame`;
:func:`checksum`, :func:`stored_checksum` and :func:`verify_frame` compute and check the
checksum of one frame.  Finding the frames in a byte stream (sync, resync, buffering, the
counters) is :class:`fogcompass.hw.decoder.Decoder`, which calls this module.  The profile
schema, the unit table and the speed notes are in ``docs/frame-profiles.md``.

>>> from fogcompass.hw.codec import BITREV_TABLE, compile_binary, encode_frame
>>> from fogcompass.hw.profiles import load_profile
>>> profile = load_profile("kvh1750-a")
>>> raw = encode_frame(profile, gyro=(1e-5, 0.0, 0.0), accel=(0.0, 0.0, -9.80665), sequence=3)
>>> make, check, _ = compile_binary(profile)
>>> check(raw, raw.translate(BITREV_TABLE), 0), make(raw, 0).sequence
(True, 3)
"""

from __future__ import annotations

import binascii
import functools
import math
import struct
from collections.abc import Mapping
from typing import NamedTuple

from . import checksums as _ck
from .checksums import BITREV_TABLE
from .profiles import ByteOrder, ChecksumKind, ChecksumSpec, FieldType, FrameKind, FrameProfile

__all__ = [
    "BITREV_TABLE",
    "AsciiLineCodec",
    "Frame",
    "checksum",
    "compile_binary",
    "encode_frame",
    "stored_checksum",
    "verify_frame",
]

#: checksum kind -> the function of :mod:`fogcompass.hw.checksums` that computes it
_CHECKSUM_FUNC = {
    ChecksumKind.CRC32_MPEG2: _ck.crc32_mpeg2,
    ChecksumKind.SUM8: _ck.sum8,
    ChecksumKind.SUM16: _ck.sum16,
    ChecksumKind.CRC8: _ck.crc8,
}


class Frame(NamedTuple):
    """One decoded frame, in SI units.

    Attributes
    ----------
    gyro : tuple of 3 float
        x, y, z: rad/s if the profile's gyro meaning is ``rate``, rad (angle
        increment over one frame period) if ``delta_angle``.
    accel : tuple of 3 float
        x, y, z: m/s^2 for ``accel``, m/s (velocity increment) for ``delta_velocity``.
    gyro_is_delta : bool
        True if ``gyro`` holds delta angles.
    accel_is_delta : bool
        True if ``accel`` holds delta velocities.
    status : int or None
        Raw status word (``None`` if the profile has none).
    sequence : int or None
        Frame counter (``None`` if the profile has none).
    temperature : float or None
        [degC] (``None`` if the profile has no temperature field).
    fields : dict of str to float
        Every ``[[field]]`` of the profile by name, in SI (see
        :data:`fogcompass.hw.profiles.UNITS`).
    raw : bytes
        The frame as received (for ASCII: the line with its terminator).
    """

    gyro: tuple[float, float, float]
    accel: tuple[float, float, float]
    gyro_is_delta: bool
    accel_is_delta: bool
    status: int | None
    sequence: int | None
    temperature: float | None
    fields: dict
    raw: bytes


# --------------------------------------------------------------------------- checksums


def checksum(spec: ChecksumSpec, frame) -> int:
    """The checksum of ``frame`` (a whole frame, bytes-like) over ``[spec.start, spec.stop)`` with padding.

    0 for checksum kind ``none``.
    """
    if spec.kind is ChecksumKind.NONE:
        return 0
    data = bytes(frame[spec.start : spec.stop])
    pad = -len(data) % spec.pad_to
    return _CHECKSUM_FUNC[spec.kind](data + bytes(pad))


def stored_checksum(spec: ChecksumSpec, frame) -> int:
    """The checksum value stored in ``frame`` (0 for checksum kind ``none``)."""
    if spec.kind is ChecksumKind.NONE:
        return 0
    return int.from_bytes(bytes(frame[spec.offset : spec.offset + spec.size]), spec.byte_order.value)


def verify_frame(profile: FrameProfile, raw: bytes) -> bool:
    """True if ``raw`` is one complete binary frame of ``profile`` with a good header and checksum.

    Uses the straightforward checksum functions of :mod:`fogcompass.hw.checksums`
    (not the decoder's fast path), so tests can re-check emitted frames.
    """
    if profile.kind is not FrameKind.BINARY:
        raise ValueError(f"verify_frame: profile {profile.name!r} has kind = {profile.kind.value!r} (expected 'binary')")
    raw = bytes(raw)
    return len(raw) == profile.length and raw.startswith(profile.header) and profile.checksum.verify(raw)


# --------------------------------------------------------------------------- encoding

def _int_range(ftype: FieldType) -> tuple[int, int]:
    bits = ftype.bits
    return (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if ftype.signed else (0, 2**bits - 1)


def _put(buf: bytearray, offset: int, ftype: FieldType, order: ByteOrder, value, what: str) -> None:
    """Write ``value`` (already in raw units) at ``offset``."""
    if ftype.is_float:
        code = ("<" if order is ByteOrder.LITTLE else ">") + ("f" if ftype is FieldType.F32 else "d")
        try:
            struct.pack_into(code, buf, offset, value)
        except (OverflowError, struct.error) as exc:
            raise ValueError(f"encode_frame: {what} = {value!r} does not fit type {ftype.value} ({exc})") from None
        return
    if not math.isfinite(value):
        raise ValueError(f"encode_frame: {what} = {value!r} is not finite (expected a finite value for type {ftype.value})")
    raw = round(value)
    lo, hi = _int_range(ftype)
    if not lo <= raw <= hi:
        raise ValueError(f"encode_frame: {what} = {value!r} raw counts is outside the range of {ftype.value} [{lo}, {hi}]")
    buf[offset : offset + ftype.size] = raw.to_bytes(ftype.size, order.value, signed=ftype.signed)


def _triple(value, name: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in value)
    except TypeError:
        raise ValueError(f"encode_frame: {name} = {value!r} is not a sequence of 3 numbers (x, y, z)") from None
    if len(vals) != 3:
        raise ValueError(f"encode_frame: {name} has {len(vals)} values (expected 3: x, y, z)")
    return vals


def encode_frame(
    profile: FrameProfile,
    gyro,
    accel,
    sequence: int = 0,
    status: int | None = None,
    temperature: float = 0.0,
    *,
    fields: Mapping[str, float] | None = None,
) -> bytes:
    """Build one frame (bytes, or an ASCII line) from SI values: the decoder's inverse.

    Parameters
    ----------
    profile : FrameProfile
    gyro : sequence of 3 float
        x, y, z gyro output in SI: rad/s if the profile's gyro meaning is
        ``rate``, rad if ``delta_angle``.
    accel : sequence of 3 float
        x, y, z accelerometer output: m/s^2 (``accel``) or m/s (``delta_velocity``).
    sequence : int
        Frame counter; written modulo the profile's ``sequence.modulo``
        (ignored if the profile has no sequence).
    status : int, optional
        Raw status word; ``None`` writes the profile's ``status.default``
        (ignored if the profile has no status).
    temperature : float
        [degC], written to the temperature field if the profile has one.
    fields : mapping of str to float, optional
        SI values for other fields by name (e.g. the STIM300 ``latency`` in s);
        may also override the gyro/accel/temperature fields.  Unlisted
        fields are written as 0.

    Returns
    -------
    bytes
        The frame, ``profile.length`` bytes with the checksum filled in; for
        ASCII profiles one line ending in ``"\\n"``.

    Raises
    ------
    ValueError
        If a value does not fit its field (integer range after dividing by
        the field's SI factor and rounding to the nearest count, float32
        range), ``gyro``/``accel`` are not 3 values, ``status`` is out of
        range or ``fields`` names an unknown field.

    Notes
    -----
    Integer fields are quantised to ``round(value / si_factor)`` counts, so
    decoding returns the value to within half a count (``si_factor / 2``).
    """
    g = _triple(gyro, "gyro")
    a = _triple(accel, "accel")
    values = {f.name: 0.0 for f in profile.fields}
    for spec, v in zip(profile.gyro_fields, g):
        values[spec.name] = v
    for spec, v in zip(profile.accel_fields, a):
        values[spec.name] = v
    temp = profile.temperature_field
    if temp is not None:
        values[temp.name] = float(temperature)
    if fields:
        for key, v in fields.items():
            if key not in values:
                raise ValueError(f"encode_frame: fields[{key!r}] names no field of profile {profile.name!r} (expected one of {', '.join(values)})")
            values[key] = float(v)
    st = None
    if profile.status is not None:
        st = profile.status.default if status is None else status
        bits = profile.status.type.bits if profile.status.type is not None else 32
        if isinstance(st, bool) or not isinstance(st, int) or not 0 <= st < 2**bits:
            raise ValueError(f"encode_frame: status = {st!r} is not an integer in [0, {2**bits - 1}]")
    seq = None
    if profile.sequence is not None:
        if isinstance(sequence, bool) or not isinstance(sequence, int):
            raise ValueError(f"encode_frame: sequence = {sequence!r} is not an integer")
        seq = sequence % profile.sequence.modulo

    if profile.kind is FrameKind.ASCII:
        width = max(list(profile.columns.values()) + [s.column for s in (profile.status, profile.sequence) if s is not None]) + 1
        parts = [""] * width
        for f in profile.fields:
            v = values[f.name] / f.si_factor
            if not math.isfinite(v):
                raise ValueError(f"encode_frame: field {f.name!r} = {values[f.name]!r} is not finite")
            parts[f.column] = repr(v)
        if st is not None:
            parts[profile.status.column] = str(st)
        if seq is not None:
            parts[profile.sequence.column] = str(seq)
        return (profile.delimiter.join(parts) + "\n").encode("ascii")

    buf = bytearray(profile.length)
    buf[: len(profile.header)] = profile.header
    for f in profile.fields:
        v = values[f.name]
        raw = v if f.si_factor == 1.0 else v / f.si_factor
        _put(buf, f.offset, f.type, f.byte_order, raw, f"field {f.name!r} ({v!r} SI)")
    if st is not None:
        _put(buf, profile.status.offset, profile.status.type, profile.status.byte_order, st, "status")
    if seq is not None:
        _put(buf, profile.sequence.offset, profile.sequence.type, profile.sequence.byte_order, seq, "sequence")
    ck = profile.checksum
    if ck.kind is not ChecksumKind.NONE:
        buf[ck.offset : ck.offset + ck.size] = checksum(ck, buf).to_bytes(ck.size, ck.byte_order.value)
    return bytes(buf)


# --------------------------------------------------------------------------- decoding: binary


def _struct_items(ftype: FieldType, order: ByteOrder) -> tuple[str, str]:
    """Struct codes for one item and a Python expression template combining them ({0}, {1})."""
    if ftype is FieldType.I24:
        return ("bH", "({0} * 65536 + {1})") if order is ByteOrder.BIG else ("Hb", "({0} + {1} * 65536)")
    if ftype is FieldType.U24:
        return ("BH", "({0} * 65536 + {1})") if order is ByteOrder.BIG else ("HB", "({0} + {1} * 65536)")
    return ftype.struct_code, "{0}"


@functools.lru_cache(maxsize=64)
def compile_binary(profile: FrameProfile):
    """Generate the decoder of one binary frame: ``make(buf, p) -> Frame`` and ``check(buf, rbuf, p) -> bool``.

    ``make`` decodes the frame that starts at ``buf[p]``; ``check`` tells whether its
    checksum is good, given also ``rbuf = buf.translate(BITREV_TABLE)`` (used for
    CRC-32/MPEG-2 only; pass ``buf`` for the other kinds).  Generated once per profile
    with ``exec``, like :func:`collections.namedtuple`: all fields are unpacked with one
    precompiled :class:`struct.Struct` per byte order and scaled to SI.  Cached per
    profile (profiles are frozen and hashable), so building a decoder is cheap after the
    first one.

    Returns
    -------
    make, check : callable
    source : str
        The generated Python source.
    """
    # items: (key, offset, type, order)
    items = [(f"f:{f.name}", f.offset, f.type, f.byte_order) for f in profile.fields]
    if profile.status is not None:
        s = profile.status
        items.append(("status", s.offset, s.type, s.byte_order))
    if profile.sequence is not None:
        s = profile.sequence
        items.append(("sequence", s.offset, s.type, s.byte_order))
    ns: dict = {"_tnew": tuple.__new__, "_Frame": Frame}
    lines = ["def make(buf, p):"]
    exprs: dict[str, str] = {}
    counter = 0
    for group, order in enumerate((ByteOrder.BIG, ByteOrder.LITTLE)):
        members = sorted((it for it in items if it[3] is order), key=lambda it: it[1])
        if not members:
            continue
        fmt = ">" if order is ByteOrder.BIG else "<"
        pos = 0
        names = []
        for key, offset, ftype, _ in members:
            if offset > pos:
                fmt += f"{offset - pos}x"
            codes, combine = _struct_items(ftype, order)
            fmt += codes
            local = [f"v{counter + k}" for k in range(len(codes))]
            counter += len(codes)
            names.extend(local)
            exprs[key] = combine.format(*local)
            pos = offset + ftype.size
        ns[f"_S{group}"] = struct.Struct(fmt)
        lines.append(f"    {', '.join(names)}, = _S{group}.unpack_from(buf, p)")

    def si(spec):
        e = exprs[f"f:{spec.name}"]
        if spec.si_factor == 1.0:
            return e if spec.type.is_float else f"float({e})"
        return f"{e} * {spec.si_factor!r}"

    for i, spec in enumerate(profile.fields):
        lines.append(f"    x{i} = {si(spec)}")
    index = {spec.name: i for i, spec in enumerate(profile.fields)}
    gyro = ", ".join(f"x{index[s.name]}" for s in profile.gyro_fields)
    accel = ", ".join(f"x{index[s.name]}" for s in profile.accel_fields)
    status = exprs.get("status", "None")
    sequence = exprs.get("sequence", "None")
    temp = profile.temperature_field
    temperature = "None" if temp is None else f"x{index[temp.name]}"
    fields = ", ".join(f"{spec.name!r}: x{i}" for i, spec in enumerate(profile.fields))
    lines.append(
        f"    return _tnew(_Frame, (({gyro}), ({accel}), {profile.gyro_is_delta!r}, {profile.accel_is_delta!r}, "
        f"{status}, {sequence}, {temperature}, {{{fields}}}, buf[p:p + {profile.length}]))"
    )

    ck = profile.checksum
    if ck.kind is ChecksumKind.NONE:
        lines += ["def check(buf, rbuf, p):", "    return True"]
    elif ck.kind is ChecksumKind.CRC32_MPEG2:
        # binascii.crc32(bitrev_bytes(d)) == bitrev32(stored) ^ 0xFFFFFFFF; bitrev32 of the stored
        # value is the bit-reversed buffer read with the opposite byte order.
        ns["_crc"] = binascii.crc32
        ns["_R"] = struct.Struct("<I" if ck.byte_order is ByteOrder.BIG else ">I")
        pad = -(ck.stop - ck.start) % ck.pad_to
        ns["_PAD"] = bytes(pad)
        inner = f"_crc(rbuf[p + {ck.start}:p + {ck.stop}])"
        if pad:
            inner = f"_crc(_PAD, {inner})"
        lines += ["def check(buf, rbuf, p):", f"    return {inner} == (_R.unpack_from(rbuf, p + {ck.offset})[0] ^ 0xFFFFFFFF)"]
    else:
        ns["_func"] = _CHECKSUM_FUNC[ck.kind]
        pad = -(ck.stop - ck.start) % ck.pad_to
        ns["_PAD"] = bytes(pad)
        data = f"buf[p + {ck.start}:p + {ck.stop}]" + (" + _PAD" if pad else "")
        stored = f"int.from_bytes(buf[p + {ck.offset}:p + {ck.offset + ck.size}], {ck.byte_order.value!r})"
        lines += ["def check(buf, rbuf, p):", f"    return _func({data}) == {stored}"]
    source = "\n".join(lines) + "\n"
    exec(compile(source, f"<fogcompass.hw.codec profile {profile.name!r}>", "exec"), ns)
    return ns["make"], ns["check"], source


# --------------------------------------------------------------------------- decoding: ascii


class AsciiLineCodec:
    """Decoder of one text line of an ASCII frame profile.

    Parameters
    ----------
    profile : FrameProfile
        With ``kind = "ascii"``.

    Attributes
    ----------
    comment : bytes
        The comment-line prefix (``b""``: none).
    """

    def __init__(self, profile: FrameProfile):
        if profile.kind is not FrameKind.ASCII:
            raise ValueError(f"AsciiLineCodec: profile {profile.name!r} has kind = {profile.kind.value!r} (expected 'ascii')")
        p = profile
        self.profile = p
        self._delim = p.delimiter
        self._cols = tuple((spec.name, spec.column, spec.si_factor) for spec in p.fields)
        idx = {spec.name: i for i, spec in enumerate(p.fields)}
        self._gyro_idx = tuple(idx[s.name] for s in p.gyro_fields)
        self._accel_idx = tuple(idx[s.name] for s in p.accel_fields)
        temp = p.temperature_field
        self._temp_idx = None if temp is None else idx[temp.name]
        self._status_col = None if p.status is None else p.status.column
        self._seq_col = None if p.sequence is None else p.sequence.column
        self._seq_mod = None if p.sequence is None else p.sequence.modulo
        self._ncols = 1 + max([c for _, c, _ in self._cols] + [c for c in (self._status_col, self._seq_col) if c is not None])
        self.comment = p.comment.encode("ascii", "replace") if p.comment else b""

    def decode(self, line: bytes, raw: bytes) -> Frame | None:
        """The frame of one ``line`` (terminator removed; ``raw``: as received), or None if it does not parse.

        A line does not parse if it is not ASCII, has too few columns, a mapped column is
        not a finite decimal number, or the status is negative or the sequence outside
        ``[0, modulo)``.
        """
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            return None
        parts = text.split(self._delim)
        if len(parts) < self._ncols:
            return None
        try:
            values = []
            for _, col, factor in self._cols:
                v = float(parts[col])
                if not math.isfinite(v):
                    return None
                values.append(v * factor)
            status = None if self._status_col is None else int(parts[self._status_col])
            seq = None if self._seq_col is None else int(parts[self._seq_col])
        except ValueError:
            return None
        if status is not None and status < 0:
            return None
        if seq is not None and not 0 <= seq < self._seq_mod:
            return None
        gi, ai = self._gyro_idx, self._accel_idx
        return Frame(
            (values[gi[0]], values[gi[1]], values[gi[2]]),
            (values[ai[0]], values[ai[1]], values[ai[2]]),
            self.profile.gyro_is_delta,
            self.profile.accel_is_delta,
            status,
            seq,
            None if self._temp_idx is None else values[self._temp_idx],
            {name: values[i] for i, (name, _, _) in enumerate(self._cols)},
            raw,
        )

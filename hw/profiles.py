"""Declarative frame profiles: what an IMU's serial frame looks like, loaded from TOML.

A *frame profile* describes one frame format -- header bytes, fixed length, field list with
type, byte order, scale and unit, status and sequence bytes, checksum -- or, for text
streams, a delimited line with one value per column.  This module is its schema
(:class:`FrameProfile` and its specs), the TOML validation (:func:`parse_profile`) and the
loader (:func:`load_profile`, :func:`builtin_profiles`: ``kvh1750-a``, ``stim300-93``,
``ascii-csv`` and the ``imu500`` template, which loading refuses).  Encoding and decoding a
frame is :mod:`fogcompass.hw.codec`; finding frames in a byte stream is
:class:`fogcompass.hw.decoder.Decoder`.

The schema reference (every key, the validation rules, the units, an example and the error
messages) is ``docs/frame-profiles.md``.  Every problem raises :class:`ProfileError` (a
:class:`ValueError`) whose message names the file, the key and what was expected, e.g.
``"kvh.toml: missing key 'header'"``; ``err.key`` holds the key path.

A frame profile is not a noise profile (:mod:`fogcompass.model.noise`).
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field as dc_field
from enum import Enum
from importlib import resources
from pathlib import Path

from fogcompass.model.units import UNITS as _MODEL_UNITS

__all__ = [
    "Axis",
    "ByteOrder",
    "ChecksumKind",
    "ChecksumSpec",
    "FieldSpec",
    "FieldType",
    "FrameKind",
    "FrameProfile",
    "Meaning",
    "PLACEHOLDER",
    "ProfileError",
    "SequenceSpec",
    "StatusSpec",
    "UNITS",
    "builtin_profiles",
    "encode_frame",
    "load_profile",
    "parse_profile",
]

#: the value a template writes where the unit's ICD has to be consulted
PLACEHOLDER = "?"


class ProfileError(ValueError):
    """A frame profile is missing a key, has a bad value or an inconsistent layout.

    Attributes
    ----------
    source : str
        The file name (or the ``source`` given to :func:`parse_profile`).
    key : str or None
        The offending key path, e.g. ``"field[2].type"``, ``"checksum.stop"``.
    path : str or None
        The full path of the file, when loaded from one.
    """

    def __init__(self, message: str, *, source: str = "<profile>", key: str | None = None, path: str | None = None):
        super().__init__(message)
        self.source = source
        self.key = key
        self.path = path


class FrameKind(str, Enum):
    """Binary fixed-length frames or delimited text lines."""

    BINARY = "binary"
    ASCII = "ascii"


class ByteOrder(str, Enum):
    """Byte order of a multi-byte item."""

    BIG = "big"
    LITTLE = "little"


class Meaning(str, Enum):
    """What a field measures (decides the SI unit it is converted to)."""

    RATE = "rate"
    DELTA_ANGLE = "delta_angle"
    ACCEL = "accel"
    DELTA_VELOCITY = "delta_velocity"
    TEMPERATURE = "temperature"
    OTHER = "other"


class Axis(str, Enum):
    """Body axis of a gyro or accelerometer field."""

    X = "x"
    Y = "y"
    Z = "z"


class ChecksumKind(str, Enum):
    """Checksum algorithms (see :mod:`fogcompass.hw.checksums`)."""

    CRC32_MPEG2 = "crc32-mpeg2"
    SUM8 = "sum8"
    SUM16 = "sum16"
    CRC8 = "crc8"
    NONE = "none"


class FieldType(str, Enum):
    """Binary field types: ``u``/``i`` = unsigned/two's-complement integer, ``f`` = IEEE float."""

    U8 = "u8"
    I8 = "i8"
    U16 = "u16"
    I16 = "i16"
    U24 = "u24"
    I24 = "i24"
    U32 = "u32"
    I32 = "i32"
    F32 = "f32"
    F64 = "f64"

    @property
    def size(self) -> int:
        """Size in bytes."""
        return _TYPE_INFO[self][0]

    @property
    def signed(self) -> bool:
        """True for two's-complement integers and floats."""
        return _TYPE_INFO[self][1]

    @property
    def is_float(self) -> bool:
        """True for f32 and f64."""
        return self in (FieldType.F32, FieldType.F64)

    @property
    def bits(self) -> int:
        """Size in bits."""
        return 8 * self.size

    @property
    def struct_code(self) -> str | None:
        """The :mod:`struct` format code of one item (None for the 24-bit types, read as two items)."""
        return _TYPE_INFO[self][2]


# size, signed, struct code (None for 24-bit: read as two items, see fogcompass.hw.codec)
_TYPE_INFO = {
    FieldType.U8: (1, False, "B"),
    FieldType.I8: (1, True, "b"),
    FieldType.U16: (2, False, "H"),
    FieldType.I16: (2, True, "h"),
    FieldType.U24: (3, False, None),
    FieldType.I24: (3, True, None),
    FieldType.U32: (4, False, "I"),
    FieldType.I32: (4, True, "i"),
    FieldType.F32: (4, True, "f"),
    FieldType.F64: (8, True, "d"),
}


class _Dim(str, Enum):
    ANGLE = "angle"
    RATE = "angular rate"
    ACCEL = "acceleration"
    VELOCITY = "velocity"
    TEMPERATURE = "temperature"
    TIME = "time"
    NONE = "dimensionless"


#: the quantity of a unit of :data:`fogcompass.model.units.UNITS` -> its dimension in a frame profile
#: (units of other quantities, e.g. Length or Frequency, are not frame-field units)
_QUANTITY_DIM = {
    "Angle": _Dim.ANGLE,
    "AngularVelocity": _Dim.RATE,
    "Acceleration": _Dim.ACCEL,
    "Velocity": _Dim.VELOCITY,
    "Temperature": _Dim.TEMPERATURE,
    "Time": _Dim.TIME,
    "Dimensionless": _Dim.NONE,
}

#: unit name -> (dimension, factor to SI); SI value = raw * scale * factor.  Derived from
#: :data:`fogcompass.model.units.UNITS`, grouped by dimension (in ``_Dim`` order)
UNITS: Mapping[str, tuple[_Dim, float]] = {
    name: (_QUANTITY_DIM[unit.quantity], unit.factor)
    for dim in _Dim
    for name, unit in _MODEL_UNITS.items()
    if _QUANTITY_DIM.get(unit.quantity) is dim
}

_MEANING_DIM = {
    Meaning.RATE: _Dim.RATE,
    Meaning.DELTA_ANGLE: _Dim.ANGLE,
    Meaning.ACCEL: _Dim.ACCEL,
    Meaning.DELTA_VELOCITY: _Dim.VELOCITY,
    Meaning.TEMPERATURE: _Dim.TEMPERATURE,
}
_GYRO_MEANINGS = (Meaning.RATE, Meaning.DELTA_ANGLE)
_ACCEL_MEANINGS = (Meaning.ACCEL, Meaning.DELTA_VELOCITY)

_CHECKSUM_SIZE = {ChecksumKind.CRC32_MPEG2: 4, ChecksumKind.SUM8: 1, ChecksumKind.SUM16: 2, ChecksumKind.CRC8: 1, ChecksumKind.NONE: 0}

# --------------------------------------------------------------------------- specs


@dataclass(frozen=True)
class FieldSpec:
    """One field of a frame.

    Attributes
    ----------
    name : str
    meaning : Meaning
    unit : str
        Unit of ``raw * scale`` (a key of :data:`UNITS`).
    scale : float
        Multiplier from the raw value to ``unit``.
    si_factor : float
        ``scale * UNITS[unit] factor``: SI value = raw * si_factor.
    axis : Axis or None
        For gyro and accelerometer fields.
    offset, type, byte_order : int, FieldType, ByteOrder or None
        Binary frames only.
    column : int or None
        ASCII frames only.
    description : str
    """

    name: str
    meaning: Meaning
    unit: str
    scale: float
    si_factor: float
    axis: Axis | None = None
    offset: int | None = None
    type: FieldType | None = None
    byte_order: ByteOrder | None = None
    column: int | None = None
    description: str = ""


@dataclass(frozen=True)
class StatusSpec:
    """The status word: where it is and its named bits.

    Attributes
    ----------
    bits : tuple of (str, int)
        Named bit numbers, bit 0 = least significant.
    default : int
        The status :func:`fogcompass.hw.codec.encode_frame` writes when given ``status=None``.
    """

    offset: int | None = None
    type: FieldType | None = None
    byte_order: ByteOrder | None = None
    column: int | None = None
    bits: tuple[tuple[str, int], ...] = ()
    default: int = 0

    def flags(self, status: int) -> dict[str, bool]:
        """The named bits of ``status`` as ``{name: bool}``."""
        return {name: bool((status >> bit) & 1) for name, bit in self.bits}


@dataclass(frozen=True)
class SequenceSpec:
    """The frame counter: where it is and where it wraps (``modulo``)."""

    offset: int | None = None
    type: FieldType | None = None
    byte_order: ByteOrder | None = None
    column: int | None = None
    modulo: int = 256


@dataclass(frozen=True)
class ChecksumSpec:
    """The checksum: algorithm, where it is stored and which bytes it covers.

    Attributes
    ----------
    kind : ChecksumKind
    offset : int or None
        Offset of the stored value (None for ``none``).
    start, stop : int
        Covered bytes ``frame[start:stop]``.
    byte_order : ByteOrder
        Byte order of the stored value.
    pad_to : int
        The covered bytes are padded with 0x00 to a multiple of ``pad_to``.
    """

    kind: ChecksumKind = ChecksumKind.NONE
    offset: int | None = None
    start: int = 0
    stop: int = 0
    byte_order: ByteOrder = ByteOrder.BIG
    pad_to: int = 1

    @property
    def size(self) -> int:
        """Size of the stored checksum value in bytes (0 for ``none``)."""
        return _CHECKSUM_SIZE[self.kind]

    def compute(self, frame) -> int:
        """The checksum of ``frame`` (a whole frame, bytes-like): :func:`fogcompass.hw.codec.checksum`."""
        from .codec import checksum

        return checksum(self, frame)

    def stored(self, frame) -> int:
        """The checksum value stored in ``frame``: :func:`fogcompass.hw.codec.stored_checksum`."""
        from .codec import stored_checksum

        return stored_checksum(self, frame)

    def verify(self, frame) -> bool:
        """True if the stored checksum of ``frame`` matches (always True for ``none``)."""
        return self.kind is ChecksumKind.NONE or self.compute(frame) == self.stored(frame)


@dataclass(frozen=True)
class FrameProfile:
    """A parsed, validated frame profile (the schema: ``docs/frame-profiles.md``).

    Attributes
    ----------
    name, description : str
    kind : FrameKind
    baud : int
        Serial line rate [bit/s].
    data_rate_hz : float
        Nominal frame rate [Hz].
    timeout_s : float
        Reader timeout [s] without a good frame.
    header : bytes
        Frame start bytes at offset 0 (binary; ``b""`` for ASCII).
    length : int or None
        Fixed frame length in bytes (binary).
    byte_order : ByteOrder
        Default byte order.
    fields : tuple of FieldSpec
        In file order.
    status : StatusSpec or None
    sequence : SequenceSpec or None
    checksum : ChecksumSpec
    delimiter : str
        ASCII column separator.
    comment : str
        ASCII comment-line prefix (``""``: none).
    max_line_bytes : int
        ASCII longest accepted line.
    source : str
        File name it was loaded from (or the ``source`` given to :func:`parse_profile`).
    path : str or None
        Full path of the file.
    """

    name: str
    description: str
    kind: FrameKind
    baud: int
    data_rate_hz: float
    timeout_s: float
    header: bytes
    length: int | None
    byte_order: ByteOrder
    fields: tuple[FieldSpec, ...]
    status: StatusSpec | None
    sequence: SequenceSpec | None
    checksum: ChecksumSpec
    delimiter: str = ","
    comment: str = "#"
    max_line_bytes: int = 1024
    source: str = "<profile>"
    path: str | None = dc_field(default=None, compare=False)

    def field(self, name: str) -> FieldSpec:
        """The field called ``name``."""
        for spec in self.fields:
            if spec.name == name:
                return spec
        raise KeyError(f"profile {self.name!r} has no field {name!r} (fields: {', '.join(f.name for f in self.fields)})")

    def _by_axis(self, meanings) -> tuple[FieldSpec, FieldSpec, FieldSpec]:
        found = {f.axis: f for f in self.fields if f.meaning in meanings}
        return (found[Axis.X], found[Axis.Y], found[Axis.Z])

    @property
    def gyro_fields(self) -> tuple[FieldSpec, FieldSpec, FieldSpec]:
        """The gyro fields in axis order x, y, z."""
        return self._by_axis(_GYRO_MEANINGS)

    @property
    def accel_fields(self) -> tuple[FieldSpec, FieldSpec, FieldSpec]:
        """The accelerometer fields in axis order x, y, z."""
        return self._by_axis(_ACCEL_MEANINGS)

    @property
    def gyro_is_delta(self) -> bool:
        """True if the gyro outputs delta angles [rad] rather than rates [rad/s]."""
        return self.gyro_fields[0].meaning is Meaning.DELTA_ANGLE

    @property
    def accel_is_delta(self) -> bool:
        """True if the accelerometer outputs delta velocities [m/s] rather than accelerations [m/s^2]."""
        return self.accel_fields[0].meaning is Meaning.DELTA_VELOCITY

    @property
    def temperature_field(self) -> FieldSpec | None:
        """The temperature field, if any."""
        for f in self.fields:
            if f.meaning is Meaning.TEMPERATURE:
                return f
        return None

    @property
    def columns(self) -> dict[str, int]:
        """ASCII: field name -> column index (empty for binary profiles)."""
        return {f.name: f.column for f in self.fields if f.column is not None}

    @property
    def max_frames_per_s(self) -> float | None:
        """Binary: the most frames per second the line carries (8N1: 10 bits a byte)."""
        if self.length is None:
            return None
        return self.baud / (10.0 * self.length)


# --------------------------------------------------------------------------- parsing

#: the nominal frame rates a profile (and --rate) may give [Hz]
FRAME_RATE_RANGE_HZ = (1e-3, 1e6)
#: the largest frame (binary length, checksum padding, ASCII line) a profile may describe [bytes]: the decoder holds
#: at most one frame, so this bounds its memory and work
MAX_FRAME_BYTES = 65536
#: the highest baud rate a profile (and --baud) may give
MAX_BAUD = 100_000_000

_TOP_COMMON = ("name", "description", "kind", "baud", "data_rate_hz", "timeout_s", "template", "field", "status", "sequence", "checksum")
_TOP_BINARY = ("header", "length", "byte_order")
_TOP_ASCII = ("delimiter", "columns", "comment", "max_line_bytes")
_FIELD_BINARY = ("name", "offset", "type", "byte_order", "scale", "unit", "meaning", "axis", "description")
_FIELD_ASCII = ("name", "scale", "unit", "meaning", "axis", "description")
_MISSING = object()


class _Checker:
    """Typed access to a TOML table with error messages naming source and key."""

    def __init__(self, source: str, path: str | None):
        self.source = source
        self.path = path

    def error(self, key: str | None, message: str) -> ProfileError:
        return ProfileError(f"{self.source}: {message}", source=self.source, key=key, path=self.path)

    def table(self, value, key: str) -> Mapping:
        if not isinstance(value, Mapping):
            raise self.error(key, f"{key} = {value!r} is not a table (expected [{key}] with keys)")
        return value

    def unknown(self, table: Mapping, allowed: Sequence[str], prefix: str, extra_hint: Mapping[str, str] | None = None):
        for key in table:
            if key not in allowed:
                full = f"{prefix}{key}"
                hint = (extra_hint or {}).get(key)
                if hint:
                    raise self.error(full, f"key '{full}' {hint}")
                raise self.error(full, f"unknown key '{full}' (expected one of {', '.join(allowed)})")

    def get(self, table: Mapping, key: str, prefix: str, default=_MISSING, hint: str = ""):
        full = f"{prefix}{key}"
        if key not in table:
            if default is _MISSING:
                raise self.error(full, f"missing key '{full}'{hint}")
            return default
        value = table[key]
        if isinstance(value, str) and value.strip() == PLACEHOLDER:
            raise self.error(
                full,
                f"{full} = {value!r} is a placeholder: fill it in from the unit's interface control document",
            )
        return value

    def string(self, table, key, prefix, default=_MISSING, nonempty=True, hint: str = "") -> str:
        value = self.get(table, key, prefix, default, hint=hint)
        full = f"{prefix}{key}"
        if not isinstance(value, str):
            raise self.error(full, f"{full} = {value!r} is not a string")
        if nonempty and not value:
            raise self.error(full, f"{full} = '' is empty (expected a non-empty string)")
        return value

    def integer(self, table, key, prefix, default=_MISSING, minimum: int | None = None, maximum: int | None = None) -> int:
        value = self.get(table, key, prefix, default)
        full = f"{prefix}{key}"
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(full, f"{full} = {value!r} is not an integer")
        if minimum is not None and value < minimum:
            raise self.error(full, f"{full} = {value!r} is below {minimum} (expected an integer >= {minimum})")
        if maximum is not None and value > maximum:
            raise self.error(full, f"{full} = {value!r} is above {maximum} (expected an integer <= {maximum})")
        return value

    def number(self, table, key, prefix, default=_MISSING, positive=False, nonzero=False) -> float:
        value = self.get(table, key, prefix, default)
        full = f"{prefix}{key}"
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.error(full, f"{full} = {value!r} is not a finite number")
        if positive and value <= 0:
            raise self.error(full, f"{full} = {value!r} is not > 0 (expected a positive number)")
        if nonzero and value == 0:
            raise self.error(full, f"{full} = {value!r} is zero (expected a non-zero number)")
        return float(value)

    def choice(self, table, key, prefix, enum, default=_MISSING, allowed=None):
        value = self.get(table, key, prefix, default)
        if isinstance(value, enum):
            return value
        full = f"{prefix}{key}"
        options = allowed if allowed is not None else tuple(enum)
        names = ", ".join(o.value for o in options)
        try:
            member = enum(value)
        except ValueError:
            raise self.error(full, f"{full} = {value!r} is not one of {names}") from None
        if member not in options:
            raise self.error(full, f"{full} = {value!r} is not one of {names}")
        return member


def _hex_header(chk: _Checker, data: Mapping) -> bytes:
    text = chk.string(data, "header", "", hint=" (expected a hex string of the frame start bytes, e.g. 'FE81FF55')")
    try:
        header = bytes.fromhex(text)
    except ValueError:
        raise chk.error("header", f"header = {text!r} is not a hex string (expected pairs of hex digits, e.g. 'FE81FF55')") from None
    if not header:
        raise chk.error("header", "header = '' is empty (expected at least one byte)")
    return header


def _parse_field(chk: _Checker, raw, index: int, kind: FrameKind, default_order: ByteOrder) -> FieldSpec:
    prefix = f"field[{index}]."
    table = chk.table(raw, f"field[{index}]")
    if kind is FrameKind.BINARY:
        chk.unknown(table, _FIELD_BINARY, prefix)
    else:
        chk.unknown(
            table,
            _FIELD_ASCII,
            prefix,
            {k: "is only used with kind = 'binary' (ASCII fields take their column from [columns])" for k in ("offset", "type", "byte_order")},
        )
    name = chk.string(table, "name", prefix)
    meaning = chk.choice(table, "meaning", prefix, Meaning, default=Meaning.OTHER.value)
    unit = chk.get(table, "unit", prefix, default="1")
    if unit not in UNITS:
        raise chk.error(f"{prefix}unit", f"{prefix}unit = {unit!r} is not one of {', '.join(UNITS)}")
    dim, factor = UNITS[unit]
    need = _MEANING_DIM.get(meaning)
    if need is not None and dim is not need:
        fits = ", ".join(u for u, (d, _) in UNITS.items() if d is need)
        raise chk.error(
            f"{prefix}unit",
            f"{prefix}unit = {unit!r} is not a unit of {need.value} for meaning = {meaning.value!r} (expected one of {fits})",
        )
    scale = chk.number(table, "scale", prefix, default=1.0, nonzero=True)
    if meaning in _GYRO_MEANINGS or meaning in _ACCEL_MEANINGS:
        axis = chk.choice(table, "axis", prefix, Axis)
    else:
        if "axis" in table:
            raise chk.error(
                f"{prefix}axis",
                f"{prefix}axis = {table['axis']!r} is only allowed with meaning rate, delta_angle, accel or delta_velocity "
                f"(this field has meaning = {meaning.value!r})",
            )
        axis = None
    description = chk.string(table, "description", prefix, default="", nonempty=False)
    spec = dict(name=name, meaning=meaning, unit=unit, scale=scale, si_factor=scale * factor, axis=axis, description=description)
    if kind is FrameKind.BINARY:
        spec["offset"] = chk.integer(table, "offset", prefix, minimum=0)
        spec["type"] = chk.choice(table, "type", prefix, FieldType)
        spec["byte_order"] = chk.choice(table, "byte_order", prefix, ByteOrder, default=default_order.value)
    return FieldSpec(**spec)


def _parse_counter(chk: _Checker, data: Mapping, key: str, kind: FrameKind, default_order: ByteOrder):
    """Common part of [status] and [sequence]: location and type."""
    prefix = f"{key}."
    table = chk.table(data[key], key)
    out = {}
    unsigned = (FieldType.U8, FieldType.U16, FieldType.U24, FieldType.U32)
    if kind is FrameKind.BINARY:
        if "column" in table:
            raise chk.error(f"{prefix}column", f"key '{prefix}column' is only used with kind = 'ascii' (binary frames use offset and type)")
        out["offset"] = chk.integer(table, "offset", prefix, minimum=0)
        out["type"] = chk.choice(table, "type", prefix, FieldType, allowed=unsigned)
        out["byte_order"] = chk.choice(table, "byte_order", prefix, ByteOrder, default=default_order.value)
        bits = out["type"].bits
    else:
        for k in ("offset", "type", "byte_order"):
            if k in table:
                raise chk.error(f"{prefix}{k}", f"key '{prefix}{k}' is only used with kind = 'binary' (ASCII uses column)")
        out["column"] = chk.integer(table, "column", prefix, minimum=0)
        bits = 32
    return table, out, bits


def _parse_status(chk, data, kind, default_order) -> StatusSpec | None:
    if "status" not in data:
        return None
    table, out, bits = _parse_counter(chk, data, "status", kind, default_order)
    allowed = ("offset", "type", "byte_order", "default", "bits") if kind is FrameKind.BINARY else ("column", "default", "bits")
    chk.unknown(table, allowed, "status.")
    out["default"] = chk.integer(table, "default", "status.", default=0, minimum=0, maximum=2**bits - 1)
    named = []
    if "bits" in table:
        bit_table = chk.table(table["bits"], "status.bits")
        for name, bit in bit_table.items():
            value = chk.integer(bit_table, name, "status.bits.", minimum=0, maximum=bits - 1)
            named.append((name, value))
    out["bits"] = tuple(named)
    return StatusSpec(**out)


def _parse_sequence(chk, data, kind, default_order) -> SequenceSpec | None:
    if "sequence" not in data:
        return None
    table, out, bits = _parse_counter(chk, data, "sequence", kind, default_order)
    allowed = ("offset", "type", "byte_order", "modulo") if kind is FrameKind.BINARY else ("column", "modulo")
    chk.unknown(table, allowed, "sequence.")
    if kind is FrameKind.BINARY:
        out["modulo"] = chk.integer(table, "modulo", "sequence.", default=2**bits, minimum=2, maximum=2**bits)
    else:
        out["modulo"] = chk.integer(table, "modulo", "sequence.", minimum=2)
    return SequenceSpec(**out)


def _parse_checksum(chk: _Checker, data: Mapping, kind: FrameKind, default_order: ByteOrder) -> ChecksumSpec:
    if kind is FrameKind.ASCII:
        if "checksum" not in data:
            return ChecksumSpec()
        table = chk.table(data["checksum"], "checksum")
        chk.unknown(table, ("kind",), "checksum.")
        chk.choice(table, "kind", "checksum.", ChecksumKind, allowed=(ChecksumKind.NONE,))
        return ChecksumSpec()
    if "checksum" not in data:
        raise chk.error("checksum", "missing key 'checksum' (expected a [checksum] table; kind = 'none' if the frame has none)")
    table = chk.table(data["checksum"], "checksum")
    chk.unknown(table, ("kind", "offset", "start", "stop", "byte_order", "pad_to"), "checksum.")
    ck_kind = chk.choice(table, "kind", "checksum.", ChecksumKind)
    if ck_kind is ChecksumKind.NONE:
        for k in ("offset", "start", "stop", "pad_to"):
            if k in table:
                raise chk.error(f"checksum.{k}", f"key 'checksum.{k}' is given but checksum.kind = 'none'")
        return ChecksumSpec()
    offset = chk.integer(table, "offset", "checksum.", minimum=0)
    start = chk.integer(table, "start", "checksum.", default=0, minimum=0)
    stop = chk.integer(table, "stop", "checksum.", default=offset, minimum=0)
    order = chk.choice(table, "byte_order", "checksum.", ByteOrder, default=default_order.value)
    pad_to = chk.integer(table, "pad_to", "checksum.", default=1, minimum=1, maximum=MAX_FRAME_BYTES)
    return ChecksumSpec(kind=ck_kind, offset=offset, start=start, stop=stop, byte_order=order, pad_to=pad_to)


def _check_gyro_accel(chk: _Checker, fields: tuple[FieldSpec, ...]) -> None:
    names: dict[str, int] = {}
    for i, f in enumerate(fields):
        if f.name in names:
            raise chk.error(f"field[{i}].name", f"field[{i}].name = {f.name!r} repeats field[{names[f.name]}].name (expected unique names)")
        names[f.name] = i
    for label, meanings in (("gyro", _GYRO_MEANINGS), ("accelerometer", _ACCEL_MEANINGS)):
        seen: dict[Axis, int] = {}
        first_meaning = None
        for i, f in enumerate(fields):
            if f.meaning not in meanings:
                continue
            if first_meaning is None:
                first_meaning = (i, f.meaning)
            elif f.meaning is not first_meaning[1]:
                raise chk.error(
                    f"field[{i}].meaning",
                    f"field[{i}].meaning = {f.meaning.value!r} differs from field[{first_meaning[0]}].meaning = "
                    f"{first_meaning[1].value!r} (expected the same meaning on all three {label} axes)",
                )
            if f.axis in seen:
                raise chk.error(
                    f"field[{i}].axis",
                    f"field[{i}].axis = {f.axis.value!r} repeats field[{seen[f.axis]}].axis (expected one {label} field per axis)",
                )
            seen[f.axis] = i
        for axis in Axis:
            if axis not in seen:
                options = " or ".join(repr(m.value) for m in meanings)
                raise chk.error(
                    "field",
                    f"no {label} field for axis {axis.value!r} (expected one [[field]] with meaning {options} "
                    f"and axis = {axis.value!r} for each of x, y, z)",
                )
    temps = [i for i, f in enumerate(fields) if f.meaning is Meaning.TEMPERATURE]
    if len(temps) > 1:
        raise chk.error(f"field[{temps[1]}].meaning", f"field[{temps[1]}].meaning = 'temperature' repeats field[{temps[0]}] (expected at most one)")


def _check_layout(chk: _Checker, length: int, header: bytes, fields, status, sequence, checksum: ChecksumSpec) -> None:
    items = [("header", "header", 0, len(header))]
    for i, f in enumerate(fields):
        items.append((f"field[{i}] {f.name!r}", f"field[{i}].offset", f.offset, f.offset + f.type.size))
    if status is not None:
        items.append(("status", "status.offset", status.offset, status.offset + status.type.size))
    if sequence is not None:
        items.append(("sequence", "sequence.offset", sequence.offset, sequence.offset + sequence.type.size))
    if checksum.kind is not ChecksumKind.NONE:
        items.append(("checksum", "checksum.offset", checksum.offset, checksum.offset + checksum.size))
    for label, key, start, stop in items:
        if stop > length:
            if key == "header":
                raise chk.error("header", f"header = {header.hex().upper()!r} ({len(header)} bytes) is longer than length = {length}")
            raise chk.error(
                key,
                f"{key} = {start} ({label}, {stop - start} bytes, bytes {start}..{stop - 1}) ends beyond length = {length} "
                f"(expected offset + size <= length)",
            )
    ordered = sorted(items, key=lambda it: (it[2], it[3]))
    for (la, ka, sa, ea), (lb, kb, sb, eb) in zip(ordered, ordered[1:]):
        if sb < ea:
            # name the later item in file order as the offender
            first, second = ((la, ka, sa, ea), (lb, kb, sb, eb)) if items.index((la, ka, sa, ea)) < items.index((lb, kb, sb, eb)) else ((lb, kb, sb, eb), (la, ka, sa, ea))
            raise chk.error(
                second[1],
                f"{second[1]} = {second[2]}: {second[0]} (bytes {second[2]}..{second[3] - 1}) overlaps {first[0]} "
                f"(bytes {first[2]}..{first[3] - 1}) (expected non-overlapping items)",
            )
    if checksum.kind is not ChecksumKind.NONE:
        if not checksum.start < checksum.stop:
            raise chk.error(
                "checksum.stop",
                f"checksum.stop = {checksum.stop} is not above checksum.start = {checksum.start} (expected start < stop <= length)",
            )
        if checksum.stop > length:
            raise chk.error(
                "checksum.stop", f"checksum.stop = {checksum.stop} is beyond length = {length} (expected start < stop <= length)"
            )
        if checksum.offset < checksum.stop and checksum.offset + checksum.size > checksum.start:
            raise chk.error(
                "checksum.offset",
                f"checksum.offset = {checksum.offset} lies inside the covered range {checksum.start}..{checksum.stop - 1} "
                f"(expected the stored checksum outside [start, stop))",
            )


def _check_columns(chk: _Checker, data: Mapping, fields: list, status, sequence) -> tuple[FieldSpec, ...]:
    if "columns" not in data:
        raise chk.error("columns", "missing key 'columns' (expected a [columns] table: field name -> 0-based column index)")
    table = chk.table(data["columns"], "columns")
    names = [f.name for f in fields]
    used: dict[int, str] = {}
    if status is not None:
        used[status.column] = "status.column"
    if sequence is not None:
        if sequence.column in used:
            raise chk.error("sequence.column", f"sequence.column = {sequence.column} repeats {used[sequence.column]}")
        used[sequence.column] = "sequence.column"
    for key in table:
        if key not in names:
            raise chk.error(f"columns.{key}", f"columns.{key} names no [[field]] (expected one of {', '.join(names)})")
    out = []
    for i, f in enumerate(fields):
        if f.name not in table:
            raise chk.error(f"columns.{f.name}", f"missing key 'columns.{f.name}' (expected a column index for field[{i}] {f.name!r})")
        col = chk.integer(table, f.name, "columns.", minimum=0)
        if col in used:
            raise chk.error(f"columns.{f.name}", f"columns.{f.name} = {col} repeats {used[col]} (expected distinct columns)")
        used[col] = f"columns.{f.name}"
        out.append(FieldSpec(**{**f.__dict__, "column": col}))
    return tuple(out)


def parse_profile(data: Mapping, source: str = "<profile>", path: str | os.PathLike | None = None) -> FrameProfile:
    """Validate a profile given as a mapping (the parsed TOML) and build a :class:`FrameProfile`.

    Parameters
    ----------
    data : mapping
        The TOML document as parsed by :func:`tomllib.loads`.
    source : str
        Name used in error messages (the file name).
    path : str or path-like, optional
        Full path, kept on the profile and on errors.

    Returns
    -------
    FrameProfile

    Raises
    ------
    ProfileError
        On any missing key, bad value, unknown key or inconsistent layout.
    """
    path_s = None if path is None else str(path)
    chk = _Checker(source, path_s)
    data = chk.table(data, "<document>")
    if data.get("template") is True:
        where = path_s or source
        raise chk.error(
            "template",
            "is a template to complete, not a usable profile (template = true). Copy "
            f"{where} to a file of your own, fill in every '{PLACEHOLDER}' value (header, length, baud, data_rate_hz, "
            "the fields' offset/type/scale/unit/meaning, status, sequence and checksum) from the unit's interface "
            "control document, delete the line 'template = true' and load the copy with load_profile(path)",
        )
    if "template" in data and data["template"] is not False:
        raise chk.error("template", f"template = {data['template']!r} is not a boolean (expected true or false)")
    kind = chk.choice(data, "kind", "", FrameKind)
    if kind is FrameKind.BINARY:
        chk.unknown(data, _TOP_COMMON + _TOP_BINARY, "", {k: "is only used with kind = 'ascii'" for k in _TOP_ASCII})
    else:
        chk.unknown(data, _TOP_COMMON + _TOP_ASCII, "", {k: "is only used with kind = 'binary'" for k in _TOP_BINARY})
    name = chk.string(data, "name", "")
    description = chk.string(data, "description", "", default="", nonempty=False)
    baud = chk.integer(data, "baud", "", minimum=1, maximum=MAX_BAUD)
    data_rate_hz = chk.number(data, "data_rate_hz", "", positive=True)
    if not FRAME_RATE_RANGE_HZ[0] <= data_rate_hz <= FRAME_RATE_RANGE_HZ[1]:
        raise chk.error("data_rate_hz", f"data_rate_hz = {data_rate_hz!r} is outside {FRAME_RATE_RANGE_HZ[0]:g} .. "
                        f"{FRAME_RATE_RANGE_HZ[1]:g} Hz (a nominal frame rate)")
    timeout_s = chk.number(data, "timeout_s", "", default=1.0, positive=True)

    if kind is FrameKind.BINARY:
        header = _hex_header(chk, data)
        length = chk.integer(data, "length", "", minimum=1, maximum=MAX_FRAME_BYTES)
        byte_order = chk.choice(data, "byte_order", "", ByteOrder, default=ByteOrder.BIG.value)
    else:
        header, length, byte_order = b"", None, ByteOrder.BIG

    raw_fields = chk.get(data, "field", "", hint=" (expected [[field]] tables)")
    if not isinstance(raw_fields, list) or not raw_fields:
        raise chk.error("field", f"field = {raw_fields!r} is not a non-empty array of tables (expected [[field]] entries)")
    fields = [_parse_field(chk, raw, i, kind, byte_order) for i, raw in enumerate(raw_fields)]
    status = _parse_status(chk, data, kind, byte_order)
    sequence = _parse_sequence(chk, data, kind, byte_order)
    checksum = _parse_checksum(chk, data, kind, byte_order)

    extra = {}
    if kind is FrameKind.ASCII:
        delimiter = chk.string(data, "delimiter", "", default=",")
        if "\n" in delimiter or "\r" in delimiter:
            raise chk.error("delimiter", f"delimiter = {delimiter!r} contains a line terminator (expected e.g. ',' or ';')")
        comment = chk.string(data, "comment", "", default="#", nonempty=False)
        max_line = chk.integer(data, "max_line_bytes", "", default=1024, minimum=8, maximum=MAX_FRAME_BYTES)
        fields_t = _check_columns(chk, data, fields, status, sequence)
        extra = dict(delimiter=delimiter, comment=comment, max_line_bytes=max_line)
    else:
        fields_t = tuple(fields)
    _check_gyro_accel(chk, fields_t)
    if kind is FrameKind.BINARY:
        _check_layout(chk, length, header, fields_t, status, sequence, checksum)

    return FrameProfile(
        name=name,
        description=description,
        kind=kind,
        baud=baud,
        data_rate_hz=data_rate_hz,
        timeout_s=timeout_s,
        header=header,
        length=length,
        byte_order=byte_order,
        fields=fields_t,
        status=status,
        sequence=sequence,
        checksum=checksum,
        source=source,
        path=path_s,
        **extra,
    )


# --------------------------------------------------------------------------- loading


def _builtin_dir():
    return resources.files("fogcompass.hw").joinpath("profiles")


def _builtin_files() -> dict[str, object]:
    out = {}
    for entry in _builtin_dir().iterdir():
        if entry.name.endswith(".toml"):
            out[entry.name[: -len(".toml")]] = entry
    return dict(sorted(out.items()))


def builtin_profiles(include_templates: bool = False) -> list[str]:
    """Names of the built-in profiles, sorted.

    Parameters
    ----------
    include_templates : bool
        Also list templates (``imu500``), which :func:`load_profile` refuses.
    """
    names = []
    for name, entry in _builtin_files().items():
        is_template = tomllib.loads(entry.read_text(encoding="utf-8")).get("template") is True
        if include_templates or not is_template:
            names.append(name)
    return names


def load_profile(name_or_path: str | os.PathLike) -> FrameProfile:
    """Load a built-in profile by name or a profile file by path.

    Parameters
    ----------
    name_or_path : str or path-like
        A built-in name (``"kvh1750-a"``, see :func:`builtin_profiles`) or the
        path of a ``.toml`` file.

    Returns
    -------
    FrameProfile

    Raises
    ------
    ProfileError
        If the name is neither built in nor an existing file, the file is not
        valid TOML, or the profile is invalid (the message names the file and key).
    """
    builtins = _builtin_files()
    if isinstance(name_or_path, str) and name_or_path in builtins:
        entry = builtins[name_or_path]
        text = entry.read_text(encoding="utf-8")
        source = entry.name
        full = str(entry)
    else:
        p = Path(name_or_path)
        source = p.name
        full = str(p)
        if not p.is_file():
            raise ProfileError(
                f"{source}: profile {str(name_or_path)!r} is neither a built-in profile ({', '.join(builtin_profiles())}) "
                "nor an existing .toml file",
                source=source,
                key=None,
                path=full,
            )
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ProfileError(f"{source}: cannot read the profile file: {exc}", source=source, path=full) from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{source}: not valid TOML: {exc}", source=source, path=full) from exc
    except RecursionError:
        raise ProfileError(f"{source}: nested too deeply to be a frame profile (a damaged or crafted file)",
                           source=source, path=full) from None
    return parse_profile(data, source=source, path=full)


# --------------------------------------------------------------------------- re-export


def __getattr__(name):
    # encode_frame moved to fogcompass.hw.codec (which imports this module); the old import path
    # ``from fogcompass.hw.profiles import encode_frame`` keeps working
    if name == "encode_frame":
        from .codec import encode_frame

        return encode_frame
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

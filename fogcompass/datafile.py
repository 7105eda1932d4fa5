"""CSV data files of the command line: writing IMU records, reading any time-stamped CSV.

A data file is a comma-separated file with one header row of column names and
one row per sample.  It must contain ``time_s`` (seconds, strictly increasing);
every other column is numeric and names its unit in its suffix
(``gyro_x_deg_h``, ``accel_z_m_s2``, ...).  Lines starting with ``#`` are
comments.  A JSON sidecar ``FILE.json`` next to ``FILE.csv`` carries the
metadata of a simulated record (profile, seed, true attitude).
"""

from __future__ import annotations

import collections
import contextlib
import csv
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fogcompass.model import signals, units

__all__ = [
    "DataFileError",
    "CSV_MEMORY_BUDGET_BYTES",
    "CsvData",
    "IMU_COLUMNS",
    "read_csv",
    "write_columns_csv",
    "write_imu_csv",
    "write_imu_csv_chunks",
    "CsvWriter",
    "check_sidecar",
    "read_sidecar",
    "sidecar_path",
    "column_scale_to_si",
    "MAX_CELL_MAGNITUDE",
    "PHYSICAL_LIMITS",
]

#: Column names of an IMU record, in file order (the signal contract's :data:`fogcompass.model.signals.IMU_COLUMNS`).
IMU_COLUMNS = signals.IMU_COLUMNS

#: the units a rate column may be in
_RATE_UNITS = ("deg/h", "deg/s", "rad/s")
#: Unit suffixes a rate column may carry, with the factor to rad/s.
_RATE_SUFFIXES = {signals.UNIT_SUFFIX[u]: units.UNITS[u].factor for u in _RATE_UNITS}


#: largest magnitude of any cell :func:`read_csv` accepts: the squares of 1e8 such values still add up to a finite
#: float64, so no statistic of a file overflows (1e300 is a corrupted cell, not a reading)
MAX_CELL_MAGNITUDE = 1e100
#: largest magnitude of a reading by the unit suffix of its column, above any IMU's range: 1e7 deg/h is 2778 deg/s
#: (fibre-optic gyros measure up to ~1000 deg/s), 1e4 m/s^2 is ~1000 g
PHYSICAL_LIMITS = {"_deg_h": 1e7, "_deg_s": 1e7 / 3600.0, "_rad_s": math.radians(1e7 / 3600.0), "_m_s2": 1e4}

#: memory :func:`read_csv` may use for the cells of one file [bytes], checked while reading
CSV_MEMORY_BUDGET_BYTES = 2 * 1024**3
#: peak bytes per cell: the flat float64 buffer, the array it is viewed as and the column copies
_CSV_BYTES_PER_CELL = 24


class DataFileError(ValueError):
    """A data file that cannot be used; the message names the file, row and column."""


@dataclass(frozen=True)
class CsvData:
    """Columns of a data file.

    Attributes
    ----------
    path : pathlib.Path
    columns : dict of str -> numpy.ndarray, shape (n,)
        Every column, in file order.
    sample_rate_hz : float
        From the median interval of ``time_s``.
    """

    path: Path
    columns: dict
    sample_rate_hz: float

    @property
    def time_s(self) -> np.ndarray:
        return self.columns["time_s"]

    def column(self, name: str) -> np.ndarray:
        """One column by name; a clear error lists the available ones."""
        try:
            return self.columns[name]
        except KeyError:
            raise DataFileError(
                f"{self.path}: no column {name!r}; columns are {', '.join(self.columns)}"
            ) from None

    def __len__(self) -> int:
        return len(self.time_s)


def _check_magnitudes(path, columns: dict, line_numbers) -> None:
    """Refuse the first cell beyond :data:`MAX_CELL_MAGNITUDE`, or beyond its column's :data:`PHYSICAL_LIMITS`."""
    for name, col in columns.items():
        if not col.size:
            continue
        limit, why = MAX_CELL_MAGNITUDE, f"beyond {MAX_CELL_MAGNITUDE:g}: no reading is that large (a damaged cell?)"
        for suffix, lim in PHYSICAL_LIMITS.items():
            if name.endswith(suffix):
                limit, why = lim, f"beyond any IMU's range ({lim:g} {suffix[1:].replace('_', '/', 1)})"
                break
        big = np.abs(col) > limit
        if big.any():
            k = int(np.argmax(big))
            raise DataFileError(f"{path}: row {line_numbers[k]}, column {name!r}: value {float(col[k]):g} is {why}")


def sidecar_path(csv_path) -> Path:
    """``FILE.json`` beside ``FILE.csv``."""
    return Path(csv_path).with_suffix(".json")


def column_scale_to_si(name: str) -> float:
    """Factor turning a rate column into rad/s, from its unit suffix.

    Raises
    ------
    DataFileError
        If the name carries none of ``_deg_h``, ``_deg_s``, ``_rad_s``.
    """
    for suffix, factor in _RATE_SUFFIXES.items():
        if name.endswith(suffix):
            return factor
    raise DataFileError(
        f"column {name!r} does not name a rate unit; expected a suffix of {', '.join(_RATE_SUFFIXES)}"
    )


def quote_names(names, limit: int = 12, width: int = 40) -> str:
    """``a, b, c`` for a message: at most ``limit`` names of at most ``width`` characters each, then
    ``... (N more)`` -- a message never quotes a whole 10-million-column header."""
    names = list(names)
    shown = [n if len(n) <= width else n[:width - 3] + "..." for n in names[:limit]]
    more = len(names) - len(shown)
    return ", ".join(shown) + (f", ... ({more} more)" if more > 0 else "")


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        if fh.tell() == 0:
            return True
        fh.seek(-1, os.SEEK_END)
        return fh.read(1) in (b"\n", b"\r")


def read_csv(path, required=("time_s",), min_rows: int = 2) -> CsvData:
    """Read and check a data file.

    Parameters
    ----------
    path : str or Path
        CSV file with a header row.
    required : sequence of str
        Columns that must be present (``time_s`` always is).
    min_rows : int
        Fewest data rows accepted.

    Returns
    -------
    CsvData

    Raises
    ------
    DataFileError
        Missing file or column, a directory, non-numeric or non-finite cell (row and column
        named; rows count from 1 at the first line of the file), ragged row, a last row without a
        line end (a cut file), non-increasing time, too few rows, or more cells than
        :data:`CSV_MEMORY_BUDGET_BYTES` holds.

    Notes
    -----
    Cells are parsed as the file is read, into flat float64 storage (about 24 bytes per cell at the
    peak, whatever the text), so the memory is bounded by the budget before it is used.
    """
    from array import array

    path = Path(path)
    if path.is_dir():
        raise DataFileError(f"{path}: is a directory, expected a CSV data file")
    if not path.is_file():
        raise DataFileError(f"{path}: no such file")
    try:
        fh = path.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise DataFileError(f"{path}: cannot open ({exc.strerror})") from None
    max_cells = CSV_MEMORY_BUDGET_BYTES // _CSV_BYTES_PER_CELL
    with fh:
        reader = csv.reader(fh)
        header = None
        ncol = 0
        values = array("d")
        line_numbers = array("q")
        cell_error = None  # the first bad cell or ragged row, reported after the file-level checks
        try:
            for row in reader:
                if not row or (len(row) == 1 and not row[0].strip()) or row[0].lstrip().startswith("#"):
                    continue
                if header is None:
                    header = [c.strip() for c in row]
                    if header and header[0].startswith("\ufeff"):  # a UTF-8 byte-order mark (Excel's CSV export)
                        header[0] = header[0][1:].strip()
                    ncol = len(header)
                    continue
                line = reader.line_num
                line_numbers.append(line)
                if cell_error is not None:
                    continue
                if len(row) != ncol:
                    cell_error = f"{path}: row {line} has {len(row)} cells, header has {ncol}"
                    continue
                if len(values) + ncol > max_cells:
                    raise DataFileError(
                        f"{path}: more than {len(line_numbers) - 1} rows of {ncol} columns would need more than the "
                        f"{CSV_MEMORY_BUDGET_BYTES / 2**30:g} GiB budget for data files; split the file")
                for j, cell in enumerate(row):
                    try:
                        value = float(cell)
                    except ValueError:
                        cell_error = f"{path}: row {line}, column {header[j]!r}: {cell.strip()!r} is not a number"
                        break
                    if not math.isfinite(value):
                        cell_error = f"{path}: row {line}, column {header[j]!r}: value {cell.strip()!r} is not finite"
                        break
                    values.append(value)
        except (csv.Error, UnicodeDecodeError) as exc:
            raise DataFileError(f"{path}: not a readable CSV file ({exc})") from None
    if header is None:
        raise DataFileError(f"{path}: empty file, expected a header row with time_s")
    if line_numbers and not _ends_with_newline(path):
        raise DataFileError(f"{path}: row {line_numbers[-1]} has no line end, so the file may be cut short (an "
                            f"interrupted copy or write); if it is complete, end it with a newline")
    if len(set(header)) != len(header):
        counts = collections.Counter(header)
        dup = sorted(c for c, k in counts.items() if k > 1)
        raise DataFileError(f"{path}: duplicate column name(s) {quote_names(dup)}")
    present = set(header)
    for name in ("time_s", *required):
        if name not in present:
            raise DataFileError(f"{path}: missing column {name!r}; columns are {quote_names(header)}")
    if cell_error is not None:
        raise DataFileError(cell_error)
    data = np.frombuffer(values, dtype=np.float64).reshape(len(line_numbers), ncol) if len(values) else \
        np.empty((len(line_numbers), ncol))
    columns = {name: data[:, j].copy() for j, name in enumerate(header)}
    del data, values
    _check_magnitudes(path, columns, line_numbers)
    t = columns["time_s"]
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise DataFileError(
            f"{path}: time_s must increase strictly; row {line_numbers[k]} has {float(t[k])!r} after {float(t[k - 1])!r}"
        )
    if len(line_numbers) < min_rows:
        raise DataFileError(f"{path}: {len(line_numbers)} data row(s), need at least {min_rows}")
    fs = 1.0 / float(np.median(dt))
    return CsvData(path, columns, fs)


def write_columns_csv(path, columns: dict, fmt: str = "%.17g") -> Path:
    """Write named equal-length columns as CSV (header + rows), atomically (:mod:`fogcompass.atomic`).

    Parameters
    ----------
    path : str or Path
    columns : dict of str -> array_like, shape (n,)
        In file order; ``time_s`` should come first.
    fmt : str
        printf format for every cell (default: round-trip exact).
    """
    names = list(columns)
    arrays = [np.asarray(columns[c], dtype=float) for c in names]
    n = len(arrays[0])
    for name, arr in zip(names, arrays):
        if arr.shape != (n,):
            raise ValueError(f"column {name!r} has shape {arr.shape}, expected ({n},)")
    with CsvWriter(path, names, fmt=fmt) as w:
        w.write(np.column_stack(arrays) if n else np.empty((0, len(names))))
    return Path(path)


class CsvWriter:
    """A data file written in chunks of rows, appearing whole (renamed into place) when closed without error.

    >>> with CsvWriter("out.csv", ["time_s", "x"]) as w:   # doctest: +SKIP
    ...     w.write(block)                                  # (n, 2) array, as many times as needed
    """

    def __init__(self, path, names, fmt: str = "%.17g"):
        from fogcompass.atomic import atomic_output

        self.path = Path(path)
        self.names = list(names)
        self.fmt = fmt
        self.rows = 0
        self._ctx = atomic_output(self.path, "w", newline="\n")
        self._fh = self._ctx.__enter__()
        self._fh.write(",".join(self.names) + "\n")

    def write(self, block) -> None:
        """Append rows: an array of shape (n, number of columns)."""
        block = np.asarray(block, dtype=float)
        if block.ndim != 2 or block.shape[1] != len(self.names):
            raise ValueError(f"{self.path}: a block of shape {block.shape}, expected (n, {len(self.names)})")
        if block.shape[0]:
            np.savetxt(self._fh, block, delimiter=",", fmt=self.fmt)
            self.rows += block.shape[0]

    def close(self, exc=None) -> None:
        """Publish the file (or, with ``exc``, discard it)."""
        if self._ctx is None:
            return
        ctx, self._ctx = self._ctx, None
        if exc is None:
            ctx.__exit__(None, None, None)
        else:
            ctx.__exit__(type(exc), exc, exc.__traceback__)

    def __enter__(self):
        return self

    def __exit__(self, typ, exc, tb):
        if exc is None:
            self.close()
        else:
            self.close(exc)
        return False


def _imu_block(time_s, gyro, accel, *extra) -> np.ndarray:
    return np.column_stack([np.asarray(time_s, dtype=float), np.asarray(gyro) / units.DEG_PER_H,
                            np.asarray(accel, dtype=float), *(np.asarray(c, dtype=float) for c in extra)])


def check_sidecar(csv_path) -> Path | None:
    """The sidecar of ``csv_path``; an error if it would be the CSV itself (``-o x.json``); None when ``csv_path`` is
    a character device or a FIFO (``/dev/null``, ``/dev/stdout``, a pipe): no sidecar is written beside one."""
    from fogcompass.atomic import is_stream

    if is_stream(csv_path):
        return None
    side = sidecar_path(csv_path)
    if Path(csv_path).resolve() == side.resolve():
        raise DataFileError(f"{csv_path}: the output would be overwritten by its own JSON sidecar; name the data "
                            f"file *.csv")
    return side


#: largest sidecar file read [bytes] (a sidecar is a few kB of metadata)
SIDECAR_MAX_BYTES = 16 * 1024**2
#: keys of ``true_attitude_deg`` in a sidecar
_ATTITUDE_KEYS = ("heading", "pitch", "roll")


def read_sidecar(csv_path) -> dict:
    """The JSON sidecar ``FILE.json`` of ``FILE.csv``, checked; ``{}`` if there is none.

    Checked (the keys ``fogcompass align`` uses): a JSON object; ``profile`` (if present) a string;
    ``true_attitude_deg`` (if present) an object with a ``heading`` and, if present, ``pitch`` and
    ``roll``, each a finite number of degrees in [-360, 360].  Other keys are kept as they are.

    Raises
    ------
    DataFileError
        Naming the sidecar file and the key (an unreadable file, not JSON, a wrong type, a missing,
        NaN or infinite value).
    """
    side = sidecar_path(csv_path)
    if not side.exists():
        return {}
    if not side.is_file():
        raise DataFileError(f"{side}: the sidecar of {csv_path} is not a regular file")
    try:
        size = side.stat().st_size
        if size > SIDECAR_MAX_BYTES:
            raise DataFileError(f"{side}: sidecar of {size} bytes, more than {SIDECAR_MAX_BYTES} (it holds a few kB "
                                f"of metadata)")
        text = side.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataFileError(f"{side}: unreadable sidecar ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{side}: unreadable sidecar, not UTF-8 text ({exc})") from None
    try:
        meta = json.loads(text)
    except ValueError as exc:
        raise DataFileError(f"{side}: unreadable sidecar, not JSON ({exc})") from None
    except RecursionError:
        raise DataFileError(f"{side}: unreadable sidecar, nested too deeply") from None
    if not isinstance(meta, dict):
        raise DataFileError(f"{side}: the sidecar must be a JSON object, got a JSON {_json_type(meta)}")

    if "profile" in meta and not isinstance(meta["profile"], str):
        raise DataFileError(f"{side}: key 'profile' must be a profile name (a string), got {_json_repr(meta['profile'])}")
    if "true_attitude_deg" in meta:
        att = meta["true_attitude_deg"]
        if not isinstance(att, dict):
            raise DataFileError(f"{side}: key 'true_attitude_deg' must be an object with heading, pitch and roll "
                                f"[deg], got {_json_repr(att)}")
        if "heading" not in att:
            raise DataFileError(f"{side}: key 'true_attitude_deg.heading' is missing (the true heading [deg])")
        for key in _ATTITUDE_KEYS:
            value = att.get(key, 0.0)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                    and abs(value) <= 360.0):
                raise DataFileError(f"{side}: key 'true_attitude_deg.{key}' must be a finite number of degrees in "
                                    f"[-360, 360], got {_json_repr(value)}")
    return meta


def _json_type(value) -> str:
    return {dict: "object", list: "array", str: "string", bool: "boolean", type(None): "null"}.get(
        type(value), "number")


def _json_repr(value) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    text = json.dumps(value)
    text = text[:60] + ("..." if len(text) > 60 else "")
    return f"{_json_type(value)} {text}" if isinstance(value, (dict, list, str)) else text


def write_imu_csv(path, record, metadata: dict | None = None) -> Path:
    """Write an IMU record (rad/s, m/s^2 inside) as a data file in edge units (atomically, with its sidecar).

    Parameters
    ----------
    path : str or Path
        Output CSV path.
    record : fogcompass.model.noise.ImuRecord
        ``time_s`` (n,), ``gyro`` (n, 3) [rad/s], ``accel`` (n, 3) [m/s^2].
    metadata : dict, optional
        Written to the JSON sidecar ``FILE.json``.
    """
    return write_imu_csv_chunks(path, [(record.time_s, record.gyro, record.accel)], metadata)


def write_imu_csv_chunks(path, chunks, metadata: dict | None = None, extra_columns=()) -> Path:
    """Write an IMU record given as an iterable of ``(time_s, gyro [rad/s], accel)`` chunks, in bounded memory.

    The CSV and its JSON sidecar (if ``metadata``) are renamed into place together once every chunk is written;
    on an error or Ctrl-C neither an existing CSV nor its sidecar is touched.  ``metadata`` may be a callable
    of the number of rows written (for counts known only at the end).  ``extra_columns`` names columns written
    after the IMU's (``table_angle_deg``, say); each chunk then carries one (n,) array per extra column after
    ``accel``, already in the column's unit.
    """
    from fogcompass.atomic import atomic_path

    path = Path(path)
    side = check_sidecar(path) if metadata is not None else None
    with contextlib.ExitStack() as stack:
        side_tmp = stack.enter_context(atomic_path(side)) if side is not None else None
        w = stack.enter_context(CsvWriter(path, (*IMU_COLUMNS, *extra_columns)))
        for chunk in chunks:
            w.write(_imu_block(*chunk))
        if side_tmp is not None:
            meta = metadata(w.rows) if callable(metadata) else metadata
            side_tmp.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return path

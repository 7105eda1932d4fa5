"""``fogcompass filter``: the gyro columns of a data file through the OKF or the SWAKF (paper eqs. 4-8)."""

from __future__ import annotations

from typing import NamedTuple

from fogcompass.cli import CliError, positive_float, positive_int, refuse_overwriting_input
from fogcompass.datafile import read_csv
from fogcompass.model import estimators, site, units

#: the Sage window N_window of the paper's setup [samples]
DEFAULT_WINDOW = int(round(site.SWAKF_WINDOW_S * site.SAMPLE_RATE_HZ))


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("filter", help="filter gyro columns with the OKF or SWAKF (paper eqs. 4-8)",
                              description="Filter every gyro_* column (or --column) of a data file with the OKF or "
                                          "the SWAKF. The AR(5) model (eq. 2) and the filter noise levels are "
                                          "identified from the first --start seconds of each column; output keeps "
                                          "every column, filtered ones replaced, in the same units.")
    p.add_argument("file", metavar="FILE.csv", help="data file with time_s and gyro columns")
    p.add_argument("--method", required=True, choices=estimators.names(filtered=True), help="filter")
    p.add_argument("--window", type=positive_int, default=DEFAULT_WINDOW, metavar="N",
                   help=f"Sage window N_window [samples] (default {DEFAULT_WINDOW})")
    p.add_argument("--start", type=positive_float, default=site.SETTLING_S, metavar="S",
                   help=f"settling time N_start [s] after which the SWAKF adapts (default {site.SETTLING_S:g})")
    p.add_argument("--column", action="append", metavar="COL", help="column to filter (repeatable; default all gyro_*)")
    p.add_argument("--q-scaling", default="allan_1s", choices=["allan_1s", "per_sample"],
                   help="reading of the paper's Q (default allan_1s; see fogcompass.model.kalman)")
    p.add_argument("--diagnostics", action="store_true", help="also write COL_r_hat and COL_R_hat columns")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="output CSV file")
    p.set_defaults(func=run)


class FilteredColumns(NamedTuple):
    """Outcome of :func:`filter_columns`.

    columns : every column of the file, the filtered ones replaced (and the diagnostics added), in their units
    identified_s : the length of the start of each column the filter parameters were identified from [s]
    report : one line per filtered column: its ARW, theta and final gain
    """

    columns: dict
    identified_s: float
    report: list


def filter_columns(data, names, method: str, start_s: float, window: int, q_scaling: str,
                   diagnostics: bool) -> FilteredColumns:
    """Filter the columns ``names`` of ``data`` (a :class:`~fogcompass.datafile.CsvData`) with ``method``.

    The white-noise level and MA(1) theta of each column are identified from its first ``start_s`` seconds
    (at least 10 samples; :func:`fogcompass.model.identify.identify_white`), the filter set up from them
    (:meth:`fogcompass.model.kalman.FilterConfig.from_noise`, Sage window ``window`` samples) and run over
    the whole column in SI units; the result is converted back to the column's unit.
    """
    from fogcompass.datafile import column_scale_to_si
    from fogcompass.model.identify import identify_white
    from fogcompass.model.kalman import FilterConfig, kalman_filter

    fs = data.sample_rate_hz
    out = dict(data.columns)
    ident_n = max(10, min(len(data), int(round(start_s * fs))))
    report = []
    for col in names:
        scale = column_scale_to_si(col)
        x = data.column(col) * scale
        white = identify_white(x[:ident_n], fs)
        try:
            cfg = FilterConfig.from_noise(max(white.arw, 1e-30), fs, white.ma1_theta, method, start_s=start_s,
                                          window_s=window / fs, q_scaling=q_scaling)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        res = kalman_filter(x, cfg)
        out[col] = res.filtered / scale
        if diagnostics:
            out[f"{col}_r_hat"] = res.r_hat / scale
            out[f"{col}_R_hat"] = res.R_hat / scale**2
        report.append(f"{col}: ARW {white.arw / units.DEG_PER_SQRT_H:.5g} deg/sqrt(h), theta {white.ma1_theta:.4f}, "
                      f"K0 at end {res.gain[-1]:.4g}")
    return FilteredColumns(out, ident_n / fs, report)


def run(args) -> int:
    from fogcompass.datafile import sidecar_path, write_columns_csv

    refuse_overwriting_input(args.output, "-o", ("input file", args.file),
                             ("sidecar of the input", sidecar_path(args.file)))
    data = read_csv(args.file, min_rows=10)
    fs = data.sample_rate_hz
    columns = args.column or [c for c in data.columns if c.startswith("gyro_")]
    if not columns:
        raise CliError(f"{args.file}: no gyro_* column to filter; name one with --column")
    for col in columns:
        data.column(col)  # a clear error for a column that is not there, before any work
    record_s = len(data) / fs
    if args.window < 2:
        raise CliError(f"--window {args.window}: the Sage window needs at least 2 samples")
    if args.method == "swakf":  # it adapts from sample max(N_start, N_window) on: that sample must be in the record
        if args.start * fs >= len(data) - 0.5:
            raise CliError(f"--start {args.start:g} s is not shorter than the record ({record_s:g} s): the SWAKF would "
                           "never adapt; give a shorter --start or use --method okf")
        if args.window >= len(data):
            raise CliError(f"--window {args.window} samples is not shorter than the record ({len(data)} samples): the "
                           "Sage window would never fill")
    start_s = args.start if args.method == "swakf" else min(args.start, record_s)  # the OKF uses it to identify only
    window = args.window if args.method == "swakf" else min(args.window, max(2, len(data)))
    res = filter_columns(data, columns, args.method, start_s, window, args.q_scaling, args.diagnostics)
    write_columns_csv(args.output, res.columns)
    print(f"wrote {args.output}: {args.method.upper()} over {len(data)} samples at {fs:g} Hz "
          f"(N_start = {args.start:g} s, N_window = {args.window} samples; parameters identified from the first "
          f"{res.identified_s:g} s)")
    for line in res.report:
        print("  " + line)
    return 0

"""``fogcompass identify``: ACF/PACF, MA(1) theta and the truncated AR model of one column."""

from __future__ import annotations

from pathlib import Path

from fogcompass.cli import CliError, positive_int, print_json, read_column, refuse_overwriting_input


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("identify", help="ACF/PACF, MA(1) theta and AR(order) model of one column",
                              description="Identify the noise model of one column: ACF and PACF with their "
                                          "±1.96/sqrt(N) bands, the Table 1 model suggestion, MA(1) theta from "
                                          "ACF(1) (eq. 3) and the truncated AR coefficients and constant (eq. 2).")
    p.add_argument("file", metavar="FILE.csv", help="data file with time_s and the column")
    p.add_argument("--column", required=True, metavar="COL", help="column to analyse, e.g. gyro_x_deg_h")
    p.add_argument("--order", type=positive_int, default=5, help="AR truncation order (default 5)")
    p.add_argument("--nlags", type=positive_int, default=40, help="lags of ACF/PACF (default 40)")
    p.add_argument("--json", action="store_true", help="write one JSON object to stdout")
    p.add_argument("--plot", metavar="PNG", help="write the ACF/PACF figure")
    p.set_defaults(func=run)


def run(args) -> int:
    from fogcompass.model.identify import identify_series

    if args.plot:
        refuse_overwriting_input(args.plot, "--plot", ("input file", args.file))
    data, x = read_column(args.file, args.column)
    try:
        result = identify_series(x, nlags=args.nlags, order=args.order)
    except ValueError as exc:
        raise CliError(f"{args.file}, column {args.column!r}: {exc}") from None
    out = result.to_dict()
    out.update({"file": str(args.file), "column": args.column, "sample_rate_hz": data.sample_rate_hz})
    if args.plot:
        from fogcompass.plots import plot_acf_pacf

        try:
            out["plot"] = str(plot_acf_pacf(result, args.plot, title=f"{Path(args.file).name}: {args.column} — "
                                                                      f"{result.suggested_model}"))
        except ValueError as exc:  # matplotlib: an unknown figure format
            raise CliError(f"--plot {args.plot}: {exc}") from None
    if args.json:
        print_json(out, blank_line=True)
        return 0
    print(f"file            {args.file}  column {args.column}  ({result.n} samples, {data.sample_rate_hz:g} Hz)")
    print(f"acf1            {result.acf1:.6f}   (band ±{result.band:.6f})")
    print(f"ma1_theta       {result.ma1_theta:.6f}   (paper eq. 3, invertible root)")
    print("ar_coefficients " + " ".join(f"{p:.6g}" for p in result.ar_coefficients) + f"   (AR({args.order}), eq. 2)")
    print(f"ar_constant     {result.ar_constant:.6g}   [unit of {args.column}]")
    print(f"suggested_model {result.suggested_model}   ({result.suggestion.reason})")
    if args.plot:
        print(f"plot            {out['plot']}")
    return 0

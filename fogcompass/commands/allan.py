"""``fogcompass allan``: overlapping Allan deviation of one rate column and its IEEE Std 952 read-offs."""

from __future__ import annotations

from pathlib import Path

from fogcompass.cli import CliError, print_json, read_column, refuse_overwriting_input
from fogcompass.model import units


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("allan", help="overlapping Allan deviation and IEEE Std 952 read-offs of one column",
                              description="Overlapping Allan deviation of a rate column (unit from its suffix "
                                          "_deg_h, _deg_s or _rad_s) and the read-offs: quantization, ARW, bias "
                                          "instability (min/0.664), RRW, rate ramp, each with its tau range.")
    p.add_argument("file", metavar="FILE.csv", help="data file with time_s and the column")
    p.add_argument("--column", required=True, metavar="COL", help="rate column, e.g. gyro_x_deg_h")
    p.add_argument("--taus", default="octave", choices=["octave", "decade", "log-dense", "all"],
                   help="tau set (default octave)")
    p.add_argument("--json", action="store_true", help="write one JSON object to stdout")
    p.add_argument("--plot", metavar="PNG", help="write the log-log Allan plot with the read-off lines")
    p.set_defaults(func=run)


def allan_dict(res, terms) -> dict:
    """The Allan deviation ``res`` (of a rate in rad/s) and its read-offs ``terms`` in the command's units.

    Parameters
    ----------
    res : fogcompass.model.allan.AllanResult
    terms : fogcompass.model.allan.NoiseTerms

    Returns
    -------
    dict
        JSON-able: the taus [s] and deviations [deg/h]; each read-off in its IEEE Std 952 unit with the
        ``[tau_min, tau_max]`` range [s] it was read from, both None when the curve has no region for it;
        the ARW also in deg/h/sqrt(Hz).
    """
    def term(t, factor):
        if t is None:
            return None, None
        return t.value / factor, [t.tau_min_s, t.tau_max_s]

    arw, arw_range = term(terms.arw, units.DEG_PER_SQRT_H)
    bi, bi_range = term(terms.bias_instability, units.DEG_PER_H)
    rrw, rrw_range = term(terms.rrw, units.DEG_PER_H_PER_SQRT_H)
    q, q_range = term(terms.quantization, units.ARCSEC)
    rr, rr_range = term(terms.rate_ramp, units.DEG_PER_H_PER_H)
    return {
        "taus_s": res.taus_s.tolist(),
        "adev_deg_h": (res.adev / units.DEG_PER_H).tolist(),
        "adev_lo_deg_h": (res.adev_lo / units.DEG_PER_H).tolist(),
        "adev_hi_deg_h": (res.adev_hi / units.DEG_PER_H).tolist(),
        "arw_deg_sqrt_h": arw, "arw_tau_range_s": arw_range,
        "arw_deg_h_sqrt_hz": None if arw is None else arw * 60.0,
        "bias_instability_deg_h": bi, "bias_instability_tau_range_s": bi_range,
        "rrw_deg_h_sqrt_h": rrw, "rrw_tau_range_s": rrw_range,
        "quantization_arcsec": q, "quantization_tau_range_s": q_range,
        "rate_ramp_deg_h_h": rr, "rate_ramp_tau_range_s": rr_range,
        "bias_instability_rule": "minimum of the Allan deviation / 0.664 (IEEE Std 952 C.1.3)",
    }


#: the read-offs in the text output: (key of allan_dict, prefix of its tau range key, unit, note)
_TEXT_ROWS = (
    ("arw_deg_sqrt_h", "arw", "deg/sqrt(h)", ""),
    ("bias_instability_deg_h", "bias_instability", "deg/h", "  [min/0.664]"),
    ("rrw_deg_h_sqrt_h", "rrw", "deg/h/sqrt(h)", ""),
    ("quantization_arcsec", "quantization", "arcsec", ""),
    ("rate_ramp_deg_h_h", "rate_ramp", "deg/h/h", ""),
)


def _print_text(args, data, res, out) -> None:
    print(f"file                    {args.file}  column {args.column}  ({len(data)} samples, "
          f"{data.sample_rate_hz:g} Hz)")
    print("tau [s]        adev [deg/h]")
    for t, a in zip(res.taus_s, res.adev / units.DEG_PER_H):
        print(f"  {t:<12.6g} {a:.6g}")
    for key, name, unit, note in _TEXT_ROWS:
        v, rng = out[key], out[f"{name}_tau_range_s"]
        text = "not found" if v is None else f"{v:.6g} {unit}   (tau {rng[0]:g}..{rng[1]:g} s)"
        print(f"{key:<24}{text}{note}")
    if args.plot:
        print(f"plot                    {out['plot']}")


def run(args) -> int:
    from fogcompass.datafile import column_scale_to_si
    from fogcompass.model.allan import overlapping_adev, read_noise_terms

    if args.plot:
        refuse_overwriting_input(args.plot, "--plot", ("input file", args.file))
    data, x = read_column(args.file, args.column)
    scale = column_scale_to_si(args.column)
    try:
        res = overlapping_adev(x * scale, data.sample_rate_hz, taus=args.taus)
    except ValueError as exc:
        raise CliError(f"{args.file}, column {args.column!r}: {exc}") from None
    terms = read_noise_terms(res)
    out = {"file": str(args.file), "column": args.column, "sample_rate_hz": data.sample_rate_hz,
           "samples": len(data), **allan_dict(res, terms)}
    if args.plot:
        from fogcompass.plots import plot_allan_readoffs

        try:
            out["plot"] = str(plot_allan_readoffs(res, terms, args.plot, f"{Path(args.file).name}: {args.column}"))
        except ValueError as exc:  # matplotlib: an unknown figure format
            raise CliError(f"--plot {args.plot}: {exc}") from None
    if args.json:
        print_json(out, blank_line=True)
        return 0
    _print_text(args, data, res, out)
    return 0

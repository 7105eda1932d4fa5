"""The ``fogcompass`` command line.

Every sub-command has ``--help``.  Bad arguments or unusable input files end
with exit status 2 and one line on stderr (``fogcompass <command>: error: ...``),
never a traceback.  Rates are in deg/h, angles in deg, accelerations in m/s^2
and noise terms in IEEE Std 952 units on the command line and in files.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import numpy as np

from fogcompass import __version__
from fogcompass.datafile import DataFileError, column_scale_to_si, read_csv
from fogcompass.model import units

__all__ = ["main", "build_parser", "CliError"]


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse parser whose errors are one line and exit status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _json_safe(value):
    """``value`` with every non-finite float (an Allan read-off with no slope region, say) as None:
    strict JSON has no NaN or Infinity."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def _print_json(out, flush: bool = False) -> None:
    """Print ``out`` as one line of strict JSON (non-finite numbers as null)."""
    print(json.dumps(_json_safe(out), allow_nan=False), flush=flush)


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _positive_float(text: str) -> float:
    value = _finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value


def _nonneg_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def _seed(text: str) -> int:
    value = _nonneg_int(text)
    if value >= 2**64:
        raise argparse.ArgumentTypeError(f"{text!r} is not a seed in 0 .. 2**64-1")
    return value


def _degrees_within(limit: float):
    """An argparse type: a finite angle in [-limit, limit] deg."""
    def parse(text: str) -> float:
        value = _finite_float(text)
        if not -limit <= value <= limit:
            raise argparse.ArgumentTypeError(f"{text!r} is outside [-{limit:g}, {limit:g}] deg")
        return value
    return parse


_angle = _degrees_within(360.0)
_latitude = _degrees_within(90.0)


def _same_file(a, b) -> bool:
    """True if the paths name one file (or would: the same resolved path)."""
    try:
        if Path(a).resolve() == Path(b).resolve():
            return True
        return Path(a).exists() and Path(b).exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _refuse_overwriting_input(output, option: str, *inputs) -> None:
    """A CliError if ``output`` is one of the input files (writing it would destroy the data it comes from)."""
    for what, path in inputs:
        if path is not None and _same_file(output, path):
            raise CliError(f"{option} {output}: is the {what} {path}; writing it would destroy the input -- name "
                           "another output file")


def _output_dir(path, option: str) -> Path:
    """An output folder: refused at once if it exists as something else than a folder (before any work)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise CliError(f"{option} {path}: exists and is not a folder")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise CliError(f"{option} {path}: {parent} is a file, not a folder")
            break
    return out


# --- simulate -------------------------------------------------------------------------------
#: bytes per row of a simulated IMU CSV at %.17g (7 columns of up to 24 characters), for the disk check
_CSV_ROW_BYTES = 7 * 24


def _check_disk(path, rows: int, row_bytes: int, what: str) -> None:
    """Refuse a run whose output would not fit on the target's filesystem (estimated before any work)."""
    import shutil

    folder = Path(path).resolve().parent
    probe = folder
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    need = rows * row_bytes
    if need > free:
        raise CliError(f"{what} is {rows:.3g} rows, about {need / 1e9:.3g} GB of CSV; {probe} has "
                       f"{free / 1e9:.3g} GB free")


def _cmd_simulate(args) -> int:
    from fogcompass.datafile import check_sidecar, write_imu_csv_chunks
    from fogcompass.model.noise import get_profile, simulate_static_chunks, static_samples

    try:
        profile = get_profile(args.profile)
        n = static_samples(args.duration, args.rate)
        check_sidecar(args.output)
    except (ValueError, DataFileError) as exc:
        raise CliError(str(exc)) from None
    _check_disk(args.output, n, _CSV_ROW_BYTES, f"--duration {args.duration:g} s at --rate {args.rate:g} Hz")
    chunks = simulate_static_chunks(
        profile,
        duration_s=args.duration,
        sample_rate_hz=args.rate,
        latitude=args.latitude * units.DEG,
        heading=args.heading * units.DEG,
        pitch=args.pitch * units.DEG,
        roll=args.roll * units.DEG,
        rng=int(args.seed),
    )

    def metadata(rows):
        return {
            "generator": f"fogcompass {__version__} simulate",
            "profile": profile.name,
            "profile_description": profile.description,
            "profile_parameters": profile.to_dict(),
            "seed": args.seed,
            "sample_rate_hz": args.rate,
            "duration_s": args.duration,
            "samples": int(rows),
            "latitude_deg": args.latitude,
            "true_attitude_deg": {"heading": args.heading, "pitch": args.pitch, "roll": args.roll},
            "columns": {
                "time_s": "time since power-on [s]",
                "gyro_*_deg_h": "angular rate, body FRD axes [deg/h]",
                "accel_*_m_s2": "specific force, body FRD axes [m/s^2]",
            },
        }

    try:
        out = write_imu_csv_chunks(args.output, ((c.time_s, c.gyro, c.accel) for c in chunks), metadata)
    except OSError as exc:
        raise CliError(f"{args.output}: cannot write ({exc.strerror or exc}); nothing was replaced") from None
    print(f"wrote {out} ({n} samples at {args.rate:g} Hz, profile {profile.name}, seed {args.seed}) "
          f"and {out.with_suffix('.json')}")
    return 0


# --- identify -------------------------------------------------------------------------------
def _load_column(path, column):
    data = read_csv(path, required=(column,), min_rows=10)
    return data, data.column(column)


def _cmd_identify(args) -> int:
    from fogcompass.model.identify import identify_series

    if args.plot:
        _refuse_overwriting_input(args.plot, "--plot", ("input file", args.file))
    data, x = _load_column(args.file, args.column)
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
        _print_json(out)
        sys.stdout.write("\n")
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


# --- allan ----------------------------------------------------------------------------------
def _cmd_allan(args) -> int:
    from fogcompass.model.allan import overlapping_adev, read_noise_terms

    if args.plot:
        _refuse_overwriting_input(args.plot, "--plot", ("input file", args.file))
    data, x = _load_column(args.file, args.column)
    scale = column_scale_to_si(args.column)
    try:
        res = overlapping_adev(x * scale, data.sample_rate_hz, taus=args.taus)
    except ValueError as exc:
        raise CliError(f"{args.file}, column {args.column!r}: {exc}") from None
    terms = read_noise_terms(res)

    def term(t, factor):
        if t is None:
            return None, None
        return t.value / factor, [t.tau_min_s, t.tau_max_s]

    arw, arw_range = term(terms.arw, units.DEG_PER_SQRT_H)
    bi, bi_range = term(terms.bias_instability, units.DEG_PER_H)
    rrw, rrw_range = term(terms.rrw, units.DEG_PER_H_PER_SQRT_H)
    q, q_range = term(terms.quantization, units.ARCSEC)
    rr, rr_range = term(terms.rate_ramp, units.DEG_PER_H_PER_H)
    out = {
        "file": str(args.file),
        "column": args.column,
        "sample_rate_hz": data.sample_rate_hz,
        "samples": len(data),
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
    if args.plot:
        from fogcompass.plots import plot_allan_readoffs

        try:
            out["plot"] = str(plot_allan_readoffs(res, terms, args.plot, f"{Path(args.file).name}: {args.column}"))
        except ValueError as exc:  # matplotlib: an unknown figure format
            raise CliError(f"--plot {args.plot}: {exc}") from None
    if args.json:
        _print_json(out)
        sys.stdout.write("\n")
        return 0

    def fmt(v, unit, rng):
        return "not found" if v is None else f"{v:.6g} {unit}   (tau {rng[0]:g}..{rng[1]:g} s)"

    print(f"file                    {args.file}  column {args.column}  ({len(data)} samples, {data.sample_rate_hz:g} Hz)")
    print("tau [s]        adev [deg/h]")
    for t, a in zip(res.taus_s, res.adev / units.DEG_PER_H):
        print(f"  {t:<12.6g} {a:.6g}")
    print(f"arw_deg_sqrt_h          {fmt(arw, 'deg/sqrt(h)', arw_range)}")
    print(f"bias_instability_deg_h  {fmt(bi, 'deg/h', bi_range)}  [min/0.664]")
    print(f"rrw_deg_h_sqrt_h        {fmt(rrw, 'deg/h/sqrt(h)', rrw_range)}")
    print(f"quantization_arcsec     {fmt(q, 'arcsec', q_range)}")
    print(f"rate_ramp_deg_h_h       {fmt(rr, 'deg/h/h', rr_range)}")
    if args.plot:
        print(f"plot                    {out['plot']}")
    return 0


# --- filter ---------------------------------------------------------------------------------
def _identify_white(x, fs):
    """ARW [rad/sqrt(s)] and MA(1) theta of a rate series [rad/s] (variance and ACF(1))."""
    from fogcompass.model.identify import ma1_theta_from_r1

    d = x - x.mean()
    var = float(np.dot(d, d) / d.size)
    if var <= 0:
        return 0.0, 0.0
    r1 = float(np.dot(d[1:], d[:-1]) / d.size / var)
    theta = ma1_theta_from_r1(max(-0.49, min(0.49, r1)))
    sigma_e = math.sqrt(var / (1.0 + theta * theta))
    return sigma_e * (1.0 + theta) / math.sqrt(fs), theta


def _cmd_filter(args) -> int:
    from fogcompass.datafile import sidecar_path, write_columns_csv
    from fogcompass.model.kalman import FilterConfig, kalman_filter

    _refuse_overwriting_input(args.output, "-o", ("input file", args.file),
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
    out = dict(data.columns)
    ident_n = max(10, min(len(data), int(round(start_s * fs))))
    report = []
    for col in columns:
        scale = column_scale_to_si(col)
        x = data.column(col) * scale
        arw, theta = _identify_white(x[:ident_n], fs)
        try:
            cfg = FilterConfig.from_noise(max(arw, 1e-30), fs, theta, args.method, start_s=start_s,
                                          window_s=window / fs, q_scaling=args.q_scaling)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        res = kalman_filter(x, cfg)
        out[col] = res.filtered / scale
        if args.diagnostics:
            out[f"{col}_r_hat"] = res.r_hat / scale
            out[f"{col}_R_hat"] = res.R_hat / scale**2
        report.append(f"{col}: ARW {arw / units.DEG_PER_SQRT_H:.5g} deg/sqrt(h), theta {theta:.4f}, "
                      f"K0 at end {res.gain[-1]:.4g}")
    write_columns_csv(args.output, out)
    print(f"wrote {args.output}: {args.method.upper()} over {len(data)} samples at {fs:g} Hz "
          f"(N_start = {args.start:g} s, N_window = {args.window} samples; parameters identified from the first "
          f"{ident_n / fs:g} s)")
    for line in report:
        print("  " + line)
    return 0


# --- align ----------------------------------------------------------------------------------
def _imu_arrays(data, path):
    from fogcompass.datafile import IMU_COLUMNS

    missing = [c for c in IMU_COLUMNS[1:] if c not in data.columns]
    if missing:
        raise CliError(f"{path}: missing column(s) {', '.join(missing)}; columns are {', '.join(data.columns)}")
    gyro = np.column_stack([data.columns[f"gyro_{a}_deg_h"] for a in "xyz"]) * units.DEG_PER_H
    accel = np.column_stack([data.columns[f"accel_{a}_m_s2"] for a in "xyz"])
    return gyro, accel


def _cmd_align(args) -> int:
    import warnings as _warnings

    from fogcompass.datafile import read_sidecar
    from fogcompass.model.gyrocompass import GyrocompassConfig, MotionWarning, align
    from fogcompass.model.noise import get_profile

    data = read_csv(args.file, min_rows=10)
    gyro, accel = _imu_arrays(data, args.file)
    side = read_sidecar(args.file)
    profile_name = args.profile or side.get("profile")
    prior = None
    accel_sigma = 0.0
    if profile_name and profile_name != "none":
        try:
            prof = get_profile(profile_name)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        prior = prof.gyro[0]
        accel_sigma = max(a.bias_sigma_m_s2 for a in prof.accel)
    duration = args.duration if args.duration is not None else len(data) / data.sample_rate_hz
    if duration * data.sample_rate_hz > len(data) + 0.5:
        raise CliError(f"--duration {duration:g} s is longer than the record ({len(data) / data.sample_rate_hz:g} s)")
    if args.settling is not None and round(args.settling * data.sample_rate_hz) > round(duration * data.sample_rate_hz):
        raise CliError(f"--settling {args.settling:g} s is longer than the alignment time ({duration:g} s): the "
                       f"filters would never settle; give --settling {duration:g} or less")
    try:
        cfg = GyrocompassConfig(
            latitude=args.latitude * units.DEG, method=args.method, formula=args.formula, noise=prior,
            accel_bias_sigma=accel_sigma, settling_s=120.0 if args.settling is None else args.settling,
            required_accuracy=None if args.required_accuracy is None else args.required_accuracy * units.DEG,
        )
        with _warnings.catch_warnings(record=True) as caught:
            _warnings.simplefilter("always", MotionWarning)
            res = align(gyro, accel, data.sample_rate_hz, cfg, duration)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    for w in caught:
        print(f"fogcompass align: warning: {w.message}", file=sys.stderr)
    out = {
        "heading_deg": math.degrees(res.heading),
        "heading_sigma_deg": math.degrees(res.heading_sigma),
        "pitch_deg": math.degrees(res.pitch),
        "roll_deg": math.degrees(res.roll),
        "aligned": res.aligned,
        "method": res.method,
        "formula": res.formula,
        "duration_s": res.duration_s,
        "required_accuracy_deg": math.degrees(res.requirement),
        "noise_prior": profile_name or None,
        "static": res.static,
        "earth_rate_estimate_deg_h": (res.rate / units.DEG_PER_H).tolist(),
        "notes": list(res.warnings),
    }
    if res.acos is not None:
        out["acos_candidates_deg"] = [math.degrees(c) for c in res.acos.candidates]
        out["acos_error_gain"] = res.acos.gain
    truth = side.get("true_attitude_deg", {}).get("heading")  # checked by read_sidecar: a finite number
    if truth is not None:
        out["true_heading_deg"] = truth
        out["heading_error_deg"] = (out["heading_deg"] - truth + 180.0) % 360.0 - 180.0
    if args.json:
        _print_json(out)
        sys.stdout.write("\n")
        return 0
    for key in ("heading_deg", "heading_sigma_deg", "pitch_deg", "roll_deg", "aligned", "method", "formula"):
        v = out[key]
        print(f"{key:<18} {v:.4f}" if isinstance(v, float) else f"{key:<18} {v}")
    print(f"{'duration_s':<18} {res.duration_s:g}   (required accuracy {out['required_accuracy_deg']:.4f} deg, "
          f"noise prior {out['noise_prior']})")
    if res.acos is not None:
        c = out["acos_candidates_deg"]
        print(f"{'acos':<18} candidates {c[0]:.3f} / {c[1]:.3f} deg, x-gyro error gain 1/|sin psi| = {res.acos.gain:.3g}")
    if truth is not None:
        print(f"{'true_heading_deg':<18} {truth:g}   error {out['heading_error_deg']:+.4f} deg")
    for note in res.warnings:
        print(f"note: {note}")
    return 0


# --- evaluate -------------------------------------------------------------------------------
def _cmd_evaluate(args) -> int:
    from fogcompass.model.evaluation import MEMORY_BUDGET_BYTES, MonteCarloSpec, run_monte_carlo
    from fogcompass.model.parallel import max_workers

    spec = MonteCarloSpec(
        profile=args.profile, latitude=args.latitude * units.DEG,
        headings=tuple(h * units.DEG for h in args.headings), runs=args.runs,
        durations_s=tuple(args.durations), sample_rate_hz=args.rate, methods=tuple(args.methods),
        formula=args.formula, seed=args.seed,
    )
    if args.workers > max_workers():
        raise CliError(f"--workers {args.workers} is more than {max_workers()} (4 per CPU of this machine, at least 8)")
    longest = max(args.durations)
    if longest * args.rate > 2**62:
        raise CliError(f"--rate {args.rate:g} Hz x --durations up to {longest:g} s is {longest * args.rate:.3g} samples "
                       "per run, not a countable record")
    for d in args.durations:
        if round(d * args.rate) < 4:
            raise CliError(f"--durations {d:g} s at --rate {args.rate:g} Hz is {round(d * args.rate)} sample(s); an "
                           f"alignment needs at least 4 ({4 / args.rate:g} s)")
    need = spec.memory_bytes(args.workers)
    if need > MEMORY_BUDGET_BYTES:
        n = spec.samples_per_run()
        total = len(spec.headings) * spec.runs
        raise CliError(f"{total} run(s) ({len(spec.headings)} --headings x --runs {spec.runs}) of {n:.3g} samples "
                       f"(--rate {args.rate:g} Hz x the longest --durations {longest:g} s) on "
                       f"{min(args.workers, total)} worker(s) need about {need / 2**30:.3g} GiB, more than the "
                       f"{MEMORY_BUDGET_BYTES / 2**30:g} GiB budget; lower --rate, the longest --durations, --runs "
                       "or --workers")
    try:
        spec.validate(args.workers)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    total = len(spec.headings) * spec.runs

    def progress(done, n):
        if sys.stderr.isatty() or done == n:
            sys.stderr.write(f"\r{done}/{n} runs")
            if done == n:
                sys.stderr.write("\n")
            sys.stderr.flush()

    res = run_monte_carlo(spec, workers=args.workers, progress=progress)
    if args.json:
        out = {
            "profile": args.profile, "latitude_deg": args.latitude, "headings_deg": args.headings,
            "runs_per_heading": args.runs, "total_runs": total, "sample_rate_hz": args.rate, "seed": args.seed,
            "durations_s": list(spec.durations_s), "formula": args.formula,
            "bound_deg": (np.sqrt(np.mean(res.bound**2, axis=0)) / units.DEG).tolist(),
            "white_bound_deg": (res.white_bound / units.DEG).tolist(),
            "bias_floor_deg": res.bias_floor / units.DEG,
            "requirement_deg": res.requirement / units.DEG,
            "methods": [s.to_dict(units.DEG) for s in res.stats],
        }
        _print_json(out)
        sys.stdout.write("\n")
        return 0
    print(f"profile {args.profile}, latitude {args.latitude:g} deg, {len(args.headings)} headings x {args.runs} runs, "
          f"{args.rate:g} Hz, seed {args.seed}, formula {args.formula}")
    print(res.table())
    print(f"bias floor (run-to-run bias): {res.bias_floor / units.ARCMIN:.2f} arcmin; requirement "
          f"{res.requirement / units.ARCMIN:.2f} arcmin")
    for s in res.stats:
        t = "never" if math.isnan(s.time_to_requirement_s) else f"{s.time_to_requirement_s:g} s"
        print(f"{s.method}: RMS error reaches the requirement at {t}")
    return 0


# --- FMUs -----------------------------------------------------------------------------------
def _cmd_build_fmus(args) -> int:
    from fogcompass.fmu.build import FMU_NAMES, BuildError, build_fmus

    names = args.fmu or list(FMU_NAMES)
    _output_dir(args.output_dir, "-o")
    if args.binary != "native" and args.platforms not in (None, "host", "linux64"):
        raise CliError(f"--platforms {args.platforms} needs --binary native (the {args.binary} build is linux64 only)")
    report = {}
    try:
        paths = build_fmus(args.output_dir, names=names, binary=args.binary,
                           platforms=args.platforms if args.binary == "native" else None, report=report)
    except BuildError as exc:
        raise CliError(str(exc)) from None
    problems = {}
    if not args.no_validate:
        from fmpy.validation import validate_fmu

        for p in paths:
            problems[p] = validate_fmu(str(p))
    skipped_notes = {}
    for name, p in zip(names, paths):
        extra = "" if args.no_validate else (f", validate_fmu: {len(problems[p])} problem(s)")
        built = [r.platform for r in report.get(name) or [] if r.built]
        where = f"; {', '.join(built)}" if built else ""
        print(f"built {p} ({args.binary} binary{where}{extra}; {p.stat().st_size / 1024:.0f} KiB)")
        for r in report.get(name) or []:
            if r.built:
                print(f"  {r.platform}: {r.detail}")
            else:
                skipped_notes[r.platform] = r.detail
        for msg in problems.get(p, []):
            print(f"  {msg}")
    for platform, detail in skipped_notes.items():
        print(f"{platform} {detail}")
    return 1 if any(problems.values()) else 0


def _cmd_cosim(args) -> int:
    from fogcompass.datafile import write_columns_csv
    from fogcompass.fmu.cosim import CosimError, SystemSpec, run_system

    if args.output:
        _refuse_overwriting_input(args.output, "-o", ("system file", args.system))
    try:
        spec = SystemSpec.load(args.system)
        if args.stop is not None:
            spec.stop = args.stop
        if args.step is not None:
            spec.step = args.step
        spec.validate()
        res = run_system(spec)
    except CosimError as exc:
        raise CliError(str(exc)) from None
    cols = {"time_s": res.time}
    cols.update({k.replace(".", "_"): v for k, v in res.values.items()})
    if args.output:
        write_columns_csv(args.output, cols)
        print(f"wrote {args.output}: {len(res.time)} rows, columns {', '.join(cols)}")
    else:
        last = {k: v[-1] for k, v in res.values.items()}
        for k, v in last.items():
            print(f"{k:<32} {v:.6g}   (at t = {res.time[-1]:g} s)")
    return 0


# --- scenarios ------------------------------------------------------------------------------
def _cmd_scenario(args) -> int:
    from fogcompass.scenarios.runner import list_scenarios, run_scenario

    if args.action == "list":
        for name, title, description in list_scenarios():
            print(f"{name:<16} {title}")
            print(f"{'':<16} {description}")
        return 0
    if not args.name:
        raise CliError("scenario run needs a NAME (see 'fogcompass scenario list')")
    out = _output_dir(args.output_dir or f"out/scenarios/{args.name}", "-o")
    try:
        run_scenario(args.name, out, quick=args.quick, seeds=args.seeds, workers=args.workers, seed=args.seed,
                     dask_address=args.dask)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(f"scenario {args.name}: wrote {out}/report.md, results.json, tables and figures")
    return 0


# --- hardware: record, replay, emulate -----------------------------------------------------
def _probability(text: str) -> float:
    value = _finite_float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a probability in [0, 1]")
    return value


def _nonneg_float(text: str) -> float:
    value = _finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def _frame_rate(text: str) -> float:
    value = _positive_float(text)
    if not 1e-3 <= value <= 1e6:
        raise argparse.ArgumentTypeError(f"{text!r} is outside 0.001 .. 1e6 Hz (a nominal frame rate)")
    return value


def _emulator_rate(text: str) -> float:
    from fogcompass.hw.emulator import MAX_RATE_HZ

    value = _positive_float(text)
    if value > MAX_RATE_HZ:
        raise argparse.ArgumentTypeError(f"{text!r} is above the emulator's {MAX_RATE_HZ:g} Hz limit")
    return value


def _load_frame_profile(name):
    from fogcompass.hw.profiles import load_profile

    try:
        return load_profile(name)
    except ValueError as exc:  # ProfileError
        raise CliError(str(exc)) from None


class _StopFlag:
    """SIGINT/SIGTERM set a flag instead of killing the command (restored on exit)."""

    def __init__(self, on_stop=None):
        import threading

        self.event = threading.Event()
        self._on_stop = on_stop
        self._old = {}

    def _handler(self, signum, frame):
        self.event.set()
        if self._on_stop is not None:
            self._on_stop()

    def __enter__(self):
        import signal

        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread
                pass
        return self

    def __exit__(self, *exc):
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)


class _Progress:
    """A progress line on stderr: rewritten with '\r' on a terminal, one line per update otherwise."""

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._width = 0

    def update(self, line: str) -> None:
        if self.tty:
            pad = max(0, self._width - len(line))
            self.stream.write("\r" + line + " " * pad)
            self._width = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def done(self) -> None:
        if self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()


def _cmd_record(args) -> int:
    import time as _time

    from fogcompass.hw.reader import HardwareError, PortStatus, SerialReader
    from fogcompass.hw.recorder import Recorder, RecordingError, read_recording

    profile = _load_frame_profile(args.profile)
    out = Path(args.output)
    if args.overwrite and args.append:
        raise CliError("--overwrite and --append exclude each other")
    mode = "w" if args.overwrite else "a" if args.append else "x"
    if mode == "x" and out.exists():
        raise CliError(f"{out}: exists; choose another file, or --overwrite it (the old file stays until the new "
                       f"recording is complete) or --append to it")
    if mode == "a" and not out.exists():
        raise CliError(f"{out}: --append needs an existing recording; there is none")
    sink = []  # the recorder, created once the port is open (a port that fails touches no file)
    try:
        reader = SerialReader(args.port, profile, baud=args.baud, timeout=args.timeout,
                              raw_sink=lambda t, data: sink[0].write(t, data))
    except (HardwareError, ValueError) as exc:
        raise CliError(str(exc)) from None
    try:
        rec = Recorder(out, profile.name, mode=mode, metadata={
            "generator": f"fogcompass {__version__} record", "port": args.port, "profile": profile.name,
            "profile_source": str(args.profile), "baud": args.baud or profile.baud,
            "data_rate_hz": profile.data_rate_hz})
    except RecordingError as exc:
        reader.close()
        raise CliError(str(exc)) from None
    sink.append(rec)
    progress = _Progress()
    frames = 0
    with _StopFlag() as stop:
        reader.start()
        if not reader.wait_status((PortStatus.CONNECTED, PortStatus.DISCONNECTED), 10.0) or \
                reader.status is PortStatus.DISCONNECTED:
            why = reader.stats.last_error or f"{args.port}: no answer within 10 s"
            reader.close()
            rec.discard()
            raise CliError(why + (f"; {out} left as it was" if mode != "x" else ""))
        t0 = _time.monotonic()
        last_t, last_frames = t0, 0
        lost = False  # the port was seen disconnected at some time
        end = None if args.duration is None else t0 + args.duration
        try:
            while not stop.event.is_set():
                now = _time.monotonic()
                if end is not None and now >= end:
                    break
                wait = 0.5 if end is None else max(0.0, min(0.5, end - now))
                stop.event.wait(wait)
                frames += len(reader.frames())
                now = _time.monotonic()
                st = reader.stats
                lost = lost or st.status is PortStatus.DISCONNECTED
                if st.last_error.startswith("raw sink failed"):
                    raise CliError(f"{out}: recording stopped: {st.last_error}")
                rate = (frames - last_frames) / max(now - last_t, 1e-9)
                last_t, last_frames = now, frames
                progress.update(f"recording {out.name}: {now - t0:7.1f} s  {frames} frames  {rate:8.1f} frames/s  "
                                f"{st.bytes_read} bytes  errors: {st.checksum_failures} checksum, "
                                f"{st.frames_dropped} dropped, {st.ascii_errors} ascii  port {st.status.value}")
        except BaseException as exc:
            reader.close()
            progress.done()
            kept = rec.abandon()
            note = f"; what was recorded is in {kept}" if kept else ""
            if isinstance(exc, CliError):
                raise CliError(f"{exc}{note}" + (f"; {out} left as it was" if mode == "w" else "")) from None
            raise
        lost = lost or reader.stats.status is PortStatus.DISCONNECTED
        reader.close()
        frames += len(reader.frames())
        rec.close()
        progress.done()
    st = reader.stats
    elapsed = _time.monotonic() - t0
    r = read_recording(out)
    print(f"wrote {out}: {r.records} records, {r.data_bytes} bytes in {elapsed:.1f} s (profile {profile.name}, "
          f"port {args.port})")
    print(f"  frames {st.frames} ({st.frames / max(elapsed, 1e-9):.1f} frames/s), checksum failures "
          f"{st.checksum_failures}, bytes skipped {st.bytes_skipped}, sequence gaps {st.sequence_gaps}, frames dropped "
          f"{st.frames_dropped}, ascii errors {st.ascii_errors}, reconnects {st.reconnects}"
          + (f", last port error: {st.last_error}" if st.last_error else ""))
    if lost or st.reconnects:
        # everything that arrived is in the file, but the stream has a gap: say so, and exit 1
        print(f"fogcompass record: warning: the port was lost during the recording ({st.reconnects} reconnect(s); "
              f"{st.last_error or 'no data'}): {out} holds every byte received, with a gap", file=sys.stderr)
        return 1
    return 0


def _cmd_replay(args) -> int:
    from fogcompass.datafile import CsvWriter
    from fogcompass.hw.recorder import FrameReplay, RecordingError
    from fogcompass.hw.source import FrameIndexer, frame_rates, status_ok

    _refuse_overwriting_input(args.output, "-o", ("recording", args.file))
    try:
        replay = FrameReplay(args.file, profile=args.profile)
    except (RecordingError, ValueError) as exc:
        raise CliError(str(exc)) from None
    rec = replay.recording
    if rec.partial and not args.allow_partial:
        raise CliError(f"{args.file}: partial recording: {rec.describe_loss()}; its {rec.records} valid records "
                       f"({rec.data_bytes} bytes) replay with --allow-partial")
    profile = replay.profile
    rate = float(args.rate or profile.data_rate_hz)
    dt = 1.0 / rate
    modulo = profile.sequence.modulo if profile.sequence is not None else None
    indexer = FrameIndexer(rate, modulo, profile.timeout_s)
    t_start = replay.recording.start_time
    rows = []  # rows not yet written: the CSV is written in blocks, in memory bounded whatever the recording
    written = 0
    invalid = 0
    names = ("time_s", "gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h", "accel_x_m_s2", "accel_y_m_s2",
             "accel_z_m_s2", "receive_time_s")

    def take(items, out):
        nonlocal invalid, written
        for idx, t, frame in items:
            g, a = frame_rates(frame, dt)
            invalid += not status_ok(profile, frame.status)
            rows.append((idx * dt, g[0] / units.DEG_PER_H, g[1] / units.DEG_PER_H, g[2] / units.DEG_PER_H,
                         a[0], a[1], a[2], t - t_start))
        if len(rows) >= 65536:
            out.write(np.asarray(rows))
            written += len(rows)
            rows.clear()

    class _NoFrames(Exception):
        pass

    try:
        with CsvWriter(args.output, names) as out:  # published only when every frame is written
            for t, frames in replay.iter_chunks():
                take(indexer.push(t, frames), out)
            take(indexer.flush(), out)
            if rows:
                out.write(np.asarray(rows))
                written += len(rows)
            if not written:
                raise _NoFrames
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    except _NoFrames:
        st = replay.stats
        raise CliError(f"{args.file}: no frame decoded with profile {profile.name} ({rec.data_bytes} bytes, "
                       f"{st.checksum_failures} checksum failures, {st.ascii_errors} ascii errors)") from None
    st = replay.stats
    print(f"wrote {args.output}: {written} frames of {profile.name} at a nominal {rate:g} Hz from {args.file} "
          f"({rec.records} records, {rec.data_bytes} bytes" + (f"; left out: {rec.describe_loss()}" if rec.partial
                                                               else "") + ")")
    print(f"  time_s = frame index / {rate:g} Hz (lost frames keep their slot); receive_time_s from the recording "
          "start")
    print(f"  checksum failures {st.checksum_failures}, bytes skipped {st.bytes_skipped}, sequence gaps "
          f"{st.sequence_gaps}, frames dropped {st.frames_dropped} (counter) / {indexer.frames_lost} (counter and "
          f"clock), ascii errors {st.ascii_errors}, frames with bad status {invalid}")
    return 0


def _cmd_emulate(args) -> int:
    from fogcompass.hw.emulator import Emulator, FaultConfig
    from fogcompass.hw.reader import HardwareError

    profile = _load_frame_profile(args.profile)
    try:
        faults = FaultConfig(bit_flip_rate=args.bit_flip_rate, drop_rate=args.drop_rate,
                             truncate_rate=args.truncate_rate, pause_every_s=args.pause_every,
                             pause_s=args.pause_s)
        em = Emulator(profile, rate_hz=args.rate, heading_deg=args.heading, pitch_deg=args.pitch,
                      roll_deg=args.roll, latitude_deg=args.latitude, noise_profile=args.noise_profile,
                      seed=args.seed, faults=faults, port=None if args.pty else args.port)
        name = em.open()
    except (HardwareError, ValueError) as exc:
        raise CliError(str(exc)) from None
    try:
        with _StopFlag(on_stop=em.request_stop):
            print(name, flush=True)
            em.run(duration_s=args.duration)
    except HardwareError as exc:
        raise CliError(str(exc)) from None
    finally:
        c = em.counters
        em.close()
    if args.json:
        out = dict(c.as_dict(), port=name, profile=profile.name, rate_hz=em.rate_hz, noise_profile=args.noise_profile,
                   seed=args.seed)
        _print_json(out, flush=True)
    print(f"fogcompass emulate: {c.frames_generated} frames of {profile.name} at {em.rate_hz:g} Hz in "
          f"{c.elapsed_s:.1f} s on {name}: {c.bytes_written} bytes written, {c.bit_flips} bit flips, "
          f"{c.dropped_bytes} dropped bytes, {c.truncated_frames} truncated, {c.pauses} pauses "
          f"({c.frames_paused} frames silent), {c.bytes_discarded} bytes not taken by the port", file=sys.stderr)
    return 0


# --- demo -----------------------------------------------------------------------------------
def _cmd_demo(args) -> int:
    from fogcompass.demo import run_demo

    return run_demo(_output_dir(args.output_dir, "-o"), seed=args.seed)


# --- parser ---------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``fogcompass`` (all sub-commands)."""
    from fogcompass.model.noise import profile_names

    parser = _Parser(
        prog="fogcompass",
        description="FOG noise model, SWAKF/OKF filters and gyrocompass for rapid start-up.",
        epilog="Units: rates deg/h, angles deg, accelerations m/s^2, noise terms IEEE Std 952.",
    )
    parser.add_argument("--version", action="version", version=f"fogcompass {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("simulate", help="simulate a static FOG IMU record to CSV",
                       description="Simulate the output of a static FOG IMU and write it as CSV "
                                   "(time_s, gyro_{x,y,z}_deg_h, accel_{x,y,z}_m_s2) with a JSON sidecar FILE.json.")
    p.add_argument("--profile", required=True, help=f"noise profile: {', '.join(profile_names())}")
    p.add_argument("--duration", required=True, type=_positive_float, metavar="S", help="record length [s]")
    p.add_argument("--rate", required=True, type=_positive_float, metavar="HZ", help="sample rate [Hz]")
    p.add_argument("--latitude", required=True, type=_latitude, metavar="DEG", help="site latitude [deg]")
    p.add_argument("--heading", required=True, type=_angle, metavar="DEG", help="true heading, clockwise from north [deg]")
    p.add_argument("--pitch", type=_angle, default=0.0, metavar="DEG", help="true pitch, nose up [deg] (default 0)")
    p.add_argument("--roll", type=_angle, default=0.0, metavar="DEG", help="true roll, right wing down [deg] (default 0)")
    p.add_argument("--seed", type=_seed, default=0, metavar="N", help="random seed (default 0)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.csv", help="output CSV file")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("identify", help="ACF/PACF, MA(1) theta and AR(order) model of one column",
                       description="Identify the noise model of one column: ACF and PACF with their ±1.96/sqrt(N) "
                                   "bands, the Table 1 model suggestion, MA(1) theta from ACF(1) (eq. 3) and the "
                                   "truncated AR coefficients and constant (eq. 2).")
    p.add_argument("file", metavar="FILE.csv", help="data file with time_s and the column")
    p.add_argument("--column", required=True, metavar="COL", help="column to analyse, e.g. gyro_x_deg_h")
    p.add_argument("--order", type=_positive_int, default=5, help="AR truncation order (default 5)")
    p.add_argument("--nlags", type=_positive_int, default=40, help="lags of ACF/PACF (default 40)")
    p.add_argument("--json", action="store_true", help="write one JSON object to stdout")
    p.add_argument("--plot", metavar="PNG", help="write the ACF/PACF figure")
    p.set_defaults(func=_cmd_identify)

    p = sub.add_parser("allan", help="overlapping Allan deviation and IEEE Std 952 read-offs of one column",
                       description="Overlapping Allan deviation of a rate column (unit from its suffix _deg_h, _deg_s "
                                   "or _rad_s) and the read-offs: quantization, ARW, bias instability "
                                   "(min/0.664), RRW, rate ramp, each with its tau range.")
    p.add_argument("file", metavar="FILE.csv", help="data file with time_s and the column")
    p.add_argument("--column", required=True, metavar="COL", help="rate column, e.g. gyro_x_deg_h")
    p.add_argument("--taus", default="octave", choices=["octave", "decade", "log-dense", "all"],
                   help="tau set (default octave)")
    p.add_argument("--json", action="store_true", help="write one JSON object to stdout")
    p.add_argument("--plot", metavar="PNG", help="write the log-log Allan plot with the read-off lines")
    p.set_defaults(func=_cmd_allan)

    p = sub.add_parser("filter", help="filter gyro columns with the OKF or SWAKF (paper eqs. 4-8)",
                       description="Filter every gyro_* column (or --column) of a data file with the OKF or the "
                                   "SWAKF. The AR(5) model (eq. 2) and the filter noise levels are identified from the "
                                   "first --start seconds of each column; output keeps every column, filtered ones "
                                   "replaced, in the same units.")
    p.add_argument("file", metavar="FILE.csv", help="data file with time_s and gyro columns")
    p.add_argument("--method", required=True, choices=["okf", "swakf"], help="filter")
    p.add_argument("--window", type=_positive_int, default=1000, metavar="N",
                   help="Sage window N_window [samples] (default 1000)")
    p.add_argument("--start", type=_positive_float, default=120.0, metavar="S",
                   help="settling time N_start [s] after which the SWAKF adapts (default 120)")
    p.add_argument("--column", action="append", metavar="COL", help="column to filter (repeatable; default all gyro_*)")
    p.add_argument("--q-scaling", default="allan_1s", choices=["allan_1s", "per_sample"],
                   help="reading of the paper's Q (default allan_1s; see fogcompass.model.kalman)")
    p.add_argument("--diagnostics", action="store_true", help="also write COL_r_hat and COL_R_hat columns")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="output CSV file")
    p.set_defaults(func=_cmd_filter)

    p = sub.add_parser("align", help="gyrocompass heading from a static record",
                       description="Static gyrocompass alignment: levelling from the accelerometers, Earth-rate "
                                   "components by the chosen estimator, heading by atan2 (two-axis) or acos (the "
                                   "paper's eq. 9). Prints heading_deg, heading_sigma_deg, pitch_deg, roll_deg, "
                                   "aligned, method, formula (and the error when FILE.json gives the true heading).")
    p.add_argument("file", metavar="FILE.csv", help="data file with time_s, gyro_{x,y,z}_deg_h, accel_{x,y,z}_m_s2")
    p.add_argument("--latitude", required=True, type=_latitude, metavar="DEG", help="site latitude [deg]")
    p.add_argument("--method", default="best", choices=["raw", "okf", "swakf", "best"], help="estimator (default best)")
    p.add_argument("--formula", default="atan2", choices=["atan2", "acos"], help="heading formula (default atan2)")
    p.add_argument("--duration", type=_positive_float, metavar="S", help="alignment time from power-on [s] (default all)")
    p.add_argument("--profile", metavar="NAME",
                   help="noise prior for sigma and the filters: a profile name or 'none' (default: the sidecar's "
                        "profile if FILE.json exists, else none)")
    p.add_argument("--settling", type=_positive_float, metavar="S",
                   help="filter settling time [s], at most the alignment time (default 120)")
    p.add_argument("--required-accuracy", type=_positive_float, metavar="DEG",
                   help="heading requirement [deg] (default 0.3 * sec(latitude))")
    p.add_argument("--json", action="store_true", help="write one JSON object to stdout")
    p.set_defaults(func=_cmd_align)

    p = sub.add_parser("evaluate", help="truth-referenced Monte Carlo of every method against the GLS bound",
                       description="Monte Carlo over true headings and seeds: heading error of each method against "
                                   "alignment time (mean, RMS, 95th percentile, max), the reported sigma's coverage "
                                   "and the efficiency bound^2/MSE against the GLS limit of the true noise model.")
    p.add_argument("--profile", default="imu500", help="noise profile (default imu500)")
    p.add_argument("--latitude", type=_latitude, default=21.0278, metavar="DEG", help="latitude [deg] (default 21.0278)")
    p.add_argument("--headings", type=_angle, nargs="+", default=[0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0],
                   metavar="DEG", help="true headings [deg]")
    p.add_argument("--runs", type=_positive_int, default=25, metavar="N", help="seeds per heading (default 25)")
    p.add_argument("--durations", type=_positive_float, nargs="+", default=[60.0 * k for k in range(1, 11)],
                   metavar="S", help="alignment times [s] (default 60..600)")
    p.add_argument("--rate", type=_positive_float, default=100.0, metavar="HZ", help="sample rate [Hz] (default 100)")
    p.add_argument("--methods", nargs="+", default=["raw", "okf", "swakf", "best"],
                   choices=["raw", "okf", "swakf", "best"], help="methods to compare")
    p.add_argument("--formula", default="atan2", choices=["atan2", "acos"], help="heading formula")
    p.add_argument("--seed", type=_seed, default=0, metavar="N", help="base seed (default 0)")
    p.add_argument("--workers", type=_positive_int, default=1, metavar="N", help="worker processes (default 1)")
    p.add_argument("--json", action="store_true", help="write one JSON object to stdout")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("build-fmus", help="build the four FMI 2.0 co-simulation FMUs",
                       description="Build Platform, FogImu, Swakf and Gyrocompass FMUs and validate them with fmpy. "
                                   "native (default): C99 FMUs with their sources and binaries for linux64 (system C "
                                   "compiler; glibc 2.17 or later), win64 (MinGW-w64 or zig) and darwin64 (zig; "
                                   "universal x86_64 + arm64), no Python needed to run them; shim / pythonfmu: the "
                                   "pythonfmu slaves with the fogcompass model code bundled in their resources (the "
                                   "Python build, linux64; the FogImu serial/replay sources).")
    p.add_argument("-o", "--output-dir", default="build/fmu", metavar="DIR", help="output folder (default build/fmu)")
    p.add_argument("--binary", default="native", choices=["native", "shim", "pythonfmu"],
                   help="native C FMUs (default), the pythonfmu slaves behind the fogcompass C shim, or behind "
                        "pythonfmu's stock binary")
    p.add_argument("--fmu", action="append", choices=["Platform", "FogImu", "Swakf", "Gyrocompass"],
                   help="build only this FMU (repeatable)")
    p.add_argument("--platforms", metavar="LIST", default=None,
                   help="native binaries to put in each FMU: a comma-separated list of linux64, win64, darwin64 "
                        "(an error if a compiler is missing), 'host' (this machine's only) or 'auto' (default: "
                        "every platform with a compiler here; the others are listed as skipped, with how to get "
                        "their compiler)")
    p.add_argument("--no-validate", action="store_true", help="skip fmpy.validation.validate_fmu")
    p.set_defaults(func=_cmd_build_fmus)

    p = sub.add_parser("cosim", help="run a co-simulation system file (FMUs, parameters, connections)",
                       description="Run a system file with the fogcompass co-simulation master (Gauss-Seidel, "
                                   "no one-step delay). Format: see fogcompass.fmu.cosim.")
    p.add_argument("system", metavar="SYSTEM.txt", help="system file")
    p.add_argument("--stop", type=_positive_float, metavar="S", help="override the stop time [s]")
    p.add_argument("--step", type=_positive_float, metavar="S", help="override the communication step [s]")
    p.add_argument("-o", "--output", metavar="OUT.csv", help="write the recorded variables (default: print last values)")
    p.set_defaults(func=_cmd_cosim)

    p = sub.add_parser("scenario", help="list or run the rapid start-up scenarios",
                       description="Scenario scripts with reports beside the paper's numbers and the physical bound. "
                                   "'scenario list' names them; 'scenario run NAME' writes results.json, CSV tables, "
                                   "PNG figures and report.md into DIR.")
    p.add_argument("action", choices=["list", "run"], help="list the scenarios or run one")
    p.add_argument("name", nargs="?", help="scenario name (for run)")
    p.add_argument("--quick", action="store_true", help="a reduced run (under a minute on 2 cores; what the tests run)")
    p.add_argument("--seeds", type=_positive_int, metavar="N", help="Monte Carlo seeds (default: the scenario's)")
    p.add_argument("--workers", type=_positive_int, default=1, metavar="N", help="worker processes (default 1)")
    p.add_argument("--seed", type=_seed, default=0, metavar="N", help="base seed (default 0)")
    p.add_argument("--dask", metavar="ADDRESS", help="run the tasks on a dask.distributed scheduler (extra 'dask')")
    p.add_argument("-o", "--output-dir", metavar="DIR", help="output folder (default out/scenarios/NAME)")
    p.set_defaults(func=_cmd_scenario)

    p = sub.add_parser("record", help="record a serial IMU stream losslessly (raw bytes + receive times)",
                       description="Record every byte read from a serial port, with receive times, to a recording "
                                   "file (format: fogcompass.hw.recorder), decoding it on the way for a live progress "
                                   "line (frames, rate, errors) on stderr. Ends after --duration or on Ctrl-C/SIGTERM; "
                                   "a killed recording stays readable up to its last complete record. Exit status 0: "
                                   "recorded without a break; 1: recorded, but the port was lost on the way (the "
                                   "file holds every byte received, with a gap); 2: nothing recorded (bad "
                                   "arguments, the port cannot be opened, FILE exists).")
    p.add_argument("--port", required=True, metavar="URL",
                   help="serial port: a device path (/dev/ttyUSB0), a pty, or a pyserial URL (socket://host:port)")
    p.add_argument("--profile", required=True, metavar="P", help="frame profile: a built-in name or a .toml file")
    p.add_argument("--duration", type=_positive_float, metavar="S", help="record length [s] (default: until Ctrl-C)")
    p.add_argument("--baud", type=_positive_int, metavar="B", help="baud rate (default: the profile's)")
    p.add_argument("--timeout", type=_positive_float, metavar="S",
                   help="silence after which the port counts as silent [s] (default: the profile's)")
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="recording file to write (a new file; see --overwrite, --append)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing FILE: the new recording goes to a temporary file beside it and replaces "
                        "FILE when recording ends (the old one survives a failure or a kill)")
    p.add_argument("--append", action="store_true",
                   help="append to an existing recording of the same profile (a new segment: its receive times "
                        "continue the file)")
    p.set_defaults(func=_cmd_record)

    p = sub.add_parser("replay", help="decode a recording into an IMU data file (CSV)",
                       description="Decode a recording (fogcompass record) and write time_s, gyro_{x,y,z}_deg_h, "
                                   "accel_{x,y,z}_m_s2 and receive_time_s. Delta angles/velocities become rates by "
                                   "the nominal data rate; time_s is the frame index (lost frames keep their slot) "
                                   "over the nominal rate; receive_time_s counts from the recording start.")
    p.add_argument("file", metavar="FILE", help="recording file")
    p.add_argument("--profile", metavar="P", help="frame profile (default: the one named in the recording)")
    p.add_argument("--rate", type=_frame_rate, metavar="HZ",
                   help="nominal data rate [Hz], 0.001 to 1e6 (default: the profile's)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="output CSV file")
    p.add_argument("--allow-partial", action="store_true",
                   help="replay a recording with corrupt or cut-off bytes (skipped, and reported) instead of "
                        "refusing it")
    p.set_defaults(func=_cmd_replay)

    p = sub.add_parser("emulate", help="emulate a static IMU streaming frames in real time on a pseudo-terminal",
                       description="Stream frames of a static IMU (the noise model at the given attitude) in real "
                                   "time, with optional fault injection. With --pty the slave path of a new "
                                   "pseudo-terminal is printed on the first line of stdout; point a reader at it "
                                   "(e.g. FogImu source = serial:<path>?profile=P). Streams until --duration or "
                                   "Ctrl-C/SIGTERM, then prints a summary on stderr.")
    p.add_argument("--profile", required=True, metavar="P", help="frame profile: a built-in name or a .toml file")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--pty", action="store_true", help="open a pseudo-terminal and print its path")
    where.add_argument("--port", metavar="URL", help="write to this serial port / pyserial URL instead (real hardware)")
    p.add_argument("--rate", type=_emulator_rate, metavar="HZ",
                   help="frame rate [Hz], at most 100000 (default: the profile's)")
    p.add_argument("--heading", type=_angle, default=0.0, metavar="DEG", help="true heading [deg] (default 0)")
    p.add_argument("--pitch", type=_angle, default=0.0, metavar="DEG", help="true pitch [deg] (default 0)")
    p.add_argument("--roll", type=_angle, default=0.0, metavar="DEG", help="true roll [deg] (default 0)")
    p.add_argument("--latitude", type=_latitude, default=21.0278, metavar="DEG", help="latitude [deg] (default 21.0278)")
    p.add_argument("--noise-profile", default="imu500", metavar="NAME",
                   help=f"noise profile: {', '.join(profile_names())} (default imu500)")
    p.add_argument("--seed", type=_seed, default=0, metavar="N", help="random seed (default 0)")
    p.add_argument("--bit-flip-rate", type=_probability, default=0.0, metavar="R",
                   help="fraction of frames with one bit flipped (default 0)")
    p.add_argument("--drop-rate", type=_probability, default=0.0, metavar="R",
                   help="fraction of frames with one byte left out (default 0)")
    p.add_argument("--truncate-rate", type=_probability, default=0.0, metavar="R",
                   help="fraction of frames cut short (default 0)")
    p.add_argument("--pause-every", type=_nonneg_float, default=0.0, metavar="S",
                   help="a silence every S seconds (default 0: none)")
    p.add_argument("--pause-s", type=_nonneg_float, default=0.0, metavar="S", help="length of each silence [s]")
    p.add_argument("--duration", type=_positive_float, metavar="S", help="stream length [s] (default: until killed)")
    p.add_argument("--json", action="store_true", help="at the end, print the counters as one JSON line on stdout")
    p.set_defaults(func=_cmd_emulate)

    p = sub.add_parser("demo", help="run the main demo and write its figures",
                       description="The main demo (see the README quick start).")
    p.add_argument("-o", "--output-dir", default="out/demo", metavar="DIR", help="where figures go (default out/demo)")
    p.add_argument("--seed", type=_seed, default=2025, metavar="N", help="random seed (default 2025)")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``fogcompass`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    prog = f"fogcompass {args.command}"
    try:
        return int(args.func(args) or 0)
    except (CliError, DataFileError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # a backstop: sizes from the command line are checked against budgets first
        print(f"{prog}: error: out of memory ({exc or 'the arguments ask for more than this machine has'})",
              file=sys.stderr)
        return 2
    except OverflowError as exc:  # a backstop, like MemoryError
        print(f"{prog}: error: a number out of range ({exc})", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into a pager or head that closed early
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - silence the interpreter's final flush
        except OSError:
            pass
        return 141
    except OSError as exc:
        name = exc.filename if exc.filename is not None else ""
        print(f"{prog}: error: {name}{': ' if name else ''}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130

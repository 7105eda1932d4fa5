"""``fogcompass align``: the gyrocompass heading of a static record (or of an IMU on a turning table)."""

from __future__ import annotations

import math
import sys

from fogcompass.cli import CliError, latitude, positive_float, print_json
from fogcompass.model import estimators, site, units
from fogcompass.model.rotation import DEFAULT_BIAS_SIGMA


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "align", help="gyrocompass heading from a static record (or one on a turning table)",
        description="Static gyrocompass alignment: levelling from the accelerometers, Earth-rate components by the "
                    "chosen estimator, heading by atan2 (two-axis) or acos (the paper's eq. 9). Prints heading_deg, "
                    "heading_sigma_deg, pitch_deg, roll_deg, aligned, method, formula (and the error when FILE.json "
                    "gives the true heading).  A column table_angle_deg is the IMU's angle on a table turning "
                    "about the vehicle's down axis at each row's time_s [deg, clockwise seen from above, 0 = the "
                    "vehicle's forward mark; any finite value, the encoder's reading mod 360 say]: --method indexed "
                    "needs it (the Earth rate and the gyro bias jointly, the table rate from the angle's change "
                    "between rows); the static methods take it when it is constant; heading_deg is then the "
                    "vehicle's (the table's zero mark).",
        epilog="Example: 'fogcompass align rot.csv --latitude 21.0278 --method indexed' on a record of "
               "'fogcompass simulate ... --table continuous' prints the vehicle heading, its sigma from the "
               "filter's covariance and, from rot.json, the true vehicle heading and the error.")
    p.add_argument("file", metavar="FILE.csv",
                   help="data file with time_s, gyro_{x,y,z}_deg_h, accel_{x,y,z}_m_s2 (and table_angle_deg)")
    p.add_argument("--latitude", required=True, type=latitude, metavar="DEG", help="site latitude [deg]")
    p.add_argument("--method", default="best", choices=estimators.names(table=None),
                   help="estimator (default best); indexed: the turning-table GLS, needs the column "
                        "table_angle_deg and a noise prior")
    p.add_argument("--formula", default="atan2", choices=["atan2", "acos"], help="heading formula (default atan2)")
    p.add_argument("--duration", type=positive_float, metavar="S",
                   help="alignment time from power-on [s] (default all)")
    p.add_argument("--noise-profile", metavar="NAME",
                   help="noise prior for sigma and the filters: a profile name or 'none' (default: the sidecar's "
                        "profile if FILE.json exists, else none)")
    p.add_deprecated_alias("--profile", "--noise-profile")
    p.add_argument("--settling", type=positive_float, metavar="S",
                   help=f"filter settling time [s], at most the alignment time (default {site.SETTLING_S:g})")
    p.add_argument("--required-accuracy", type=positive_float, metavar="DEG",
                   help="heading requirement [deg] (default 0.3 * sec(latitude))")
    p.add_argument("--bias-prior", type=positive_float, metavar="DEG_H",
                   help="prior 1-sigma of each horizontal gyro bias of --method indexed [deg/h] (default "
                        f"{DEFAULT_BIAS_SIGMA / units.DEG_PER_H:g})")
    p.add_argument("--json", action="store_true", help="write one JSON object to stdout")
    p.set_defaults(func=run)


def imu_arrays(data, path):
    """Gyro [rad/s] and accelerometer [m/s^2] samples of a data file, each of shape (n, 3)."""
    import numpy as np

    from fogcompass.model.signals import ACCEL_NAMES, GYRO_NAMES, IMU_NAMES

    missing = [c for c in IMU_NAMES if c not in data.columns]
    if missing:
        raise CliError(f"{path}: missing column(s) {', '.join(missing)}; columns are {', '.join(data.columns)}")
    gyro = np.column_stack([data.columns[c] for c in GYRO_NAMES]) * units.DEG_PER_H
    accel = np.column_stack([data.columns[c] for c in ACCEL_NAMES])
    return gyro, accel


def table_angle(data, path, method: str):
    """The column ``table_angle_deg`` of a data file as angles [rad], shape (n,); None if the file has none.

    Raises
    ------
    CliError
        If ``method`` needs the column (``indexed``) and the file has none, naming the file and the column.
    """
    import numpy as np

    from fogcompass.model.signals import TABLE_ANGLE

    if TABLE_ANGLE.name in data.columns:
        return np.radians(data.columns[TABLE_ANGLE.name])
    if estimators.get(method).table:
        raise CliError(f"{path}: --method {method} needs the column {TABLE_ANGLE.name} ({TABLE_ANGLE.description} "
                       f"[deg]); columns are {', '.join(data.columns)}")
    return None


def align_indexed(gyro, accel, theta, sample_rate_hz: float, config, duration_s: float, bias_sigma: float):
    """:func:`fogcompass.model.gyrocompass.align`'s ``indexed`` alignment, with the bias prior ``bias_sigma``
    [rad/s]: :class:`~fogcompass.model.rotation.IndexedGyrocompass` fed the first ``duration_s`` [s] sample by
    sample (the table rate from the angle's change between samples)."""
    from fogcompass.model.rotation import IndexedGyrocompass

    n = int(round(duration_s * sample_rate_hz))
    if n < 4:
        raise CliError(f"--duration {duration_s:g} s is {n} sample(s) at {sample_rate_hz:g} Hz; method indexed needs "
                       "at least 4")
    stream = IndexedGyrocompass(config, sample_rate_hz, bias_sigma=bias_sigma, initial_angle=float(theta[0]))
    stream.push(gyro[:n], accel[:n], theta[:n])
    return stream.result()


def alignment_dict(res, noise_prior, true_heading_deg=None) -> dict:
    """An :class:`~fogcompass.model.gyrocompass.Alignment` in the command's units (deg, deg/h), JSON-able.

    ``noise_prior`` is the name of the noise profile used as the prior (or None); with ``true_heading_deg``
    [deg] the heading error, wrapped into [-180, 180) deg, is added.
    """
    from fogcompass.model.angles import wrap_deg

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
        "noise_prior": noise_prior or None,
        "static": res.static,
        "earth_rate_estimate_deg_h": (res.rate / units.DEG_PER_H).tolist(),
        "notes": list(res.warnings),
    }
    if res.acos is not None:
        out["acos_candidates_deg"] = [math.degrees(c) for c in res.acos.candidates]
        out["acos_error_gain"] = res.acos.gain
    if true_heading_deg is not None:
        out["true_heading_deg"] = true_heading_deg
        out["heading_error_deg"] = wrap_deg(out["heading_deg"] - true_heading_deg)
    return out


def _print_text(res, out) -> None:
    for key in ("heading_deg", "heading_sigma_deg", "pitch_deg", "roll_deg", "aligned", "method", "formula"):
        v = out[key]
        print(f"{key:<18} {v:.4f}" if isinstance(v, float) else f"{key:<18} {v}")
    print(f"{'duration_s':<18} {res.duration_s:g}   (required accuracy {out['required_accuracy_deg']:.4f} deg, "
          f"noise prior {out['noise_prior']})")
    if res.acos is not None:
        c = out["acos_candidates_deg"]
        print(f"{'acos':<18} candidates {c[0]:.3f} / {c[1]:.3f} deg, x-gyro error gain 1/|sin psi| = "
              f"{res.acos.gain:.3g}")
    if "bias_prior_deg_h" in out:
        print(f"{'bias_prior_deg_h':<18} {out['bias_prior_deg_h']:g}   (prior 1-sigma of each horizontal gyro bias)")
    if "true_heading_deg" in out:
        print(f"{'true_heading_deg':<18} {out['true_heading_deg']:g}   error {out['heading_error_deg']:+.4f} deg")
    for note in res.warnings:
        print(f"note: {note}")


def run(args) -> int:
    import warnings

    from fogcompass.datafile import read_csv, read_sidecar, sidecar_path
    from fogcompass.model.gyrocompass import GyrocompassConfig, MotionWarning, align
    from fogcompass.model.noise import get_profile

    indexed = estimators.get(args.method).table
    if args.bias_prior is not None and not indexed:
        raise CliError(f"--bias-prior is an option of --method indexed, not of --method {args.method} (the static "
                       "methods take the bias terms from the noise prior)")
    data = read_csv(args.file, min_rows=10)
    gyro, accel = imu_arrays(data, args.file)
    theta = table_angle(data, args.file, args.method)
    side = read_sidecar(args.file)
    profile_name = args.noise_profile or side.get("profile")
    prior = None
    accel_sigma = 0.0
    if profile_name and profile_name != "none":
        try:
            prof = get_profile(profile_name)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        prior = prof.gyro[0]
        accel_sigma = max(a.bias_sigma_m_s2 for a in prof.accel)
    elif indexed:
        raise CliError(f"--method {args.method} needs a noise prior to design its filter: give --noise-profile NAME "
                       f"(or a sidecar {sidecar_path(args.file)} naming its profile)")
    duration = args.duration if args.duration is not None else len(data) / data.sample_rate_hz
    if duration * data.sample_rate_hz > len(data) + 0.5:
        raise CliError(f"--duration {duration:g} s is longer than the record ({len(data) / data.sample_rate_hz:g} s)")
    if args.settling is not None and not args.settling <= duration + 0.5 / data.sample_rate_hz:  # 1e308: no int()
        raise CliError(f"--settling {args.settling:g} s is longer than the alignment time ({duration:g} s): the "
                       f"filters would never settle; give --settling {duration:g} or less")
    try:
        cfg = GyrocompassConfig(
            latitude=args.latitude * units.DEG, method=args.method, formula=args.formula, noise=prior,
            accel_bias_sigma=accel_sigma, settling_s=site.SETTLING_S if args.settling is None else args.settling,
            required_accuracy=None if args.required_accuracy is None else args.required_accuracy * units.DEG,
        )
    except ValueError as exc:
        raise CliError(str(exc)) from None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", MotionWarning)
            if indexed:
                bias = DEFAULT_BIAS_SIGMA if args.bias_prior is None else args.bias_prior * units.DEG_PER_H
                res = align_indexed(gyro, accel, theta, data.sample_rate_hz, cfg, duration, bias)
            else:
                res = align(gyro, accel, data.sample_rate_hz, cfg, duration, table_angle=theta)
    except ValueError as exc:  # a record that does not fit the method (a turning table for a static one, say)
        raise CliError(f"{args.file}: {exc}" if theta is not None else str(exc)) from None
    for w in caught:
        print(f"fogcompass align: warning: {w.message}", file=sys.stderr)
    # the vehicle's heading with a table (simulate's sidecar); checked by read_sidecar: a finite number
    truth = side.get("true_attitude_deg", {}).get("heading")
    out = alignment_dict(res, profile_name, truth)
    if indexed:
        out["bias_prior_deg_h"] = bias / units.DEG_PER_H
    if args.json:
        print_json(out, blank_line=True)
        return 0
    _print_text(res, out)
    return 0

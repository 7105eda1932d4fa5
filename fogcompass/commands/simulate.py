"""``fogcompass simulate``: a static FOG IMU record as CSV with its JSON sidecar."""

from __future__ import annotations

import shutil
from pathlib import Path

from fogcompass import __version__
from fogcompass.cli import CliError, angle, latitude, positive_float, seed
from fogcompass.datafile import DataFileError
from fogcompass.model import units

#: bytes per row of a simulated IMU CSV at %.17g (7 columns of up to 24 characters), for the disk check
_CSV_ROW_BYTES = 7 * 24


def add_parser(subparsers) -> None:
    from fogcompass.model.noise import profile_names

    p = subparsers.add_parser("simulate", help="simulate a static FOG IMU record to CSV",
                              description="Simulate the output of a static FOG IMU and write it as CSV "
                                          "(time_s, gyro_{x,y,z}_deg_h, accel_{x,y,z}_m_s2) with a JSON sidecar "
                                          "FILE.json.")
    p.add_argument("--noise-profile", required=True, metavar="NAME",
                   help=f"noise profile: {', '.join(profile_names())}")
    p.add_deprecated_alias("--profile", "--noise-profile")
    p.add_argument("--duration", required=True, type=positive_float, metavar="S", help="record length [s]")
    p.add_argument("--rate", required=True, type=positive_float, metavar="HZ", help="sample rate [Hz]")
    p.add_argument("--latitude", required=True, type=latitude, metavar="DEG", help="site latitude [deg]")
    p.add_argument("--heading", required=True, type=angle, metavar="DEG",
                   help="true heading, clockwise from north [deg]")
    p.add_argument("--pitch", type=angle, default=0.0, metavar="DEG", help="true pitch, nose up [deg] (default 0)")
    p.add_argument("--roll", type=angle, default=0.0, metavar="DEG",
                   help="true roll, right wing down [deg] (default 0)")
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="random seed (default 0)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.csv", help="output CSV file")
    p.set_defaults(func=run)


def _check_disk(path, rows: int, row_bytes: int, what: str) -> None:
    """Refuse a run whose output would not fit on the target's filesystem (estimated before any work)."""
    probe = Path(path).resolve().parent
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    need = rows * row_bytes
    if need > free:
        raise CliError(f"{what} is {rows:.3g} rows, about {need / 1e9:.3g} GB of CSV; {probe} has "
                       f"{free / 1e9:.3g} GB free")


def _metadata(args, profile):
    """The sidecar's contents for a record of ``rows`` rows (a function of the row count)."""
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
    return metadata


def run(args) -> int:
    from fogcompass.datafile import check_sidecar, write_imu_csv_chunks
    from fogcompass.model.noise import get_profile, simulate_static_chunks, static_samples

    try:
        profile = get_profile(args.noise_profile)
        n = static_samples(args.duration, args.rate)
        check_sidecar(args.output)
    except (ValueError, DataFileError) as exc:
        raise CliError(str(exc)) from None
    _check_disk(args.output, n, _CSV_ROW_BYTES, f"--duration {args.duration:g} s at --rate {args.rate:g} Hz")
    chunks = simulate_static_chunks(profile, duration_s=args.duration, sample_rate_hz=args.rate,
                                    latitude=args.latitude * units.DEG, heading=args.heading * units.DEG,
                                    pitch=args.pitch * units.DEG, roll=args.roll * units.DEG, rng=int(args.seed))
    try:
        out = write_imu_csv_chunks(args.output, ((c.time_s, c.gyro, c.accel) for c in chunks),
                                   _metadata(args, profile))
    except OSError as exc:
        raise CliError(f"{args.output}: cannot write ({exc.strerror or exc}); nothing was replaced") from None
    print(f"wrote {out} ({n} samples at {args.rate:g} Hz, profile {profile.name}, seed {args.seed}) "
          f"and {out.with_suffix('.json')}")
    return 0

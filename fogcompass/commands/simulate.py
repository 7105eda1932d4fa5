"""``fogcompass simulate``: a FOG IMU record (static, or on a turning table) as CSV with its JSON sidecar."""

from __future__ import annotations

import argparse
import math
import shutil
from pathlib import Path

from fogcompass import __version__
from fogcompass.cli import CliError, angle, finite_float, latitude, positive_float, positive_int, seed
from fogcompass.datafile import DataFileError
from fogcompass.model import signals, units
from fogcompass.model.table import TableKind, TableSchedule

#: bytes per cell of a simulated IMU CSV at %.17g (up to 24 characters), for the disk check
_CSV_CELL_BYTES = 24
#: bytes per row of a simulated IMU CSV (7 columns), for the disk check
_CSV_ROW_BYTES = 7 * _CSV_CELL_BYTES
#: the --table choices (a user schedule has no command-line form)
_TABLE_CHOICES = (TableKind.STATIC.value, TableKind.POSITIONS.value, TableKind.CONTINUOUS.value)
#: the table options and the --table each belongs to
_TABLE_OPTIONS = {"table_positions": ("--table-positions", TableKind.POSITIONS),
                  "dwell": ("--dwell", TableKind.POSITIONS),
                  "slew_rate": ("--slew-rate", TableKind.POSITIONS),
                  "table_rate": ("--table-rate", TableKind.CONTINUOUS)}


def _nonzero_float(text: str) -> float:
    """An argparse type: a finite number other than 0."""
    value = finite_float(text)
    if value == 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be non-zero (a table that does not turn is --table static)")
    return value


def add_parser(subparsers) -> None:
    from fogcompass.model.noise import profile_names

    default = TableSchedule()
    p = subparsers.add_parser(
        "simulate", help="simulate a static FOG IMU record (optionally on a turning table) to CSV",
        description="Simulate the output of a FOG IMU on a static vehicle and write it as CSV "
                    "(time_s, gyro_{x,y,z}_deg_h, accel_{x,y,z}_m_s2) with a JSON sidecar FILE.json.  With "
                    "--table positions or continuous the IMU turns on a table about the vehicle's down axis and "
                    "the CSV gains the column table_angle_deg: the table encoder's reading (mod 360) [deg, "
                    "clockwise seen from above, 0 = the vehicle's forward mark] at each row's time_s, the instant "
                    "the row's readings are simulated at; the sidecar's true attitude is then the vehicle's (the "
                    "heading 'fogcompass align --method indexed' reports).",
        epilog="Examples: 'fogcompass simulate --noise-profile imu500 --duration 150 --rate 100 --latitude 21.0278 "
               "--heading 30 --table continuous --table-rate 6 -o rot.csv' (a table turning at 6 deg/s); "
               "'... --table positions --table-positions 2 --dwell 60 --slew-rate 10 -o two.csv' (two positions "
               "0/180 deg, 60 s each, 10 deg/s peak slews).")
    p.add_argument("--noise-profile", required=True, metavar="NAME",
                   help=f"noise profile: {', '.join(profile_names())}")
    p.add_deprecated_alias("--profile", "--noise-profile")
    p.add_argument("--duration", required=True, type=positive_float, metavar="S", help="record length [s]")
    p.add_argument("--rate", required=True, type=positive_float, metavar="HZ", help="sample rate [Hz]")
    p.add_argument("--latitude", required=True, type=latitude, metavar="DEG", help="site latitude [deg]")
    p.add_argument("--heading", required=True, type=angle, metavar="DEG",
                   help="true heading of the vehicle (the table's zero mark), clockwise from north [deg]")
    p.add_argument("--pitch", type=angle, default=0.0, metavar="DEG", help="true pitch, nose up [deg] (default 0)")
    p.add_argument("--roll", type=angle, default=0.0, metavar="DEG",
                   help="true roll, right wing down [deg] (default 0)")
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="random seed (default 0)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.csv", help="output CSV file")
    t = p.add_argument_group("turning table", "the IMU on a table turning about the vehicle's down axis "
                                              "(angles clockwise seen from above, 0 at the vehicle's forward mark)")
    t.add_argument("--table", choices=_TABLE_CHOICES, default=TableKind.STATIC.value,
                   help="static: one position, no table_angle_deg column (default); positions: indexed "
                        "positions 0, 360/N, ... deg, turning the same way (a carousel); continuous: a constant "
                        "rotation rate")
    t.add_argument("--table-positions", type=positive_int, metavar="N",
                   help=f"number of equally spaced positions, 2..360, of --table positions (2: 0/180 deg, "
                        f"4: 0/90/180/270 deg; default {default.positions})")
    t.add_argument("--dwell", type=positive_float, metavar="S",
                   help=f"time held at each position of --table positions [s] (default {default.dwell_s:g})")
    t.add_argument("--slew-rate", type=positive_float, metavar="DEG_S",
                   help=f"peak table rate of the cosine-profile slews of --table positions [deg/s] "
                        f"(default {math.degrees(default.slew_rate):g})")
    t.add_argument("--table-rate", type=_nonzero_float, metavar="DEG_S",
                   help=f"table rate of --table continuous [deg/s], negative turns anticlockwise "
                        f"(default {math.degrees(default.rate):g})")
    p.set_defaults(func=run)


def table_schedule(args) -> TableSchedule | None:
    """The :class:`~fogcompass.model.table.TableSchedule` of the table options (None for ``--table static``).

    Raises
    ------
    CliError
        An option given that does not belong to the chosen ``--table`` (``--table-rate`` with ``--table
        positions``, say), or a value the schedule refuses (``--table-positions 1``).
    """
    kind = TableKind(args.table)
    for dest, (option, owner) in _TABLE_OPTIONS.items():
        if getattr(args, dest) is not None and owner is not kind:
            raise CliError(f"{option} {getattr(args, dest):g} is an option of --table {owner.value}, not of "
                           f"--table {kind.value}")
    if kind is TableKind.STATIC:
        return None
    default = TableSchedule()
    if kind is TableKind.POSITIONS:
        positions = default.positions if args.table_positions is None else args.table_positions
        if not 2 <= positions <= 360:
            raise CliError(f"--table-positions {positions}: expected 2..360 positions")
        return TableSchedule(kind, positions=positions,
                             dwell_s=default.dwell_s if args.dwell is None else args.dwell,
                             slew_rate=default.slew_rate if args.slew_rate is None else args.slew_rate * units.DEG)
    return TableSchedule(kind, rate=default.rate if args.table_rate is None else args.table_rate * units.DEG)


def encoder_reading_deg(table_angle):
    """The table encoder's reading [deg, 0 <= reading < 360] of unwrapped table angles [rad]."""
    import numpy as np

    deg = np.mod(np.degrees(table_angle), 360.0)
    deg[deg >= 360.0] = 0.0  # a tiny negative angle rounds to 360 in the modulo
    return deg


def _table_chunks(profile, schedule: TableSchedule, n: int, args, chunk: int = 65536):
    """The record of an IMU on a turning table on the static vehicle of ``args``, as chunks of ``(time_s,
    gyro [rad/s], accel [m/s^2], table angle [deg])`` of up to ``chunk`` samples (bounded memory).

    Each row's attitude, body rate and table angle are those at its ``time_s`` (the instant the readings are
    simulated at), so a reader taking the angle per row sees the angle the readings were made at.
    """
    import numpy as np

    from fogcompass.model.earth import ideal_imu
    from fogcompass.model.noise import ImuModel
    from fogcompass.model.platform import PlatformConfig, platform_motion

    config = PlatformConfig(heading=args.heading * units.DEG, pitch=args.pitch * units.DEG,
                            roll=args.roll * units.DEG, table=schedule)
    model = ImuModel(profile, args.rate, int(args.seed))
    lat = args.latitude * units.DEG
    while model.samples_generated < n:
        k = model.samples_generated
        t = (k + np.arange(min(chunk, n - k))) * model.dt  # the times ImuModel.generate gives these rows
        m = platform_motion(config, t)
        truth = ideal_imu(lat, m.roll, m.pitch, m.heading, m.body_rate)
        rec = model.generate(truth.gyro, truth.accel)
        yield rec.time_s, rec.gyro, rec.accel, encoder_reading_deg(m.table_angle)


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


def _table_metadata(args, schedule: TableSchedule) -> dict:
    """The sidecar's keys describing the table: which heading is the truth, and the schedule."""
    def deg(rad):  # [deg], without the last-bit residue of the deg -> rad -> deg round trip
        return round(math.degrees(rad), 12)

    table = {"mode": schedule.kind.value, "description": schedule.describe()}
    if schedule.kind is TableKind.POSITIONS:
        table.update(positions=schedule.positions, dwell_s=schedule.dwell_s, slew_rate_deg_s=deg(schedule.slew_rate),
                     slew_time_s=schedule.slew_time_s, position_step_deg=deg(schedule.step))
    else:
        table["rate_deg_s"] = deg(schedule.rate)
    return {
        "table": table,
        "true_vehicle_heading_deg": args.heading,
        "truth_frame": "true_attitude_deg is the vehicle's attitude (the table's zero mark); the IMU is turned on "
                       "it by table_angle_deg about the vehicle's down axis, so its own heading is the vehicle "
                       "heading plus the table angle (and its own roll and pitch change as the table turns)",
    }


def _metadata(args, profile, schedule: TableSchedule | None = None):
    """The sidecar's contents for a record of ``rows`` rows (a function of the row count)."""
    def metadata(rows):
        meta = {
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
        if schedule is not None:
            meta["columns"][signals.TABLE_ANGLE.name] = (f"{signals.TABLE_ANGLE.description}: the encoder "
                                                         "reading mod 360 at the row's time_s [deg]")
            meta.update(_table_metadata(args, schedule))
        return meta
    return metadata


def run(args) -> int:
    from fogcompass.datafile import check_sidecar, write_imu_csv_chunks
    from fogcompass.model.noise import get_profile, simulate_static_chunks, static_samples

    try:
        profile = get_profile(args.noise_profile)
        n = static_samples(args.duration, args.rate)
        check_sidecar(args.output)
        schedule = table_schedule(args)
    except (ValueError, DataFileError) as exc:
        raise CliError(str(exc)) from None
    extra = () if schedule is None else (signals.TABLE_ANGLE.name,)
    _check_disk(args.output, n, _CSV_ROW_BYTES + len(extra) * _CSV_CELL_BYTES,
                f"--duration {args.duration:g} s at --rate {args.rate:g} Hz")
    if schedule is None:
        chunks = ((c.time_s, c.gyro, c.accel) for c in simulate_static_chunks(
            profile, duration_s=args.duration, sample_rate_hz=args.rate, latitude=args.latitude * units.DEG,
            heading=args.heading * units.DEG, pitch=args.pitch * units.DEG, roll=args.roll * units.DEG,
            rng=int(args.seed)))
    else:
        chunks = _table_chunks(profile, schedule, n, args)
    try:
        out = write_imu_csv_chunks(args.output, chunks, _metadata(args, profile, schedule), extra_columns=extra)
    except OSError as exc:
        raise CliError(f"{args.output}: cannot write ({exc.strerror or exc}); nothing was replaced") from None
    table = "" if schedule is None else f", {schedule.describe()}"
    print(f"wrote {out} ({n} samples at {args.rate:g} Hz, profile {profile.name}, seed {args.seed}{table}) "
          f"and {out.with_suffix('.json')}")
    return 0

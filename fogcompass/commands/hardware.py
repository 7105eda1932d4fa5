"""``fogcompass record``, ``replay`` and ``emulate``: the serial side (:mod:`fogcompass.hw`)."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

from fogcompass import __version__
from fogcompass.cli import (CliError, angle, latitude, nonneg_float, positive_float, positive_int, print_json,
                            probability, refuse_overwriting_input, seed)
from fogcompass.model import site


# --- argument types ----------------------------------------------------------------------------
def frame_rate(text: str) -> float:
    """An argparse type: a nominal frame rate in 0.001 .. 1e6 Hz (the frame profiles' range)."""
    from fogcompass.hw.profiles import FRAME_RATE_RANGE_HZ

    value = positive_float(text)
    lo, hi = FRAME_RATE_RANGE_HZ
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"{text!r} is outside {lo:g} .. {hi:.0e} Hz (a nominal frame rate)"
                                         .replace("e+0", "e"))
    return value


def baud_rate(text: str) -> int:
    """An argparse type: a baud rate, 1 .. 1e8."""
    from fogcompass.hw.profiles import MAX_BAUD

    value = positive_int(text)
    if value > MAX_BAUD:
        raise argparse.ArgumentTypeError(f"{text!r} is above {MAX_BAUD} (a serial baud rate)")
    return value


def emulator_rate(text: str) -> float:
    """An argparse type: a frame rate the emulator can keep [Hz]."""
    from fogcompass.hw.emulator import MAX_RATE_HZ

    value = positive_float(text)
    if value > MAX_RATE_HZ:
        raise argparse.ArgumentTypeError(f"{text!r} is above the emulator's {MAX_RATE_HZ:g} Hz limit")
    return value


def _add_frame_profile(p, required: bool, help: str) -> None:
    p.add_argument("--frame-profile", required=required, metavar="P", help=help)
    p.add_deprecated_alias("--profile", "--frame-profile")


def add_parser(subparsers) -> None:
    from fogcompass.model.noise import profile_names

    p = subparsers.add_parser("record", help="record a serial IMU stream losslessly (raw bytes + receive times)",
                              description="Record every byte read from a serial port, with receive times, to a "
                                          "recording file (format: fogcompass.hw.recorder), decoding it on the way "
                                          "for a live progress line (frames, rate, errors) on stderr. Ends after "
                                          "--duration or on Ctrl-C/SIGTERM; a killed recording stays readable up to "
                                          "its last complete record. Exit status 0: recorded without a break; 1: "
                                          "recorded, but the port was lost on the way (the file holds every byte "
                                          "received, with a gap), or the recording stopped early (a full disk: the "
                                          "file holds what was received before); 2: nothing recorded (bad "
                                          "arguments, the port "
                                          "cannot be opened, FILE exists).")
    p.add_argument("--port", required=True, metavar="URL",
                   help="serial port: a device path (/dev/ttyUSB0), a pty, or a pyserial URL (socket://host:port)")
    _add_frame_profile(p, True, "frame profile: a built-in name or a .toml file")
    p.add_argument("--duration", type=positive_float, metavar="S", help="record length [s] (default: until Ctrl-C)")
    p.add_argument("--baud", type=baud_rate, metavar="B", help="baud rate (default: the profile's)")
    p.add_argument("--timeout", type=positive_float, metavar="S",
                   help="silence after which the port counts as silent [s] (default: the profile's)")
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="recording file to write (a new file; see --overwrite, --append)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing FILE: the new recording goes to a temporary file beside it and replaces "
                        "FILE when recording ends (the old one survives a failure or a kill)")
    p.add_argument("--append", action="store_true",
                   help="append to an existing recording of the same profile (a new segment: its receive times "
                        "continue the file)")
    p.set_defaults(func=run_record)

    p = subparsers.add_parser("replay", help="decode a recording into an IMU data file (CSV)",
                              description="Decode a recording (fogcompass record) and write time_s, "
                                          "gyro_{x,y,z}_deg_h, accel_{x,y,z}_m_s2 and receive_time_s. Delta "
                                          "angles/velocities become rates by the nominal data rate; time_s is the "
                                          "frame index (lost frames keep their slot) over the nominal rate; "
                                          "receive_time_s counts from the recording start.")
    p.add_argument("file", metavar="FILE", help="recording file")
    _add_frame_profile(p, False, "frame profile (default: the one named in the recording)")
    p.add_argument("--rate", type=frame_rate, metavar="HZ",
                   help="nominal data rate [Hz], 0.001 to 1e6 (default: the profile's)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="output CSV file")
    p.add_argument("--allow-partial", action="store_true",
                   help="replay a recording with corrupt or cut-off bytes (skipped, and reported) instead of "
                        "refusing it")
    p.set_defaults(func=run_replay)

    p = subparsers.add_parser("emulate", help="emulate a static IMU streaming frames in real time on a pseudo-terminal",
                              description="Stream frames of a static IMU (the noise model at the given attitude) in "
                                          "real time, with optional fault injection. With --pty the slave path of a "
                                          "new pseudo-terminal is printed on the first line of stdout; point a "
                                          "reader at it (e.g. FogImu source = serial:<path>?frame_profile=P). Streams "
                                          "until --duration or Ctrl-C/SIGTERM, then prints a summary on stderr.")
    _add_frame_profile(p, True, "frame profile: a built-in name or a .toml file")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--pty", action="store_true", help="open a pseudo-terminal and print its path")
    where.add_argument("--port", metavar="URL", help="write to this serial port / pyserial URL instead (real hardware)")
    p.add_argument("--rate", type=emulator_rate, metavar="HZ",
                   help="frame rate [Hz], at most 100000 (default: the profile's)")
    p.add_argument("--heading", type=angle, default=0.0, metavar="DEG", help="true heading [deg] (default 0)")
    p.add_argument("--pitch", type=angle, default=0.0, metavar="DEG", help="true pitch [deg] (default 0)")
    p.add_argument("--roll", type=angle, default=0.0, metavar="DEG", help="true roll [deg] (default 0)")
    p.add_argument("--latitude", type=latitude, default=site.LATITUDE_DEG, metavar="DEG",
                   help=f"latitude [deg] (default {site.LATITUDE_DEG:g})")
    p.add_argument("--noise-profile", default=site.NOISE_PROFILE, metavar="NAME",
                   help=f"noise profile: {', '.join(profile_names())} (default {site.NOISE_PROFILE})")
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="random seed (default 0)")
    p.add_argument("--bit-flip-rate", type=probability, default=0.0, metavar="R",
                   help="fraction of frames with one bit flipped (default 0)")
    p.add_argument("--drop-rate", type=probability, default=0.0, metavar="R",
                   help="fraction of frames with one byte left out (default 0)")
    p.add_argument("--truncate-rate", type=probability, default=0.0, metavar="R",
                   help="fraction of frames cut short (default 0)")
    p.add_argument("--pause-every", type=nonneg_float, default=0.0, metavar="S",
                   help="a silence every S seconds (default 0: none)")
    p.add_argument("--pause-s", type=nonneg_float, default=0.0, metavar="S", help="length of each silence [s]")
    p.add_argument("--duration", type=positive_float, metavar="S", help="stream length [s] (default: until killed)")
    p.add_argument("--json", action="store_true", help="at the end, print the counters as one JSON line on stdout")
    p.set_defaults(func=run_emulate)


# --- shared --------------------------------------------------------------------------------------
def _load_frame_profile(name):
    from fogcompass.hw.profiles import load_profile

    try:
        return load_profile(name)
    except ValueError as exc:  # ProfileError
        raise CliError(str(exc)) from None


class StopFlag:
    """SIGINT/SIGTERM set ``event`` (a :class:`threading.Event`; and call ``on_stop``) instead of killing the command; the previous
    handlers are restored on exit."""

    def __init__(self, on_stop=None):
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


# --- the commands -------------------------------------------------------------------------------
def run_record(args) -> int:
    from fogcompass.console import StatusLine
    from fogcompass.hw.reader import HardwareError
    from fogcompass.hw.recorder import RecordingStopped, record_port

    profile = _load_frame_profile(args.frame_profile)
    out = Path(args.output)
    if args.overwrite and args.append:
        raise CliError("--overwrite and --append exclude each other")
    mode = "w" if args.overwrite else "a" if args.append else "x"
    line = StatusLine()

    def show(p):
        st = p.stats
        line.update(f"recording {out.name}: {p.elapsed_s:7.1f} s  {p.frames} frames  {p.frames_per_s:8.1f} frames/s  "
                    f"{st.bytes_read} bytes  errors: {st.checksum_failures} checksum, "
                    f"{st.frames_dropped} dropped, {st.ascii_errors} ascii  port {st.status.value}")

    try:
        with StopFlag() as stop:
            res = record_port(args.port, profile, out, mode=mode, duration_s=args.duration, baud=args.baud,
                              timeout_s=args.timeout, stop=stop.event, progress=show,
                              metadata={"generator": f"fogcompass {__version__} record",
                                        "profile_source": str(args.frame_profile)})
    except RecordingStopped as exc:
        line.done()
        r = exc.recording
        print(f"fogcompass record: error: {exc}", file=sys.stderr)
        print(f"fogcompass record: {r.path} holds {r.records} records, {r.data_bytes} bytes received before the "
              "recording stopped" + (f" (a cut last record of {r.truncated_bytes} bytes is left out on replay)"
                                     if r.truncated_bytes else ""), file=sys.stderr)
        return 1
    except (HardwareError, ValueError) as exc:
        raise CliError(str(exc)) from None
    finally:
        line.done()
    st, r, elapsed = res.stats, res.recording, res.elapsed_s
    print(f"wrote {out}: {r.records} records, {r.data_bytes} bytes in {elapsed:.1f} s (profile {profile.name}, "
          f"port {args.port})")
    print(f"  frames {st.frames} ({st.frames / max(elapsed, 1e-9):.1f} frames/s), checksum failures "
          f"{st.checksum_failures}, bytes skipped {st.bytes_skipped}, sequence gaps {st.sequence_gaps}, frames dropped "
          f"{st.frames_dropped}, ascii errors {st.ascii_errors}, reconnects {st.reconnects}"
          + (f", last port error: {st.last_error}" if st.last_error else ""))
    if res.port_lost:
        # everything that arrived is in the file, but the stream has a gap: say so, and exit 1
        print(f"fogcompass record: warning: the port was lost during the recording ({st.reconnects} reconnect(s); "
              f"{st.last_error or 'no data'}): {out} holds every byte received, with a gap", file=sys.stderr)
        return 1
    return 0


def run_replay(args) -> int:
    from fogcompass.hw.reader import HardwareError
    from fogcompass.hw.recorder import replay_record

    refuse_overwriting_input(args.output, "-o", ("recording", args.file))
    try:
        res = replay_record(args.file, args.output, profile=args.frame_profile, rate_hz=args.rate,
                            allow_partial=args.allow_partial)
    except (HardwareError, ValueError) as exc:
        raise CliError(str(exc)) from None
    rec, st, rate = res.recording, res.stats, res.rate_hz
    print(f"wrote {args.output}: {res.frames} frames of {res.profile.name} at a nominal {rate:g} Hz from {args.file} "
          f"({rec.records} records, {rec.data_bytes} bytes" + (f"; left out: {rec.describe_loss()}" if rec.partial
                                                               else "") + ")")
    print(f"  time_s = frame index / {rate:g} Hz (lost frames keep their slot); receive_time_s from the recording "
          "start")
    print(f"  checksum failures {st.checksum_failures}, bytes skipped {st.bytes_skipped}, sequence gaps "
          f"{st.sequence_gaps}, frames dropped {st.frames_dropped} (counter) / {res.frames_lost} (counter and "
          f"clock), ascii errors {st.ascii_errors}, frames with bad status {res.bad_status}")
    return 0


def run_emulate(args) -> int:
    from fogcompass.hw.emulator import Emulator, FaultConfig
    from fogcompass.hw.reader import HardwareError

    profile = _load_frame_profile(args.frame_profile)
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
        with StopFlag(on_stop=em.request_stop):
            print(name, flush=True)
            em.run(duration_s=args.duration)
    except HardwareError as exc:
        raise CliError(str(exc)) from None
    finally:
        c = em.counters
        em.close()
    if args.json:
        print_json(dict(c.as_dict(), port=name, profile=profile.name, rate_hz=em.rate_hz,
                        noise_profile=args.noise_profile, seed=args.seed), flush=True)
    print(f"fogcompass emulate: {c.frames_generated} frames of {profile.name} at {em.rate_hz:g} Hz in "
          f"{c.elapsed_s:.1f} s on {name}: {c.bytes_written} bytes written, {c.bit_flips} bit flips, "
          f"{c.dropped_bytes} dropped bytes, {c.truncated_frames} truncated, {c.pauses} pauses "
          f"({c.frames_paused} frames silent), {c.bytes_discarded} bytes not taken by the port", file=sys.stderr)
    return 0

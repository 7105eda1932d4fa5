"""The ``fogcompass`` command line.

Every sub-command has ``--help``.  Bad arguments or unusable input files end
with exit status 2 and one line on stderr (``fogcompass <command>: error: ...``),
never a traceback.  Rates are in deg/h, angles in deg, accelerations in m/s^2
and noise terms in IEEE Std 952 units on the command line and in files.

This module holds what the commands share: the parser, the argument types, the
output helpers and the error handling of :func:`main`.  Each command lives in
:mod:`fogcompass.commands` (``add_parser`` and a handler that checks the
arguments, calls one library function and prints its result).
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
from fogcompass.datafile import DataFileError, read_csv

__all__ = ["main", "build_parser", "CliError"]


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse parser whose errors are one line and exit status 2, with deprecated option aliases.

    An alias (:meth:`add_deprecated_alias`) is accepted in place of its option, hidden from ``--help``, and
    warned about on stderr (one line, once per command line).  It is rewritten to the option before
    argparse sees the arguments, so a required option stays required (and shown so in the usage) while the
    alias satisfies it.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._aliases = {}

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")

    def add_deprecated_alias(self, alias: str, option: str) -> None:
        """Accept ``alias`` (e.g. ``--profile``) as a deprecated spelling of ``option`` (``--noise-profile``)."""
        self._aliases[alias] = option

    def parse_known_args(self, args=None, namespace=None):
        if self._aliases and args is not None:
            args = self._rewrite_aliases(list(args))
        return super().parse_known_args(args, namespace)

    def _rewrite_aliases(self, args: list) -> list:
        out, warned = [], set()
        for i, arg in enumerate(args):
            if arg == "--":
                return out + args[i:]
            name, eq, value = arg.partition("=")
            option = self._aliases.get(name)
            if option is None:
                out.append(arg)
                continue
            if name not in warned:
                print(f"fogcompass: {name} is deprecated here, use {option}", file=sys.stderr)
                warned.add(name)
            out.append(option + eq + value)
        return out


# --- argument types ---------------------------------------------------------------------------
def finite_float(text: str) -> float:
    """An argparse type: a finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def nonneg_float(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def probability(text: str) -> float:
    """An argparse type: a probability in [0, 1]."""
    value = finite_float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a probability in [0, 1]")
    return value


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value


def nonneg_int(text: str) -> int:
    """An argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def seed(text: str) -> int:
    """An argparse type: a random seed in 0 .. 2**64-1."""
    value = nonneg_int(text)
    if value >= 2**64:
        raise argparse.ArgumentTypeError(f"{text!r} is not a seed in 0 .. 2**64-1")
    return value


def degrees_within(limit: float):
    """An argparse type: a finite angle in [-limit, limit] deg."""
    def parse(text: str) -> float:
        value = finite_float(text)
        if not -limit <= value <= limit:
            raise argparse.ArgumentTypeError(f"{text!r} is outside [-{limit:g}, {limit:g}] deg")
        return value
    return parse


#: an angle [deg] within one turn either way; a latitude [deg]
angle = degrees_within(360.0)
latitude = degrees_within(90.0)


# --- inputs and outputs -----------------------------------------------------------------------
def read_column(path, column):
    """The data file ``path`` (at least 10 rows) and its column ``column``."""
    data = read_csv(path, required=(column,), min_rows=10)
    return data, data.column(column)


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


def print_json(out, flush: bool = False, blank_line: bool = False) -> None:
    """Print ``out`` as one line of strict JSON (non-finite numbers as null), with ``blank_line`` one more
    line end after it."""
    print(json.dumps(_json_safe(out), allow_nan=False), flush=flush)
    if blank_line:
        sys.stdout.write("\n")


def _same_file(a, b) -> bool:
    """True if the paths name one file (or would: the same resolved path)."""
    try:
        if Path(a).resolve() == Path(b).resolve():
            return True
        return Path(a).exists() and Path(b).exists() and os.path.samefile(a, b)
    except OSError:
        return False


def refuse_overwriting_input(output, option: str, *inputs) -> None:
    """A CliError if ``output`` is one of the input files (writing it would destroy the data it comes from).

    ``inputs`` are ``(what, path)`` pairs; a None path is skipped.
    """
    for what, path in inputs:
        if path is not None and _same_file(output, path):
            raise CliError(f"{option} {output}: is the {what} {path}; writing it would destroy the input -- name "
                           "another output file")


def output_dir(path, option: str) -> Path:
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


# --- parser and entry point -------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``fogcompass``: every sub-command of :mod:`fogcompass.commands`."""
    from fogcompass.commands import add_parsers

    parser = _Parser(
        prog="fogcompass",
        description="FOG noise model, SWAKF/OKF filters and gyrocompass for rapid start-up.",
        epilog="Units: rates deg/h, angles deg, accelerations m/s^2, noise terms IEEE Std 952.",
    )
    parser.add_argument("--version", action="version", version=f"fogcompass {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    add_parsers(sub)
    return parser


class _Terminated(BaseException):
    """SIGTERM (a timeout, CI, docker stop) raised in the main thread: every ``finally`` and context manager runs, so
    temporary folders are removed and outputs stay whole, as for Ctrl-C."""


def _terminate_as_interrupt() -> None:
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return

    def handler(signum, frame):
        raise _Terminated()

    try:
        signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):  # not the main thread of the interpreter, or a platform without it
        pass


def _supervised() -> bool:
    from fogcompass.supervisor import WORKER_ENV

    return WORKER_ENV in os.environ


def main(argv=None) -> int:
    """Entry point of the ``fogcompass`` console script; returns the exit status.

    From the console (``argv`` None), ``cosim`` runs in a supervised child process (:mod:`fogcompass.supervisor`):
    an FMU that crashes or holds a call cannot take the command down silently or hold off Ctrl-C."""
    if argv is None:
        from fogcompass import supervisor

        if supervisor.wanted(sys.argv[1:]):
            return supervisor.run_supervised(sys.argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    prog = f"fogcompass {args.command}"
    _terminate_as_interrupt()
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
        if not _supervised():  # else the supervising process says where the run stopped
            print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except _Terminated:
        if not _supervised():
            print(f"{prog}: terminated (SIGTERM); temporary files removed", file=sys.stderr)
        return 143

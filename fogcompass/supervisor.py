"""``fogcompass cosim`` in a child process: an FMU that crashes or hangs cannot take the command down with it.

The FMUs of a system file are code from anywhere.  Run in the command's own process, a segfault in one of them ends
the command with no word on stderr and its temporary folders left behind, and a step of 1e7 samples inside one C
call holds off Ctrl-C until the call returns.  So the console command runs the co-simulation in a child process
(the same command line, with :data:`WORKER_ENV` set) and supervises it:

* the child's temporary files go to a private folder (its ``TMPDIR``) that the parent removes whatever happens;
* the child marks each FMU call in a shared file (:mod:`fogcompass.calltrace`), so a child killed by a signal is
  reported by component, call and step: ``component 'imu' crashed (SIGSEGV) in fmi2Instantiate``, exit 1;
* Ctrl-C (SIGINT) and SIGTERM are passed to the child, which stops after the FMU call in progress (silently: the
  parent says where the run stopped); a child still busy :data:`GRACE_S` later, or still starting up, is killed,
  so the command ends within a second whatever the FMUs do (exit 130 or 143; nothing is written, an existing output
  file stays as it was, a half-written ``.part`` file of it is removed);
* the child dies with the parent (Linux: ``PR_SET_PDEATHSIG``), and is its own process group, so a Ctrl-C at the
  terminal reaches it once, through the parent.

stdin, stdout and stderr are the parent's: the child's messages and progress appear as they are written.
Only the console command is supervised (:func:`fogcompass.cli.main` called with no arguments, on POSIX); a call of
``main([...])`` from Python, or the library's :func:`fogcompass.fmu.cosim.run_system`, runs in the calling process.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fogcompass.calltrace import create_trace, read_trace

__all__ = ["WORKER_ENV", "GRACE_S", "wanted", "run_supervised", "note_output"]

#: set in the child's environment to the trace file: the child runs the command itself
WORKER_ENV = "FOGCOMPASS_COSIM_TRACE"
#: how long a child may take to stop after SIGINT / SIGTERM before it is killed [s]
GRACE_S = 0.5
#: exit status of a run whose child was killed by a signal it did not ask for (an FMU crashed)
CRASH_STATUS = 1
_OUTPUT_NOTE = "output"


def wanted(argv) -> bool:
    """Whether this command line is one to supervise: ``cosim`` from the console, on POSIX, not already the child."""
    return (bool(argv) and argv[0] == "cosim" and os.name == "posix" and WORKER_ENV not in os.environ
            and not any(a in ("-h", "--help") for a in argv[1:]))


def note_output(path) -> None:
    """In the child: tell the parent the output file (so that a ``.part`` of it left by a killed child is removed)."""
    trace = os.environ.get(WORKER_ENV)
    if trace and path:
        try:
            (Path(trace).parent / _OUTPUT_NOTE).write_text(os.path.abspath(path), encoding="utf-8")
        except OSError:
            pass


def _die_with_parent() -> None:  # pragma: no cover - runs in the forked child before exec
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _signal_name(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return f"signal {num}"


def _where(trace) -> str:
    if trace is None:
        return "before any FMU was loaded"
    text = f"in {trace['call']} of component {trace['component']!r}"
    if trace["step"] >= 0:
        text += f" (step {trace['step'] + 1}, t = {trace['t']:g} s)"
    return text


def _remove_parts(folder: Path, started: float) -> None:
    note = folder / _OUTPUT_NOTE
    try:
        out = Path(note.read_text(encoding="utf-8"))
    except OSError:
        return
    try:
        for part in out.parent.glob(f".{out.name}.*.part"):
            if part.is_file() and part.stat().st_mtime >= started - 1.0:
                part.unlink()
    except OSError:
        pass


def run_supervised(argv, prog: str = "fogcompass cosim") -> int:
    """Run ``fogcompass`` with ``argv`` in a supervised child process; its exit status (see the module docstring)."""
    started = time.time()
    folder = Path(tempfile.mkdtemp(prefix="fogcompass_run_"))
    trace = folder / "trace"
    create_trace(trace)
    env = dict(os.environ, **{WORKER_ENV: str(trace), "TMPDIR": str(folder)})
    received = []

    def on_signal(signum, frame):
        received.append((signum, time.monotonic()))

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        proc = subprocess.Popen([sys.executable, "-m", "fogcompass", *argv], env=env, process_group=0,
                                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
        forwarded = 0
        killed = False
        while True:
            try:
                rc = proc.wait(timeout=0.05)
                break
            except subprocess.TimeoutExpired:
                pass
            while forwarded < len(received):
                try:
                    if read_trace(trace) is None:  # still starting up: nothing of the run to stop gracefully
                        proc.kill()
                        killed = True
                    else:
                        proc.send_signal(received[forwarded][0])
                except ProcessLookupError:
                    pass
                forwarded += 1
            if received and not killed and time.monotonic() - received[0][1] > GRACE_S:
                proc.kill()
                killed = True
        last = read_trace(trace)
        if rc >= 0 and not killed and not received:
            return rc
        _remove_parts(folder, started)
        if received:
            signum = received[0][0]
            word = "interrupted" if signum == signal.SIGINT else f"terminated ({_signal_name(signum)})"
            print(f"{prog}: {word}: the run was stopped {_where(last)}; nothing written (an existing output file is "
                  "as it was); temporary files removed", file=sys.stderr)
            return 130 if signum == signal.SIGINT else 143
        print(f"{prog}: error: an FMU crashed the co-simulation ({_signal_name(-rc)}) {_where(last)}; nothing "
              "written; temporary files removed", file=sys.stderr)
        return CRASH_STATUS
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        shutil.rmtree(folder, ignore_errors=True)

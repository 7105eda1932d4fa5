"""Run a :class:`~fogcompass.fmu.cosim.SystemSpec` in the Open Simulation Platform's libcosim.

A second, independent co-simulation engine for the same system files
(:func:`fogcompass.fmu.cosim.chain_spec` or a parsed system file): libcosim [1]_
through its Python binding ``libcosimpy`` (optional extra ``fogcompass[cosim]``).
libcosim loads the FMUs with FMI Library, in this process; a pythonfmu FMU's
binary then finds the interpreter already initialised and runs its slave in it
(libcosim calls the FMUs from its worker threads; the FMU takes the GIL).

What it does: one execution with the spec's fixed ``step`` (libcosim counts time
in integer nanoseconds; the step must be a whole number of them), one local
slave per FMU (the .fmu file, instance name = alias), the ``set`` values as
initial values (typed from the model description read with
:func:`fmpy.read_model_description`: Real, Integer, Boolean, String; the text
forms of the system file are accepted), one libcosim connection per
``connect``, a last-value observer read after every step, and a time-series
observer for the values after initialisation (row 0).

Stepping: Jacobi, one step of delay per connection
--------------------------------------------------
libcosim's fixed-step algorithm (``fixed_step_algorithm::do_step``; libcosim
0.11.2 in libcosimpy 0.0.6) steps all slaves from t_k to t_k + h in parallel with the inputs they
already hold, and only then copies every connected output to its input.  So a
slave's step k (t_k -> t_k + h) sees its upstream outputs at t_k (after the
upstream's step k - 1, or after initialisation when k = 0), whereas our
Gauss-Seidel master (:mod:`fogcompass.fmu.cosim`) feeds it the upstream outputs
at t_k + h, produced in the same step.  Each connection therefore adds exactly
one communication step h of delay, and a chain of m connections m h
end to end: in Platform -> FogImu -> Gyrocompass the IMU's truth lags the
platform by h, and the Gyrocompass's sample sequence lags the IMU by h.

For the Gyrocompass this means: at its first step libcosim passes it the IMU's
outputs after initialisation (FogImu computes no sample before its first step:
gyro 0, accel 0, ``samples_in_step = 0``); the Gyrocompass skips a step whose
``samples_in_step`` is 0, so from then on it receives exactly the samples our
master gives it, one step later.  On a static platform (where the platform ->
IMU delay changes nothing) the samples are bit-identical, because the IMU's
random stream does not depend on its inputs, and libcosim's heading, sigma,
pitch and roll at t equal ours at t - h for every method
(``tests/test_libcosim.py``; measured bit for bit).  The same holds for any
Jacobi master, e.g. fmpy's container FMU (:mod:`fogcompass.fmu.container`).
(Before the ``samples_in_step`` input existed the Gyrocompass took those
initial zeros as a sample: 0.01 deg on ``best`` but up to 0.35 deg on ``swakf``.)

A turning table follows the same rule since the encoder travels with the samples:
the chain connects ``platform.table_angle_deg -> imu.table_encoder_deg`` and
``imu.table_angle_deg -> compass.table_angle_deg``
(``fogcompass.fmu.cosim.CHAIN_CONNECTIONS``), the FogImu passing its encoder
input on as an output at the start of every step, so angle and samples cross the
same two connections and a Jacobi master delays them alike.  What remains is the
one-step delay of the whole data path (the IMU sees the platform one step late, so
the table turns one step later against the noise stream, and the Gyrocompass has
one block fewer at the end): measured in libcosim (native FMUs, imu500, continuous
rotation at 6 deg/s, method ``indexed``, h = 1 s, 180 s, seed 21) a heading error
of -0.117 deg (sigma 0.268 deg) against -0.120 deg (sigma 0.267 deg) in our master,
and over seeds 0..9 at most 0.10 deg from our master's (0.04 deg at 2 deg/s);
fmpy's container gives libcosim's numbers bit for bit
(``tests/test_native_table.py``).  (With the encoder connected straight from the
Platform to the Gyrocompass, one connection against the samples' two, the
Gyrocompass got each block's angle one step before its samples: -6.1 deg at
6 deg/s and h = 1 s, -2.1 deg at 2 deg/s, -0.70 deg at 6 deg/s and h = 0.1 s.)

Failures, and why the run is isolated by default
------------------------------------------------
libcosim runs an FMU's initialisation (``fmi2SetupExperiment`` ..
``fmi2ExitInitializationMode``) as tasks of its worker-thread pool without a
``try``/``catch`` (``fixed_step_algorithm::initialize``; only ``do_step``
wraps its tasks), so an FMU that reports fmi2Error or fmi2Fatal there -- our
slaves do for every bad parameter, e.g. ``compass.method = bogus`` -- throws a
``cosim::error`` out of a worker thread and the process ends in
``std::terminate`` (SIGABRT, no Python traceback).  Failures in ``doStep`` are
caught by libcosim and come back here as a :class:`~fogcompass.fmu.cosim.CosimError`.

A second hazard is pythonfmu's own: with the stock pythonfmu binary
(``build_fmus(binary="pythonfmu")``) a Python exception in any FMU callback
runs ``handle_py_exception``, which releases the slave object, its class and
its message list (``cleanPyObject``) without clearing the pointers, and
``fmi2FreeInstance`` releases them again -- a double ``Py_DECREF`` that
corrupts the host interpreter's heap and crashes it later (seen here as a
segfault in an unrelated ``ast.parse``; our own fmpy master is hit the same
way).  Hence ``isolate=True`` (default) runs the execution in a child Python
process: an abort becomes a :class:`~fogcompass.fmu.cosim.CosimError` that quotes libcosim's log (it
contains the FMU's exception message), and a failed run's FMUs are released
there, after the error has been handed back.  ``isolate=False`` runs it in this
process (fast; safe as long as no FMU raises).

Row 0 (after initialisation) comes from libcosim's time-series observer, which
records Real and Integer variables only; Boolean variables are NaN in row 0
(libcosimpy offers no hook between initialisation and the first step).  String
variables are not recorded (as in our master).  FMU log messages go to
libcosim's console log (level ``log_level``), not into ``CosimResult.logs``.

References
----------
.. [1] Open Simulation Platform, libcosim, https://github.com/open-simulation-platform/libcosim,
   ``src/cosim/algorithm/fixed_step_algorithm.cpp`` (``initialize``, ``do_step``) and
   ``src/cosim/slave_simulator.cpp`` (``do_step``: set inputs, doStep, get outputs).
"""

from __future__ import annotations

import ctypes
import math
import os
import pickle
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from fogcompass.fmu.cosim import (NANOSECONDS_PER_SECOND, CosimError, CosimResult, SystemSpec, lookup_variable, to_ns,
                                   typed_value)
from fogcompass.model.sample_clock import step_count

__all__ = ["run_system_libcosim", "run_ssp_libcosim", "libcosim_version", "NANOSECONDS_PER_SECOND"]

_LOG_LEVELS = ("trace", "debug", "info", "warning", "error", "fatal")


def _libcosimc():
    """libcosimpy's bundled libcosimc, for its public C functions libcosimpy does not wrap."""
    import libcosimpy

    return ctypes.CDLL(str(Path(libcosimpy.__file__).resolve().parent / "libcosimc" / "libcosimc.so"))


def _last_error() -> str:
    try:
        fn = _libcosimc().cosim_last_error_message
    except (OSError, AttributeError):  # pragma: no cover - another platform's library name
        return "no libcosim error message available"
    fn.restype = ctypes.c_char_p
    fn.argtypes = []
    msg = fn()
    return msg.decode("utf-8", errors="replace").strip() if msg else "no libcosim error message"


def libcosim_version() -> str:
    """The libcosim version inside the installed libcosimpy (0.11.2 in libcosimpy 0.0.6)."""

    class _Version(ctypes.Structure):
        _fields_ = [("major", ctypes.c_int), ("minor", ctypes.c_int), ("patch", ctypes.c_int)]

    fn = _libcosimc().cosim_libcosim_version
    fn.restype = _Version
    fn.argtypes = []
    v = fn()
    return f"{v.major}.{v.minor}.{v.patch}"


class _Slave:
    """One FMU: its libcosim slave index and model-description variables."""

    def __init__(self, alias, path, execution, local_slave_cls):
        from fmpy import read_model_description

        path = Path(path)
        if not path.is_file():
            raise CosimError(f"FMU {alias!r}: no such file {path}")
        self.alias = alias
        self.md = read_model_description(str(path))
        if self.md.coSimulation is None:
            raise CosimError(f"FMU {alias!r} ({path}) has no co-simulation interface")
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.local = local_slave_cls(fmu_path=str(path.resolve()), instance_name=alias)  # kept alive with the run
        self.index = execution.add_local_slave(self.local)
        if self.index < 0:
            raise CosimError(f"FMU {alias!r} ({path}): libcosim cannot add it as a slave ({_last_error()})")

    def variable(self, name, causality=None):
        return lookup_variable(self.vars, self.alias, name, causality)


def _integer_connector(execution):
    """``connect_integer_variables``, working around libcosimpy 0.0.6.

    libcosimpy 0.0.6's ``CosimExecution.connect_integer_variables`` calls an attribute that its
    constructor never creates (it stores the C function as ``__connect_int_variables``), so every
    call raises AttributeError.  The C function it wraps, ``cosim_execution_connect_integer_variables``,
    is called here through that stored wrapper; the public method is used when it works.
    """
    def connect(out_index, out_vr, in_index, in_vr):
        try:
            return execution.connect_integer_variables(out_index, out_vr, in_index, in_vr)
        except AttributeError:
            fn = getattr(execution, "_CosimExecution__connect_int_variables")
            ptr = getattr(execution, "_CosimExecution__ptr")
            return fn(ptr, out_index, out_vr, in_index, in_vr)
    return connect


def run_system_libcosim(spec: SystemSpec, *, isolate: bool = True, log_level: str = "warning",
                        timeout_s: float | None = None) -> CosimResult:
    """Run ``spec`` in libcosim's fixed-step (Jacobi) algorithm; same result layout as ``run_system``.

    Parameters
    ----------
    spec : SystemSpec
        The system (FMUs, ``set`` values, connections, recorded variables, step,
        stop).  ``spec.start`` must be 0 (libcosimpy creates executions at t = 0).
    isolate : bool
        True (default): run libcosim in a child Python process (same interpreter,
        ``sys.executable``), so that an FMU failing during initialisation -- which
        makes libcosim abort the whole process (module docstring) -- becomes a
        :class:`~fogcompass.fmu.cosim.CosimError` carrying the child's log, and an FMU that raised
        (stock pythonfmu binary: its slave object is released twice) is released
        there.  False: run in this process (the FMUs' pythonfmu binaries then share
        this interpreter; about 1.5 s faster); a parameter an FMU rejects in
        ``exitInitializationMode`` then kills this process, and a stock-pythonfmu
        FMU that raises corrupts it.
    log_level : {'trace', 'debug', 'info', 'warning', 'error', 'fatal'}
        libcosim's console log level (a process-wide libcosim setting; libcosim's
        own default is 'debug', which prints every FMI call).
    timeout_s : float or None
        With ``isolate``: stop the child after this many seconds (CosimError).

    Returns
    -------
    CosimResult
        ``time`` (n + 1,) [s], libcosim's communication points 0, h, ..., and
        ``values['alias.variable']`` (n + 1,) for every recorded Real, Integer or
        Boolean variable (Booleans as 0/1, NaN in row 0); ``logs`` has an empty
        list per alias (FMU messages go to libcosim's log).  Every connection
        delays its signal by one step relative to :func:`fogcompass.fmu.cosim.run_system`
        (module docstring).

    Raises
    ------
    CosimError
        A bad spec (unknown variable, wrong causality, step not in whole
        nanoseconds, start != 0), a slave libcosim cannot load, a rejected
        initial value or connection, or a failed step (with libcosim's message
        and the time).
    ImportError
        libcosimpy is not installed (``pip install fogcompass[cosim]``).
    """
    spec.validate()
    if log_level not in _LOG_LEVELS:
        raise CosimError(f"log_level = {log_level!r} is not one of {', '.join(_LOG_LEVELS)}")
    if isolate:
        return _run_isolated(spec, log_level, timeout_s)
    return _run_here(spec, log_level)


def _run_here(spec: SystemSpec, log_level: str) -> CosimResult:
    """The libcosim run, in this process."""
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave
    except ImportError as exc:
        raise ImportError(f"run_system_libcosim needs libcosimpy (pip install 'fogcompass[cosim]'): {exc}") from exc

    if spec.start != 0.0:
        raise CosimError(f"start = {spec.start!r} s: the libcosim runner starts at 0 s (libcosimpy's executions do)")
    if spec.scaling:
        raise CosimError(f"the system scales {', '.join(f'{a}.{v}' for a, v in spec.scaling)} (an SSP unit "
                         "conversion or transformation), which libcosimpy's connections cannot: run the .ssp "
                         "with run_ssp_libcosim, libcosim's own SSP loader")
    step_ns = to_ns(spec.step, "step")
    n_steps = step_count(spec.stop - spec.start, spec.step)
    log_output_level(getattr(CosimLogLevel, log_level.upper()))

    execution = CosimExecution.from_step_size(step_ns)
    last = CosimObserver.create_last_value()
    initial = CosimObserver.create_time_series()
    if not (execution.add_observer(last) and execution.add_observer(initial)):
        raise CosimError(f"libcosim: cannot add the observers ({_last_error()})")
    slaves = {alias: _Slave(alias, path, execution, CosimLocalSlave) for alias, path in spec.fmus.items()}

    # parameters / start values, typed from the model description
    setters = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
               "Enumeration": execution.integer_initial_value, "Boolean": execution.boolean_initial_value,
               "String": execution.string_initial_value}
    for alias, name, value in spec.parameters:
        s = slaves[alias]
        var = s.variable(name)
        if not setters[var.type](s.index, var.valueReference, typed_value(var, value)):
            raise CosimError(f"{alias}.{name} = {value!r}: libcosim rejected the initial value ({_last_error()})")

    connectors = {"Real": execution.connect_real_variables, "Integer": _integer_connector(execution),
                  "Boolean": execution.connect_boolean_variables, "String": execution.connect_string_variables}
    for sa, sv, da, dv in spec.connections:
        src = slaves[sa].variable(sv, ("output",))
        dst = slaves[da].variable(dv, ("input",))
        if src.type != dst.type or src.type not in connectors:
            raise CosimError(f"connection {sa}.{sv} -> {da}.{dv}: types {src.type} -> {dst.type} "
                             "(libcosim connects equal Real, Integer, Boolean or String variables)")
        if connectors[src.type](slaves[sa].index, src.valueReference, slaves[da].index, dst.valueReference) != 0:
            raise CosimError(f"connection {sa}.{sv} -> {da}.{dv}: libcosim rejected it ({_last_error()})")

    lookup = {alias: (s.index, s.variable) for alias, s in slaves.items()}
    result = _record(execution, last, initial, lookup, spec.records, n_steps, spec.step, list(spec.fmus))
    # tear down in libcosim's order: the execution (it owns the slave instances) before the wrappers
    del execution
    del slaves
    return result


def _record(execution, last, initial, lookup, records, n_steps, step, aliases) -> CosimResult:
    """Step ``execution`` ``n_steps`` times, reading ``records`` [(alias, variable)] after each step.

    ``lookup``: alias -> (slave index, function name -> fmpy-like variable with ``type`` and
    ``valueReference``).  Row 0 holds the values after initialisation (Booleans NaN).
    """
    from libcosimpy.CosimEnums import CosimVariableType

    # what to read: (column, slave index, value reference, kind)
    reads = []
    for col, (alias, name) in enumerate(records):
        index, variable = lookup[alias]
        var = variable(name)
        kind = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean"}.get(var.type)
        if kind is None:
            continue  # strings are not recorded
        reads.append((col, index, var.valueReference, kind))
        if kind != "Boolean":
            vtype = CosimVariableType.REAL if kind == "Real" else CosimVariableType.INTEGER
            if not initial.start_time_series(index, var.valueReference, vtype):
                raise CosimError(f"{alias}.{name}: libcosim cannot observe it ({_last_error()})")

    out = np.full((n_steps + 1, len(records)), np.nan)
    times = np.empty(n_steps + 1)
    times[0] = execution.status().current_time / NANOSECONDS_PER_SECOND
    by_kind = {}
    for col, idx, vr, kind in reads:
        by_kind.setdefault((idx, kind), ([], []))
        by_kind[(idx, kind)][0].append(vr)
        by_kind[(idx, kind)][1].append(col)
    getters = {"Real": last.last_real_values, "Integer": last.last_integer_values,
               "Boolean": last.last_boolean_values}

    for k in range(n_steps):
        if not execution.step():
            t = times[0] + k * step
            raise CosimError(f"libcosim: the step from t = {t:g} s failed ({_last_error()})")
        if k == 0:
            # row 0: the values after initialisation (step number 0) from the time-series observer.
            # (libcosimpy 0.0.6 trims the samples it returns by the number of step-number-0 entries,
            # so ask for two and keep the one whose step number is 0.)
            for col, idx, vr, kind in reads:
                if kind == "Boolean":
                    continue
                get = initial.time_series_real_samples if kind == "Real" else initial.time_series_integer_samples
                tp, steps, vals = get(idx, vr, from_step=0, sample_count=2)
                zero = [v for s, v in zip(steps, vals) if s == 0]
                if zero:
                    out[0, col] = float(zero[0])
                vtype = CosimVariableType.REAL if kind == "Real" else CosimVariableType.INTEGER
                initial.stop_time_series(idx, vr, vtype)
        for (idx, kind), (vrs, cols) in by_kind.items():
            out[k + 1, cols] = [float(v) for v in getters[kind](idx, vrs)]
        times[k + 1] = execution.status().current_time / NANOSECONDS_PER_SECOND

    values = {f"{a}.{v}": out[:, i] for i, (a, v) in enumerate(records)}
    return CosimResult(times, values, {alias: [] for alias in aliases})


class _LibcosimVariable:
    """A variable of a slave as libcosim lists it, shaped like fmpy's (``name``, ``type``, ``valueReference``)."""

    def __init__(self, desc):
        from libcosimpy.CosimEnums import CosimVariableType

        self.name = desc.name.decode()
        self.valueReference = int(desc.reference)
        self.type = CosimVariableType(int(desc.type)).name.capitalize()  # REAL -> Real, ...


def run_ssp_libcosim(path, records=None, *, stop: float | None = None, isolate: bool = True,
                     log_level: str = "warning", timeout_s: float | None = None) -> CosimResult:
    """Run an SSP system (``.ssp`` or a folder with ``SystemStructure.ssd``) with libcosim's own SSP loader.

    libcosim reads the file itself (``CosimExecution.from_ssp_file``: components, connections
    with their linear transformations, parameter sets, the start time and the step of the
    ``com.opensimulationplatform`` annotation); fogcompass only steps it and records.

    Parameters
    ----------
    path : str or Path
        The system.
    records : list of (alias, variable) or None
        What to record; None: every Real, Integer and Boolean output of every component.
    stop : float or None
        Stop time [s]; None: the SSD's ``DefaultExperiment/@stopTime``.
    isolate, log_level, timeout_s
        As :func:`run_system_libcosim`.

    Returns
    -------
    CosimResult
        As :func:`run_system_libcosim` (libcosim steps Jacobi: one step of delay per connection).
    """
    from fogcompass.fmu import ssp

    if log_level not in _LOG_LEVELS:
        raise CosimError(f"log_level = {log_level!r} is not one of {', '.join(_LOG_LEVELS)}")
    path = Path(path).resolve()
    with ssp.open_system(path) as spec:  # our reader, for the stop time, step and outputs only
        if stop is not None:
            spec.stop, spec.stop_given = float(stop), True
        if not math.isfinite(spec.step):
            raise CosimError(f"{path}: the SSD gives no step (osp:FixedStepAlgorithm baseStepSize), which "
                             "libcosim needs")
        spec.records = list(records) if records else ssp.all_outputs(spec)
        spec.validate()
        request = ("ssp", str(path), spec.records, spec.steps(), spec.step, list(spec.fmus))
    if isolate:
        return _run_isolated(request, log_level, timeout_s)
    return _run_ssp_here(request, log_level)


def _run_ssp_here(request, log_level: str) -> CosimResult:
    _, path, records, n_steps, step, aliases = request
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(getattr(CosimLogLevel, log_level.upper()))
    try:
        execution = CosimExecution.from_ssp_file(str(path))
    except AssertionError:
        raise CosimError(f"{path}: libcosim cannot load the SSP system ({_last_error()})") from None
    last = CosimObserver.create_last_value()
    initial = CosimObserver.create_time_series()
    if not (execution.add_observer(last) and execution.add_observer(initial)):
        raise CosimError(f"libcosim: cannot add the observers ({_last_error()})")
    lookup = {}
    for alias in aliases:
        index = execution.slave_index_from_instance_name(alias)
        if index is None or index < 0:
            raise CosimError(f"{path}: libcosim has no slave {alias!r} ({_last_error()})")
        variables = {v.name: v for v in map(_LibcosimVariable, execution.slave_variables(index))}
        lookup[alias] = (index, lambda name, _v=variables, _a=alias: lookup_variable(_v, _a, name))
    result = _record(execution, last, initial, lookup, records, n_steps, step, aliases)
    del execution
    return result


_CHILD = ("import sys; from fogcompass.fmu.libcosim_runner import _child_main; "
          "sys.exit(_child_main(sys.argv[1], sys.argv[2]))")


def _child_main(request: str, reply: str) -> int:
    """Entry point of the isolated run: read (request, log_level), write ('ok', result) or ('error', kind, message).

    ``request``: a :class:`SystemSpec`, or the tuple of :func:`run_ssp_libcosim`.
    """
    job, log_level = pickle.loads(Path(request).read_bytes())  # noqa: S301 - written by our parent process

    def answer(value):
        Path(reply).write_bytes(pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))

    # the reply is written before the failed execution is released: releasing FMUs that failed
    # can crash the process (stock pythonfmu binary, module docstring)
    try:
        answer(("ok", _run_ssp_here(job, log_level) if isinstance(job, tuple) else _run_here(job, log_level)))
    except CosimError as exc:
        answer(("error", "CosimError", str(exc)))
    except ImportError as exc:
        answer(("error", "ImportError", str(exc)))
    return 0


def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit status {code}"


def _run_isolated(job, log_level: str, timeout_s) -> CosimResult:
    with tempfile.TemporaryDirectory(prefix="fogcompass_libcosim_") as tmp:
        request, reply = Path(tmp) / "request.pickle", Path(tmp) / "reply.pickle"
        request.write_bytes(pickle.dumps((job, log_level), protocol=pickle.HIGHEST_PROTOCOL))
        # libcosim unpacks each FMU into $TMPDIR/libcosim_<uuid> and removes it in destructors that an
        # aborted child never runs: give the child a TMPDIR inside ours, removed with it
        child_tmp = Path(tmp) / "tmp"
        child_tmp.mkdir()
        env = dict(os.environ, TMPDIR=str(child_tmp))
        try:
            proc = subprocess.run([sys.executable, "-c", _CHILD, str(request), str(reply)], env=env,
                                  capture_output=True, text=True, errors="replace", timeout=timeout_s, check=False)
        except subprocess.TimeoutExpired:
            raise CosimError(f"libcosim run did not finish within timeout_s = {timeout_s} s (child stopped)") from None
        if reply.is_file():
            answer = pickle.loads(reply.read_bytes())  # noqa: S301 - written by our child process
            if answer[0] == "ok":
                return answer[1]
            kind, message = answer[1], answer[2]
            raise (ImportError if kind == "ImportError" else CosimError)(message)
    tail = "\n".join((proc.stderr or "").strip().splitlines()[-12:]) or "(nothing on stderr)"
    raise CosimError(f"the libcosim process ended with {_describe_exit(proc.returncode)} before returning a result "
                     f"(libcosim aborts when an FMU fails during initialisation); its log ends:\n{tail}")

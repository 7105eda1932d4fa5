"""A small FMI 2.0 co-simulation master on fmpy's ``FMU2Slave``.

System file format (plain text, one statement per line, ``#`` starts a comment,
paths relative to the file)::

    fmu     platform  Platform.fmu
    fmu     imu       FogImu.fmu
    fmu     compass   Gyrocompass.fmu
    set     platform.heading0_deg = 30         # parameter (or an input's start value)
    set     imu.noise_profile = imu500         # strings need no quotes
    connect platform.roll_deg -> imu.roll_deg  # output -> input
    connect platform.heading_deg -> imu.heading_deg scale 1 10   # input = 1 * output + 10
    record  compass.heading_deg                # recorded at every communication point
    step    1.0                                # communication step [s]
    stop    600                                # stop time [s]
    start   0                                  # start time [s] (optional)

Execution: the FMUs are ordered along their connections (a topological order;
a cycle is an error naming the FMUs), and every macro step is Gauss-Seidel: an
FMU's inputs are set from the outputs its upstream FMUs produced in the SAME
step, so there is no artificial one-step delay along the chain.  Buffers are
preallocated, every FMI status is checked (any status worse than warning stops
the run with the FMU, the time and its log messages), and the recorded
variables come back as arrays.

References
----------
.. [1] Modelica Association, "Functional Mock-up Interface for Model Exchange
   and Co-Simulation", version 2.0.4 (2022), sec. 4 (co-simulation).
"""

from __future__ import annotations

import math
import re
import shutil
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fogcompass.model.signals import IMU_NAMES, INCREMENT_NAMES, PLATFORM_NAMES, SAMPLES_IN_STEP, TABLE_ANGLE
from fogcompass.model import site
from fogcompass.model.sample_clock import step_count

__all__ = ["SystemSpec", "CosimError", "CosimResult", "CoSimulation", "run_system", "chain_spec", "typed_value",
           "CHAIN_CONNECTIONS", "to_ns", "NANOSECONDS_PER_SECOND"]


class CosimError(RuntimeError):
    """The system cannot be set up or an FMU failed; the message names the FMU, the time and its log."""


@dataclass
class SystemSpec:
    """A co-simulation system (see the module docstring for the file format)."""

    fmus: dict = field(default_factory=dict)          # alias -> Path
    parameters: list = field(default_factory=list)    # (alias, variable, value-as-text or python value)
    connections: list = field(default_factory=list)   # (src alias, src var, dst alias, dst var)
    records: list = field(default_factory=list)       # (alias, var)
    step: float = 1.0
    stop: float = 1.0
    start: float = 0.0
    #: (dst alias, dst var) -> (factor, offset): a Real connection's value into that input is
    #: factor * output + offset (an SSP unit conversion and/or LinearTransformation)
    scaling: dict = field(default_factory=dict)
    #: the system's name (SSP), "" for a text system file
    name: str = ""
    #: False when the system's file gave no stop time (an SSD without DefaultExperiment/@stopTime)
    stop_given: bool = True

    @classmethod
    def parse(cls, text: str, base_dir=".") -> "SystemSpec":
        """Parse the system file format; errors name the line."""
        spec = cls()
        base = Path(base_dir)
        for lineno, raw in enumerate(text.splitlines(), start=1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            word, _, rest = line.partition(" ")
            rest = rest.strip()
            try:
                if word == "fmu":
                    alias, _, path = rest.partition(" ")
                    path = path.strip()
                    if not alias or not path:
                        raise ValueError("expected 'fmu ALIAS PATH'")
                    if alias in spec.fmus:
                        raise ValueError(f"FMU alias {alias!r} defined twice")
                    p = Path(path)
                    spec.fmus[alias] = p if p.is_absolute() else base / p
                elif word == "set":
                    target, eq, value = rest.partition("=")
                    alias, dot, var = target.strip().partition(".")
                    if not eq or not dot:
                        raise ValueError("expected 'set ALIAS.VARIABLE = VALUE'")
                    spec.parameters.append((alias, var, value.strip()))
                elif word == "connect":
                    src, arrow, dst = rest.partition("->")
                    dst, scaled, factors = dst.partition(" scale ")
                    sa, d1, sv = src.strip().partition(".")
                    da, d2, dv = dst.strip().partition(".")
                    if not arrow or not d1 or not d2 or " " in dv:
                        raise ValueError("expected 'connect A.OUT -> B.IN [scale FACTOR OFFSET]'")
                    spec.connections.append((sa, sv, da, dv))
                    if scaled:
                        parts = factors.split()
                        if len(parts) != 2:
                            raise ValueError("expected 'scale FACTOR OFFSET' (input = FACTOR * output + OFFSET)")
                        spec.scaling[(da, dv)] = (float(parts[0]), float(parts[1]))
                elif word == "record":
                    for item in rest.split():
                        alias, dot, var = item.partition(".")
                        if not dot:
                            raise ValueError("expected 'record ALIAS.VARIABLE [...]'")
                        spec.records.append((alias, var))
                elif word in ("step", "stop", "start"):
                    value = float(rest)
                    if not math.isfinite(value):
                        raise ValueError(f"{word} must be finite")
                    setattr(spec, word, value)
                else:
                    raise ValueError(f"unknown statement {word!r} (fmu, set, connect, record, step, stop, start)")
            except ValueError as exc:
                raise CosimError(f"line {lineno}: {exc}: {raw.strip()!r}") from None
        spec.validate()
        return spec

    @classmethod
    def load(cls, path) -> "SystemSpec":
        """Read a system file."""
        path = Path(path)
        try:
            if path.is_file() and path.stat().st_size > _MAX_SYSTEM_FILE_BYTES:
                raise CosimError(f"{path}: {path.stat().st_size} bytes, more than {_MAX_SYSTEM_FILE_BYTES} for a system "
                                 "file (a few lines of statements); is it the right file?")
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise CosimError(f"{path}: cannot read ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            raise CosimError(f"{path}: not a text system file ({exc})") from None
        try:
            return cls.parse(text, path.parent)
        except CosimError as exc:
            raise CosimError(f"{path}: {exc}") from None

    def validate(self) -> None:
        """Check references and times (FMU existence is checked when loading)."""
        if not self.fmus:
            raise CosimError("the system has no 'fmu' statement")
        if len(self.fmus) > MAX_COMPONENTS:
            raise CosimError(f"the system has {len(self.fmus)} components, more than the {MAX_COMPONENTS} a system may "
                             "have")
        for alias in self.fmus:
            check_alias(alias)
        for alias, var, *_ in [(a, v) for a, v, _ in self.parameters] + self.records:
            if alias not in self.fmus:
                raise CosimError(f"unknown FMU alias {alias!r} (in {alias}.{var})")
        fed = {}
        for sa, sv, da, dv in self.connections:
            for a in (sa, da):
                if a not in self.fmus:
                    raise CosimError(f"unknown FMU alias {a!r} in connection {sa}.{sv} -> {da}.{dv}")
            if (da, dv) in fed:
                raise CosimError(f"input {da}.{dv} is connected twice: from {fed[(da, dv)]} and from {sa}.{sv} (an "
                                 "input takes one output)")
            fed[(da, dv)] = f"{sa}.{sv}"
        for (da, dv), (factor, offset) in self.scaling.items():
            if (da, dv) not in fed:
                raise CosimError(f"a scaling is given for {da}.{dv}, which no connection feeds")
            if not (math.isfinite(factor) and math.isfinite(offset)):
                raise CosimError(f"the scaling of {da}.{dv} (factor {factor!r}, offset {offset!r}) is not finite")
        if not self.stop_given:
            raise CosimError("the system's file gives no stop time (DefaultExperiment stopTime): pass --stop S")
        for name in ("start", "step", "stop"):
            if not math.isfinite(getattr(self, name)):
                hint = " (the system's file gives none: pass --step S)" if name == "step" else ""
                raise CosimError(f"{name} = {getattr(self, name)} is not finite{hint}")
        if not self.step > 0:
            raise CosimError(f"step must be > 0, got {self.step}")
        if not self.stop > self.start:
            raise CosimError(f"stop must be > start, got start {self.start}, stop {self.stop}")
        ratio = (self.stop - self.start) / self.step
        if not ratio <= 2**62:
            raise CosimError(f"{self.stop - self.start:g} s at step {self.step:g} s is {ratio:.3g} communication "
                             "steps, not a countable run: use a longer step or a shorter run")
        steps = self.steps()
        need = (steps + 1) * (len(self.records) + 1) * RECORD_BYTES_PER_VALUE
        if need > RECORD_BUDGET_BYTES:
            raise CosimError(f"{self.stop - self.start:g} s at step {self.step:g} s is {steps:.3g} communication "
                             + (f"steps; recording {len(self.records)} variable(s) at every step needs " if self.records
                                else "steps; the time column alone needs ")
                             + f"{need / 2**30:.3g} GiB, more than the {RECORD_BUDGET_BYTES / 2**30:g} GiB budget: "
                             "use a longer step or a shorter run")

    def steps(self) -> int:
        """Communication steps from start to stop (the last one shorter if step does not divide the run)."""
        return step_count(self.stop - self.start, self.step)

    def to_text(self) -> str:
        """The system in the file format."""
        lines = [f"fmu {a} {p}" for a, p in self.fmus.items()]
        lines += [f"set {a}.{v} = {val}" for a, v, val in self.parameters]
        for sa, sv, da, dv in self.connections:
            scale = self.scaling.get((da, dv))
            lines.append(f"connect {sa}.{sv} -> {da}.{dv}" + (f" scale {scale[0]!r} {scale[1]!r}" if scale else ""))
        lines += [f"record {a}.{v}" for a, v in self.records]
        lines += [f"step {self.step!r}", f"stop {self.stop!r}", f"start {self.start!r}"]
        return "\n".join(lines) + "\n"


#: most memory the recorded values of a run may take (bytes)
RECORD_BUDGET_BYTES = 2 * 1024**3
#: what one recorded value (the time column counts as one) costs at the peak of a run: 8 bytes in the run's table
#: and 8 in the result's column (measured: max RSS of a one-variable cosim grew 31 bytes per step from 2e5 to 2e6
#: steps, i.e. 2 values x 16 bytes)
RECORD_BYTES_PER_VALUE = 16
#: largest system file read [bytes]
_MAX_SYSTEM_FILE_BYTES = 16 * 1024**2


#: most components a system may have (each is an FMU loaded, unpacked and instantiated in this process)
MAX_COMPONENTS = 64
_ALIAS = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}\Z")


#: most bytes an FMU may unpack to, and most entries it may have (a zip bomb inside a system is refused before any
#: byte is written)
MAX_FMU_UNPACKED_BYTES = 1024**3
MAX_FMU_ENTRIES = 20000


def check_unpacked_size(path, alias) -> None:
    """Refuse an FMU whose entries declare more than ``MAX_FMU_UNPACKED_BYTES`` in all (zipfile never writes more
    than an entry declares) or that has more than ``MAX_FMU_ENTRIES`` entries."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except (OSError, zipfile.BadZipFile) as exc:
        raise CosimError(f"FMU {alias!r}: {path} is not a readable FMU ({exc})") from None
    total = sum(i.file_size for i in infos)
    if len(infos) > MAX_FMU_ENTRIES or total > MAX_FMU_UNPACKED_BYTES:
        raise CosimError(f"FMU {alias!r}: {path} unpacks to {total / 2**20:.0f} MiB in {len(infos)} entries, more than "
                         f"the {MAX_FMU_UNPACKED_BYTES / 2**20:.0f} MiB / {MAX_FMU_ENTRIES} entries an FMU may have "
                         "(a compressed bomb?): refused before unpacking")


def check_alias(alias) -> None:
    """A component name must be a plain name: a letter or '_' first, then letters, digits and '_', at most 64
    characters (it names the folder its FMU is unpacked into: never a path).

    Raises
    ------
    CosimError
        Naming the component.
    """
    if not isinstance(alias, str) or not _ALIAS.match(alias):
        shown = repr(alias) if len(repr(alias)) <= 80 else repr(alias)[:77] + "..."
        raise CosimError(f"component name {shown} is not a plain name (a letter or '_', then letters, digits or '_', "
                         "at most 64 characters): a component name names the folder its FMU is unpacked into")


@dataclass
class CosimResult:
    """Recorded variables: ``time`` (n,) [s] and ``values[name]`` (n,) for name = 'alias.variable'.

    ``step_seconds``: with ``run(timing=True)``, the wall time spent in each FMU's ``fmi2DoStep``
    calls [s] by alias, and ``loop_seconds`` the wall time of the whole step loop.
    """

    time: np.ndarray
    values: dict
    logs: dict
    step_seconds: dict = field(default_factory=dict)
    loop_seconds: float = 0.0

    def __getitem__(self, name):
        return self.values[name]

    def to_structured(self) -> np.ndarray:
        """As a numpy structured array with a 'time' field (fmpy.util style)."""
        dtype = [("time", float)] + [(n, float) for n in self.values]
        out = np.empty(len(self.time), dtype=dtype)
        out["time"] = self.time
        for n, v in self.values.items():
            out[n] = v
        return out


class _Unit:
    """One loaded FMU instance and its value-reference tables."""

    def __init__(self, alias, path, tmp_root, logs, trace=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks

        if not Path(path).is_file():
            raise CosimError(f"FMU {alias!r}: no such file {path}")
        self.alias = alias
        try:
            self.md = read_model_description(str(path))
        except Exception as exc:  # noqa: BLE001 - not a ZIP, no or a broken modelDescription.xml, ...
            raise CosimError(f"FMU {alias!r}: {path} is not a readable FMU ({type(exc).__name__}: {exc})") from None
        if self.md.coSimulation is None:
            raise CosimError(f"FMU {alias!r}: {path} has no co-simulation interface")
        check_unpacked_size(path, alias)
        try:
            self.dir = extract(str(path), unzipdir=str(Path(tmp_root) / alias))
        except Exception as exc:  # noqa: BLE001
            raise CosimError(f"FMU {alias!r}: cannot unpack {path} ({exc})") from None
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log = logs.setdefault(alias, [])
        log = self.log

        def _logger(env, instance, status, category, message):
            log.append((int(status), (category or b"").decode(errors="replace"), (message or b"").decode(errors="replace")))

        self._cb_logger = fmi2CallbackLoggerTYPE(_logger)
        cb = fmi2CallbackFunctions()
        cb.logger = self._cb_logger
        cb.allocateMemory = defaultCallbacks.allocateMemory
        cb.freeMemory = defaultCallbacks.freeMemory
        self._callbacks = cb
        if trace is not None:
            trace.call(alias, "loading its binary")
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=alias)
        if trace is not None:
            trace.call(alias, "fmi2Instantiate")
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=False)
        self.instantiated = True

    def variable(self, name, causality=None):
        return lookup_variable(self.vars, self.alias, name, causality)

    def set_value(self, name, value):
        v = self.variable(name)
        try:
            value = typed_value(v, value)
        except CosimError as exc:
            raise CosimError(f"{self.alias}.{exc}") from None
        kind = "Integer" if v.type == "Enumeration" else v.type
        getattr(self.fmu, f"set{kind}")([v.valueReference], [value])


#: libcosim's and SSP's time unit: a step must be a whole number of nanoseconds for them
NANOSECONDS_PER_SECOND = 1_000_000_000


def to_ns(seconds: float, what: str) -> int:
    """``seconds`` as whole nanoseconds (CosimError naming ``what`` when it is not one, e.g. a step of 1/3 s)."""
    ns = int(round(seconds * NANOSECONDS_PER_SECOND))
    if abs(ns - seconds * NANOSECONDS_PER_SECOND) > 1e-3:
        raise CosimError(f"{what} = {seconds!r} s is not a whole number of nanoseconds (libcosim's time unit)")
    return ns


def typed_value(var, value):
    """A system-file value (text or Python) as the type of the FMU variable ``var`` (fmpy's model variable).

    Real: ``float``; Integer/Enumeration: ``int``; Boolean: text ``1``/``true``/``yes``/``on`` (any
    case) is True, ``0``/``false``/``no``/``off`` False, any other text an error; String: the text, one
    pair of surrounding quotes removed.  An error names the variable, the value and its type.
    """
    t = var.type
    try:
        if t == "Real":
            return float(value)
        if t in ("Integer", "Enumeration"):
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            return int(value)
        if t == "Boolean":
            if isinstance(value, str):
                word = value.strip().lower()
                if word in ("1", "true", "yes", "on"):
                    return True
                if word in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            return bool(value)
    except (TypeError, ValueError):
        raise CosimError(f"{var.name}: value {value!r} is not a valid {t}") from None
    s = str(value)
    if len(s) >= 2 and s[0] == s[-1] and s[0] in "\"'":
        s = s[1:-1]
    return s


def lookup_variable(variables: dict, alias: str, name: str, causality=None):
    """Model variable ``name`` of FMU ``alias`` (``variables``: name -> fmpy variable); errors name both."""
    try:
        v = variables[name]
    except KeyError:
        raise CosimError(f"FMU {alias!r} has no variable {name!r}") from None
    if causality and v.causality not in causality:
        raise CosimError(f"{alias}.{name} has causality {v.causality}, expected {' or '.join(causality)}")
    return v


def _order(aliases, connections):
    deps = {a: set() for a in aliases}
    for sa, _, da, _ in connections:
        if sa != da:
            deps[da].add(sa)
    order, done = [], set()
    remaining = list(aliases)
    while remaining:
        ready = [a for a in remaining if deps[a] <= done]
        if not ready:
            raise CosimError(f"the connections form a cycle among {', '.join(remaining)}; "
                             "break it (this master has no fixed-point iteration)")
        for a in ready:
            order.append(a)
            done.add(a)
            remaining.remove(a)
    return order


class CoSimulation:
    """Load, initialise and run a :class:`SystemSpec` (use as a context manager or call :meth:`close`)."""

    def __init__(self, spec: SystemSpec, trace=None):
        spec.validate()
        self.spec = spec
        self._trace = trace  # a fogcompass.calltrace.CallTrace: each FMU call is marked there before it is made
        self.logs = {}
        self._tmp = tempfile.mkdtemp(prefix="fogcompass_cosim_")
        self.units = {}
        try:
            for alias, path in spec.fmus.items():
                self.units[alias] = _Unit(alias, path, self._tmp, self.logs, trace)
            self.order = _order(list(spec.fmus), spec.connections)
            for sa, sv, da, dv in spec.connections:
                self.units[sa].variable(sv, ("output",))
                self.units[da].variable(dv, ("input",))
            for a, v in spec.records:
                self.units[a].variable(v)
        except BaseException:
            self.close()
            raise

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def unconnected_inputs(self) -> list:
        """``(alias, variable, start, unit)`` of every FMU input that no connection feeds and no parameter line
        sets, in the system's order: each keeps its start value for the whole run (often a wiring mistake,
        e.g. a vehicle FMU whose body rates are not connected to the FogImu)."""
        fed = {(da, dv) for _, _, da, dv in self.spec.connections}
        fed |= {(a, v) for a, v, _ in self.spec.parameters}
        out = []
        for alias in self.spec.fmus:
            for v in self.units[alias].md.modelVariables:
                if v.causality == "input" and (alias, v.name) not in fed:
                    declared = getattr(v, "declaredType", None)
                    unit = getattr(v, "unit", None) or (getattr(declared, "unit", None) if declared else None)
                    out.append((alias, v.name, v.start, unit))
        return out

    def _fail(self, alias, what, t, exc):
        msgs = "; ".join(m for s, _, m in self.logs.get(alias, []) if s >= 2) or "no log message"
        raise CosimError(f"{alias}: {what} at t = {t:g} s failed ({exc}); log: {msgs}") from None

    def run(self, timing: bool = False) -> CosimResult:
        """Run from start to stop; returns the recorded variables (and, with ``timing``, doStep wall times)."""
        from fmpy.fmi1 import FMICallException

        spec = self.spec
        h = spec.step
        n_steps = spec.steps()
        # the last step ends at stop exactly (shorter if step does not divide the run)
        last_h = spec.stop - (spec.start + (n_steps - 1) * h)
        if abs(last_h - h) > 1e-9 * max(1.0, abs(spec.stop)):
            fixed = [a for a in self.order if not self.units[a].md.coSimulation.canHandleVariableCommunicationStepSize]
            if fixed:
                raise CosimError(f"stop - start = {spec.stop - spec.start:g} s is not a multiple of step = {h:g} s "
                                 f"and {', '.join(fixed)} cannot take a shorter last step "
                                 "(canHandleVariableCommunicationStepSize = false)")
        else:
            last_h = h
        # per-FMU "get" tables by type: connected outputs + recorded variables
        gets = {a: {} for a in self.order}
        slot = {}
        names = []
        for a, v in [(sa, sv) for sa, sv, _, _ in spec.connections] + list(spec.records):
            key = (a, v)
            if key in slot:
                continue
            var = self.units[a].variable(v)
            kind = "Real" if var.type == "Real" else ("Boolean" if var.type == "Boolean" else
                                                     ("Integer" if var.type in ("Integer", "Enumeration") else None))
            if kind is None:
                raise CosimError(f"{a}.{v} is a {var.type} variable; only Real, Integer and Boolean can be "
                                 "recorded or connected")
            table = gets[a].setdefault(kind, ([], []))
            table[0].append(var.valueReference)
            table[1].append(len(names))
            slot[key] = len(names)
            names.append(key)
        buf = np.zeros(len(names))
        sets = {a: {} for a in self.order}
        scale = {a: ([], []) for a in self.order}  # per FMU: factor and offset of each Real input set
        for sa, sv, da, dv in spec.connections:
            var = self.units[da].variable(dv)
            kind = "Real" if var.type == "Real" else ("Boolean" if var.type == "Boolean" else "Integer")
            if (da, dv) in spec.scaling and kind != "Real":
                raise CosimError(f"{da}.{dv} is a {var.type} input; only a Real connection can be scaled")
            table = sets[da].setdefault(kind, ([], []))
            table[0].append(var.valueReference)
            table[1].append(slot[(sa, sv)])
            if kind == "Real":
                factor, offset = spec.scaling.get((da, dv), (1.0, 0.0))
                scale[da][0].append(factor)
                scale[da][1].append(offset)
        # only FMUs with a scaled input pay for it
        scale = {a: (np.array(f), np.array(o)) for a, (f, o) in scale.items()
                 if any(x != 1.0 for x in f) or any(x != 0.0 for x in o)}
        rec_idx = np.array([slot[(a, v)] for a, v in spec.records], dtype=int)
        out = np.empty((n_steps + 1, len(rec_idx)))
        times = spec.start + h * np.arange(n_steps + 1)
        times[-1] = spec.start + (n_steps - 1) * h + last_h

        # preallocated ctypes arrays per FMU and type, with numpy views: one FMI call per FMU, type and step
        import ctypes

        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

        ctype = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}

        def _calls(tables, alias, direction):
            fmu = self.units[alias].fmu
            calls = []
            for kind, (vrs, idx) in tables[alias].items():
                vr_arr = (fmi2ValueReference * len(vrs))(*vrs)
                val_arr = (ctype[kind] * len(vrs))()
                view = np.ctypeslib.as_array(val_arr)
                func = getattr(fmu, f"fmi2{direction}{kind}")
                calls.append((func, vr_arr, len(vrs), val_arr, view, np.asarray(idx, dtype=np.intp), kind))
            return fmu, calls

        get_calls = {a: _calls(gets, a, "Get") for a in self.order}
        set_calls = {a: _calls(sets, a, "Set") for a in self.order}

        def fetch(alias):
            fmu, calls = get_calls[alias]
            comp = fmu.component
            for func, vr_arr, n, val_arr, view, idx, _kind in calls:
                func(comp, vr_arr, n, val_arr)
                buf[idx] = view

        def push(alias):
            fmu, calls = set_calls[alias]
            comp = fmu.component
            for func, vr_arr, n, val_arr, view, idx, kind in calls:
                if kind == "Real":
                    if alias in scale:
                        view[:] = buf[idx] * scale[alias][0] + scale[alias][1]
                    else:
                        view[:] = buf[idx]
                elif kind == "Boolean":
                    view[:] = buf[idx] != 0.0
                else:
                    view[:] = np.rint(buf[idx])
                func(comp, vr_arr, n, val_arr)

        del ctypes
        t = spec.start
        alias = self.order[0]
        what = "initialisation"
        tr = self._trace
        try:
            for alias in self.order:
                u = self.units[alias]
                if tr is not None:
                    tr.call(alias, "initialisation", -1, t)
                u.fmu.setupExperiment(startTime=spec.start, stopTime=spec.stop)
                for a, v, value in spec.parameters:
                    if a == alias:
                        u.set_value(v, value)
                u.fmu.enterInitializationMode()
            for alias in self.order:
                if tr is not None:
                    tr.call(alias, "fmi2ExitInitializationMode", -1, t)
                push(alias)
                what = "exitInitializationMode"
                self.units[alias].fmu.exitInitializationMode()
                fetch(alias)
            out[0] = buf[rec_idx]
            what = "doStep"
            spent = {a: 0.0 for a in self.order}
            clock = time.perf_counter
            loop0 = clock()
            for k in range(n_steps):
                t = spec.start + k * h
                hk = h if k < n_steps - 1 else last_h
                for alias in self.order:
                    if tr is not None:
                        tr.call(alias, "fmi2DoStep", k, t)
                    push(alias)
                    if timing:
                        c0 = clock()
                        self.units[alias].fmu.doStep(currentCommunicationPoint=t, communicationStepSize=hk)
                        spent[alias] += clock() - c0
                    else:
                        self.units[alias].fmu.doStep(currentCommunicationPoint=t, communicationStepSize=hk)
                    fetch(alias)
                out[k + 1] = buf[rec_idx]
            loop_seconds = clock() - loop0
            for alias in self.order:
                what = "terminate"
                if tr is not None:
                    tr.call(alias, "fmi2Terminate", n_steps, t)
                self.units[alias].fmu.terminate()
        except FMICallException as exc:
            self._fail(alias, what, t, exc)
        except CosimError:
            raise
        except Exception as exc:  # a set/get call with a bad value (e.g. wrong type in the system file)
            self._fail(alias, what, t, exc)
        values = {f"{a}.{v}": out[:, i] for i, (a, v) in enumerate(spec.records)}
        return CosimResult(times, values, self.logs, spent if timing else {}, loop_seconds)

    def close(self) -> None:
        """Free every instance and remove the extracted FMUs."""
        for u in self.units.values():
            if self._trace is not None:
                self._trace.call(u.alias, "fmi2FreeInstance")
            try:
                u.fmu.freeInstance()
            except Exception:  # noqa: BLE001 - best effort on teardown
                pass
        self.units = {}
        shutil.rmtree(self._tmp, ignore_errors=True)


def run_system(spec: SystemSpec, timing: bool = False, warn=None, trace=None) -> CosimResult:
    """Load, run and close a system (``timing``: record each FMU's doStep wall time).

    ``warn``: a callable given one message per unconnected FMU input (:meth:`CoSimulation.unconnected_inputs`)
    before the run, e.g. a print to stderr; None: not checked.  ``trace``: a :class:`fogcompass.calltrace.CallTrace`
    marked before every FMU call (what ``fogcompass cosim``'s supervising process reads when an FMU crashes).
    """
    with CoSimulation(spec, trace) as sim:
        if warn is not None:
            for alias, name, start, unit in sim.unconnected_inputs():
                warn(f"{alias}.{name} is an input that nothing connects or sets: it keeps its start value "
                     f"{start if start is not None else 0}{' ' + unit if unit else ''} for the whole run")
        return sim.run(timing=timing)


#: the chain's connections: the platform signals into the FogImu, the IMU signals and their sample count into the
#: Gyrocompass (names from :mod:`fogcompass.model.signals`)
from fogcompass.fmu.contract import TABLE_ENCODER  # noqa: E402 - the FogImu's encoder input

CHAIN_CONNECTIONS = (
    [("platform", n, "imu", n) for n in PLATFORM_NAMES]
    + [("imu", n, "compass", n) for n in IMU_NAMES + INCREMENT_NAMES + (SAMPLES_IN_STEP.name,)]
    + [("platform", TABLE_ANGLE.name, "imu", TABLE_ENCODER), ("imu", TABLE_ANGLE.name, "compass", TABLE_ANGLE.name)]
)


def chain_spec(fmu_dir, *, heading_deg=30.0, pitch_deg=0.0, roll_deg=0.0, latitude_deg=site.LATITUDE_DEG,
               noise_profile="imu500", seed=0, sample_rate_hz=100.0, method="best", formula="atan2", step=1.0,
               stop=600.0, platform=None, imu=None, compass=None, records=None, profile=None) -> SystemSpec:
    """The Platform -> FogImu -> Gyrocompass chain as a :class:`SystemSpec`.

    ``noise_profile``: the FogImu's noise profile and the Gyrocompass's noise prior (``none`` for
    ``ideal``); ``profile`` is its deprecated old name (a DeprecationWarning).
    ``platform``, ``imu``, ``compass``: extra ``{variable: value}`` settings.
    """
    if profile is not None:
        warnings.warn("chain_spec: the keyword profile is deprecated, use noise_profile", DeprecationWarning,
                      stacklevel=2)
        noise_profile = profile
    d = Path(fmu_dir)
    spec = SystemSpec(fmus={"platform": d / "Platform.fmu", "imu": d / "FogImu.fmu", "compass": d / "Gyrocompass.fmu"},
                      step=float(step), stop=float(stop))
    params = [("platform", "heading0_deg", heading_deg), ("platform", "pitch0_deg", pitch_deg),
              ("platform", "roll0_deg", roll_deg),
              ("imu", "noise_profile", noise_profile), ("imu", "seed", seed),
              ("imu", "sample_rate_hz", sample_rate_hz),
              ("imu", "latitude_deg", latitude_deg),
              ("compass", "latitude_deg", latitude_deg), ("compass", "method", method),
              ("compass", "formula", formula),
              ("compass", "noise_profile", noise_profile if noise_profile != "ideal" else "none"),
              ("compass", "sample_rate_hz", sample_rate_hz)]
    for alias, extra in (("platform", platform), ("imu", imu), ("compass", compass)):
        for k, v in (extra or {}).items():
            params.append((alias, k, v))
    spec.parameters = params
    spec.connections = list(CHAIN_CONNECTIONS)
    spec.records = records or [("platform", "heading_deg"), ("compass", "heading_deg"),
                               ("compass", "heading_sigma_deg"), ("compass", "pitch_deg"), ("compass", "roll_deg"),
                               ("compass", "aligned"), ("compass", "alignment_time_s"), ("imu", "sensor_ok"),
                               ("imu", "samples_in_step")]
    spec.validate()
    return spec

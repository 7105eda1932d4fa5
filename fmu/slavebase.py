"""Common base of the fogcompass FMU slaves (pythonfmu ``Fmi2Slave``).

A slave's FMI variables are its table in :mod:`fogcompass.fmu.contract` (the one
contract of the Python and the native build), set as ``VARIABLES``; the base class
registers them with pythonfmu, :meth:`FogcompassSlave.check_declared` enforces their
declared ranges and allowed strings, and the build (:mod:`fogcompass.fmu.build`)
completes the model description from the same table.

Call order: the base class keeps the FMI 2.0 co-simulation state machine of the
native build (instantiated -> initialization mode -> step mode -> terminated, and
error after a failed initialisation) and refuses, with the native build's messages,
doStep outside step mode, setup/enter/exit/terminate out of turn, and setting a fixed
parameter or a computed output after initialisation (a subclass's
``setup_experiment``, ``enter_initialization_mode``, ``exit_initialization_mode``,
``do_step`` and ``terminate`` run only when the call is allowed).

FMU state: the variable values, the phase and the slave's dynamic state
(:meth:`FogcompassSlave.internal_state`: plain numbers and arrays, no objects); a
restore rebuilds the models from the restored parameters
(:meth:`FogcompassSlave.build_from_state`) and only then changes the slave, so a
refused state leaves it as it was.  Serialised with :mod:`fogcompass.fmu.state_format`
(versioned, length-checked, CRC-32; no pickle): a damaged or crafted blob is refused.

Errors: a bad parameter raises ``ValueError`` naming the variable and the value
in ``exit_initialization_mode``; the fogcompass FMI shim turns that into
fmi2Error with the message in the log (the stock pythonfmu binary reports
fmi2Fatal).
"""

from __future__ import annotations

import copy
import functools
import math
import weakref


from fogcompass.fmu.contract import UNITS, Var, check_parameters, format_value
from fogcompass.fmu.state_format import StateFormatError, decode, encode
from fogcompass.model.sample_clock import SAMPLE_CLOCK_SLACK, accumulate_rows, samples_due
from fogcompass.model.state_fields import state_array, state_number
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial

__all__ = ["Var", "FogcompassSlave", "UNITS", "require", "CallOrderError", "state_array", "state_number", "PHASES",
           "accumulate_rows", "check_step_clock", "SAMPLE_CLOCK_SLACK", "samples_due"]

_KIND = {"real": Real, "integer": Integer, "boolean": Boolean, "string": String}


PHASES = ("instantiated", "initialization mode", "step mode", "terminated", "error")
INSTANTIATED, INIT_MODE, STEP_MODE, TERMINATED, ERROR = range(5)
#: the subclass methods the base class guards (the subclass's own versions are kept as ``_impl_<name>``)
_GUARDED = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step", "terminate")



def _g17(x: float) -> str:
    """C's %.17g."""
    return f"{x:.17g}"

def _weak_get(ref, name):
    return getattr(ref(), name)


def _weak_set(ref, name, value):
    setattr(ref(), name, value)


def _weak_set_both(ref, name, also, value):
    """Set ``name`` and the variable ``also`` it stands for (contract ``Var.sets``)."""
    slave = ref()
    setattr(slave, name, value)
    setattr(slave, also, value)


def weak_method(method):
    """A callable that calls the bound ``method`` while its object lives (and does nothing after): a callback
    an object hands to its own parts without making a reference cycle."""
    ref = weakref.WeakMethod(method)

    def call(*args, **kwargs):
        m = ref()
        return None if m is None else m(*args, **kwargs)

    return call


class CallOrderError(ValueError):
    """An FMI function called out of turn (the message names the function and the phase)."""


class FogcompassSlave(Fmi2Slave):
    """Base slave: registers ``VARIABLES``, keeps the call order and carries the internal state in the FMU state."""

    VARIABLES: tuple = ()
    author = "fogcompass"
    license = "MIT"
    version = "0.1.0"

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for name in _GUARDED:
            impl = cls.__dict__.get(name)
            if impl is not None:
                setattr(cls, f"_impl_{name}", impl)
                setattr(cls, name, getattr(FogcompassSlave, name))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.initialized = False
        self._phase = INSTANTIATED
        self._var_by_vr = {}
        me = weakref.ref(self)
        for v in self.VARIABLES:
            setattr(self, v.name, v.start)
            cls = _KIND[v.kind]
            kw = {"description": v.description}
            if v.causality == "parameter":
                kw.update(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
            elif v.causality == "input":
                kw.update(causality=Fmi2Causality.input,
                          variability=Fmi2Variability.continuous if v.kind == "real" else Fmi2Variability.discrete)
            else:
                kw.update(causality=Fmi2Causality.output,
                          variability=Fmi2Variability.continuous if v.kind == "real" else Fmi2Variability.discrete,
                          initial=Fmi2Initial.exact if v.initial_exact else Fmi2Initial.calculated)
            # getter/setter through a weak reference: pythonfmu's default lambdas hold the slave, which holds
            # them (self -> vars -> variable -> lambda -> self), so a freed instance waited for a full garbage
            # collection -- in a C host that keeps the interpreter's many long-lived objects, RSS grew by
            # ~0.3-0.9 KB per instantiate/free cycle
            var = cls(v.name, getter=functools.partial(_weak_get, me, v.name),
                      setter=(functools.partial(_weak_set_both, me, v.name, v.sets) if v.sets else
                              functools.partial(_weak_set, me, v.name)), **kw)
            self.register_variable(var)
            self._var_by_vr[var.value_reference] = v

    # --- call order ---------------------------------------------------------------------
    def _require_phase(self, fn: str, allowed) -> None:
        if self._phase not in allowed:
            raise CallOrderError(f"{fn} is not allowed in {PHASES[self._phase]}")

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._require_phase("fmi2SetupExperiment", (INSTANTIATED,))
        if not math.isfinite(start_time) or (stop_time is not None and not stop_time >= start_time):
            raise ValueError(f"fmi2SetupExperiment: start time {start_time:g} / stop time {stop_time} are not a "
                             "valid interval")
        impl = getattr(self, "_impl_setup_experiment", None)
        if impl is not None:
            impl(start_time, stop_time, tolerance)

    def enter_initialization_mode(self):
        self._require_phase("fmi2EnterInitializationMode", (INSTANTIATED,))
        impl = getattr(self, "_impl_enter_initialization_mode", None)
        if impl is not None:
            impl()
        self._phase = INIT_MODE

    def exit_initialization_mode(self):
        self._require_phase("fmi2ExitInitializationMode", (INIT_MODE,))
        try:
            self.check_declared()
            impl = getattr(self, "_impl_exit_initialization_mode", None)
            if impl is not None:
                impl()
        except BaseException:
            self._phase = ERROR
            raise
        self._phase = STEP_MODE

    def do_step(self, current_time, step_size):
        if self._phase != STEP_MODE:
            hint = (": call fmi2EnterInitializationMode and fmi2ExitInitializationMode first"
                    if self._phase < STEP_MODE else "")
            raise CallOrderError(f"fmi2DoStep is not allowed in {PHASES[self._phase]}{hint}")
        if not (math.isfinite(step_size) and step_size >= 0 and math.isfinite(current_time)):
            raise ValueError(f"fmi2DoStep: communication step {step_size:g} s at t = {current_time:g} s must be "
                             "finite and >= 0")
        self._check_input_ranges(current_time)
        return self._impl_do_step(current_time, step_size)

    def _check_input_ranges(self, t) -> None:
        """The declared ranges of the inputs (samples_in_step >= 0), with the native build's message."""
        for v in self.VARIABLES:
            if v.causality != "input" or v.kind not in ("real", "integer") or (v.min is None and v.max is None):
                continue
            x = getattr(self, v.name)
            lo = -math.inf if v.min is None else v.min
            hi = math.inf if v.max is None else v.max
            if not lo <= x <= hi:
                raise ValueError(f"input {v.name} = {format_value(x)} at t = {t:g} s is outside "
                                 f"{_g17(lo)}..{_g17(hi)}")

    def terminate(self):
        self._require_phase("fmi2Terminate", (STEP_MODE, INIT_MODE))
        impl = getattr(self, "_impl_terminate", None)
        if impl is not None:
            impl()
        self._phase = TERMINATED

    def _check_settable(self, fn: str, vrs) -> None:
        self._require_phase(fn, (INSTANTIATED, INIT_MODE, STEP_MODE))
        for vr in vrs:
            v = self._var_by_vr.get(vr)
            if v is None:
                raise ValueError(f"{fn}: value reference {vr} is not a variable of this FMU")
            if v.causality == "input":
                continue
            if self._phase in (INSTANTIATED, INIT_MODE):
                if v.causality == "parameter" or v.initial_exact:
                    continue
                raise ValueError(f"{fn}: {v.name} is an output computed by the FMU and cannot be set")
            kind = "parameter" if v.causality == "parameter" else "start value"
            raise ValueError(f"{fn}: {v.name} is a fixed {kind} and cannot be set after initialisation (in "
                             f"{PHASES[self._phase]})")

    def _check_type(self, fn: str, vrs, kind: str) -> None:
        for vr in vrs:
            v = self._var_by_vr.get(vr)
            if v is None or v.kind != kind:
                raise ValueError(f"{fn}: value reference {vr} is not a variable of this type")

    def initial_outputs(self) -> None:
        """In initialisation mode, compute the outputs that follow from the parameters and inputs set so far
        (called before every get there; a parameter set that is not valid yet leaves them as they are, the
        error comes at fmi2ExitInitializationMode).  Default: nothing to compute."""

    def _in_init(self) -> None:
        if self._phase == INIT_MODE:
            self.initial_outputs()

    def get_real(self, vrs):
        self._check_type("fmi2GetReal", vrs, "real")
        self._in_init()
        return super().get_real(vrs)

    def get_integer(self, vrs):
        self._check_type("fmi2GetInteger", vrs, "integer")
        self._in_init()
        return super().get_integer(vrs)

    def get_boolean(self, vrs):
        self._check_type("fmi2GetBoolean", vrs, "boolean")
        self._in_init()
        return super().get_boolean(vrs)

    def get_string(self, vrs):
        self._check_type("fmi2GetString", vrs, "string")
        self._in_init()
        return super().get_string(vrs)

    def set_real(self, vrs, values):
        self._check_type("fmi2SetReal", vrs, "real")
        self._check_settable("fmi2SetReal", vrs)
        super().set_real(vrs, values)

    def set_integer(self, vrs, values):
        self._check_type("fmi2SetInteger", vrs, "integer")
        self._check_settable("fmi2SetInteger", vrs)
        super().set_integer(vrs, values)

    def set_boolean(self, vrs, values):
        self._check_type("fmi2SetBoolean", vrs, "boolean")
        self._check_settable("fmi2SetBoolean", vrs)
        super().set_boolean(vrs, values)

    def set_string(self, vrs, values):
        self._check_type("fmi2SetString", vrs, "string")
        self._check_settable("fmi2SetString", vrs)
        super().set_string(vrs, values)

    # --- helpers for subclasses ---------------------------------------------------------
    def check_declared(self, values=None) -> None:
        """Raise ValueError for the first parameter outside its declared range or allowed strings."""
        source = values if values is not None else {v.name: getattr(self, v.name) for v in self.VARIABLES}
        check_parameters(self.VARIABLES, {v.name: source[v.name] for v in self.VARIABLES
                                          if v.causality == "parameter"})

    def check_finite_inputs(self, names) -> None:
        """Raise ValueError naming the first non-finite input."""
        for name in names:
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"input {name} = {value} is not finite")

    def internal_state(self) -> dict:
        """The dynamic state beyond the FMI variables, as plain values and arrays (override)."""
        return {}

    def build_from_state(self, p, internal: dict) -> dict:
        """The attributes to set for a restored state (override): ``p`` holds the restored variable values
        (``p.name``), ``internal`` what :meth:`internal_state` returned.  Must not change ``self``; raise
        ValueError if the state does not fit."""
        return {}

    # --- FMU state ----------------------------------------------------------------------
    def _get_fmu_state(self):
        if self._phase == ERROR:
            raise CallOrderError(f"fmi2GetFMUstate is not allowed in {PHASES[ERROR]}")
        values = {v.name: getattr(self, v.name) for v in self.VARIABLES}
        internal = self.internal_state() if self._phase in (STEP_MODE, TERMINATED) else {}
        return {"slave": type(self).__name__, "phase": self._phase, "values": values,
                "internal": copy.deepcopy(internal)}

    def _set_fmu_state(self, state):
        try:
            self._restore_fmu_state(state)
        except ValueError as exc:
            raise type(exc)(f"fmi2SetFMUstate: {exc}") from None

    def _restore_fmu_state(self, state):
        if not isinstance(state, dict) or set(state) != {"slave", "phase", "values", "internal"}:
            raise ValueError("the FMU state is not a fogcompass slave state")
        if state["slave"] != type(self).__name__:
            raise ValueError(f"the FMU state is of a {state['slave']!r} FMU, not {type(self).__name__!r}")
        phase = state["phase"]
        if not isinstance(phase, int) or isinstance(phase, bool) or not INSTANTIATED <= phase <= TERMINATED:
            raise ValueError(f"the FMU state has an impossible phase {phase!r}")
        values = state["values"]
        if not isinstance(values, dict) or set(values) != {v.name for v in self.VARIABLES}:
            raise ValueError("the FMU state's variables are not this FMU's")
        clean = {}
        for v in self.VARIABLES:
            clean[v.name] = _typed(v, values[v.name])
        internal = state["internal"]
        if not isinstance(internal, dict):
            raise ValueError("the FMU state's internal part is not a dict")
        attrs = {}
        if phase in (STEP_MODE, TERMINATED):
            self.check_declared(clean)
            attrs = self.build_from_state(_Params(clean), copy.deepcopy(internal))
        # everything checked and built: now change the slave
        for name, value in clean.items():
            setattr(self, name, value)
        for name, value in attrs.items():
            setattr(self, name, value)
        self._phase = phase
        self.initialized = phase in (STEP_MODE, TERMINATED)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return encode(state)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        try:
            return decode(data)
        except StateFormatError as exc:
            raise StateFormatError(f"fmi2DeSerializeFMUstate: {exc}") from None


class _Params:
    """Read-only view of restored variable values as attributes."""

    def __init__(self, values: dict):
        self.__dict__.update(values)


def _typed(v: Var, value):
    """A restored variable value of the right type (bool/int/float/str), or ValueError."""
    if v.kind == "real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"the FMU state's {v.name} is not a number")
        return float(value)
    if v.kind == "integer":
        if isinstance(value, bool) or not isinstance(value, int) or not -(2**31) <= value < 2**31:
            raise ValueError(f"the FMU state's {v.name} is not a 32-bit integer")
        return int(value)
    if v.kind == "boolean":
        if not isinstance(value, bool):
            raise ValueError(f"the FMU state's {v.name} is not a boolean")
        return value
    if not isinstance(value, str):
        raise ValueError(f"the FMU state's {v.name} is not a string")
    return value


def check_step_clock(slave, t: float, h: float, t0: float, fs: float, held: str, flag: str) -> None:
    """The FogImu's checks of a communication step against its sample clock (the native build's messages): not
    before the start time, within the clock's range, at most MAX_STEP_SAMPLES new samples.  On failure the
    boolean output ``flag`` is set false and a ValueError names the step (``held``: what happens to the outputs)."""
    from fogcompass.fmu.contract import MAX_SAMPLE_CLOCK, MAX_STEP_SAMPLES

    problem = None
    due = (t + h - t0) * fs
    if not t - t0 >= -1e-9 * max(1.0, abs(t0)):
        problem = f"fmi2DoStep: t = {t:g} s is before the start time {t0:g} s; {held}"
    elif not due <= MAX_SAMPLE_CLOCK:
        problem = (f"fmi2DoStep: the step to t = {t + h:g} s is {due:.3g} samples from the start at sample_rate_hz = "
                   f"{fs:g} Hz, beyond the sample clock's range ({MAX_SAMPLE_CLOCK:.3g}); {held}")
    else:
        new = samples_due(t + h, t0, fs) - samples_due(t, t0, fs)
        if new > MAX_STEP_SAMPLES + 1:
            problem = (f"fmi2DoStep: the step from t = {t:g} s to {t + h:g} s is about {new} samples at sample_rate_hz "
                       f"= {fs:g} Hz, more than the {MAX_STEP_SAMPLES} one step may produce: take shorter steps; {held}")
    if problem is not None:
        setattr(slave, flag, False)
        raise ValueError(problem)


def require(condition: bool, message: str) -> None:
    """Raise ValueError(message) unless condition (parameter checks)."""
    if not condition:
        raise ValueError(message)

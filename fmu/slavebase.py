"""Common base of the fogcompass FMU slaves (pythonfmu ``Fmi2Slave``).

A slave's FMI variables are its table in :mod:`fogcompass.fmu.contract` (the one
contract of the Python and the native build), set as ``VARIABLES``; the base class
registers them with pythonfmu, :meth:`FogcompassSlave.check_declared` enforces their
declared ranges and allowed strings, and the build (:mod:`fogcompass.fmu.build`)
completes the model description from the same table.

The full internal state (models, filters, windows, random generators) is part
of the FMU state: ``_get_fmu_state`` returns the variable values plus a deep
copy of what :meth:`FogcompassSlave.internal_state` returns, so a restore
repeats the outputs bit for bit; serialisation uses pickle (the bytes are only
ever read back by the same FMU).

Errors: a bad parameter raises ``ValueError`` naming the variable and the value
in ``exit_initialization_mode``; the fogcompass FMI shim turns that into
fmi2Error with the message in the log (the stock pythonfmu binary reports
fmi2Fatal).
"""

from __future__ import annotations

import copy
import math
import pickle

from fogcompass.fmu.contract import UNITS, Var, check_parameters
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial

__all__ = ["Var", "FogcompassSlave", "UNITS", "require"]

_KIND = {"real": Real, "integer": Integer, "boolean": Boolean, "string": String}


class FogcompassSlave(Fmi2Slave):
    """Base slave: registers ``VARIABLES`` and carries the internal state in the FMU state."""

    VARIABLES: tuple = ()
    author = "fogcompass"
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.initialized = False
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
            self.register_variable(cls(v.name, **kw))

    # --- helpers for subclasses ---------------------------------------------------------
    def check_declared(self) -> None:
        """Raise ValueError for the first parameter outside its declared range or allowed strings."""
        check_parameters(self.VARIABLES, {v.name: getattr(self, v.name) for v in self.VARIABLES
                                          if v.causality == "parameter"})

    def check_finite_inputs(self, names) -> None:
        """Raise ValueError naming the first non-finite input."""
        for name in names:
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"input {name} = {value} is not finite")

    def internal_state(self) -> dict:
        """State beyond the FMI variables (override)."""
        return {}

    def restore_internal_state(self, state: dict) -> None:
        """Restore :meth:`internal_state` (override)."""

    # --- FMU state ----------------------------------------------------------------------
    def _get_fmu_state(self):
        values = {v.name: getattr(self, v.name) for v in self.VARIABLES}
        return copy.deepcopy({"values": values, "initialized": self.initialized,
                              "internal": self.internal_state()})

    def _set_fmu_state(self, state):
        state = copy.deepcopy(state)
        for name, value in state["values"].items():
            setattr(self, name, value)
        self.initialized = state["initialized"]
        self.restore_internal_state(state["internal"])

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        return pickle.loads(data)  # noqa: S301 - bytes produced by this FMU's own serialiser


def require(condition: bool, message: str) -> None:
    """Raise ValueError(message) unless condition (parameter checks)."""
    if not condition:
        raise ValueError(message)

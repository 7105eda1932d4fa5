"""Tests of fogcompass.fmu.shim: our FMI 2.0 binary for pythonfmu FMUs.

FMU integration tier: tiny slaves are built with pythonfmu into a temporary
directory, the shim replaces pythonfmu's binary, and the FMUs are run by fmpy
(in this process and in a subprocess) and by a C host compiled here that links
only libdl and runs with an empty environment. The shim is compiled once per
session (and cached on disk by build_shim).
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from pythonfmu.builder import FmuBuilder

from fogcompass.fmu.shim import (
    PLATFORM_FOLDER,
    SHIM_SOURCE,
    ShimBuildError,
    build_shim,
    install_shim,
    python_embedding,
)

pytestmark = pytest.mark.fmu  # tiny pythonfmu FMUs of its own behind the shim (not the fogcompass FMUs)

FMI_ERROR = 3  # fmi2Error

ADDER_SOURCE = '''
"""y = gain * u with a step counter and a running integral (imports numpy)."""
import math

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status


class Adder(Fmi2Slave):
    author = "fogcompass tests"
    description = "y = gain * u"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.gain = 3.0
        self.u = 0.0
        self.y = 0.0
        self.total = 0.0
        self.steps = 0
        self.positive = False
        self.label = "adder"
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Real("total", causality=Fmi2Causality.output))
        self.register_variable(Integer("steps", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Boolean("positive", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(String("label", causality=Fmi2Causality.parameter,
                                      variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        if self.gain < 0:
            raise ValueError(
                f"gain = {self.gain:g} is outside [0, inf); expected a non-negative gain")
        self.log(f"gain {self.gain:g} accepted (100% of nominal)")

    def do_step(self, current_time, step_size):
        if math.isnan(self.u):
            self.log("input u is NaN", status=Fmi2Status.warning)
            raise ValueError(f"u is NaN at t = {current_time:g} s; expected a finite input")
        self.y = float(np.multiply(self.gain, self.u))
        self.total += self.y * step_size
        self.steps += 1
        self.positive = self.y > 0
        return True

    def _get_fmu_state(self):
        return {"gain": self.gain, "u": self.u, "y": self.y, "total": self.total,
                "steps": self.steps, "label": self.label}

    def _set_fmu_state(self, state):
        for name, value in state.items():
            setattr(self, name, value)
'''

PLAIN_SOURCE = '''
"""A slave without numpy: x integrates u."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Plain(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 1.0
        self.x = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.x += self.u * step_size
        return True
'''

C_HOST_SOURCE = r'''
/* A minimal FMI 2.0 co-simulation host: dlopen + dlsym, no libpython. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list ap;
    (void)env;
    printf("LOG %d %s %s: ", (int)status, name, category ? category : "");
    va_start(ap, message);
    vprintf(message, ap);
    va_end(ap);
    printf("\n");
}

#define LOAD(T, name) T *name = (T *)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }
#define CHECK(call, expected) do { fmi2Status st_ = (call); if (st_ != (expected)) { \
    fprintf(stderr, "%s returned %d, expected %d\n", #call, (int)st_, (int)(expected)); \
    return 3; } } while (0)

/* usage: host LIB RESOURCE_URI VR_IN VR_OUT U [VR_GAIN GAIN EXPECTED_EXIT_INIT_STATUS] */
int main(int argc, char **argv)
{
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference vr_in, vr_out, vr_gain = 0;
    fmi2Real u, gain = 0.0, y = 0.0, t = 0.0, h = 0.01;
    int has_gain = argc >= 9, expected = fmi2OK, i;
    void *lib;
    fmi2Component c;
    if (argc < 6) { fprintf(stderr, "usage\n"); return 1; }
    vr_in = (fmi2ValueReference)strtoul(argv[3], NULL, 10);
    vr_out = (fmi2ValueReference)strtoul(argv[4], NULL, 10);
    u = strtod(argv[5], NULL);
    if (has_gain) {
        vr_gain = (fmi2ValueReference)strtoul(argv[6], NULL, 10);
        gain = strtod(argv[7], NULL);
        expected = atoi(argv[8]);
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    {
        LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
        LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)
        LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
        LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
        LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
        LOAD(fmi2SetRealTYPE, fmi2SetReal)
        LOAD(fmi2GetRealTYPE, fmi2GetReal)
        LOAD(fmi2DoStepTYPE, fmi2DoStep)
        LOAD(fmi2TerminateTYPE, fmi2Terminate)
        LOAD(fmi2GetVersionTYPE, fmi2GetVersion)
        if (strcmp(fmi2GetVersion(), "2.0") != 0) return 4;
        c = fmi2Instantiate("host", fmi2CoSimulation, "", argv[2], &cb, fmi2False, fmi2False);
        if (!c) { fprintf(stderr, "fmi2Instantiate returned NULL\n"); return 5; }
        CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
        if (has_gain) CHECK(fmi2SetReal(c, &vr_gain, 1, &gain), fmi2OK);
        CHECK(fmi2EnterInitializationMode(c), fmi2OK);
        CHECK(fmi2ExitInitializationMode(c), expected);
        if (expected == fmi2OK) {
            for (i = 0; i < 100; i++) {
                CHECK(fmi2SetReal(c, &vr_in, 1, &u), fmi2OK);
                CHECK(fmi2DoStep(c, t, h, fmi2True), fmi2OK);
                t += h;
                CHECK(fmi2GetReal(c, &vr_out, 1, &y), fmi2OK);
            }
            CHECK(fmi2Terminate(c), fmi2OK);
            printf("RESULT %.17g\n", y);
        } else {
            printf("RESULT exitInitializationMode status %d\n", expected);
        }
        fmi2FreeInstance(c);
    }
    if (dlclose(lib) != 0) { fprintf(stderr, "dlclose: %s\n", dlerror()); return 6; }
    fflush(stdout);
    return 0;
}
'''


# ---------------------------------------------------------------------------
# fixtures
# ---------------------------------------------------------------------------


def _build_fmu(workdir: Path, module: str, source: str) -> Path:
    """Build a pythonfmu FMU from `source`, leaving sys.path and sys.modules as found."""
    src_dir = workdir / f"{module}_src"
    src_dir.mkdir()
    script = src_dir / f"{module}.py"
    script.write_text(textwrap.dedent(source), encoding="utf-8")
    saved_path = list(sys.path)
    try:
        fmu = FmuBuilder.build_FMU(
            script,
            dest=workdir,
            project_files=[],
            needsExecutionTool="true",
            canGetAndSetFMUstate="true",
            canSerializeFMUstate="true",
        )
    finally:
        sys.path[:] = saved_path
        sys.modules.pop(module, None)
    return Path(fmu)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("shim")


@pytest.fixture(scope="module")
def shim_so(workdir) -> Path:
    return build_shim(workdir / "fmi2_shim.so")


@pytest.fixture(scope="module")
def stock_fmu(workdir) -> Path:
    """The Adder FMU as pythonfmu built it (stock binary)."""
    (workdir / "stock").mkdir()
    return _build_fmu(workdir / "stock", "shim_adder", ADDER_SOURCE)


@pytest.fixture(scope="module")
def adder_fmu(workdir, stock_fmu, shim_so) -> Path:
    fmu = workdir / "Adder.fmu"
    shutil.copyfile(stock_fmu, fmu)
    install_shim(fmu)
    return fmu


@pytest.fixture(scope="module")
def plain_fmu(workdir, shim_so) -> Path:
    (workdir / "plain").mkdir()
    fmu = _build_fmu(workdir / "plain", "shim_plain", PLAIN_SOURCE)
    install_shim(fmu)
    return fmu


@pytest.fixture(scope="module")
def c_host(workdir) -> Path:
    src = workdir / "host.c"
    src.write_text(C_HOST_SOURCE, encoding="utf-8")
    exe = workdir / "host"
    fmi_headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(
        ["cc", "-std=c99", "-Wall", "-I", str(fmi_headers), str(src), "-o", str(exe), "-ldl"],
        check=True,
        capture_output=True,
    )
    return exe


def _vrs(fmu: Path) -> dict[str, int]:
    md = fmpy.read_model_description(str(fmu))
    return {v.name: v.valueReference for v in md.modelVariables}


class LogCapture:
    """An fmi2CallbackFunctions whose logger records (status, category, message)."""

    def __init__(self):
        self.records: list[tuple[int, str, str]] = []
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        from fmpy.logging import addLoggerProxy  # formats the printf-style message

        addLoggerProxy(ctypes.byref(self.callbacks))

    def _log(self, env, instance_name, status, category, message):
        self.records.append((status, (category or b"").decode(), message.decode()))

    def messages(self, status: int | None = None) -> list[str]:
        return [m for s, _, m in self.records if status is None or s == status]


def _slave(fmu: Path, unzipdir: Path, name: str, log: LogCapture, logging_on=False) -> FMU2Slave:
    md = fmpy.read_model_description(str(fmu))
    slave = FMU2Slave(
        guid=md.guid,
        unzipDirectory=str(unzipdir),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    slave.instantiate(callbacks=log.callbacks, loggingOn=logging_on)
    return slave


# ---------------------------------------------------------------------------
# build and install
# ---------------------------------------------------------------------------


def test_shim_exports_only_fmi2_functions(shim_so):
    out = subprocess.run(
        ["nm", "-D", "--defined-only", str(shim_so)], check=True, capture_output=True, text=True
    ).stdout
    symbols = {line.split()[-1] for line in out.splitlines() if line.strip()}
    expected = {
        "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
        "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
        "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal",
        "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger",
        "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
        "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
        "fmi2DeSerializeFMUstate", "fmi2GetDirectionalDerivative",
        "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep",
        "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
        "fmi2GetBooleanStatus", "fmi2GetStringStatus",
    }
    assert symbols == expected


def test_shim_links_libpython_with_rpath(shim_so):
    emb = python_embedding()
    out = subprocess.run(
        ["readelf", "-d", str(shim_so)], check=True, capture_output=True, text=True
    ).stdout
    assert f"lib{emb.link_name}.so" in out
    assert str(emb.libdir) in out  # RUNPATH / RPATH


def test_build_shim_is_cached_and_names_output(workdir, shim_so):
    out_dir = workdir / "named"
    out_dir.mkdir()
    built = build_shim(out_dir, model_identifier="Foo")
    assert built == out_dir / "Foo.so"
    assert built.read_bytes() == shim_so.read_bytes()


def test_build_shim_without_compiler_raises(workdir, monkeypatch):
    monkeypatch.setenv("PATH", str(workdir / "no-such-bin"))
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(ShimBuildError, match="no C compiler found"):
        build_shim(workdir / "never.so")


def test_build_shim_without_shared_libpython_raises(workdir, monkeypatch):
    import sysconfig

    real = sysconfig.get_config_var
    monkeypatch.setattr(
        sysconfig, "get_config_var",
        lambda name: 0 if name == "Py_ENABLE_SHARED" else real(name),
    )
    with pytest.raises(ShimBuildError, match="Py_ENABLE_SHARED=0"):
        build_shim(workdir / "never.so")


def test_install_shim_replaces_only_the_linux_binary(stock_fmu, adder_fmu, shim_so):
    member = f"binaries/{PLATFORM_FOLDER}/Adder.so"
    with zipfile.ZipFile(stock_fmu) as before, zipfile.ZipFile(adder_fmu) as after:
        assert sorted(before.namelist()) == sorted(after.namelist())
        for name in before.namelist():
            if name != member:
                assert before.read(name) == after.read(name), name
        assert after.read(member) == shim_so.read_bytes()
        assert before.read(member) != after.read(member)
        assert (after.getinfo(member).external_attr >> 16) & 0o111


def test_install_shim_rejects_non_fmu(workdir):
    bogus = workdir / "bogus.fmu"
    bogus.write_text("not a zip")
    with pytest.raises(ValueError, match="is not a zip file"):
        install_shim(bogus)


def test_shim_never_finalizes_python():
    source = SHIM_SOURCE.read_text()
    assert "Py_Finalize(" not in source and "Py_FinalizeEx(" not in source


# ---------------------------------------------------------------------------
# fmpy (Python host)
# ---------------------------------------------------------------------------


def test_simulate_fmu_outputs(adder_fmu):
    result = fmpy.simulate_fmu(
        str(adder_fmu),
        start_values={"gain": 2.5, "u": 2.0},
        stop_time=1.0,
        step_size=0.1,
        output_interval=0.1,
        output=["y", "steps", "total", "positive"],
    )
    assert result["y"][-1] == 5.0
    assert result["steps"][-1] == 10
    assert result["total"][-1] == pytest.approx(5.0, rel=1e-12)
    assert bool(result["positive"][-1])


def test_two_instances_and_two_fmus_in_one_process(adder_fmu, plain_fmu, tmp_path):
    log = LogCapture()
    adder_dir = Path(fmpy.extract(str(adder_fmu), unzipdir=tmp_path / "adder"))
    plain_dir = Path(fmpy.extract(str(plain_fmu), unzipdir=tmp_path / "plain"))
    vr = _vrs(adder_fmu)
    pvr = _vrs(plain_fmu)
    a = _slave(adder_fmu, adder_dir, "a", log)
    b = _slave(adder_fmu, adder_dir, "b", log)
    p = _slave(plain_fmu, plain_dir, "p", log)
    gains = {"a": 2.0, "b": 0.5}
    try:
        for name, slave in (("a", a), ("b", b), ("p", p)):
            slave.setupExperiment(startTime=0.0)
            if name in gains:
                slave.setReal([vr["gain"]], [gains[name]])
                slave.setString([vr["label"]], [f"instance {name}"])
            slave.enterInitializationMode()
            slave.exitInitializationMode()
        rng = np.random.default_rng(20250101)
        for k, (ua, ub) in enumerate(rng.uniform(-3, 3, size=(20, 2))):
            a.setReal([vr["u"]], [ua])
            b.setReal([vr["u"]], [ub])
            for slave in (a, b, p):
                slave.doStep(currentCommunicationPoint=0.1 * k, communicationStepSize=0.1)
            assert a.getReal([vr["y"]]) == [2.0 * ua]
            assert b.getReal([vr["y"]]) == [0.5 * ub]
            assert a.getBoolean([vr["positive"]]) == [bool(ua > 0)]
        a.doStep(currentCommunicationPoint=2.0, communicationStepSize=0.1)
        assert a.getInteger([vr["steps"]]) == [21]
        assert b.getInteger([vr["steps"]]) == [20]
        assert a.getString([vr["label"]]) == [b"instance a"]
        assert b.getString([vr["label"]]) == [b"instance b"]
        assert p.getReal([pvr["x"]]) == [pytest.approx(2.0, rel=1e-12)]
        assert str(adder_dir / "resources") in sys.path
    finally:
        for slave in (a, b, p):
            slave.freeInstance()
    assert log.messages(FMI_ERROR) == []
    # the resources directories leave sys.path with the last instance using them
    assert str(adder_dir / "resources") not in sys.path
    assert str(plain_dir / "resources") not in sys.path


def test_instances_in_concurrent_threads(adder_fmu, tmp_path):
    unzipdir = Path(fmpy.extract(str(adder_fmu), unzipdir=tmp_path / "x"))
    vr = _vrs(adder_fmu)
    results: dict[int, tuple[list[float], list[int]]] = {}
    errors: list[BaseException] = []

    def run(index: int) -> None:
        log = LogCapture()
        try:
            s = _slave(adder_fmu, unzipdir, f"thread{index}", log)
            try:
                s.setupExperiment(startTime=0.0)
                s.setReal([vr["gain"]], [float(index)])
                s.enterInitializationMode()
                s.exitInitializationMode()
                for k in range(200):
                    s.setReal([vr["u"]], [1.0])
                    s.doStep(currentCommunicationPoint=0.01 * k, communicationStepSize=0.01)
                results[index] = (s.getReal([vr["y"]]), s.getInteger([vr["steps"]]))
            finally:
                s.freeInstance()
        except BaseException as exc:  # collected and re-raised in the main thread
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert errors == []
    assert results == {i: ([float(i)], [200]) for i in range(4)}


def test_log_queue_is_forwarded_with_percent_intact(adder_fmu, tmp_path):
    log = LogCapture()
    unzipdir = Path(fmpy.extract(str(adder_fmu), unzipdir=tmp_path / "x"))
    s = _slave(adder_fmu, unzipdir, "logged", log, logging_on=True)
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
    finally:
        s.freeInstance()
    assert "gain 3 accepted (100% of nominal)" in log.messages(0)


BAD_GAIN_SCRIPT = """
import json, sys
import fmpy
from fmpy.fmi1 import FMICallException

records = []
def logger(component, instance_name, status, category, message):
    records.append([status, category.decode(), message.decode()])

try:
    fmpy.simulate_fmu(sys.argv[1], start_values={"gain": -1.0}, stop_time=0.1, logger=logger)
except FMICallException as exc:
    outcome = {"function": exc.function, "status": exc.status}
else:
    outcome = {"function": None, "status": 0}
outcome["records"] = records
print(json.dumps(outcome))
"""


def test_bad_parameter_gives_fmi2_error_with_message(adder_fmu, tmp_path):
    script = tmp_path / "bad_gain.py"
    script.write_text(BAD_GAIN_SCRIPT, encoding="utf-8")
    proc = subprocess.run(
        [sys.executable, str(script), str(adder_fmu)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    outcome = json.loads(proc.stdout.strip().splitlines()[-1])
    assert outcome["function"] == "fmi2ExitInitializationMode"
    assert outcome["status"] == FMI_ERROR
    errors = [r for r in outcome["records"] if r[0] == FMI_ERROR]
    assert errors == [
        [
            FMI_ERROR,
            "logStatusError",
            "ValueError: gain = -1 is outside [0, inf); expected a non-negative gain",
        ]
    ]


def test_exception_in_do_step_then_reset(adder_fmu, tmp_path):
    log = LogCapture()
    unzipdir = Path(fmpy.extract(str(adder_fmu), unzipdir=tmp_path / "x"))
    vr = _vrs(adder_fmu)
    s = _slave(adder_fmu, unzipdir, "nan", log)
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        s.setReal([vr["u"]], [float("nan")])
        with pytest.raises(FMICallException) as info:
            s.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.5)
        assert info.value.status == FMI_ERROR
        # the slave's own message (queued before it raised) comes first
        assert log.records[-2:] == [
            (1, "logStatusWarning", "input u is NaN"),
            (FMI_ERROR, "logStatusError",
             "ValueError: u is NaN at t = 0 s; expected a finite input"),
        ]
        with pytest.raises(FMICallException) as info:
            s.getReal([12345])
        assert info.value.status == FMI_ERROR
        assert log.messages(FMI_ERROR)[-1] == "KeyError: 12345"
        s.reset()  # a fresh Python instance
        assert s.getReal([vr["u"], vr["gain"]]) == [0.0, 3.0]
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        s.setReal([vr["u"]], [1.5])
        s.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.5)
        assert s.getReal([vr["y"]]) == [4.5]
    finally:
        s.freeInstance()


def test_instantiate_failure_returns_null_and_logs_why(adder_fmu, tmp_path):
    log = LogCapture()
    unzipdir = Path(fmpy.extract(str(adder_fmu), unzipdir=tmp_path / "x"))
    (unzipdir / "resources" / "slavemodule.txt").write_text("no_such_slave_module")
    with pytest.raises(Exception, match="Failed to instantiate model"):
        _slave(adder_fmu, unzipdir, "broken", log)
    (message,) = log.messages(FMI_ERROR)
    assert message.startswith("FileNotFoundError: slave module ")
    assert "no_such_slave_module.py" in message


def test_fmu_state_get_set_and_serialize_repeat_outputs(adder_fmu, tmp_path):
    log = LogCapture()
    unzipdir = Path(fmpy.extract(str(adder_fmu), unzipdir=tmp_path / "x"))
    vr = _vrs(adder_fmu)
    outs = [vr["y"], vr["total"]]
    s = _slave(adder_fmu, unzipdir, "state", log)
    rng = np.random.default_rng(7)
    inputs = rng.normal(size=10)

    def run(t0: float) -> list[tuple[list[float], list[int]]]:
        seen = []
        for k, u in enumerate(inputs):
            s.setReal([vr["u"]], [float(u)])
            s.doStep(currentCommunicationPoint=t0 + 0.1 * k, communicationStepSize=0.1)
            seen.append((s.getReal(outs), s.getInteger([vr["steps"]])))
        return seen

    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        run(0.0)
        state = s.getFMUstate()
        blob = s.serializeFMUstate(state)
        first = run(1.0)
        s.setFMUstate(state)
        assert run(1.0) == first
        restored = s.deSerializeFMUstate(blob)
        run(2.0)
        s.setFMUstate(restored)
        assert run(1.0) == first
        s.getFMUstate()  # overwriting an existing state is allowed too
        s.freeFMUstate(state)
        s.freeFMUstate(restored)
    finally:
        s.freeInstance()
    assert log.messages(FMI_ERROR) == []


# ---------------------------------------------------------------------------
# C host (no libpython linked, empty environment)
# ---------------------------------------------------------------------------


def _run_c_host(c_host: Path, fmu: Path, tmp_path: Path, *args: str,
                uri_form: str = "file:///") -> subprocess.CompletedProcess:
    md = fmpy.read_model_description(str(fmu))
    # a space in the path exercises the %20 decoding of the resource URI
    unzipdir = Path(fmpy.extract(str(fmu), unzipdir=tmp_path / "with space"))
    lib = unzipdir / "binaries" / PLATFORM_FOLDER / f"{md.coSimulation.modelIdentifier}.so"
    uri = (unzipdir / "resources").as_uri()  # file:///...
    assert uri.startswith("file:///") and "%20" in uri
    uri = {
        "file:///": uri,
        "file:/": "file:" + uri[len("file://"):],
        "file://localhost/": "file://localhost" + uri[len("file://"):] + "/",
    }[uri_form]
    return subprocess.run(
        [str(c_host), str(lib), uri, *args],
        env={"PATH": os.environ["PATH"]},
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_c_host_runs_numpy_slave_in_clean_environment(c_host, adder_fmu, tmp_path):
    vr = _vrs(adder_fmu)
    proc = _run_c_host(
        c_host, adder_fmu, tmp_path, str(vr["u"]), str(vr["y"]), "1.25", str(vr["gain"]), "4", "0"
    )
    assert proc.returncode == 0, proc.stderr
    assert "RESULT 5\n" in proc.stdout
    assert "corrupted" not in proc.stderr
    assert proc.stderr == ""


@pytest.mark.parametrize("uri_form", ["file:///", "file:/", "file://localhost/"])
def test_c_host_runs_plain_slave_in_clean_environment(c_host, plain_fmu, tmp_path, uri_form):
    vr = _vrs(plain_fmu)
    proc = _run_c_host(
        c_host, plain_fmu, tmp_path, str(vr["u"]), str(vr["x"]), "2", uri_form=uri_form
    )
    assert proc.returncode == 0, proc.stderr
    value = float(proc.stdout.split("RESULT ")[1].split()[0])
    assert value == pytest.approx(2.0, rel=1e-12)  # 100 steps of 0.01 s at u = 2
    assert proc.stderr == ""


def test_c_host_sees_fmi2_error_for_bad_gain(c_host, adder_fmu, tmp_path):
    vr = _vrs(adder_fmu)
    proc = _run_c_host(
        c_host, adder_fmu, tmp_path, str(vr["u"]), str(vr["y"]), "1", str(vr["gain"]), "-1",
        str(FMI_ERROR),
    )
    assert proc.returncode == 0, proc.stderr
    assert (
        "LOG 3 host logStatusError: ValueError: gain = -1 is outside [0, inf); "
        "expected a non-negative gain\n" in proc.stdout
    )
    assert "Traceback" not in proc.stderr
    assert proc.stderr == ""

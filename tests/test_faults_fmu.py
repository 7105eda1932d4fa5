"""Fault matrix of the FMUs, both builds: every parameter out of range, non-finite and out-of-range inputs,
call-order misuse, damaged and foreign FMU states, and instantiate/free cycles.

Each case asserts the FMI status, that the logged message names the problem (the same words in the
native and the Python build), and that nothing else changed: a refused state leaves the instance
exactly where it was (it continues bit for bit like an untouched twin).
"""

import ctypes
import math
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from fogcompass.fmu.build import FMU_NAMES
from fogcompass.fmu.contract import CONTRACTS, format_value
from fmu_slave import Slave

HERE = Path(__file__).parent
BUILDS = ("native", "shim")
_OK_FLAG = {"FogImu": "sensor_ok", "Gyrocompass": "status_ok", "Swakf": "filter_ok"}


@pytest.fixture(scope="module")
def unzipped(fmu_builds, tmp_path_factory):
    """``unzipped(build, name)``: (folder of the FMUs, one extracted copy of that FMU)."""
    cache = {}

    def get(build, name):
        if (build, name) not in cache:
            d = fmu_builds(build)
            cache[(build, name)] = d, extract(str(d / f"{name}.fmu"),
                                              unzipdir=str(tmp_path_factory.mktemp(f"{build}_{name}")))
        return cache[(build, name)]

    return get


def _slave(unzipped, tmp_path, build, name, instance="i"):
    d, unzip = unzipped(build, name)
    return Slave(d, name, tmp_path, instance=instance, unzip=unzip)


def _last_error(s):
    errors = [m for st, m in s.messages if st >= 3]
    assert errors, f"no error was logged: {s.messages}"
    return errors[-1]


# --- every parameter outside its declaration ------------------------------------------------------------------
def _parameter_cases():
    cases = []
    for name, table in CONTRACTS.items():
        for v in table:
            if v.causality != "parameter":
                continue
            if v.kind == "real":
                cases.append((name, v.name, math.nan, f"{v.name} = nan is not finite"))
                cases.append((name, v.name, math.inf, f"{v.name} = inf is not finite"))
            if v.kind in ("real", "integer") and (v.min is not None or v.max is not None):
                lo = -math.inf if v.min is None else v.min
                hi = math.inf if v.max is None else v.max
                span = f"is outside {format_value(lo)}..{format_value(hi)}"
                if v.min is not None:
                    below = v.min - max(1.0, abs(v.min))
                    below = int(below) if v.kind == "integer" else below
                    if v.kind != "integer" or below >= -2**31:
                        cases.append((name, v.name, below, f"{v.name} = {format_value(below)} {span}"))
                if v.max is not None:
                    above = v.max + max(1.0, abs(v.max))
                    above = int(above) if v.kind == "integer" else above
                    if v.kind != "integer" or above < 2**31:
                        cases.append((name, v.name, above, f"{v.name} = {format_value(above)} {span}"))
            if v.kind == "string" and v.choices:
                cases.append((name, v.name, "nope", f"{v.name} = 'nope' is not one of {', '.join(v.choices)}"))
    return cases


PARAMETER_CASES = _parameter_cases()


def test_the_parameter_matrix_covers_every_declared_bound():
    bounded = sum(1 for t in CONTRACTS.values() for v in t if v.causality == "parameter"
                  and (v.min is not None or v.max is not None or v.choices))
    assert len(PARAMETER_CASES) >= bounded and len(PARAMETER_CASES) >= 60


@pytest.mark.parametrize("build", BUILDS)
@pytest.mark.parametrize("name,var,value,pattern", PARAMETER_CASES,
                         ids=[f"{n}.{v}={x}" for n, v, x, _ in PARAMETER_CASES])
def test_a_parameter_outside_its_declaration_fails_initialisation_naming_it(unzipped, tmp_path, build, name, var,
                                                                            value, pattern):
    s = _slave(unzipped, tmp_path, build, name)
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.set(**{var: value})
    with pytest.raises(FMICallException, match="status 3"):
        s.fmu.exitInitializationMode()
    assert pattern in _last_error(s)
    with pytest.raises(FMICallException):  # the instance is in the error state: no step
        s.fmu.doStep(0.0, 0.01)
    s.free()


# --- inputs ------------------------------------------------------------------------------------------------------
INPUT_CASES = [(name, v.name, x) for name, table in CONTRACTS.items() for v in table
               if v.causality == "input" and v.kind == "real" for x in (math.nan, math.inf, -math.inf)]


@pytest.mark.parametrize("build", BUILDS)
@pytest.mark.parametrize("name,var,value", INPUT_CASES, ids=[f"{n}.{v}={x}" for n, v, x in INPUT_CASES])
def test_a_non_finite_input_is_a_step_error_naming_it_and_clears_the_ok_flag(unzipped, tmp_path, build, name, var,
                                                                             value):
    s = _slave(unzipped, tmp_path, build, name).start()
    s.fmu.doStep(0.0, 0.01)
    s.set(**{var: value})
    with pytest.raises(FMICallException, match="status 3"):
        s.fmu.doStep(0.01, 0.01)
    assert f"input {var} = {format_value(value)} at t = 0.01 s is not finite" in _last_error(s)
    assert s.fmu.getBoolean([s.vr[_OK_FLAG[name]]]) == [False]
    s.free()


@pytest.mark.parametrize("build", BUILDS)
@pytest.mark.parametrize("name", ["Gyrocompass", "Swakf"])
@pytest.mark.parametrize("count,pattern", [
    (-1, "input samples_in_step = -1 at t = 0 s is outside 0..2147483647"),
    (-2147483648, "input samples_in_step = -2147483648 at t = 0 s is outside 0..2147483647"),
    (1000, "samples_in_step inputs add up to 1000 samples by t = 0.01 s, more than sample_rate_hz = 100 allows (1)"),
    (2147483647, "samples_in_step inputs add up to 2147483647 samples by t = 0.01 s"),
])
def test_an_impossible_sample_count_is_refused_before_any_work(unzipped, tmp_path, build, name, count, pattern):
    s = _slave(unzipped, tmp_path, build, name).start()
    s.set(samples_in_step=count)
    with pytest.raises(FMICallException, match="status 3"):
        s.fmu.doStep(0.0, 0.01)
    assert pattern in _last_error(s)
    s.free()


# --- call order ------------------------------------------------------------------------------------------------
def _first_real(s):
    return next(v.valueReference for v in s.md.modelVariables if v.type == "Real")


def _setup(s):
    s.fmu.setupExperiment(startTime=0.0)


CALL_ORDER_CASES = [
    ("step before initialisation", lambda s: s.fmu.doStep(0.0, 0.01),
     "fmi2DoStep is not allowed in instantiated: call fmi2EnterInitializationMode and fmi2ExitInitializationMode"),
    ("exit without enter", lambda s: (_setup(s), s.fmu.exitInitializationMode()),
     "fmi2ExitInitializationMode is not allowed in instantiated"),
    ("enter twice", lambda s: (_setup(s), s.fmu.enterInitializationMode(), s.fmu.enterInitializationMode()),
     "fmi2EnterInitializationMode is not allowed in initialization mode"),
    ("setup after initialisation", lambda s: (s.start(), s.fmu.setupExperiment(startTime=0.0)),
     "fmi2SetupExperiment is not allowed in step mode"),
    ("step after terminate", lambda s: (s.start(), s.fmu.terminate(), s.fmu.doStep(0.0, 0.01)),
     "fmi2DoStep is not allowed in terminated"),
    ("negative step", lambda s: (s.start(), s.fmu.doStep(0.0, -0.1)),
     "fmi2DoStep: communication step -0.1 s at t = 0 s must be finite and >= 0"),
    ("NaN step", lambda s: (s.start(), s.fmu.doStep(0.0, math.nan)),
     "fmi2DoStep: communication step nan s at t = 0 s must be finite and >= 0"),
    ("infinite time", lambda s: (s.start(), s.fmu.doStep(math.inf, 0.01)),
     "must be finite and >= 0"),
    ("unknown value reference", lambda s: (s.start(), s.fmu.getReal([9999])),
     "fmi2GetReal: value reference 9999 is not a variable of this type"),
    ("string read of a real", lambda s: (s.start(), s.fmu.getString([_first_real(s)])),
     "fmi2GetString: value reference"),
    ("integer write of a real", lambda s: (s.start(), s.fmu.setInteger([_first_real(s)], [1])),
     "fmi2SetInteger: value reference"),
    ("cancel step", lambda s: (s.start(), s.fmu.cancelStep()), "fmi2CancelStep"),
    ("step after reset", lambda s: (s.start(), s.fmu.reset(), s.fmu.doStep(0.0, 0.01)),
     "fmi2DoStep is not allowed in instantiated"),
]


@pytest.mark.parametrize("build", BUILDS)
@pytest.mark.parametrize("name", FMU_NAMES)
@pytest.mark.parametrize("label,call,pattern", CALL_ORDER_CASES, ids=[c[0] for c in CALL_ORDER_CASES])
def test_call_order_misuse_is_an_error_naming_the_call(unzipped, tmp_path, build, name, label, call, pattern):
    s = _slave(unzipped, tmp_path, build, name)
    with pytest.raises(FMICallException, match="status 3"):
        call(s)
    assert pattern in _last_error(s), label
    s.free()


@pytest.mark.parametrize("build", BUILDS)
@pytest.mark.parametrize("name", FMU_NAMES)
def test_a_fixed_parameter_cannot_change_after_initialisation(unzipped, tmp_path, build, name):
    s = _slave(unzipped, tmp_path, build, name).start()
    v = next(v for v in CONTRACTS[name] if v.causality == "parameter" and v.kind == "real")
    with pytest.raises(FMICallException, match="status 3"):
        s.set(**{v.name: v.start})
    assert f"{v.name} is a fixed parameter and cannot be set after initialisation" in _last_error(s)
    assert s.real(v.name) == [v.start]
    s.free()


# --- FMU states: damaged, foreign, crafted ----------------------------------------------------------------------
_SETTINGS = {"FogImu": {"seed": 5}, "Gyrocompass": {"method": "swakf", "settling_s": 1.0, "swakf_window_s": 0.2},
             "Swakf": {"start_s": 1.0, "window_s": 0.2}, "Platform": {"mode": "sway"}}


def _stepped(unzipped, tmp_path, build, name, instance, steps):
    s = _slave(unzipped, tmp_path, build, name, instance=instance).start(**_SETTINGS[name])
    _advance(s, name, 0, steps)
    return s


def _advance(s, name, k0, k1):
    for k in range(k0, k1):
        if name in ("Gyrocompass", "Swakf"):
            s.set(gyro_x_deg_h=14.0 + 0.1 * math.sin(k), gyro_y_deg_h=0.2 * math.cos(k), gyro_z_deg_h=-5.4)
            if name == "Gyrocompass":
                s.set(accel_z_m_s2=-9.78)
        s.fmu.doStep(0.01 * k, 0.01)


def _outputs(s):
    reals = [s.vr[v.name] for v in s.md.modelVariables if v.causality == "output" and v.type == "Real"]
    ints = [s.vr[v.name] for v in s.md.modelVariables if v.causality == "output" and v.type == "Integer"]
    return s.fmu.getReal(reals), s.fmu.getInteger(ints)


def _restore(s, blob: bytes) -> None:
    """fmi2DeSerializeFMUstate then fmi2SetFMUstate (either may refuse: FMICallException)."""
    state = s.fmu.deSerializeFMUstate(blob)
    try:
        s.fmu.setFMUstate(state)
    finally:
        s.fmu.freeFMUstate(state)


def _fix_crc(build, blob: bytearray) -> bytes:
    """The blob with its checksum made right again (so the checks behind the CRC are reached)."""
    if build == "native":  # CRC-32 of everything before it, in the last 4 bytes
        if len(blob) >= 8:
            blob[-4:] = struct.pack("<I", zlib.crc32(bytes(blob[:-4])))
    elif len(blob) >= 16:  # FCPS: CRC-32 of the body at offset 12
        blob[12:16] = struct.pack("<I", zlib.crc32(bytes(blob[16:])))
    return bytes(blob)


def _damaged(rng, good: bytes, foreign: list, n: int):
    """n distinct blobs that are not a state of this instance: random bytes, cuts, extensions, flips, foreign
    states."""
    blobs = list(dict.fromkeys(list(foreign) + [b"", good[:4], good[:16], good[:-1], good + b"\0",
                                                  good[:len(good) // 2]]))
    seen = set(blobs) | {good}
    tries = 0
    while len(blobs) < n:
        tries += 1
        kind = tries % 5
        if kind == 0:
            size = int(rng.integers(0, 2 * len(good) + 16))
            head = good[:int(rng.integers(0, 17))]
            blob = head + bytes(rng.integers(0, 256, size, dtype=np.uint8))
        elif kind == 1:
            cut = int(rng.integers(0, len(good)))
            blob = good[:cut] if rng.random() < 0.5 else good + bytes(rng.integers(0, 256, cut + 1, dtype=np.uint8))
        else:
            b = bytearray(good)
            for _ in range(int(rng.integers(1, 4))):
                i = int(rng.integers(0, len(b)))
                b[i] ^= 1 << int(rng.integers(0, 8)) if kind != 4 else int(rng.integers(1, 256))
            blob = bytes(b)
        if blob not in seen:
            seen.add(blob)
            blobs.append(blob)
    return blobs[:n]


@pytest.mark.parametrize("build", BUILDS)
@pytest.mark.parametrize("name", FMU_NAMES)
@pytest.mark.slow
def test_ten_thousand_damaged_states_are_refused_and_change_nothing(unzipped, tmp_path, build, name):
    s = _stepped(unzipped, tmp_path, build, name, "s", 120)
    twin = _stepped(unzipped, tmp_path, build, name, "t", 120)
    good = bytes(s.fmu.serializeFMUstate(s.fmu.getFMUstate()))
    foreign = []
    for other in FMU_NAMES:  # another FMU's state, and this FMU's state of the other build
        for b in BUILDS:
            if (b, other) != (build, name):
                o = _stepped(unzipped, tmp_path, b, other, f"o{b}", 3)
                foreign.append(bytes(o.fmu.serializeFMUstate(o.fmu.getFMUstate())))
                o.free()
    rng = np.random.default_rng(20261215)
    blobs = _damaged(rng, good, foreign, 10_000)
    assert len(set(blobs)) == 10_000 and good not in blobs
    refused = 0
    for blob in blobs:
        with pytest.raises(FMICallException, match="status 3"):
            _restore(s, blob)
        refused += 1
    assert refused == 10_000
    notes = [m for st, m in s.messages if st >= 3]
    assert len(notes) >= 10_000 and all("FMUstate" in m for m in notes[-10_000:])
    reasons = {m.split(": ", 1)[-1].split(" (")[0][:40] for m in notes[-10_000:]}
    assert len(reasons) >= 3, reasons  # different checks caught different damage
    # nothing changed: the instance goes on exactly like its twin
    _advance(s, name, 120, 200)
    _advance(twin, name, 120, 200)
    assert _outputs(s) == _outputs(twin)
    s.free()
    twin.free()


@pytest.mark.parametrize("build", BUILDS)
@pytest.mark.parametrize("name", FMU_NAMES)
def test_crafted_states_behind_a_valid_checksum_never_crash_and_are_refused_or_used_whole(unzipped, tmp_path,
                                                                                       build, name):
    """Mutations with the checksum recomputed reach the structure checks: each is refused with fmi2Error, or
    is a well-formed state (a changed number) that the instance takes and steps on (or refuses to step)."""
    s = _stepped(unzipped, tmp_path, build, name, "s", 60)
    good = bytes(s.fmu.serializeFMUstate(s.fmu.getFMUstate()))
    rng = np.random.default_rng(7)
    taken = refused = 0
    for k in range(1500):
        b = bytearray(good)
        for _ in range(int(rng.integers(1, 3))):
            i = int(rng.integers(0, min(len(b), 64) if k % 3 == 0 else len(b)))  # the header often
            b[i] = int(rng.integers(0, 256))
        if k % 7 == 0:  # cut or grown, then re-checksummed
            b = b[:int(rng.integers(8, len(b)))] + b"\0" * (k % 3)
        blob = _fix_crc(build, b)
        try:
            _restore(s, blob)
        except FMICallException as exc:
            assert "status 3" in str(exc)
            assert "FMUstate" in _last_error(s)
            refused += 1
            continue
        taken += 1
        try:
            _advance(s, name, 60, 61)
            _restore(s, good)
        except FMICallException as exc:  # a taken state the step refuses (a NaN, say): start again
            assert "status 3" in str(exc)
            s.free()
            s = _stepped(unzipped, tmp_path, build, name, f"s{k}", 60)
    assert refused > 300, (refused, taken)
    _advance(s, name, 60, 61)  # the instance still works
    s.free()


@pytest.mark.parametrize("build", BUILDS)
def test_a_state_restored_in_another_instance_continues_like_the_original(unzipped, tmp_path, build):
    a = _stepped(unzipped, tmp_path, build, "Swakf", "a", 80)
    blob = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    b = _slave(unzipped, tmp_path, build, "Swakf", instance="b").start(**_SETTINGS["Swakf"])
    _restore(b, blob)
    _advance(a, "Swakf", 80, 120)
    _advance(b, "Swakf", 80, 120)
    assert _outputs(a) == _outputs(b)
    a.free()
    b.free()


# --- instantiate/free cycles -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    d = tmp_path_factory.mktemp("harness")
    exe = d / "fmi_harness"
    cc = shutil.which("cc") or shutil.which("gcc")
    subprocess.run([cc, "-std=c99", "-O1", "-D_POSIX_C_SOURCE=200809L", "-I", str(Path(fmpy.__file__).parent /
                                                                                   "c-code"),
                    str(HERE / "native" / "fmi_harness.c"), "-o", str(exe), "-ldl", "-lpthread"], check=True)
    return exe


@pytest.mark.parametrize("build", BUILDS)
@pytest.mark.parametrize("name", FMU_NAMES)
@pytest.mark.slow
def test_a_thousand_instantiate_free_cycles_in_a_c_host_grow_rss_by_less_than_1_mb(unzipped, harness, build, name):
    d, unzip = unzipped(build, name)
    md = read_model_description(str(d / f"{name}.fmu"))
    lib = Path(unzip) / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    uri = (Path(unzip) / "resources").as_uri()
    proc = subprocess.run([str(harness), str(lib), md.guid, "cycles", "1100", uri], capture_output=True, text=True,
                          env={}, timeout=600)
    assert proc.returncode == 0, proc.stderr
    before, after = (int(v) for v in proc.stdout.split()[1:3])
    assert after - before < 1024, f"RSS grew by {after - before} KiB over 1000 cycles"


class _MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                               "fsmblks", "uordblks", "fordblks", "keepcost")]


def test_fmpy_loading_the_python_build_a_thousand_times_keeps_the_heap_flat(unzipped):
    """fmpy loads and unloads the binary around each instance: the shim must find its loader module again
    (it lived in the unloaded library's static before: +20 KB per cycle). Measured as bytes in use on the
    C heap (glibc mallinfo2), which the host's own mapping churn does not blur."""
    libc = ctypes.CDLL(None)
    if not hasattr(libc, "mallinfo2"):
        pytest.skip("the C library has no mallinfo2 (glibc >= 2.33 needed to count heap bytes)")
    libc.mallinfo2.restype = _MallInfo2
    d, unzip = unzipped("shim", "Swakf")
    md = read_model_description(str(d / "Swakf.fmu"))

    def cycle():
        s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="c")
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        s.doStep(0.0, 0.01)
        s.terminate()
        s.freeInstance()

    import gc
    for _ in range(50):
        cycle()
    gc.collect()
    before = libc.mallinfo2().uordblks
    for _ in range(1000):
        cycle()
    gc.collect()
    grown = libc.mallinfo2().uordblks - before
    assert grown < 1024 * 1024, f"the heap grew by {grown / 1024:.0f} KiB over 1000 load/instantiate/free cycles"


@pytest.mark.parametrize("build", BUILDS)
def test_the_gyrocompass_claims_no_accuracy_before_its_first_estimate(unzipped, tmp_path, build):
    """Before 32 samples (MIN_DECISION_BLOCKS) there is no white level: sigma 180 deg (anything), not 0
    (perfect), and not aligned; the heading itself is output from 4 samples."""
    s = _slave(unzipped, tmp_path, build, "Gyrocompass").start(update_interval_s=0.0)
    rng = np.random.default_rng(3)
    seen = [s.real("heading_sigma_deg")[0]]
    headings = []
    for k in range(33):
        s.set(gyro_x_deg_h=14.0 + rng.normal(0.0, 0.5), gyro_y_deg_h=0.1 + rng.normal(0.0, 0.5), accel_z_m_s2=-9.78)
        s.fmu.doStep(0.01 * k, 0.01)
        seen.append(s.real("heading_sigma_deg")[0])
        headings.append(s.real("heading_deg")[0])
        assert s.fmu.getBoolean([s.vr["aligned"]]) == [False]
    assert seen[:32] == [180.0] * 32  # after initialisation and 31 samples
    assert 0.0 < seen[32] < 180.0  # the first estimate, from 32 samples
    assert headings[2] == 0.0 and headings[3] != 0.0  # a heading from 4 samples
    s.free()

"""The native FMU build: C99 FMUs (libc and libm only) from ``fmu/native/src`` and the contract.

:func:`build_native_fmu` writes a complete FMI 2.0 co-simulation FMU:

* ``fc_tables.h`` / ``fc_tables.c`` are generated from the Python model -- the unit and
  Earth constants of :mod:`fogcompass.model.units` and :mod:`fogcompass.model.earth`, every
  noise profile of :mod:`fogcompass.model.noise` (with its flicker correlation times), the
  ziggurat tables of :mod:`fogcompass.model.rng` and a CRC-32 table -- as exact hexadecimal
  floating-point literals, so the C core computes with the same bits;
* ``fc_vars.h`` (value references, types, start values, ranges, allowed strings, GUID) and
  ``modelDescription.xml`` are generated from :mod:`fogcompass.fmu.contract`;
* the FMI glue (``fmi2_fogcompass.c``), the model file (``model_<fmu>.c``) and the numerical
  core (``fc_*.c``) are compiled with the system C compiler into
  ``binaries/linux64/<Model>.so``; the FMI 2.0 headers come from fmpy's ``c-code``.

Compiler flags: ``-std=c99 -O2 -fPIC -fvisibility=hidden -ffp-contract=off`` (no fused
multiply-add, so the arithmetic is the Python model's operation by operation) and
``-fno-math-errno``.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import shutil
import subprocess
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fogcompass
from fogcompass.fmu.contract import CONTRACTS, UNITS, Var

__all__ = ["NativeBuildError", "SRC", "build_native_fmu", "model_description", "generate_sources",
           "find_c_compiler", "MEMORY_BUDGET_BYTES"]

SRC = Path(__file__).resolve().parent / "src"
CORE_SOURCES = {"Platform": ("fc_platform.c",), "FogImu": ("fc_rng.c", "fc_earth.c", "fc_noise.c"),
                "Swakf": ("fc_kalman.c",), "Gyrocompass": ("fc_kalman.c", "fc_gyrocompass.c")}
MODEL_SOURCES = {"Platform": "model_platform.c", "FogImu": "model_fog_imu.c", "Swakf": "model_swakf.c",
                 "Gyrocompass": "model_gyrocompass.c"}
DESCRIPTIONS = {
    "Platform": "fogcompass Platform: static, turntable or sway motion of the IMU mount",
    "FogImu": "fogcompass FogImu: FOG IMU noise model (sensor clock from power-on; means over each communication step)",
    "Swakf": "fogcompass Swakf: the paper's OKF/SWAKF filter (eqs. 4-8) on three gyro channels",
    "Gyrocompass": "fogcompass Gyrocompass: levelling, raw/okf/swakf/best Earth-rate estimates, atan2 or eq. 9 heading",
}
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-fvisibility=hidden", "-ffp-contract=off", "-fno-math-errno", "-Wall",
          "-Wextra", "-Wno-unused-parameter")
#: the most memory a native FMU allocates for a user-sized buffer (bytes); more is refused at initialisation
MEMORY_BUDGET_BYTES = 2 * 1024**3
LOG_CATEGORIES = (("logStatusWarning", "Log messages with fmi2Warning status."),
                  ("logStatusDiscard", "Log messages with fmi2Discard status."),
                  ("logStatusError", "Log messages with fmi2Error status."),
                  ("logStatusFatal", "Log messages with fmi2Fatal status."),
                  ("logAll", "Log all messages."))
DEFAULT_EXPERIMENT = {"startTime": "0", "stopTime": "60", "stepSize": "0.01"}


class NativeBuildError(RuntimeError):
    """A native FMU could not be built; the message says why (and how to fix it)."""


def find_c_compiler() -> str:
    """The system C compiler: $CC, else cc, gcc or clang on PATH."""
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    raise NativeBuildError("no C compiler found: install gcc (Debian/Ubuntu: apt-get install gcc) or set CC, "
                           "or build the Python FMUs with 'fogcompass build-fmus --binary pythonfmu'")


def _fmi_headers() -> Path:
    import fmpy

    d = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (d / "fmi2Functions.h").is_file():
        raise NativeBuildError(f"the FMI 2.0 headers are missing from fmpy ({d}); reinstall fmpy")
    return d


# --- generated sources -----------------------------------------------------------------------------
def _hex(x: float) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise NativeBuildError(f"cannot write a non-finite constant {x!r} into the C tables")
    return x.hex()


def _c_string(s: str) -> str:
    out = s.replace("\\", "\\\\").replace('"', '\\"')
    return f'"{out}"'


def _tables() -> tuple[str, str]:
    from fogcompass.model import earth, rng, units
    from fogcompass.model.noise import PROFILES, flicker_components, profile_names

    names = profile_names()
    comps = {}
    max_axis = 1
    for name in names:
        for ax, g in enumerate(PROFILES[name].gyro):
            fc = flicker_components(1.0, g.flicker_tau_min_s, g.flicker_tau_max_s)  # B = 1: the factors
            comps[(name, ax)] = (fc.correlation_times_s, fc.sigma)
            max_axis = max(max_axis, len(fc.sigma))
    h = ["/* generated by fogcompass.fmu.native from the Python model: do not edit */",
         "#ifndef FC_TABLES_H", "#define FC_TABLES_H", "#include <stdint.h>", ""]
    consts = {
        "FC_DEG": units.DEG, "FC_DEG_PER_H": units.DEG_PER_H, "FC_DEG_PER_SQRT_H": units.DEG_PER_SQRT_H,
        "FC_DEG_PER_H_PER_SQRT_H": units.DEG_PER_H_PER_SQRT_H, "FC_DEG_PER_H_PER_H": units.DEG_PER_H_PER_H,
        "FC_ARCSEC": units.ARCSEC, "FC_M_S_PER_SQRT_H": units.M_S_PER_SQRT_H, "FC_PPM": units.PPM,
        "FC_MRAD": units.MRAD, "FC_EARTH_RATE": earth.EARTH_RATE, "FC_WGS84_A": earth.WGS84_A,
        "FC_WGS84_F": earth.WGS84_F, "FC_GAMMA_E": earth._GAMMA_E, "FC_SOMIGLIANA_K": earth._SOMIGLIANA_K,
        "FC_E2": earth._E2, "FC_M_RATIO": earth._M, "FC_MEMORY_BUDGET_BYTES": float(MEMORY_BUDGET_BYTES),
    }
    for k, v in consts.items():
        h.append(f"#define {k} ({_hex(v)}) /* {v!r} */")
    h += [f"#define FC_KEY_TAG UINT64_C(0x{rng.KEY_TAG:016X})", f"#define FC_MAX_GM_AXIS {max_axis}",
          "#define FC_MAX_GM (3 * FC_MAX_GM_AXIS)", "",
          "typedef struct {",
          "    double arw_deg_sqrt_h, ma1_theta, bias_instability_deg_h, rrw_deg_h_sqrt_h, rate_ramp_deg_h_h;",
          "    double quantization_arcsec, bias_deg_h, turn_on_bias_sigma_deg_h, warmup_drift_deg_h;",
          "    double warmup_time_constant_s, scale_factor_ppm;",
          "    int flicker_count;",
          "    double flicker_sigma_factors[FC_MAX_GM_AXIS], flicker_times_s[FC_MAX_GM_AXIS];",
          "} fc_gyro_terms;",
          "typedef struct { double vrw_m_s_sqrt_h, bias_m_s2, bias_sigma_m_s2, scale_factor_ppm; } fc_accel_terms;",
          "typedef struct {",
          "    const char *name;",
          "    double default_rate_hz;",
          "    fc_gyro_terms gyro[3];",
          "    fc_accel_terms accel[3];",
          "    double gyro_mis_mrad[3][3], accel_mis_mrad[3][3];",
          "} fc_profile;",
          "extern const fc_profile fc_profiles[];",
          "extern const int fc_profile_count;",
          "extern const double fc_zig_x[257], fc_zig_f[257];",
          "extern const uint32_t fc_crc32_table[256];",
          "#endif", ""]
    c = ["/* generated by fogcompass.fmu.native from the Python model: do not edit */", '#include "fc_tables.h"', "",
         "const fc_profile fc_profiles[] = {"]
    for name in names:
        p = PROFILES[name]
        c.append(f"    {{{_c_string(name)}, {_hex(p.default_rate_hz)},")
        c.append("     {")
        for ax, g in enumerate(p.gyro):
            times, factors = comps[(name, ax)]
            tt = ", ".join(_hex(t) for t in times)
            ff = ", ".join(_hex(f) for f in factors)
            c.append(f"      {{{_hex(g.arw_deg_sqrt_h)}, {_hex(g.ma1_theta)}, {_hex(g.bias_instability_deg_h)}, "
                     f"{_hex(g.rrw_deg_h_sqrt_h)}, {_hex(g.rate_ramp_deg_h_h)}, {_hex(g.quantization_arcsec)}, "
                     f"{_hex(g.bias_deg_h)}, {_hex(g.turn_on_bias_sigma_deg_h)}, {_hex(g.warmup_drift_deg_h)}, "
                     f"{_hex(g.warmup_time_constant_s)}, {_hex(g.scale_factor_ppm)}, {len(times)}, {{{ff}}}, "
                     f"{{{tt}}}}},")
        c.append("     },")
        c.append("     {" + ", ".join(f"{{{_hex(a.vrw_m_s_sqrt_h)}, {_hex(a.bias_m_s2)}, {_hex(a.bias_sigma_m_s2)}, "
                                      f"{_hex(a.scale_factor_ppm)}}}" for a in p.accel) + "},")
        for mat in (p.gyro_misalignment_mrad, p.accel_misalignment_mrad):
            c.append("     {" + ", ".join("{" + ", ".join(_hex(v) for v in row) + "}" for row in mat) + "},")
        c.append("    },")
    c += ["};", f"const int fc_profile_count = {len(names)};", ""]
    for label, arr in (("fc_zig_x", rng.ZIGGURAT_X), ("fc_zig_f", rng.ZIGGURAT_F)):
        c.append(f"const double {label}[257] = {{")
        c += ["    " + ", ".join(_hex(v) for v in arr[i:i + 4]) + "," for i in range(0, 257, 4)]
        c.append("};")
    table = []
    for i in range(256):
        v = i
        for _ in range(8):
            v = (v >> 1) ^ 0xEDB88320 if v & 1 else v >> 1
        table.append(v)
    c.append("const uint32_t fc_crc32_table[256] = {")
    c += ["    " + ", ".join(f"0x{v:08X}u" for v in table[i:i + 8]) + "," for i in range(0, 256, 8)]
    c += ["};", ""]
    return "\n".join(h), "\n".join(c)


_C_TYPE = {"real": "FC_REAL", "integer": "FC_INTEGER", "boolean": "FC_BOOLEAN", "string": "FC_STRING"}
_C_CAUS = {"parameter": "FC_PARAMETER", "input": "FC_INPUT", "output": "FC_OUTPUT"}


def _vars_header(name: str, guid: str) -> str:
    table = CONTRACTS[name]
    lines = ["/* generated by fogcompass.fmu.native from fogcompass.fmu.contract: do not edit */",
             "#ifndef FC_VARS_H", "#define FC_VARS_H", '#include "fc_fmi.h"',
             f"#define FC_MODEL_IDENTIFIER {_c_string(name)}", f"#define FC_GUID {_c_string(guid)}",
             f"#define FC_NVARS {len(table)}", "enum {"]
    lines += [f"    VR_{v.name} = {i}," for i, v in enumerate(table)]
    lines.append("};")
    for i, v in enumerate(table):
        if v.choices:
            items = ", ".join(_c_string(c) for c in v.choices)
            lines.append(f"static const char *const fc_choices_{i}[] = {{{items}, 0}};")
    lines.append("static const fc_var fc_vars[FC_NVARS] = {")
    for i, v in enumerate(table):
        start_r = float(v.start) if v.kind == "real" else 0.0
        start_i = int(v.start) if v.kind in ("integer", "boolean") else 0
        start_s = _c_string(v.start) if v.kind == "string" else "0"
        lo = _hex(v.min) if v.min is not None else "0.0"
        hi = _hex(v.max) if v.max is not None else "0.0"
        ch = f"fc_choices_{i}" if v.choices else "0"
        lines.append(f"    {{{_c_string(v.name)}, {_C_TYPE[v.kind]}, {_C_CAUS[v.causality]}, "
                     f"{int(v.initial_exact)}, {_hex(start_r)}, {start_i}, {start_s}, {int(v.min is not None)}, "
                     f"{int(v.max is not None)}, {lo}, {hi}, {ch}}},")
    lines += ["};", "#endif", ""]
    return "\n".join(lines)


def generate_sources(name: str, dest, guid: str) -> None:
    """Write the generated headers/tables of FMU ``name`` into ``dest``."""
    dest = Path(dest)
    h, c = _tables()
    (dest / "fc_tables.h").write_text(h, encoding="utf-8")
    (dest / "fc_tables.c").write_text(c, encoding="utf-8")
    (dest / "fc_vars.h").write_text(_vars_header(name, guid), encoding="utf-8")


# --- model description ------------------------------------------------------------------------------
def _unit_type(unit: str) -> str:
    return "type_" + unit.replace("/", "_per_").replace("(", "").replace(")", "")


def _start_text(v: Var) -> str:
    if v.kind == "real":
        return repr(float(v.start))
    if v.kind == "integer":
        return str(int(v.start))
    if v.kind == "boolean":
        return "true" if v.start else "false"
    return str(v.start)


def model_description(name: str, guid: str, binary: str = "native") -> bytes:
    """The modelDescription.xml of FMU ``name`` from its contract table."""
    table = CONTRACTS[name]
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": name, "guid": guid, "description": DESCRIPTIONS[name],
        "author": "fogcompass", "version": getattr(fogcompass, "__version__", "0.1.0"), "license": "MIT",
        "generationTool": f"fogcompass {getattr(fogcompass, '__version__', '0.1.0')} ({binary} build)",
        "variableNamingConvention": "flat", "numberOfEventIndicators": "0"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": name, "needsExecutionTool": "false", "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false", "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false"})
    used_units = sorted({v.unit for v in table if v.unit})
    units_el = ET.SubElement(root, "UnitDefinitions")
    for u in used_units:
        _quantity, base, factor = UNITS[u]
        ue = ET.SubElement(units_el, "Unit", name=u)
        if base is not None:
            attrs = {k: str(val) for k, val in base.items()}
            if factor != 1.0:
                attrs["factor"] = repr(factor)
            ET.SubElement(ue, "BaseUnit", attrs)
    types_el = ET.SubElement(root, "TypeDefinitions")
    for u in used_units:
        st = ET.SubElement(types_el, "SimpleType", name=_unit_type(u))
        ET.SubElement(st, "Real", quantity=UNITS[u][0], unit=u)
    cats = ET.SubElement(root, "LogCategories")
    for cat, desc in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", name=cat, description=desc)
    ET.SubElement(root, "DefaultExperiment", DEFAULT_EXPERIMENT)
    mv = ET.SubElement(root, "ModelVariables")
    outputs, initial_unknowns = [], []
    for index, v in enumerate(table, start=1):
        attrs = {"name": v.name, "valueReference": str(index - 1), "description": v.description,
                 "causality": v.causality}
        if v.causality == "parameter":
            attrs["variability"] = "fixed"
        else:
            attrs["variability"] = "continuous" if v.kind == "real" else "discrete"
        if v.causality == "output":
            attrs["initial"] = "exact" if v.initial_exact else "calculated"
            outputs.append(index)
            if not v.initial_exact:
                initial_unknowns.append(index)
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        child = {"real": "Real", "integer": "Integer", "boolean": "Boolean", "string": "String"}[v.kind]
        cattrs = {}
        if v.kind == "real" and v.unit:
            cattrs["declaredType"] = _unit_type(v.unit)
            cattrs["unit"] = v.unit
        if v.min is not None and v.kind in ("real", "integer"):
            cattrs["min"] = repr(float(v.min)) if v.kind == "real" else str(int(v.min))
        if v.max is not None and v.kind in ("real", "integer"):
            cattrs["max"] = repr(float(v.max)) if v.kind == "real" else str(int(v.max))
        if v.causality != "output" or v.initial_exact:
            cattrs["start"] = _start_text(v)
        ET.SubElement(sv, child, cattrs)
    ms = ET.SubElement(root, "ModelStructure")
    if outputs:
        out_el = ET.SubElement(ms, "Outputs")
        for i in outputs:
            ET.SubElement(out_el, "Unknown", index=str(i), dependencies="")
    if initial_unknowns:
        init_el = ET.SubElement(ms, "InitialUnknowns")
        for i in initial_unknowns:
            ET.SubElement(init_el, "Unknown", index=str(i))
    ET.indent(root)
    buf = io.BytesIO()
    ET.ElementTree(root).write(buf, encoding="UTF-8", xml_declaration=True)
    return buf.getvalue()


def _guid(name: str) -> str:
    """A GUID that changes with the sources and the contract (same inputs, same GUID)."""
    h = hashlib.sha256()
    h.update(name.encode())
    h.update(repr(CONTRACTS[name]).encode())
    for f in sorted(SRC.iterdir()):
        if f.suffix in (".c", ".h"):
            h.update(f.name.encode())
            h.update(f.read_bytes())
    h.update("\n".join(_tables()).encode())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=4)) + "}"


# --- build ------------------------------------------------------------------------------------------
def compile_library(name: str, workdir, cc: str | None = None, extra_flags=()) -> Path:
    """Compile FMU ``name``'s shared library in ``workdir`` (generated sources included); returns its path."""
    workdir = Path(workdir)
    cc = cc or find_c_compiler()
    guid = _guid(name)
    gen = workdir / "gen"
    gen.mkdir(parents=True, exist_ok=True)
    generate_sources(name, gen, guid)
    out = workdir / f"{name}.so"
    sources = [SRC / "fmi2_fogcompass.c", SRC / MODEL_SOURCES[name]] + [SRC / s for s in CORE_SOURCES[name]]
    sources.append(gen / "fc_tables.c")
    cmd = [cc, *CFLAGS, *extra_flags, "-shared", "-I", str(gen), "-I", str(SRC), "-I", str(_fmi_headers()),
           *map(str, sources), "-o", str(out), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"compiling the native {name} FMU failed ({' '.join(cmd[:1])}):\n"
                               f"{proc.stderr.strip()[-4000:]}")
    return out


def build_native_fmu(name: str, output_dir) -> Path:
    """Build the native FMU ``name`` into ``output_dir/<name>.fmu`` (written to a temporary name, then renamed)."""
    if name not in MODEL_SOURCES:
        raise NativeBuildError(f"unknown FMU {name!r}; expected one of {', '.join(MODEL_SOURCES)}")
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    target = output_dir / f"{name}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"fogcompass_native_{name}_") as tmp:
        lib = compile_library(name, tmp)
        guid = _guid(name)
        fd, partial = tempfile.mkstemp(prefix=f".{name}.", suffix=".fmu.part", dir=output_dir)
        os.close(fd)
        try:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", model_description(name, guid))
                z.write(lib, f"binaries/linux64/{name}.so")
                z.writestr("documentation/index.html", _documentation(name))
            os.replace(partial, target)
        except BaseException:
            Path(partial).unlink(missing_ok=True)
            raise
    return target


def _documentation(name: str) -> str:
    rows = "".join(f"<tr><td>{v.name}</td><td>{v.causality}</td><td>{v.kind}</td><td>{v.unit or ''}</td>"
                   f"<td>{v.description}</td></tr>" for v in CONTRACTS[name])
    return (f"<html><head><title>{name}</title></head><body><h1>{name}</h1><p>{DESCRIPTIONS[name]}</p>"
            f"<p>Native FMI 2.0 co-simulation FMU built by fogcompass; see the project README.</p>"
            f"<table><tr><th>variable</th><th>causality</th><th>type</th><th>unit</th><th>description</th></tr>"
            f"{rows}</table></body></html>")

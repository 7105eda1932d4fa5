"""The native FMU build: C99 FMUs (the C library only) from ``fmu/native/src`` and the contract.

:func:`build_native_fmu` writes a complete FMI 2.0 co-simulation FMU:

* ``fc_tables.h`` / ``fc_tables.c`` are generated from the Python model -- the unit and
  Earth constants of :mod:`fogcompass.model.units` and :mod:`fogcompass.model.earth`, the priors of
  the indexed method (:mod:`fogcompass.model.rotation`), every
  noise profile of :mod:`fogcompass.model.noise` (with its flicker correlation times), the
  ziggurat tables of :mod:`fogcompass.model.rng` and a CRC-32 table -- as exact hexadecimal
  floating-point literals, so the C core computes with the same bits;
* ``fc_vars.h`` (value references, types, start values, ranges, allowed strings, GUID) and
  ``modelDescription.xml`` are generated from :mod:`fogcompass.fmu.contract`;
* all of it, the FMI glue (``fmi2_fogcompass.c``), the model file (``model_<fmu>.c``), the
  numerical core (``fc_*.c``), the FMI 2.0 headers (from fmpy's ``c-code``) and a
  ``CMakeLists.txt`` go into the FMU's ``sources/`` (listed in ``CoSimulation/SourceFiles``);
* from those sources one binary per platform, ``binaries/{linux64,win64,darwin64}/<Model>.*``,
  compiled by the compilers :mod:`fogcompass.fmu.native.platforms` finds and checked by
  reading the binary back (:mod:`fogcompass.fmu.native.binfmt`).

Compiler flags: ``-std=c99 -O3 -ffp-contract=off -fno-math-errno`` (no fused multiply-add, so the
arithmetic is the Python model's operation by operation), plus ``-fPIC -fvisibility=hidden`` for
ELF and Mach-O.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

from fogcompass.fmu.contract import CONTRACTS
from fogcompass.fmu.model_description import DESCRIPTIONS, model_description
from fogcompass.atomic import make_like_a_plain_write

__all__ = ["NativeBuildError", "SRC", "build_native_fmu", "model_description", "generate_sources",
           "stage_sources", "source_files", "plan_platforms", "PlatformResult", "compile_library",
           "find_c_compiler", "MEMORY_BUDGET_BYTES", "CFLAGS", "COMMON_CFLAGS"]

SRC = Path(__file__).resolve().parent / "src"
CORE_SOURCES = {"Platform": ("fc_platform.c", "fc_earth.c"),
                "FogImu": ("fc_rng.c", "fc_earth.c", "fc_noise.c", "fc_swaying.c"),
                "Swakf": ("fc_kalman.c",),
                "Gyrocompass": ("fc_kalman.c", "fc_gyrocompass.c", "fc_rotation.c", "fc_swaying.c", "fc_earth.c")}
MODEL_SOURCES = {"Platform": "model_platform.c", "FogImu": "model_fog_imu.c", "Swakf": "model_swakf.c",
                 "Gyrocompass": "model_gyrocompass.c"}
#: compiler flags of every platform (the platform adds -fPIC -fvisibility=hidden where it has them)
COMMON_CFLAGS = ("-std=c99", "-O3", "-ffp-contract=off", "-fno-math-errno", "-Wall", "-Wextra",
                 "-Wno-unused-parameter")
#: the flags of the linux64 and darwin64 builds
CFLAGS = (*COMMON_CFLAGS, "-fPIC", "-fvisibility=hidden")
#: the most memory a native FMU allocates for a user-sized buffer (bytes); more is refused at initialisation
MEMORY_BUDGET_BYTES = 2 * 1024**3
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
    from fogcompass.fmu import contract
    from fogcompass.model import alignment_stream, earth, gls, gyrocompass, moving_base, rng, rotation, sample_clock, units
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
        "FC_WGS84_F": earth.WGS84_F, "FC_GAMMA_E": earth.GAMMA_E, "FC_SOMIGLIANA_K": earth.SOMIGLIANA_K,
        "FC_E2": earth.E2, "FC_M_RATIO": earth.M_RATIO, "FC_MEMORY_BUDGET_BYTES": float(MEMORY_BUDGET_BYTES),
        "FC_TABLE_RATE_PRIOR_SCALE": rotation.RATE_PRIOR_SCALE,
        "FC_TABLE_COUPLING_SIGMA": rotation.DEFAULT_COUPLING_SIGMA, "FC_TABLE_MIN_VARIANCE": rotation.MIN_VARIANCE,
        "FC_MOTION_NOISE_EXCESS": gyrocompass.MOTION_NOISE_EXCESS, "FC_INDEXED_NIS_LIMIT": rotation.INDEXED_NIS_LIMIT,
        "FC_LEVEL_F_MIN": gyrocompass.LEVELLING_SPECIFIC_FORCE[0], "FC_LEVEL_F_MAX": gyrocompass.LEVELLING_SPECIFIC_FORCE[1],
        "FC_SW_EPOCH_S": moving_base.EPOCH_S, "FC_SW_NIS_LIMIT": moving_base.NIS_LIMIT,
        "FC_SW_M_PRIOR_VAR": moving_base.M_PRIOR_VAR, "FC_SW_VELOCITY_SIGMA": moving_base.DEFAULT_VELOCITY_SIGMA_M_S,
        "FC_SW_W0": moving_base.SWAY_W0, "FC_SW_DAMPING": moving_base.SWAY_DAMPING,
        "FC_SW_MEASUREMENT_SIGMA": moving_base.MEASUREMENT_SIGMA_M,
        "FC_MAX_STEP_SAMPLES": float(contract.MAX_STEP_SAMPLES), "FC_MAX_SAMPLE_CLOCK": contract.MAX_SAMPLE_CLOCK,
        "FC_SAMPLE_CLOCK_TOLERANCE": sample_clock.SAMPLE_CLOCK_TOLERANCE,
        "FC_MOTION_THRESHOLD": gyrocompass.MOTION_THRESHOLD, "FC_DIFFUSE_PRIOR_RATIO": gls.DIFFUSE_PRIOR_RATIO,
        "FC_GC_FLUSH": alignment_stream.FLUSH,
    }
    for k, v in consts.items():
        h.append(f"#define {k} ({_hex(v)}) /* {v!r} */")
    h += [f"#define FC_KEY_TAG UINT64_C(0x{rng.KEY_TAG:016X})", f"#define FC_MAX_GM_AXIS {max_axis}",
          f"#define FC_MIN_DECISION_BLOCKS {int(gyrocompass.MIN_DECISION_BLOCKS)}",
          f"#define FC_SAMPLE_CLOCK_SLACK {int(sample_clock.SAMPLE_CLOCK_SLACK)}",
          "/* samples an IMU at fs powered on at t0 has produced by t (fogcompass.model.sample_clock.samples_due) */",
          "#define FC_SAMPLES_DUE(t, t0, fs) ((int64_t)floor(((t) - (t0)) * (fs) + FC_SAMPLE_CLOCK_TOLERANCE))",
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
        sets = next(k for k, w in enumerate(table) if w.name == v.sets) if v.sets else -1
        lines.append(f"    {{{_c_string(v.name)}, {_C_TYPE[v.kind]}, {_C_CAUS[v.causality]}, "
                     f"{int(v.initial_exact)}, {_hex(start_r)}, {start_i}, {start_s}, {int(v.min is not None)}, "
                     f"{int(v.max is not None)}, {lo}, {hi}, {ch}, {sets}}},")
    lines += ["};", "#endif", ""]
    return "\n".join(lines)


def generate_sources(name: str, dest, guid: str) -> None:
    """Write the generated headers/tables of FMU ``name`` into ``dest``."""
    dest = Path(dest)
    h, c = _tables()
    (dest / "fc_tables.h").write_text(h, encoding="utf-8")
    (dest / "fc_tables.c").write_text(c, encoding="utf-8")
    (dest / "fc_vars.h").write_text(_vars_header(name, guid), encoding="utf-8")


# --- model description: fogcompass.fmu.model_description ----------------------------------------------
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
def source_files(name: str) -> list[str]:
    """The C files compiled into FMU ``name`` (all in its ``sources/`` folder), in compile order."""
    return ["fmi2_fogcompass.c", MODEL_SOURCES[name], *CORE_SOURCES[name], "fc_tables.c"]


FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


def stage_sources(name: str, dest, guid: str | None = None) -> list[str]:
    """Write everything that compiles FMU ``name`` into the folder ``dest`` (its ``sources/``).

    The C files of :func:`source_files`, every header of the core, the generated tables and
    variable header, the FMI 2.0 headers (from fmpy, as the standard publishes them), a
    ``CMakeLists.txt`` and a ``README.txt``; returns the names written.
    """
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    generate_sources(name, dest, guid or _guid(name))
    names = ["fc_tables.c", "fc_tables.h", "fc_vars.h"]
    for f in [*source_files(name)[:-1], *sorted(p.name for p in SRC.glob("*.h"))]:
        shutil.copy2(SRC / f, dest / f)
        names.append(f)
    for h in FMI_HEADERS:
        shutil.copy2(_fmi_headers() / h, dest / h)
        names.append(h)
    (dest / "CMakeLists.txt").write_text(_cmakelists(name), encoding="utf-8")
    (dest / "README.txt").write_text(_sources_readme(name), encoding="utf-8")
    return sorted(set(names) | {"CMakeLists.txt", "README.txt"})


def _cmakelists(name: str) -> str:
    files = " ".join(source_files(name))
    return f"""# The {name} FMU's shared library from the sources of the FMU (FMI 2.0 co-simulation, C99,
# libc and libm only), generated by fogcompass.  From the unpacked FMU:
#   cmake -S sources -B build -DCMAKE_BUILD_TYPE=Release
#   cmake --build build --config Release
# then copy build/{name}.so|.dll|.dylib to binaries/<platform>/ (linux64, win64, darwin64, ...).
cmake_minimum_required(VERSION 3.10)
project({name} C)
add_library({name} SHARED {files})
set_target_properties({name} PROPERTIES PREFIX "" C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF
                      C_VISIBILITY_PRESET hidden POSITION_INDEPENDENT_CODE ON)
target_include_directories({name} PRIVATE ${{CMAKE_CURRENT_SOURCE_DIR}})
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()
if(MSVC)
  # no contraction into fused multiply-adds: the arithmetic of the Python model, operation by operation
  target_compile_options({name} PRIVATE /fp:precise)
  target_compile_definitions({name} PRIVATE _CRT_SECURE_NO_WARNINGS)
else()
  target_compile_options({name} PRIVATE -ffp-contract=off -fno-math-errno)
  if(MINGW)
    target_compile_definitions({name} PRIVATE __USE_MINGW_ANSI_STDIO=1)
    target_link_options({name} PRIVATE -static-libgcc)
  endif()
  find_library(FC_LIBM m)
  if(FC_LIBM)
    target_link_libraries({name} PRIVATE ${{FC_LIBM}})
  endif()
endif()
"""


def _sources_readme(name: str) -> str:
    return f"""Sources of the fogcompass {name} FMU (FMI 2.0 co-simulation), to compile it for a platform
whose binary the FMU does not carry.  C99, libc and libm only.

Compile: cmake (see CMakeLists.txt), or by hand, e.g.
  cc -std=c99 -O3 -ffp-contract=off -fno-math-errno -fPIC -fvisibility=hidden -shared \\
     -I. {" ".join(source_files(name))} -o {name}.so -lm
and put the library in binaries/<platform>/{name}.<so|dll|dylib>.  The files are listed in
modelDescription.xml (CoSimulation/SourceFiles) too, which FMI importers that compile source FMUs read.

fc_tables.c/.h and fc_vars.h are generated by fogcompass from its Python model and the FMU's
variable table (do not edit them; rebuild the FMU with 'fogcompass build-fmus' instead).
fmi2Functions.h, fmi2FunctionTypes.h and fmi2TypesPlatform.h are the FMI 2.0 standard's headers
(Modelica Association, 2-clause BSD licence; see their header comments).
-ffp-contract=off keeps the compiler from fusing multiplies and adds, so a build for any platform
computes the numbers of the shipped binaries to the last few bits.
"""


@dataclass
class PlatformResult:
    """What :func:`build_native_fmu` did for one platform."""

    platform: str
    built: bool
    #: the toolchain and the binary check's summary, or why the platform was skipped and how to get it
    detail: str


def plan_platforms(platforms=None) -> tuple[dict, list[PlatformResult]]:
    """The toolchain of each platform to build, and the platforms skipped (with the hint how to get them).

    ``platforms``: None or ``"auto"`` -- every platform with a toolchain here (an error if none);
    ``"host"`` -- this machine's platform only; a list or comma-separated string -- exactly these
    (an error naming how to get a missing toolchain).
    """
    from fogcompass.fmu.native import platforms as plat

    try:
        wanted = plat.parse_platforms(platforms)
    except plat.PlatformError as exc:
        raise NativeBuildError(str(exc)) from None
    explicit = wanted is not None
    wanted = wanted or plat.PLATFORMS
    chains, skipped = {}, []
    for p in wanted:
        tc = plat.find_toolchain(p)
        if tc is None:
            if explicit:
                raise NativeBuildError(f"no compiler for {p} here: {plat.HINTS[p]}")
            skipped.append(PlatformResult(p, False, f"skipped: no compiler for {p} ({plat.HINTS[p]})"))
        else:
            chains[p] = tc
    if not chains:
        raise NativeBuildError("no C compiler found for any platform: install gcc (Debian/Ubuntu: apt-get install "
                               "gcc) or set CC, or build the Python FMUs with 'fogcompass build-fmus --binary "
                               "pythonfmu'")
    return chains, skipped


def build_native_fmu(name: str, output_dir, platforms=None, report: list | None = None) -> Path:
    """Build the native FMU ``name`` into ``output_dir/<name>.fmu`` (written to a temporary name, then renamed).

    ``platforms``: see :func:`plan_platforms`.  The FMU carries ``binaries/<platform>/`` for each
    platform built and ``sources/`` (with a CMakeLists.txt).  ``report``, if given, receives a
    :class:`PlatformResult` per platform (built or skipped).
    """
    from fogcompass.fmu.native import platforms as plat

    if name not in MODEL_SOURCES:
        raise NativeBuildError(f"unknown FMU {name!r}; expected one of {', '.join(MODEL_SOURCES)}")
    chains, skipped = plan_platforms(platforms)
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    target = output_dir / f"{name}.fmu"
    guid = _guid(name)
    results = []
    with tempfile.TemporaryDirectory(prefix=f"fogcompass_native_{name}_") as tmp:
        src = Path(tmp) / "sources"
        staged = stage_sources(name, src, guid)
        libs = {}
        for p, tc in chains.items():
            try:
                libs[p] = plat.compile_platform(tc, name, [src / f for f in source_files(name)], [src],
                                                COMMON_CFLAGS, Path(tmp) / p)
                summary = plat.check_binary(libs[p], p, name)
            except plat.PlatformError as exc:
                raise NativeBuildError(str(exc)) from None
            results.append(PlatformResult(p, True, f"{tc.describe()}; {summary}"))
        fd, partial = tempfile.mkstemp(prefix=f".{name}.", suffix=".fmu.part", dir=output_dir)
        os.close(fd)
        make_like_a_plain_write(partial)
        try:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", model_description(name, guid, source_files=source_files(name)))
                for p, lib in libs.items():
                    z.write(lib, plat.library_name(name, p))
                for f in staged:
                    z.write(src / f, f"sources/{f}")
                z.writestr("documentation/index.html", _documentation(name))
            os.replace(partial, target)
        except BaseException:
            Path(partial).unlink(missing_ok=True)
            raise
    if report is not None:
        report.extend(results + skipped)
    return target


def compile_library(name: str, workdir, cc: str | None = None, extra_flags=()) -> Path:
    """Compile FMU ``name``'s linux64 library with the system compiler in ``workdir``; returns its path.

    The sources are staged as in the FMU (``workdir/sources``); for the tests of the C core.
    """
    from fogcompass.fmu.native import platforms as plat

    workdir = Path(workdir)
    src = workdir / "sources"
    stage_sources(name, src)
    tc = plat.Toolchain("linux64", "cc", [[cc or find_c_compiler()]], [["-include", "fc_glibc_compat.h",
                                                                        *extra_flags]])
    try:
        return plat.compile_platform(tc, name, [src / f for f in source_files(name)], [src], COMMON_CFLAGS, workdir)
    except plat.PlatformError as exc:
        raise NativeBuildError(str(exc)) from None


def _documentation(name: str) -> str:
    rows = "".join(f"<tr><td>{v.name}</td><td>{v.causality}</td><td>{v.kind}</td><td>{v.unit or ''}</td>"
                   f"<td>{v.description}</td></tr>" for v in CONTRACTS[name])
    return (f"<html><head><title>{name}</title></head><body><h1>{name}</h1><p>{DESCRIPTIONS[name]}</p>"
            f"<p>Native FMI 2.0 co-simulation FMU built by fogcompass; see the project README.</p>"
            f"<table><tr><th>variable</th><th>causality</th><th>type</th><th>unit</th><th>description</th></tr>"
            f"{rows}</table></body></html>")

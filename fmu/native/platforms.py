"""The platforms of the native FMUs: which compiler builds each, and the check of what it built.

=========  ==========================================================  ===========================
platform   compiler (first found)                                      binary and what it may need
=========  ==========================================================  ===========================
linux64    the system C compiler ($CC, cc, gcc, clang) on an x86_64    ``<id>.so``: libc.so.6 and
           Linux host, with the glibc symbol versions of the math      libm.so.6, no glibc symbol
           functions pinned to GLIBC_2.2.5 (``fc_glibc_compat.h``);    newer than 2.17
           else ``zig cc -target x86_64-linux-gnu.2.17``
win64      ``x86_64-w64-mingw32-gcc`` (Debian/Ubuntu package           ``<id>.dll``: system DLLs
           gcc-mingw-w64-x86-64), else ``zig cc -target                only (KERNEL32, msvcrt or
           x86_64-windows-gnu``                                        the UCRT api sets)
darwin64   ``zig cc`` twice, ``-target x86_64-macos.10.13`` and        ``<id>.dylib``: universal
           ``-target aarch64-macos.11.0``, joined into one universal   x86_64 + arm64, install
           file                                                        name ``@rpath/<id>.dylib``,
           (:func:`~fogcompass.fmu.native.binfmt.write_universal`)     libSystem only
=========  ==========================================================  ===========================

``zig`` is the ``zig`` on PATH or the one of the ``ziglang`` Python package (``pip install
ziglang``, or the project's ``cross`` extra).  Every built binary is read back
(:mod:`fogcompass.fmu.native.binfmt`) and refused with a :class:`PlatformError` if it needs more
than the table allows or does not export the FMI 2.0 co-simulation functions.
"""

from __future__ import annotations

import importlib.util
import os
import platform as _platform
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from fogcompass.fmu.native import binfmt

__all__ = ["PLATFORMS", "FMI2_CS_FUNCTIONS", "Toolchain", "PlatformError", "find_toolchain", "find_zig",
           "host_platform", "parse_platforms", "library_name", "compile_platform", "check_binary",
           "GLIBC_MAX", "MACOS_TARGETS", "WIN64_SYSTEM_DLLS"]

PLATFORMS = ("linux64", "win64", "darwin64")
SUFFIX = {"linux64": ".so", "win64": ".dll", "darwin64": ".dylib"}
#: the newest glibc symbol version a linux64 binary may need (RHEL/CentOS 7, Ubuntu 14.04 and later)
GLIBC_MAX = (2, 17)
#: the darwin64 slices: (zig target, architecture, minimum macOS)
MACOS_TARGETS = (("x86_64-macos.10.13", "x86_64", (10, 13, 0)), ("aarch64-macos.11.0", "arm64", (11, 0, 0)))
#: DLLs every 64-bit Windows has (lower case); plus the UCRT api sets ``api-ms-win-crt-*``
WIN64_SYSTEM_DLLS = frozenset({"kernel32.dll", "msvcrt.dll", "ucrtbase.dll", "user32.dll", "advapi32.dll"})
#: the functions an FMI 2.0 co-simulation FMU exports (FMI 2.0 standard, sections 2.1 and 4.2)
FMI2_CS_FUNCTIONS = frozenset(f"fmi2{n}" for n in (
    "GetTypesPlatform", "GetVersion", "SetDebugLogging", "Instantiate", "FreeInstance", "SetupExperiment",
    "EnterInitializationMode", "ExitInitializationMode", "Terminate", "Reset", "GetReal", "GetInteger",
    "GetBoolean", "GetString", "SetReal", "SetInteger", "SetBoolean", "SetString", "GetFMUstate", "SetFMUstate",
    "FreeFMUstate", "SerializedFMUstateSize", "SerializeFMUstate", "DeSerializeFMUstate",
    "GetDirectionalDerivative", "SetRealInputDerivatives", "GetRealOutputDerivatives", "DoStep", "CancelStep",
    "GetStatus", "GetRealStatus", "GetIntegerStatus", "GetBooleanStatus", "GetStringStatus"))

HINTS = {
    "linux64": "install a C compiler (Debian/Ubuntu: apt-get install gcc) or zig (pip install ziglang)",
    "win64": "install the MinGW-w64 cross compiler (Debian/Ubuntu: apt-get install gcc-mingw-w64-x86-64) "
             "or zig (pip install ziglang, or pip install 'fogcompass[cross]')",
    "darwin64": "install zig (pip install ziglang, or pip install 'fogcompass[cross]')",
}


class PlatformError(RuntimeError):
    """A platform cannot be built here, or its binary breaks the platform's rules; the message says which."""


@dataclass
class Toolchain:
    """How one platform's binary is compiled: a compiler command per slice (one, or two for darwin64)."""

    platform: str
    kind: str  # "cc", "mingw" or "zig"
    #: one compiler command prefix (argv) per slice
    commands: list[list[str]]
    #: extra flags per slice (targets, glibc pins, ...)
    flags: list[list[str]] = field(default_factory=list)
    version: str = ""

    def describe(self) -> str:
        exe = Path(self.commands[0][0]).name
        if self.kind == "zig":
            targets = " + ".join(f[1] for f in self.flags)
            return f"zig {self.version} ({targets})".strip()
        return self.version or exe


def host_platform() -> str | None:
    """The FMI 2.0 platform this machine runs (``linux64``, ``win64``, ``darwin64``), None if another."""
    machine = _platform.machine().lower()
    if sys.platform.startswith("linux") and machine in ("x86_64", "amd64"):
        return "linux64"
    if sys.platform == "win32" and machine in ("amd64", "x86_64"):
        return "win64"
    if sys.platform == "darwin":
        return "darwin64"
    return None


def find_zig(which=None) -> str | None:
    """The zig executable: ``zig`` on PATH, else the one in the ``ziglang`` Python package; None if neither.

    ``$FOGCOMPASS_ZIG`` names a zig to use instead; set to ``none``, no zig is used.
    """
    forced = os.environ.get("FOGCOMPASS_ZIG")
    if forced:
        return None if forced.strip().lower() == "none" else forced
    exe = (which or shutil.which)("zig")
    if exe:
        return exe
    spec = importlib.util.find_spec("ziglang")
    if spec and spec.origin:
        for name in ("zig", "zig.exe"):
            cand = Path(spec.origin).parent / name
            if cand.is_file() and os.access(cand, os.X_OK):
                return str(cand)
    return None


def _version(cmd) -> str:
    try:
        out = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return ""
    line = (out.stdout or out.stderr).strip().splitlines()
    return line[0].strip() if line else ""


def _zig_version(zig: str) -> str:
    try:
        out = subprocess.run([zig, "version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip()


def find_toolchain(platform: str, which=None, zig_finder=None, host=None) -> Toolchain | None:
    """The toolchain that builds ``platform`` here (the table of the module docstring), None if there is none.

    ``which``, ``zig_finder`` and ``host`` default to this machine's PATH, zig and platform.
    """
    if platform not in PLATFORMS:
        raise PlatformError(f"unknown platform {platform!r}; expected one of {', '.join(PLATFORMS)}")
    which = which or shutil.which
    zig_finder = zig_finder or (lambda: find_zig(which))
    host = host_platform() if host is None else host
    if platform == "linux64" and host == "linux64" and _platform.libc_ver()[0] == "glibc":
        for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
            exe = which(cand) if cand else None
            if exe:
                return Toolchain("linux64", "cc", [[exe]], [["-include", "fc_glibc_compat.h"]], _version([exe]))
    if platform == "win64" and host == "win64":
        for cand in (os.environ.get("CC"), "gcc", "clang"):
            exe = which(cand) if cand else None
            if exe:
                return Toolchain("win64", "mingw", [[exe]], [[]], _version([exe]))
    if platform == "win64":
        exe = which("x86_64-w64-mingw32-gcc")
        if exe:
            return Toolchain("win64", "mingw", [[exe]], [[]], _version([exe]))
    zig = zig_finder()
    if not zig:
        return None
    version = _zig_version(zig)
    if platform == "linux64":
        return Toolchain("linux64", "zig", [[zig, "cc"]], [["-target", "x86_64-linux-gnu.2.17"]], version)
    if platform == "win64":
        return Toolchain("win64", "zig", [[zig, "cc"]], [["-target", "x86_64-windows-gnu"]], version)
    return Toolchain("darwin64", "zig", [[zig, "cc"]] * len(MACOS_TARGETS),
                     [["-target", t] for t, _a, _v in MACOS_TARGETS], version)


def parse_platforms(text) -> tuple[str, ...] | None:
    """``"linux64,win64"`` -> ``("linux64", "win64")``; ``"host"`` -> this machine's platform;
    ``None``/``"auto"`` -> None (every platform with a compiler here)."""
    if text is None:
        return None
    if isinstance(text, str):
        word = text.strip().lower()
        if word == "auto":
            return None
        if word == "host":
            host = host_platform()
            if host is None:
                raise PlatformError("this machine is not linux64, win64 or darwin64: name the platforms to build")
            return (host,)
        items = [t.strip() for t in text.split(",") if t.strip()]
    else:
        items = [str(t) for t in text]
    bad = [t for t in items if t not in PLATFORMS]
    if bad or not items:
        raise PlatformError(f"platforms must be 'auto', 'host' or a comma-separated list of {', '.join(PLATFORMS)}; "
                            f"got {text!r}")
    return tuple(dict.fromkeys(items))


def library_name(name: str, platform: str) -> str:
    """``binaries/<platform>/<name><suffix>`` inside the FMU."""
    return f"binaries/{platform}/{name}{SUFFIX[platform]}"


def _link_flags(tc: Toolchain, name: str) -> list[str]:
    if tc.platform == "linux64":
        return ["-fPIC", "-fvisibility=hidden"]
    if tc.platform == "win64":
        # C99 printf/strtod from MinGW's own (static) stdio, libgcc linked in: only system DLLs remain
        return ["-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc", "-s"] if tc.kind == "mingw" else ["-s"]
    return ["-fPIC", "-fvisibility=hidden", f"-Wl,-install_name,@rpath/{name}.dylib"]


def compile_platform(tc: Toolchain, name: str, sources, include_dirs, cflags, workdir) -> Path:
    """Compile the shared library of FMU ``name`` for ``tc.platform`` into ``workdir``; returns its path."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    out = workdir / f"{name}{SUFFIX[tc.platform]}"
    slices = []
    env = dict(os.environ)
    for i, (cmd, flags) in enumerate(zip(tc.commands, tc.flags)):
        target = out if len(tc.commands) == 1 else workdir / f"{name}.{i}{SUFFIX[tc.platform]}"
        argv = [*cmd, *flags, *cflags, "-shared", *_link_flags(tc, name)]
        for d in include_dirs:
            argv += ["-I", str(d)]
        argv += [*map(str, sources), "-o", str(target)]
        if tc.platform == "linux64":
            argv.append("-lm")
        try:
            proc = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=900)
        except (OSError, subprocess.SubprocessError) as exc:
            raise PlatformError(f"compiling {name} for {tc.platform} with {tc.describe()} failed to run: {exc}") from None
        if proc.returncode != 0:
            raise PlatformError(f"compiling {name} for {tc.platform} with {tc.describe()} failed:\n"
                                f"{' '.join(argv[:3])} ...\n{proc.stderr.strip()[-4000:]}")
        slices.append(target)
    if len(slices) > 1:
        binfmt.write_universal(slices, out)
    check_binary(out, tc.platform, name)
    return out


def check_binary(path, platform: str, name: str) -> str:
    """Read ``path`` back and check it against ``platform``'s rules; returns a one-line summary.

    Raises :class:`PlatformError` naming what breaks the rules.
    """
    path = Path(path)
    try:
        if platform == "linux64":
            info = binfmt.read_elf(path)
            problems = []
            if info.machine != binfmt.EM_X86_64:
                problems.append(f"machine {info.machine} is not x86-64")
            extra = sorted(set(info.needed) - {"libc.so.6", "libm.so.6"})
            if extra:
                problems.append(f"needs {', '.join(extra)} beyond libc/libm")
            newer = sorted({v for vs in info.version_needs.values() for v in vs
                            if (binfmt.glibc_version(v) or ()) > GLIBC_MAX})
            if newer:
                problems.append(f"needs glibc symbol versions {', '.join(newer)}, newer than "
                                f"{'.'.join(map(str, GLIBC_MAX))}")
            summary = (f"needs {', '.join(info.needed)}, glibc >= {'.'.join(map(str, info.max_glibc))}")
            exports = set(info.exports)
        elif platform == "win64":
            info = binfmt.read_pe(path)
            problems = []
            if info.machine != binfmt.IMAGE_FILE_MACHINE_AMD64 or not info.is_dll:
                problems.append(f"not an x64 DLL (machine {info.machine:#x})")
            extra = [d for d in info.imports
                     if d.lower() not in WIN64_SYSTEM_DLLS and not d.lower().startswith("api-ms-win-crt-")]
            if extra:
                problems.append(f"imports {', '.join(extra)}, not system DLLs")
            summary = f"imports {', '.join(info.imports)}"
            exports = set(info.exports)
        elif platform == "darwin64":
            slices = binfmt.read_macho(path)
            problems = []
            archs = {s.arch: s for s in slices}
            for _t, arch, minos in MACOS_TARGETS:
                s = archs.get(arch)
                if s is None:
                    problems.append(f"no {arch} slice")
                    continue
                if s.install_name != f"@rpath/{name}.dylib":
                    problems.append(f"{arch} install name {s.install_name!r} is not '@rpath/{name}.dylib'")
                if s.min_macos != minos:
                    problems.append(f"{arch} minimum macOS {s.min_macos} is not {minos}")
                extra = [d for d in s.dylibs if d != "/usr/lib/libSystem.B.dylib"]
                if extra:
                    problems.append(f"{arch} links {', '.join(extra)} beyond libSystem")
                if arch == "arm64" and not s.code_signature:
                    problems.append("the arm64 slice has no code signature (macOS refuses to load it)")
            exports = set.intersection(*[{e[1:] for e in s.exports if e.startswith("_")} for s in slices])
            summary = "universal " + " + ".join(f"{s.arch} (macOS >= {'.'.join(map(str, s.min_macos[:2]))})"
                                                for s in slices if s.min_macos)
        else:
            raise PlatformError(f"unknown platform {platform!r}")
    except binfmt.BinaryFormatError as exc:
        raise PlatformError(f"the {platform} binary of {name} cannot be read: {exc}") from None
    missing = sorted(FMI2_CS_FUNCTIONS - exports)
    if missing:
        problems.append(f"does not export {', '.join(missing)}")
    if problems:
        raise PlatformError(f"the {platform} binary of {name} ({path.name}) " + "; ".join(problems))
    return summary

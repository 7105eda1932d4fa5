"""A minimal C master for the native FMUs (``chain_host.c``): compile it, write its script, run it.

The host links only the C library (and libdl; on Windows KERNEL32, msvcrt and psapi), loads each
FMU's binary, steps the FMUs Gauss-Seidel in the order given (the semantics of
:mod:`fogcompass.fmu.cosim`), checks every status and prints the requested outputs (and, with
``timing``, the wall time of the loop and of each FMU's doStep; with ``trace``, the outputs at every
communication point).  The tests run the FMUs in it with an empty environment, and its win64 build
under wine; ``benchmarks/bench_cosim.py`` times them.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from fmpy import extract, read_model_description

__all__ = ["SOURCE", "compile_host", "host_script", "find_wine", "run_host", "parse_output", "HostError"]

SOURCE = Path(__file__).resolve().parent / "chain_host.c"


class HostError(RuntimeError):
    """The C host cannot be compiled or run here; the message says why."""


def compile_host(dest, cc: str | None = None, platform: str = "linux64") -> Path:
    """Compile the C master for ``platform`` (linux64 or win64) into ``dest``; returns the executable."""
    from fogcompass.fmu.native import _fmi_headers, find_c_compiler
    from fogcompass.fmu.native.platforms import HINTS, find_toolchain

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    if platform == "linux64":
        exe = dest / "chain_host"
        argv = [cc or find_c_compiler(), "-std=c99", "-O2", "-Wall", "-I", str(_fmi_headers()), str(SOURCE),
                "-o", str(exe), "-ldl"]
    elif platform == "win64":
        tc = find_toolchain("win64")
        if tc is None and cc is None:
            raise HostError(f"no compiler for win64 here: {HINTS['win64']}")
        exe = dest / "chain_host.exe"
        prefix = [cc] if cc else [*tc.commands[0], *tc.flags[0]]
        argv = [*prefix, "-std=c99", "-O2", "-Wall", "-D__USE_MINGW_ANSI_STDIO=1", "-I", str(_fmi_headers()),
                str(SOURCE), "-o", str(exe), "-lpsapi"]
        if cc or tc.kind == "mingw":
            argv.append("-static-libgcc")
    else:
        raise HostError(f"the C host is built for linux64 or win64, not {platform!r}")
    proc = subprocess.run(argv, capture_output=True, text=True)
    if proc.returncode != 0:
        raise HostError(f"compiling the {platform} C host failed:\n{proc.stderr.strip()[-3000:]}")
    return exe


def wine_path(path) -> str:
    """The Windows path under wine of a local path (wine maps drive Z: to /)."""
    return "Z:" + str(Path(path).resolve()).replace("/", "\\")


def host_script(spec, root, timing: str | None = None, platform: str = "linux64", trace: bool = False) -> str:
    """The host's script for a :class:`~fogcompass.fmu.cosim.SystemSpec` (FMUs extracted under ``root``).

    The FMUs are listed in the spec's order, which must be an execution order (upstream first).
    ``timing``: ``"loop"`` (the wall time of the step loop) or ``"fmu"`` (also each FMU's doStep time).
    ``platform``: whose binaries the host loads (``win64``: paths as wine sees them).
    ``trace``: print the Real outputs recorded after initialisation and every step.
    """
    from fogcompass.fmu.native.platforms import library_name

    if getattr(spec, "scaling", None):
        raise HostError(f"the C host connects outputs to inputs unscaled; the system scales "
                        f"{', '.join(f'{a}.{v}' for a, v in spec.scaling)} (an SSP unit conversion or transformation)")
    root = Path(root)
    local = wine_path if platform == "win64" else str
    order = list(spec.fmus)
    idx = {a: i for i, a in enumerate(order)}
    lines, mds = [], {}
    for alias in order:
        path = Path(spec.fmus[alias])
        md = read_model_description(str(path))
        mds[alias] = {v.name: v for v in md.modelVariables}
        unzip = Path(extract(str(path), unzipdir=str(root / alias)))
        lib = unzip / library_name(md.coSimulation.modelIdentifier, platform)
        if not lib.is_file():
            raise HostError(f"{path.name} has no {platform} binary ({library_name(md.coSimulation.modelIdentifier, platform)})")
        resources = (unzip / "resources").as_uri() if platform != "win64" else \
            "file:///" + wine_path(unzip / "resources").replace("\\", "/")
        lines.append(f"fmu {local(lib)} {resources} {alias} {md.guid}")
    kinds = {"Real": "real", "Integer": "int", "Boolean": "bool", "String": "string"}
    for alias, var, value in spec.parameters:
        v = mds[alias][var]
        if v.type == "Boolean":
            value = 1 if str(value).strip().lower() in ("1", "true", "yes") else 0
        lines.append(f"{kinds[v.type]} {idx[alias]} {v.valueReference} {value}")
    for sa, sv, da, dv in spec.connections:
        word = "iconnect" if mds[sa][sv].type == "Integer" else "connect"
        lines.append(f"{word} {idx[sa]} {mds[sa][sv].valueReference} {idx[da]} {mds[da][dv].valueReference}")
    for alias, var in spec.records:
        word = "printbool" if mds[alias][var].type == "Boolean" else "print"
        lines.append(f"{word} {idx[alias]} {mds[alias][var].valueReference} {alias}.{var}")
    lines += [f"step {spec.step!r}", f"stop {spec.stop!r}"]
    if timing == "loop":
        lines.append("timing")
    elif timing == "fmu":
        lines.append("timing_fmu")
    elif timing is not None:
        raise ValueError(f"timing must be None, 'loop' or 'fmu', got {timing!r}")
    if trace:
        lines.append("trace")
    return "\n".join(lines) + "\n"


def find_wine() -> str | None:
    """The wine loader that runs 64-bit programs: ``wine64`` or ``wine`` on PATH, else Debian's
    ``/usr/lib/wine/wine64`` (not on PATH there); None if there is none."""
    for name in ("wine64", "wine"):
        exe = shutil.which(name)
        if exe:
            return exe
    for cand in ("/usr/lib/wine/wine64", "/usr/lib/wine/wine", "/opt/wine-stable/bin/wine64"):
        if os.access(cand, os.X_OK):
            return cand
    return None


def run_host(exe, script, platform: str = "linux64", wineprefix=None, timeout: float = 600.0):
    """Run the host on ``script`` with an empty environment; returns the ``CompletedProcess``.

    ``platform="win64"`` runs it under wine, headless, with ``WINEPREFIX=wineprefix`` (created on
    first use, a few seconds; later runs start in under a second) and wine's own messages off.
    """
    if platform == "win64":
        wine = find_wine()
        if wine is None:
            raise HostError("wine is not installed: apt-get install wine64 (Debian/Ubuntu)")
        if wineprefix is None:
            raise HostError("run_host(platform='win64') needs a wineprefix folder")
        Path(wineprefix).mkdir(parents=True, exist_ok=True)
        env = {"WINEPREFIX": str(Path(wineprefix).resolve()), "WINEDEBUG": "-all",
               "WINEDLLOVERRIDES": "mscoree,mshtml=", "HOME": str(Path(wineprefix).resolve()), "DISPLAY": ""}
        argv = [wine, str(exe), wine_path(script)]
    else:
        env = {}
        argv = [str(exe), str(script)]
    return subprocess.run(argv, capture_output=True, text=True, env=env, timeout=timeout)


def parse_output(stdout: str) -> tuple[dict, list]:
    """``(results, trace)`` from the host's output: ``{label: value}`` of the RESULT lines and the
    TRACE rows as lists of floats (time first)."""
    results, rows = {}, []
    for ln in stdout.splitlines():
        parts = ln.split()
        if ln.startswith("RESULT ") and len(parts) == 3:
            results[parts[1]] = float(parts[2])
        elif ln.startswith("TRACE "):
            rows.append([float(x) for x in parts[1:]])
    return results, rows

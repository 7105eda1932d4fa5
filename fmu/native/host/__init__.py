"""A minimal C master for the native FMUs (``chain_host.c``): compile it, write its system script.

The host links only libdl, loads each FMU's binary with ``dlopen``, steps the FMUs Gauss-Seidel in
the order given (the semantics of :mod:`fogcompass.fmu.cosim`), checks every status and prints the
requested outputs (and, with ``timing``, the wall time of the loop and of each FMU's doStep).  The
tests run the FMUs in it with an empty environment; ``benchmarks/bench_cosim.py`` times them.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from fmpy import extract, read_model_description

__all__ = ["SOURCE", "compile_host", "host_script"]

SOURCE = Path(__file__).resolve().parent / "chain_host.c"


def compile_host(dest, cc: str | None = None) -> Path:
    """Compile the C master into ``dest`` (a folder); returns the executable."""
    from fogcompass.fmu.native import _fmi_headers, find_c_compiler

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    exe = dest / "chain_host"
    subprocess.run([cc or find_c_compiler(), "-std=c99", "-O2", "-Wall", "-I", str(_fmi_headers()), str(SOURCE),
                    "-o", str(exe), "-ldl"], check=True, capture_output=True, text=True)
    return exe


def host_script(spec, root, timing: str | None = None) -> str:
    """The host's script for a :class:`~fogcompass.fmu.cosim.SystemSpec` (FMUs extracted under ``root``).

    The FMUs are listed in the spec's order, which must be an execution order (upstream first).
    ``timing``: ``"loop"`` (the wall time of the step loop) or ``"fmu"`` (also each FMU's doStep time).
    """
    root = Path(root)
    order = list(spec.fmus)
    idx = {a: i for i, a in enumerate(order)}
    lines, mds = [], {}
    for alias in order:
        path = Path(spec.fmus[alias])
        md = read_model_description(str(path))
        mds[alias] = {v.name: v for v in md.modelVariables}
        unzip = Path(extract(str(path), unzipdir=str(root / alias)))
        lib = unzip / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        lines.append(f"fmu {lib} {(unzip / 'resources').as_uri()} {alias} {md.guid}")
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
    return "\n".join(lines) + "\n"

"""Write the intersphinx inventories of numpy and fmpy that this docs build reads offline.

Neither inventory can be fetched here (no network in CI), and neither is in a package registry:

* numpy: Debian 12 ships no numpy documentation package (scipy's and Python's are taken from
  Debian, see ``README.md`` beside this file).  This script lists the installed numpy's public
  functions and classes with the URL layout of numpy's published reference
  (``reference/generated/numpy.NAME.html``, the random, typing and scalar pages), relative to
  ``https://numpy.org/doc/stable/``.
* fmpy: FMPy's documentation is a MkDocs site (its ``mkdocs.yml``), which publishes no Sphinx
  inventory.  This script lists the functions and classes of the installed fmpy's modules with a
  link to their source line in FMPy's repository at the installed release's tag
  (``https://github.com/CATIA-Systems/FMPy/blob/vVERSION/src/``), the nearest thing to an API
  reference FMPy has.

Run it from the repository root with the project's environment when numpy or fmpy is upgraded::

    .venv/bin/python docs/_inventories/make_inventories.py

It writes ``numpy.inv`` and ``fmpy.inv`` (Sphinx inventory version 2) beside itself, atomically.
"""

from __future__ import annotations

import importlib
import inspect
import os
import pathlib
import zlib

HERE = pathlib.Path(__file__).resolve().parent

#: fmpy modules whose functions and classes are listed (those fogcompass uses, and their neighbours)
FMPY_MODULES = ("fmpy", "fmpy.fmi1", "fmpy.fmi2", "fmpy.simulation", "fmpy.model_description",
                "fmpy.validation", "fmpy.util", "fmpy.fmucontainer", "fmpy.ssp", "fmpy.build")


def write_inventory(path: pathlib.Path, project: str, version: str, entries: list[tuple[str, str, str]]) -> None:
    """Write ``entries`` (name, ``domain:role``, uri) as a Sphinx version-2 inventory, atomically."""
    header = (f"# Sphinx inventory version 2\n# Project: {project}\n# Version: {version}\n"
              "# The remainder of this file is compressed using zlib.\n").encode()
    lines = []
    for name, role, uri in sorted(set(entries)):
        if uri.endswith("#" + name):  # the inventory's shorthand for an anchor equal to the name
            uri = uri[:-len(name)] + "$"
        lines.append(f"{name} {role} 1 {uri} -\n")
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(header + zlib.compress("".join(lines).encode()))
    os.replace(tmp, path)


def numpy_entries() -> tuple[str, list[tuple[str, str, str]]]:
    """numpy's public functions, classes, random and typing names with their published URLs."""
    import numpy as np
    import numpy.random
    import numpy.typing

    entries = [("numpy", "py:module", "reference/index.html#module-numpy")]
    for name in dir(np):
        if name.startswith("_"):
            continue
        obj = getattr(np, name)
        full = f"numpy.{name}"
        if isinstance(obj, type) and issubclass(obj, np.generic):
            entries.append((full, "py:class", f"reference/arrays.scalars.html#{full}"))
        elif isinstance(obj, type):
            entries.append((full, "py:class", f"reference/generated/{full}.html#{full}"))
        elif callable(obj):
            entries.append((full, "py:function", f"reference/generated/{full}.html#{full}"))
    for meth in dir(np.ndarray):
        if not meth.startswith("_"):
            full = f"numpy.ndarray.{meth}"
            entries.append((full, "py:method", f"reference/generated/{full}.html#{full}"))
    entries += [
        ("numpy.random", "py:module", "reference/random/index.html#module-numpy.random"),
        ("numpy.random.Generator", "py:class", "reference/random/generator.html#numpy.random.Generator"),
        ("numpy.random.default_rng", "py:function", "reference/random/generator.html#numpy.random.default_rng"),
        ("numpy.random.Philox", "py:class", "reference/random/bit_generators/philox.html#numpy.random.Philox"),
        ("numpy.random.SeedSequence", "py:class",
         "reference/random/bit_generators/generated/numpy.random.SeedSequence.html#numpy.random.SeedSequence"),
        ("numpy.typing", "py:module", "reference/typing.html#module-numpy.typing"),
    ]
    for meth in dir(numpy.random.Generator):
        if not meth.startswith("_"):
            full = f"numpy.random.Generator.{meth}"
            entries.append((full, "py:method", f"reference/random/generated/{full}.html#{full}"))
    for name in ("ArrayLike", "DTypeLike", "NDArray"):
        if hasattr(numpy.typing, name):
            entries.append((f"numpy.typing.{name}", "py:data", f"reference/typing.html#numpy.typing.{name}"))
    return np.__version__, entries


def fmpy_entries() -> tuple[str, list[tuple[str, str, str]]]:
    """fmpy's functions and classes, each linked to its source line at the installed release's tag."""
    import fmpy

    root = pathlib.Path(fmpy.__file__).resolve().parent
    entries = []
    for modname in FMPY_MODULES:
        try:
            mod = importlib.import_module(modname)
        except ImportError:
            continue
        rel = pathlib.Path(mod.__file__).resolve().relative_to(root.parent).as_posix()
        entries.append((modname, "py:module", rel))
        for name, obj in vars(mod).items():
            owner = getattr(obj, "__module__", None) or ""
            # a module's own names; the package also lists what it re-exports (fmpy.simulate_fmu)
            if name.startswith("_") or not (owner == modname or (modname == "fmpy" and owner.startswith("fmpy."))):
                continue
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            try:
                line = inspect.getsourcelines(obj)[1]
                src = pathlib.Path(inspect.getsourcefile(obj)).resolve().relative_to(root.parent).as_posix()
            except (OSError, TypeError, ValueError):
                continue
            role = "py:class" if inspect.isclass(obj) else "py:function"
            entries.append((f"{modname}.{name}", role, f"{src}#L{line}"))
            if inspect.isclass(obj):
                for mname, meth in vars(obj).items():
                    if mname.startswith("_") or not inspect.isfunction(meth):
                        continue
                    try:
                        mline = inspect.getsourcelines(meth)[1]
                    except (OSError, TypeError):
                        continue
                    entries.append((f"{modname}.{name}.{mname}", "py:method", f"{src}#L{mline}"))
    return fmpy.__version__, entries


def main() -> None:
    version, entries = numpy_entries()
    write_inventory(HERE / "numpy.inv", "NumPy", version, entries)
    version, entries = fmpy_entries()
    write_inventory(HERE / "fmpy.inv", "FMPy", version, entries)
    print(f"wrote {HERE / 'numpy.inv'} and {HERE / 'fmpy.inv'}")


if __name__ == "__main__":
    main()

"""Build the fogcompass FMUs (FMI 2.0 co-simulation).

``build_fmus(output_dir, binary="native")`` builds Platform, FogImu, Swakf and Gyrocompass.

``binary="native"`` (default): the C FMUs of :mod:`fogcompass.fmu.native`, compiled for linux64
with the system C compiler and for win64/darwin64 with the cross compilers found
(:mod:`fogcompass.fmu.native.platforms`); they need nothing but the C library to run, and carry
their sources.

The Python build (``binary="shim"`` or ``"pythonfmu"``), the executable reference:

1. pythonfmu packs the slave module with a copy of the ``fogcompass.model``
   code it needs (plus ``fogcompass.fmu.slavebase`` and ``fogcompass.fmu.contract``, and
   ``fogcompass.hw`` with its ``profiles/*.toml`` for FogImu's serial/replay sources) under
   ``resources/``, so the FMU runs in a Python that has numpy/scipy (and
   pyserial for a serial source) but not fogcompass.
2. The model description is completed from the contract by
   :func:`fogcompass.fmu.model_description.complete` (units and their types, ranges, exact
   start values, the ModelStructure, log categories, the default experiment), the same
   helpers that write the native build's, so both declare the same variables.
3. With ``binary="shim"`` the stock pythonfmu binary is replaced by
   the fogcompass FMI shim (:mod:`fogcompass.fmu.shim`), compiled with the
   system C compiler: exceptions become fmi2Error with the message in the log,
   libpython is loaded by the FMU itself, and the interpreter is never
   finalised.  ``binary="pythonfmu"`` keeps the stock binary (errors then
   surface as fmi2Fatal).

:func:`bundled_sources` lists the package files that decide an FMU's content (what the Python
build copies, the C core and generator of the native one) and :func:`sources_digest` hashes
them; :mod:`fogcompass.fmu.cache` keeps built FMUs while that digest is unchanged.
"""

from __future__ import annotations

import fnmatch
import hashlib
import importlib
import importlib.resources
import os
import shutil
import tempfile
import zipfile
from pathlib import Path

from fogcompass.fmu.model_description import complete
from fogcompass.atomic import make_like_a_plain_write

__all__ = ["FMU_NAMES", "BINARIES", "build_fmus", "build_fmu", "bundled_sources", "sources_digest", "BuildError"]

#: FMU name -> slave module (file in this package)
SLAVES = {
    "Platform": "platform_fmu",
    "FogImu": "fog_imu_fmu",
    "Swakf": "swakf_fmu",
    "Gyrocompass": "gyrocompass_fmu",
}
#: the FMU names, in chain order: Platform, FogImu, Swakf, Gyrocompass
FMU_NAMES = tuple(SLAVES)
#: the FMU binaries :func:`build_fmu` makes
BINARIES = ("native", "shim", "pythonfmu")
_HERE = Path(__file__).resolve().parent


class BuildError(RuntimeError):
    """An FMU could not be built; the message says why."""


#: what the Python build copies under ``resources/fogcompass``: (package, file patterns), in copy order; the
#: bundled ``fogcompass/fmu/__init__.py`` is written, not copied
_PYTHON_BUNDLE = (
    ("fogcompass", ("__init__.py",)),
    ("fogcompass.model", ("*.py",)),
    ("fogcompass.fmu", ("slavebase.py", "contract.py", "state_format.py")),
    # the hardware adapter (FogImu's serial:/replay: sources) with its built-in frame profiles
    ("fogcompass.hw", ("*.py", "profiles/*.toml")),
)
#: what else decides the content of an FMU, by binary: the model description writer and this build (Python),
#: the shim installer and its C source (shim), the native generator and C core (native; its tables and
#: variable header come from ``fogcompass.model`` and the contract)
_BUILD_SOURCES = {
    "pythonfmu": (("fogcompass.fmu", ("build.py", "model_description.py")),),
    "shim": (("fogcompass.fmu", ("build.py", "model_description.py")),
             ("fogcompass.fmu.shim", ("*.py", "*.c", "*.h"))),
    "native": (("fogcompass", ("__init__.py",)),
               ("fogcompass.model", ("*.py",)),
               ("fogcompass.fmu", ("build.py", "contract.py", "model_description.py")),
               ("fogcompass.fmu.native", ("*.py", "src/*.c", "src/*.h"))),
}
_BUNDLED_FMU_INIT = '"""fogcompass FMU support code (bundled)."""\n'


def _package_files(package: str, patterns) -> list:
    """The files of ``package`` (read through :mod:`importlib.resources`) matching ``patterns``.

    A pattern is ``NAME_GLOB`` or ``FOLDER/NAME_GLOB`` (one folder level); returns ``(relative path,
    Traversable)`` pairs, sorted by path within each pattern.
    """
    root = importlib.resources.files(package)
    out = []
    for pattern in patterns:
        folder, _, name_glob = pattern.rpartition("/")
        base = root.joinpath(folder) if folder else root
        found = sorted((f.name, f) for f in base.iterdir() if f.is_file() and fnmatch.fnmatchcase(f.name, name_glob))
        out += [(f"{folder}/{n}" if folder else n, f) for n, f in found]
    return out


def bundled_sources(name: str, binary: str = "native") -> list:
    """The package sources that decide the content of FMU ``name`` built with ``binary``.

    For the Python builds: what :func:`build_fmu` copies into the FMU (the ``fogcompass.model``
    code, the slave support modules, ``fogcompass.hw``), the slave module, and the code that
    writes the model description (plus the shim's, for ``shim``); for ``native``: the C core,
    the generator and the modules its tables, variable header and model description are made
    from.

    Returns
    -------
    list of (str, str)
        ``(package, path inside the package)``, in a fixed order.

    Raises
    ------
    BuildError
        For an unknown FMU name or binary.
    """
    if name not in SLAVES:
        raise BuildError(f"unknown FMU {name!r}; expected one of {', '.join(FMU_NAMES)}")
    if binary not in BINARIES:
        raise BuildError(f"binary must be one of {', '.join(BINARIES)}, got {binary!r}")
    groups = _BUILD_SOURCES[binary] if binary == "native" else (
        _PYTHON_BUNDLE + (("fogcompass.fmu", (f"{SLAVES[name]}.py",)),) + _BUILD_SOURCES[binary])
    return [(pkg, rel) for pkg, patterns in groups for rel, _ in _package_files(pkg, patterns)]


def sources_digest(name: str, binary: str = "native") -> str:
    """SHA-256 (hex) of the names and contents of :func:`bundled_sources`: it changes whenever one of them does."""
    h = hashlib.sha256()
    for pkg, rel in bundled_sources(name, binary):
        data = importlib.resources.files(pkg).joinpath(rel).read_bytes()
        for part in (pkg.encode(), rel.encode(), str(len(data)).encode(), data):
            h.update(part)
            h.update(b"\0")
    return h.hexdigest()


def _stage_package(dest: Path) -> Path:
    """Copy the code an FMU needs (:data:`_PYTHON_BUNDLE`) into ``dest/fogcompass``."""
    root = dest / "fogcompass"
    for pkg, patterns in _PYTHON_BUNDLE:
        folder = root.joinpath(*pkg.split(".")[1:])
        for rel, src in _package_files(pkg, patterns):
            target = folder / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            with importlib.resources.as_file(src) as path:
                shutil.copy2(path, target)
    (root / "fmu" / "__init__.py").write_text(_BUNDLED_FMU_INIT, encoding="utf-8")
    return root


def _rewrite_zip(fmu: Path, replace: dict) -> None:
    fd, name = tempfile.mkstemp(prefix=f".{fmu.name}.", suffix=".part", dir=fmu.parent)
    os.close(fd)
    make_like_a_plain_write(name)
    tmp = Path(name)
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        names = set()
        for item in zin.infolist():
            if item.filename.split("/")[-1] == "__pycache__" or "/__pycache__/" in item.filename:
                continue
            data = replace.get(item.filename, zin.read(item.filename))
            zout.writestr(item.filename, data)
            names.add(item.filename)
        for name, data in replace.items():
            if name not in names:
                zout.writestr(name, data)
    tmp.replace(fmu)



def build_fmu(name: str, output_dir, binary: str = "native", platforms=None, report: list | None = None) -> Path:
    """Build one FMU (``name`` in :data:`FMU_NAMES`) into ``output_dir``; returns its path.

    ``binary``: ``native`` (default: the C FMU of :mod:`fogcompass.fmu.native`, no Python needed),
    ``shim`` (the pythonfmu slave behind the fogcompass FMI shim) or ``pythonfmu`` (the stock
    pythonfmu binary).  ``platforms`` (native only): None/``"auto"`` every platform with a
    compiler here, ``"host"`` this machine's, or a list such as ``"linux64,win64,darwin64"``
    (:func:`fogcompass.fmu.native.plan_platforms`); ``report`` receives what was built or skipped.
    """
    if name not in SLAVES:
        raise BuildError(f"unknown FMU {name!r}; expected one of {', '.join(FMU_NAMES)}")
    if binary not in BINARIES:
        raise BuildError(f"binary must be one of {', '.join(BINARIES)}, got {binary!r}")
    if binary != "native" and platforms not in (None, "auto", "host", "linux64", ("linux64",), ["linux64"]):
        raise BuildError(f"the {binary} build has a linux64 binary only; platforms {platforms!r} need --binary native")
    if binary == "native":
        from fogcompass.fmu.native import NativeBuildError, build_native_fmu

        try:
            return build_native_fmu(name, output_dir, platforms=platforms, report=report)
        except NativeBuildError as exc:
            raise BuildError(str(exc)) from None
    from pythonfmu import FmuBuilder

    from fogcompass.atomic import atomic_path

    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    module_name = SLAVES[name]
    module = importlib.import_module(f"fogcompass.fmu.{module_name}")
    slave_cls = getattr(module, name)
    script = _HERE / f"{module_name}.py"
    target = output_dir / f"{name}.fmu"
    # built and completed in a private folder, then renamed into place: concurrent builds into one
    # folder both succeed, and a failed build leaves the previous FMU
    with tempfile.TemporaryDirectory(prefix="fogcompass_fmu_") as tmp:
        staged = _stage_package(Path(tmp) / "src")
        fmu = FmuBuilder.build_FMU(
            script, dest=Path(tmp) / f"{name}.fmu", project_files=[staged],
            needsExecutionTool="true", canGetAndSetFMUstate="true", canSerializeFMUstate="true",
            canHandleVariableCommunicationStepSize="true", canBeInstantiatedOnlyOncePerProcess="false",
        )
        fmu = Path(fmu)
        with zipfile.ZipFile(fmu) as z:
            md = z.read("modelDescription.xml")
        _rewrite_zip(fmu, {
            "modelDescription.xml": complete(md, slave_cls.VARIABLES),
            "resources/slaveclass.txt": name.encode("utf-8"),
        })
        if binary == "shim":
            from fogcompass.fmu.shim import install_shim

            install_shim(fmu)
        with atomic_path(target) as part:
            shutil.copyfile(fmu, part)
    return target


def build_fmus(output_dir="build/fmu", names=FMU_NAMES, binary: str = "native", platforms=None,
               report: dict | None = None) -> list:
    """Build the FMUs into ``output_dir`` (default ``build/fmu``); returns their paths.

    ``platforms``: see :func:`build_fmu`; ``report``, if given, maps each FMU name to its list of
    :class:`fogcompass.fmu.native.PlatformResult` (native build).
    """
    paths = []
    for n in names:
        items = [] if report is not None else None
        paths.append(build_fmu(n, output_dir, binary=binary, platforms=platforms, report=items))
        if report is not None:
            report[n] = items
    return paths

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
"""

from __future__ import annotations

import importlib
import os
import shutil
import tempfile
import zipfile
from pathlib import Path

import fogcompass
from fogcompass.fmu.model_description import complete

__all__ = ["FMU_NAMES", "build_fmus", "build_fmu", "BuildError"]

#: FMU name -> slave module (file in this package)
SLAVES = {
    "Platform": "platform_fmu",
    "FogImu": "fog_imu_fmu",
    "Swakf": "swakf_fmu",
    "Gyrocompass": "gyrocompass_fmu",
}
FMU_NAMES = tuple(SLAVES)
_HERE = Path(__file__).resolve().parent


class BuildError(RuntimeError):
    """An FMU could not be built; the message says why."""


def _stage_package(dest: Path) -> Path:
    """Copy the code an FMU needs into ``dest/fogcompass``."""
    root = dest / "fogcompass"
    (root / "model").mkdir(parents=True)
    (root / "fmu").mkdir()
    pkg = Path(fogcompass.__file__).resolve().parent
    shutil.copy2(pkg / "__init__.py", root / "__init__.py")
    model_dir = Path(importlib.import_module("fogcompass.model").__file__).resolve().parent
    for f in sorted(model_dir.glob("*.py")):
        shutil.copy2(f, root / "model" / f.name)
    (root / "fmu" / "__init__.py").write_text('"""fogcompass FMU support code (bundled)."""\n', encoding="utf-8")
    shutil.copy2(_HERE / "slavebase.py", root / "fmu" / "slavebase.py")
    shutil.copy2(_HERE / "contract.py", root / "fmu" / "contract.py")
    shutil.copy2(_HERE / "state_format.py", root / "fmu" / "state_format.py")
    # the hardware adapter (FogImu's serial:/replay: sources) with its built-in frame profiles
    hw_dir = Path(importlib.import_module("fogcompass.hw").__file__).resolve().parent
    (root / "hw" / "profiles").mkdir(parents=True)
    for f in sorted(hw_dir.glob("*.py")):
        shutil.copy2(f, root / "hw" / f.name)
    for f in sorted((hw_dir / "profiles").glob("*.toml")):
        shutil.copy2(f, root / "hw" / "profiles" / f.name)
    return root


def _rewrite_zip(fmu: Path, replace: dict) -> None:
    fd, name = tempfile.mkstemp(prefix=f".{fmu.name}.", suffix=".part", dir=fmu.parent)
    os.close(fd)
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


BINARIES = ("native", "shim", "pythonfmu")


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

"""Build the fogcompass FMUs (FMI 2.0 co-simulation) with pythonfmu.

``build_fmus(output_dir)`` builds Platform, FogImu, Swakf and Gyrocompass:

1. pythonfmu packs the slave module with a copy of the ``fogcompass.model``
   code it needs (plus ``fogcompass.fmu.slavebase``, and ``fogcompass.hw`` with
   its ``profiles/*.toml`` for FogImu's serial/replay sources) under
   ``resources/``, so the FMU runs in a Python that has numpy/scipy (and
   pyserial for a serial source) but not fogcompass.
2. The model description is completed: UnitDefinitions (with SI base units
   where the unit has integer exponents), TypeDefinitions (one declared type
   per unit), unit/min/max/description on every variable, and the
   ModelStructure: every output listed with ``dependencies=""`` (no direct
   feed-through: outputs change only in doStep) and the outputs computed at
   initialisation listed as InitialUnknowns.
3. With ``binary="shim"`` (default) the stock pythonfmu binary is replaced by
   the fogcompass FMI shim (:mod:`fogcompass.fmu.shim`), compiled with the
   system C compiler: exceptions become fmi2Error with the message in the log,
   libpython is loaded by the FMU itself, and the interpreter is never
   finalised.  ``binary="pythonfmu"`` keeps the stock binary (errors then
   surface as fmi2Fatal).
"""

from __future__ import annotations

import importlib
import io
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fogcompass
from fogcompass.fmu.contract import UNITS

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
    # the hardware adapter (FogImu's serial:/replay: sources) with its built-in frame profiles
    hw_dir = Path(importlib.import_module("fogcompass.hw").__file__).resolve().parent
    (root / "hw" / "profiles").mkdir(parents=True)
    for f in sorted(hw_dir.glob("*.py")):
        shutil.copy2(f, root / "hw" / f.name)
    for f in sorted((hw_dir / "profiles").glob("*.toml")):
        shutil.copy2(f, root / "hw" / "profiles" / f.name)
    return root


def _start_text(v) -> str:
    from fogcompass.fmu.native import _start_text as text

    return text(v)


def _unit_name_to_type(unit: str) -> str:
    return "type_" + unit.replace("/", "_per_").replace("(", "").replace(")", "")


def _complete_model_description(xml_bytes: bytes, slave_cls) -> bytes:
    root = ET.fromstring(xml_bytes)
    meta = {v.name: v for v in slave_cls.VARIABLES}
    used_units = sorted({v.unit for v in slave_cls.VARIABLES if v.unit})
    # UnitDefinitions and TypeDefinitions go right after CoSimulation (schema order)
    cosim = root.find("CoSimulation")
    pos = list(root).index(cosim) + 1
    units_el = ET.Element("UnitDefinitions")
    for u in used_units:
        quantity, base, factor = UNITS[u]
        ue = ET.SubElement(units_el, "Unit", name=u)
        if base is not None:
            attrs = {k: str(v) for k, v in base.items()}
            if factor != 1.0:
                attrs["factor"] = repr(factor)
            ET.SubElement(ue, "BaseUnit", attrs)
    types_el = ET.Element("TypeDefinitions")
    for u in used_units:
        st = ET.SubElement(types_el, "SimpleType", name=_unit_name_to_type(u))
        ET.SubElement(st, "Real", quantity=UNITS[u][0], unit=u)
    root.insert(pos, units_el)
    root.insert(pos + 1, types_el)
    # variables
    outputs, initial_unknowns = [], []
    for index, sv in enumerate(root.find("ModelVariables").findall("ScalarVariable"), start=1):
        v = meta[sv.get("name")]
        child = sv[0]
        if v.kind == "real" and v.unit:
            child.set("declaredType", _unit_name_to_type(v.unit))
            child.set("unit", v.unit)
        if v.min is not None and v.kind in ("real", "integer"):
            child.set("min", repr(float(v.min)) if v.kind == "real" else str(int(v.min)))
        if v.max is not None and v.kind in ("real", "integer"):
            child.set("max", repr(float(v.max)) if v.kind == "real" else str(int(v.max)))
        if child.get("start") is not None:
            child.set("start", _start_text(v))  # exact (pythonfmu prints 6 significant digits)
        if v.causality == "output":
            outputs.append(index)
            if not v.initial_exact:
                initial_unknowns.append(index)
        # attribute order inside <Real>: declaredType first reads better; start kept as pythonfmu wrote it
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    if outputs:
        out_el = ET.SubElement(structure, "Outputs")
        for i in outputs:
            ET.SubElement(out_el, "Unknown", index=str(i), dependencies="")
    if initial_unknowns:
        init_el = ET.SubElement(structure, "InitialUnknowns")
        for i in initial_unknowns:
            ET.SubElement(init_el, "Unknown", index=str(i))
    ET.indent(root)
    buf = io.BytesIO()
    ET.ElementTree(root).write(buf, encoding="UTF-8", xml_declaration=True)
    return buf.getvalue()


def _rewrite_zip(fmu: Path, replace: dict) -> None:
    tmp = fmu.with_suffix(".tmp")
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


def build_fmu(name: str, output_dir, binary: str = "native") -> Path:
    """Build one FMU (``name`` in :data:`FMU_NAMES`) into ``output_dir``; returns its path.

    ``binary``: ``native`` (default: the C FMU of :mod:`fogcompass.fmu.native`, no Python needed),
    ``shim`` (the pythonfmu slave behind the fogcompass FMI shim) or ``pythonfmu`` (the stock
    pythonfmu binary).
    """
    if name not in SLAVES:
        raise BuildError(f"unknown FMU {name!r}; expected one of {', '.join(FMU_NAMES)}")
    if binary not in BINARIES:
        raise BuildError(f"binary must be one of {', '.join(BINARIES)}, got {binary!r}")
    if binary == "native":
        from fogcompass.fmu.native import NativeBuildError, build_native_fmu

        try:
            return build_native_fmu(name, output_dir)
        except NativeBuildError as exc:
            raise BuildError(str(exc)) from None
    from pythonfmu import FmuBuilder

    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    module_name = SLAVES[name]
    module = importlib.import_module(f"fogcompass.fmu.{module_name}")
    slave_cls = getattr(module, name)
    script = _HERE / f"{module_name}.py"
    with tempfile.TemporaryDirectory(prefix="fogcompass_fmu_") as tmp:
        staged = _stage_package(Path(tmp))
        fmu = FmuBuilder.build_FMU(
            script, dest=output_dir / f"{name}.fmu", project_files=[staged],
            needsExecutionTool="true", canGetAndSetFMUstate="true", canSerializeFMUstate="true",
            canHandleVariableCommunicationStepSize="true", canBeInstantiatedOnlyOncePerProcess="false",
        )
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as z:
        md = z.read("modelDescription.xml")
    _rewrite_zip(fmu, {
        "modelDescription.xml": _complete_model_description(md, slave_cls),
        "resources/slaveclass.txt": name.encode("utf-8"),
    })
    if binary == "shim":
        from fogcompass.fmu.shim import install_shim

        install_shim(fmu)
    return fmu


def build_fmus(output_dir="build/fmu", names=FMU_NAMES, binary: str = "native") -> list:
    """Build the FMUs into ``output_dir`` (default ``build/fmu``); returns their paths."""
    return [build_fmu(n, output_dir, binary=binary) for n in names]

"""The modelDescription.xml of both FMU builds, from the variable contract.

:func:`model_description` writes the whole file for the native build; :func:`complete` fills in
what pythonfmu leaves out of the Python build's file (units and their types, ranges, exact start
values, the model structure, the log categories and the default experiment), with the same
helpers, so the two builds declare the same variables the same way.
"""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET

import fogcompass
from fogcompass.fmu.contract import CONTRACTS, UNITS, Var

__all__ = ["DESCRIPTIONS", "LOG_CATEGORIES", "DEFAULT_EXPERIMENT", "model_description", "complete", "start_text",
           "unit_type"]

DESCRIPTIONS = {
    "Platform": "fogcompass Platform: static, turntable or sway motion of the IMU mount",
    "FogImu": "fogcompass FogImu: FOG IMU noise model (sensor clock from power-on; means over each communication step)",
    "Swakf": "fogcompass Swakf: the paper's OKF/SWAKF filter (eqs. 4-8) on three gyro channels",
    "Gyrocompass": "fogcompass Gyrocompass: levelling, raw/okf/swakf/best Earth-rate estimates, atan2 or eq. 9 heading",
}
LOG_CATEGORIES = (("logStatusWarning", "Log messages with fmi2Warning status."),
                  ("logStatusDiscard", "Log messages with fmi2Discard status."),
                  ("logStatusError", "Log messages with fmi2Error status."),
                  ("logStatusFatal", "Log messages with fmi2Fatal status."),
                  ("logAll", "Log all messages."))
DEFAULT_EXPERIMENT = {"startTime": "0", "stopTime": "60", "stepSize": "0.01"}
_CHILD = {"real": "Real", "integer": "Integer", "boolean": "Boolean", "string": "String"}


def unit_type(unit: str) -> str:
    """Name of the declared type of a unit."""
    return "type_" + unit.replace("/", "_per_").replace("(", "").replace(")", "")


def start_text(v: Var) -> str:
    """A start value as the XML carries it (exact for Reals)."""
    if v.kind == "real":
        return repr(float(v.start))
    if v.kind == "integer":
        return str(int(v.start))
    if v.kind == "boolean":
        return "true" if v.start else "false"
    return str(v.start)


def _unit_elements(table):
    used = sorted({v.unit for v in table if v.unit})
    units_el = ET.Element("UnitDefinitions")
    for u in used:
        unit = UNITS[u]
        ue = ET.SubElement(units_el, "Unit", name=u)
        if unit.base is not None:
            attrs = {k: str(val) for k, val in unit.base.items()}
            if unit.factor != 1.0:
                attrs["factor"] = repr(unit.factor)
            ET.SubElement(ue, "BaseUnit", attrs)
    types_el = ET.Element("TypeDefinitions")
    for u in used:
        st = ET.SubElement(types_el, "SimpleType", name=unit_type(u))
        ET.SubElement(st, "Real", quantity=UNITS[u].quantity, unit=u)
    return units_el, types_el


def _log_categories():
    cats = ET.Element("LogCategories")
    for cat, desc in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", name=cat, description=desc)
    return cats


def _type_attributes(v: Var, child: ET.Element) -> None:
    if v.kind == "real" and v.unit:
        child.set("declaredType", unit_type(v.unit))
        child.set("unit", v.unit)
    if v.min is not None and v.kind in ("real", "integer"):
        child.set("min", repr(float(v.min)) if v.kind == "real" else str(int(v.min)))
    if v.max is not None and v.kind in ("real", "integer"):
        child.set("max", repr(float(v.max)) if v.kind == "real" else str(int(v.max)))


def _structure(table, structure: ET.Element) -> None:
    for child in list(structure):
        structure.remove(child)
    outputs = [i for i, v in enumerate(table, start=1) if v.causality == "output"]
    initial = [i for i in outputs if not table[i - 1].initial_exact]
    if outputs:
        out_el = ET.SubElement(structure, "Outputs")
        for i in outputs:
            ET.SubElement(out_el, "Unknown", index=str(i), dependencies="")
    if initial:
        init_el = ET.SubElement(structure, "InitialUnknowns")
        for i in initial:
            ET.SubElement(init_el, "Unknown", index=str(i))


def _bytes(root: ET.Element) -> bytes:
    ET.indent(root)
    buf = io.BytesIO()
    ET.ElementTree(root).write(buf, encoding="UTF-8", xml_declaration=True)
    return buf.getvalue()


def model_description(name: str, guid: str, binary: str = "native", source_files=()) -> bytes:
    """The native build's modelDescription.xml of FMU ``name`` (``source_files``: its ``sources/`` C files)."""
    table = CONTRACTS[name]
    version = getattr(fogcompass, "__version__", "0.1.0")
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": name, "guid": guid, "description": DESCRIPTIONS[name],
        "author": "fogcompass", "version": version, "license": "MIT",
        "generationTool": f"fogcompass {version} ({binary} build)",
        "variableNamingConvention": "flat", "numberOfEventIndicators": "0"})
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": name, "needsExecutionTool": "false", "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false", "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false"})
    if source_files:
        files = ET.SubElement(cs, "SourceFiles")
        for f in source_files:
            ET.SubElement(files, "File", {"name": f})
    root.extend(_unit_elements(table))
    root.append(_log_categories())
    ET.SubElement(root, "DefaultExperiment", DEFAULT_EXPERIMENT)
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(table):
        attrs = {"name": v.name, "valueReference": str(vr), "description": v.description, "causality": v.causality}
        if v.causality == "parameter":
            attrs["variability"] = "fixed"
        else:
            attrs["variability"] = "continuous" if v.kind == "real" else "discrete"
        if v.causality == "output":
            attrs["initial"] = "exact" if v.initial_exact else "calculated"
        child = ET.SubElement(ET.SubElement(mv, "ScalarVariable", attrs), _CHILD[v.kind])
        _type_attributes(v, child)
        if v.causality != "output" or v.initial_exact:
            child.set("start", start_text(v))
    _structure(table, ET.SubElement(root, "ModelStructure"))
    return _bytes(root)


def complete(xml_bytes: bytes, table) -> bytes:
    """pythonfmu's modelDescription.xml with what it leaves out, from the contract ``table``."""
    root = ET.fromstring(xml_bytes)
    meta = {v.name: v for v in table}
    cosim = root.find("CoSimulation")
    pos = list(root).index(cosim) + 1  # UnitDefinitions and TypeDefinitions right after it (schema order)
    units_el, types_el = _unit_elements(table)
    root.insert(pos, units_el)
    root.insert(pos + 1, types_el)
    if root.find("LogCategories") is None:
        root.insert(pos + 2, _log_categories())
    if root.find("DefaultExperiment") is None:
        root.insert(list(root).index(root.find("LogCategories")) + 1,
                    ET.Element("DefaultExperiment", DEFAULT_EXPERIMENT))
    for sv in root.find("ModelVariables").findall("ScalarVariable"):
        v = meta[sv.get("name")]
        child = sv[0]
        _type_attributes(v, child)
        if child.get("start") is not None:
            child.set("start", start_text(v))  # exact (pythonfmu prints 6 significant digits)
    _structure(table, root.find("ModelStructure"))
    return _bytes(root)

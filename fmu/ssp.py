"""Systems as SSP 1.0 files: read a System Structure Description, write one with its FMUs.

SSP (System Structure and Parameterization, Modelica Association, version 1.0 [1]_) is
the format in which co-simulation systems go from tool to tool: an ``.ssp`` file is a
ZIP archive holding ``SystemStructure.ssd`` (the components, their connectors, the
connections, units and the default experiment), parameter sets (``.ssv``) and the FMUs,
conventionally under ``resources/``.  A folder holding ``SystemStructure.ssd`` is the
unpacked form.  Both read into one :class:`~fogcompass.fmu.cosim.SystemSpec`, the single
system model of fogcompass: the master (:func:`fogcompass.fmu.cosim.run_system`), the
libcosim runner, the C host and the container FMU all run that.  The text system file
of :mod:`fogcompass.fmu.cosim` is a shorthand for the same model; :func:`write_ssp`
turns any :class:`~fogcompass.fmu.cosim.SystemSpec` into an ``.ssp``.

What is read
------------
* ``ssd:Component`` elements of type ``application/x-fmu-sharedlibrary`` with a relative
  ``source`` (URI relative to the SSD, e.g. ``resources/FogImu.fmu``, inside the SSD's
  folder: absolute paths, ``file:`` and other schemes and ``..`` out of the folder are
  refused); the component name is the alias.  Nested systems, signal dictionaries,
  system-level connectors and parameter mappings are refused with a message naming them.
* ``ssd:Connector`` elements: each must be a variable of its FMU with a matching kind
  (input/output/parameter) and type; a Real connector's ``unit`` must be the FMU's unit
  or one of the same dimension (SSP units: ``ssc:Unit`` with ``ssc:BaseUnit`` exponents,
  factor and offset).
* ``ssd:Connection``: an output and an input of two components, either way round (start
  and end do not denote the direction; the connector kinds do).  A Real value is
  converted from the start FMU's unit into the end connector's unit, an
  ``ssc:LinearTransformation`` (``factor``, ``offset``) is applied there, and the result
  is converted into the end FMU's unit (SSP 1.0: unit conversion before the
  transformation; with ``suppressUnitConversion`` only the transformation).  The whole
  is one factor and offset of the connection (``SystemSpec.scaling``).
* ``ssd:ParameterBindings`` of the system (parameter names ``component.variable``) and
  of components (names relative to the component), inline (``ssd:ParameterValues``) or
  in an ``.ssv`` file (``source`` relative to the SSD, as above); a binding's ``prefix``
  is prepended to every name of its source; a later binding overrides an earlier one and
  a system binding a component one (SSP 1.0 sec. 5.3.4).  Every parameter must name a
  variable of the FMU that a parameter set may set (a parameter or an input, or a
  non-constant variable with ``initial`` exact or approx) and have its type (SSP lets a
  tool ignore a parameter it cannot apply; this reader stops at it, naming it, since a
  mistyped name would otherwise run a different system).  A Real value with a ``unit``
  is converted into the FMU variable's unit.
* ``ssd:DefaultExperiment``: ``startTime``, ``stopTime`` and the communication step from
  the Open Simulation Platform annotation (``osp:FixedStepAlgorithm`` ``baseStepSize``,
  which libcosim reads too) -- SSP 1.0 itself has no step.

What is written
---------------
:func:`write_ssp` writes ``SystemStructure.ssd`` (one component per alias, its inputs
and outputs as connectors with their types and units, the units used, the connections,
one parameter binding per component to ``resources/ALIAS.ssv``, the default experiment
with the step as above), the ``.ssv`` parameter sets (values typed from the FMU's model
description, Real values with their unit) and each FMU once under ``resources/``.  Only
parameters and inputs are written into a parameter set (libcosim's loader refuses values
for other variables), and a connection between two different units is written with
``suppressUnitConversion`` (its value passes as it is, scaled only by its
LinearTransformation, as in the fogcompass master and in libcosim, which reads no
units).  The prefixes ``ssd``, ``ssc``, ``ssv`` and ``osp`` are the ones the standard's
examples use (libcosim's parser reads them literally).  Each XML document is validated
against the SSP 1.0 schemas (``fmu/ssp_schema``, from the standard's repository) before
the archive is published (atomically; entries in a fixed order with fixed time stamps,
so the same system gives the same bytes).  The recorded variables of a text system file
have no place in SSP and are not written.

Reading is bounded: at most :data:`MAX_ENTRIES` archive entries and
:data:`MAX_UNPACKED_BYTES` unpacked, each XML document at most :data:`MAX_XML_BYTES`, no
document type declarations (refused by the parser, in any encoding: no entity
expansion), no entry outside the archive's folder.

References
----------
.. [1] Modelica Association, "System Structure and Parameterization", version 1.0
   (2019), https://ssp-standard.org; schemas: https://github.com/modelica/ssp-standard,
   ``schema/*.xsd`` at tag v1.0.1.
.. [2] Open Simulation Platform, libcosim, ``src/cosim/ssp/ssp_parser.cpp`` (the
   ``com.opensimulationplatform`` annotation of the default experiment).
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
import urllib.parse
import xml.etree.ElementTree as ET
import xml.parsers.expat
import zipfile
from pathlib import Path, PurePosixPath

from fogcompass.fmu.contract import start_parameter
from fogcompass.fmu.cosim import CosimError, SystemSpec, to_ns, typed_value

__all__ = ["SspError", "read_ssp", "write_ssp", "open_system", "all_outputs", "is_ssp", "schema_problems", "SSD_NAME",
           "NAMESPACES",
           "MAX_ENTRIES", "MAX_UNPACKED_BYTES", "MAX_XML_BYTES"]

#: the SSD's file name in an .ssp archive or folder
SSD_NAME = "SystemStructure.ssd"
#: prefix -> namespace of the documents written (and the ones read)
NAMESPACES = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
#: the annotation type of the Open Simulation Platform (libcosim reads the step from it)
OSP_ANNOTATION = "com.opensimulationplatform"
#: most entries an .ssp archive may have
MAX_ENTRIES = 4096
#: most bytes an .ssp archive may unpack to
MAX_UNPACKED_BYTES = 4 * 1024**3
#: largest .ssd or .ssv document read [bytes]
MAX_XML_BYTES = 16 * 1024**2

_SSD, _SSC, _SSV, _OSP = (NAMESPACES[k] for k in ("ssd", "ssc", "ssv", "osp"))
_FMU_TYPE = "application/x-fmu-sharedlibrary"
_SCHEMA_DIR = Path(__file__).resolve().parent / "ssp_schema"
_SCHEMAS = {"ssd": "SystemStructureDescription.xsd", "ssv": "SystemStructureParameterValues.xsd"}
_BASE_KEYS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_KINDS = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String"}
#: FMU causality -> the SSP connector kinds that may stand for it
_CONNECTOR_KINDS = {"input": ("input", "inout"), "output": ("output", "inout"),
                    "parameter": ("parameter",), "calculatedParameter": ("calculatedParameter",)}

for _prefix, _uri in NAMESPACES.items():
    ET.register_namespace(_prefix, _uri)


class SspError(CosimError):
    """An SSP file or folder that cannot be read or written; the message names the file and the element."""


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


# ---------------------------------------------------------------------------------------------- schemas

_schema_cache: dict = {}


def schema_problems(document, kind: str = "ssd") -> list:
    """Problems of an SSD (``kind='ssd'``) or SSV (``'ssv'``) document against the SSP 1.0 schema.

    Parameters
    ----------
    document : bytes, str or Path
        The XML text, or the path of the file.
    kind : {'ssd', 'ssv'}

    Returns
    -------
    list of str
        One line per problem (``line N: message``); empty when the document is valid.
    """
    from lxml import etree

    if kind not in _SCHEMAS:
        raise ValueError(f"kind = {kind!r}: expected 'ssd' or 'ssv'")
    if kind not in _schema_cache:
        _schema_cache[kind] = etree.XMLSchema(etree.parse(str(_SCHEMA_DIR / _SCHEMAS[kind])))
    schema = _schema_cache[kind]
    data = Path(document).read_bytes() if isinstance(document, Path) else document
    if isinstance(data, str):
        data = data.encode("utf-8")
    try:
        tree = etree.fromstring(data, etree.XMLParser(resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError as exc:
        return [f"not well-formed XML: {exc}"]
    if schema.validate(tree):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


# ---------------------------------------------------------------------------------------------- units

def _unit_defs(parent, where: str) -> dict:
    """name -> (exponents tuple, factor, offset) of the ``ssc:Unit`` elements under ``parent``'s Units."""
    defs = {}
    if parent is None:
        return defs
    for units in parent.findall(_q(_SSD, "Units")) + parent.findall(_q(_SSV, "Units")):
        for u in units.findall(_q(_SSC, "Unit")):
            name = u.get("name")
            base = u.find(_q(_SSC, "BaseUnit"))
            if not name or base is None:
                raise SspError(f"{where}: a Unit without a name or BaseUnit")
            try:
                defs[name] = (tuple(int(base.get(k, "0")) for k in _BASE_KEYS), float(base.get("factor", "1")),
                              float(base.get("offset", "0")))
            except ValueError as exc:
                raise SspError(f"{where}: Unit {name!r}: {exc}") from None
    return defs


def _fmu_unit_defs(md) -> dict:
    defs = {}
    for u in md.unitDefinitions or []:
        if u.baseUnit is not None:
            b = u.baseUnit
            defs[u.name] = (tuple(int(getattr(b, k)) for k in _BASE_KEYS), float(b.factor), float(b.offset))
    return defs


def _variable_unit(var) -> str | None:
    if var.unit:
        return var.unit
    return getattr(var.declaredType, "unit", None) if var.declaredType is not None else None


def _conversion(src_unit, src_defs, dst_unit, dst_defs, what: str) -> tuple:
    """(a, b) with value_dst = a * value_src + b between two units (identity if equal or either absent)."""
    if not src_unit or not dst_unit or src_unit == dst_unit:
        return 1.0, 0.0
    s, d = src_defs.get(src_unit), dst_defs.get(dst_unit)
    if s is None or d is None:
        missing = src_unit if s is None else dst_unit
        raise SspError(f"{what}: unit {missing!r} has no definition (ssc:Unit with a BaseUnit), so "
                       f"{src_unit!r} cannot be converted to {dst_unit!r}")
    if s[0] != d[0]:
        raise SspError(f"{what}: units {src_unit!r} and {dst_unit!r} have different dimensions")
    # SI value = factor * value + offset
    return s[1] / d[1], (s[2] - d[2]) / d[1]


# ---------------------------------------------------------------------------------------------- reading

def _parse_xml(path: Path, what: str):
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise SspError(f"{what} {path}: cannot read ({exc.strerror})") from None
    if size > MAX_XML_BYTES:
        raise SspError(f"{what} {path}: {size} bytes, more than {MAX_XML_BYTES} for an SSP document")
    data = path.read_bytes()
    # a document type declaration (entities) is refused by the parser itself, in any encoding
    scan = xml.parsers.expat.ParserCreate()

    def refuse(*_):
        raise SspError(f"{what} {path}: has a document type declaration (not allowed in SSP documents)")

    scan.StartDoctypeDeclHandler = scan.EntityDeclHandler = refuse
    try:
        scan.Parse(data, True)
        return ET.fromstring(data), data
    except (xml.parsers.expat.ExpatError, ET.ParseError) as exc:
        raise SspError(f"{what} {path}: not well-formed XML ({exc})") from None


def _local_path(base: Path, uri: str, what: str) -> Path:
    """A relative URI resolved against ``base``, the SSD's folder; anything that leads out of it is refused.

    An absolute path, a ``file:`` or any other scheme, and ``..`` steps that leave the folder would let
    a system file load an FMU (a shared library) or a parameter set from anywhere on the machine.
    """
    parts = urllib.parse.urlsplit(uri)
    rel = PurePosixPath(urllib.parse.unquote(parts.path))
    if parts.scheme or parts.netloc or rel.is_absolute() or not rel.parts:
        raise SspError(f"{what}: source {uri!r} is not a file in the system (only URIs relative to the SSD, "
                       "inside its folder, are read)")
    root = os.path.normpath(os.path.abspath(base))
    target = os.path.normpath(os.path.join(root, *rel.parts))
    if os.path.commonpath([root, target]) != root or target == root:
        raise SspError(f"{what}: source {uri!r} points outside the system's folder")
    # and by the real paths: a symbolic link inside the folder (a linked resources/ or .fmu) must not lead out
    real_root = os.path.realpath(root)
    real = os.path.realpath(target)
    if os.path.commonpath([real_root, real]) != real_root or real == real_root:
        raise SspError(f"{what}: source {uri!r} is a link that leads outside the system's folder (to {real})")
    return Path(target)


def _typed_param(el, what: str):
    """(ssv type, value) of an ``ssv:Parameter`` element's value child."""
    for kind in ("Real", "Integer", "Boolean", "String", "Enumeration"):
        child = el.find(_q(_SSV, kind))
        if child is None:
            continue
        raw = child.get("value")
        if raw is None:
            raise SspError(f"{what}: {kind} value missing")
        try:
            if kind == "Real":
                x = float(raw)
                if not math.isfinite(x):
                    raise ValueError(f"value {raw!r} is not finite")
                return "Real", x, child.get("unit")
            if kind == "Integer":
                return "Integer", int(raw), None
            if kind == "Boolean":
                word = raw.strip()  # xs:boolean collapses white space
                if word not in ("true", "false", "1", "0"):
                    raise ValueError(f"{raw!r} is not an xs:boolean")
                return "Boolean", word in ("true", "1"), None
        except ValueError as exc:
            raise SspError(f"{what}: {exc}") from None
        if kind == "Enumeration":
            raise SspError(f"{what}: Enumeration parameters are not supported (FMI 2.0 FMUs here take Integer)")
        return "String", raw, None
    raise SspError(f"{what}: no Real, Integer, Boolean or String value")


def _parameter_set(root, where: str) -> tuple:
    """[(name, type, value, unit)] and the unit definitions of an ``ssv:ParameterSet`` element."""
    if root.tag != _q(_SSV, "ParameterSet"):
        raise SspError(f"{where}: the root element is {root.tag}, expected ssv:ParameterSet")
    params = root.find(_q(_SSV, "Parameters"))
    out = []
    for p in (params if params is not None else []):
        name = p.get("name")
        if p.tag != _q(_SSV, "Parameter") or not name:
            raise SspError(f"{where}: a Parameter without a name")
        out.append((name,) + _typed_param(p, f"{where}: parameter {name!r}"))
    return out, _unit_defs(root, where)


def _bindings(element, ssd_dir: Path, where: str) -> list:
    """The parameters of ``element``'s ParameterBindings, in order: [(name, type, value, unit, unit defs, where)]."""
    out = []
    pb = element.find(_q(_SSD, "ParameterBindings"))
    if pb is None:
        return out
    for k, b in enumerate(pb.findall(_q(_SSD, "ParameterBinding")), start=1):
        here = f"{where}, ParameterBinding {k}"
        if b.find(_q(_SSD, "ParameterMapping")) is not None:
            raise SspError(f"{here}: ParameterMapping is not supported (give the values under their variable names)")
        btype = b.get("type", "application/x-ssp-parameter-set")
        if btype != "application/x-ssp-parameter-set":
            raise SspError(f"{here}: type {btype!r} is not supported (application/x-ssp-parameter-set)")
        prefix = b.get("prefix", "")
        source = b.get("source")
        if source is not None:
            if b.get("sourceBase", "SSD") != "SSD":
                raise SspError(f"{here}: sourceBase {b.get('sourceBase')!r} is not supported (SSD)")
            path = _local_path(ssd_dir, source, here)
            if not path.is_file():
                raise SspError(f"{here}: parameter file {source!r} not found ({path})")
            root, data = _parse_xml(path, "parameter set")
            problems = schema_problems(data, "ssv")
            if problems:
                raise SspError(f"{here}: {source} is not a valid SSP 1.0 parameter set: " + "; ".join(problems[:5]))
            params, units = _parameter_set(root, f"{here} ({source})")
        else:
            values = b.find(_q(_SSD, "ParameterValues"))
            inline = values.find(_q(_SSV, "ParameterSet")) if values is not None else None
            if inline is None:
                continue
            params, units = _parameter_set(inline, here)
        for name, ptype, value, unit in params:
            # SSP 1.0, ParameterBinding/@prefix: prepended to every name of the parameter source
            out.append((prefix + name, ptype, value, unit, units, here))
    return out


def _settable(md, alias: str, name: str, fmu_path, where: str = "", portable: bool = False):
    """The variable ``name`` of FMU ``alias`` (model description ``md``) if a parameter set may set it.

    SSP 1.0 (sec. 5.3.4) lets a parameter set give any FMI 2.0 variable that is not constant and has
    ``initial`` exact or approx (parameters, inputs, such outputs).  ``portable``: only parameters and
    inputs, the ones libcosim's SSP loader applies (it refuses a value for any other causality), so that
    a written file runs the same there.
    """
    var = next((v for v in md.modelVariables if v.name == name), None)
    if var is None:
        raise SspError(f"{where}parameter {alias}.{name}: the FMU {Path(fmu_path).name} has no such variable")
    if var.causality in ("parameter", "input"):
        return var
    via = start_parameter(md.modelName, name)
    hint = f"; its start value follows the parameter {alias}.{via}, set that instead" if via else ""
    if var.variability == "constant" or var.initial not in ("exact", "approx"):
        raise SspError(f"{where}parameter {alias}.{name}: the variable has causality {var.causality} and initial "
                       f"{var.initial or 'calculated'} (a parameter set sets parameters, inputs and variables "
                       f"with initial exact or approx){hint}")
    if portable:
        raise SspError(f"{where}parameter {alias}.{name}: the variable is an {var.causality}; libcosim's SSP loader "
                       f"refuses a parameter value for it, so the file would not run the same there{hint}")
    return var


def _md(path: Path, alias: str):
    from fmpy import read_model_description

    if not path.is_file():
        raise SspError(f"component {alias!r}: its FMU {path} does not exist")
    try:
        return read_model_description(str(path))
    except Exception as exc:  # noqa: BLE001 - not a ZIP, no or a broken modelDescription.xml
        raise SspError(f"component {alias!r}: {path} is not a readable FMU ({type(exc).__name__}: {exc})") from None


def _read_ssd(ssd_path: Path) -> SystemSpec:
    root, data = _parse_xml(ssd_path, "system structure")
    where = str(ssd_path)
    if root.tag != _q(_SSD, "SystemStructureDescription"):
        raise SspError(f"{where}: the root element is {root.tag}, expected ssd:SystemStructureDescription (SSP 1.0)")
    if root.get("version") != "1.0":
        raise SspError(f"{where}: version {root.get('version')!r}; this reader takes SSP 1.0")
    problems = schema_problems(data, "ssd")
    if problems:
        raise SspError(f"{where}: not a valid SSP 1.0 system structure description: " + "; ".join(problems[:5]))
    system = root.find(_q(_SSD, "System"))
    ssd_dir = ssd_path.parent
    ssd_units = _unit_defs(root, where)
    spec = SystemSpec()
    spec.name = root.get("name") or system.get("name") or ""
    if system.find(_q(_SSD, "SignalDictionaries")) is not None:
        raise SspError(f"{where}: signal dictionaries are not supported")
    conns = system.find(_q(_SSD, "Connectors"))
    system_connectors = {c.get("name") for c in conns} if conns is not None else set()
    mds, connectors = {}, {}
    elements = system.find(_q(_SSD, "Elements"))
    for el in (elements if elements is not None else []):
        tag = el.tag.split("}", 1)[-1]
        name = el.get("name")
        if tag != "Component":
            raise SspError(f"{where}: element {name!r} is a {tag}; only FMU components are supported "
                           "(no nested systems or signal dictionary references)")
        ctype = el.get("type", _FMU_TYPE)
        if ctype != _FMU_TYPE:
            raise SspError(f"{where}: component {name!r} has type {ctype!r}; only FMUs ({_FMU_TYPE}) are supported")
        if name in spec.fmus:
            raise SspError(f"{where}: component name {name!r} appears twice")
        path = _local_path(ssd_dir, el.get("source", ""), f"{where}: component {name!r}")
        spec.fmus[name] = path
        md = mds[name] = _md(path, name)
        variables = {v.name: v for v in md.modelVariables}
        fmu_units = _fmu_unit_defs(md)
        cs = el.find(_q(_SSD, "Connectors"))
        for c in (cs if cs is not None else []):
            cname, kind = c.get("name"), c.get("kind")
            here = f"{where}: connector {name}.{cname}"
            var = variables.get(cname)
            if var is None:
                raise SspError(f"{here}: the FMU {path.name} has no variable {cname!r}")
            if kind not in _CONNECTOR_KINDS.get(var.causality, ()):
                raise SspError(f"{here}: kind {kind!r} but the FMU's variable has causality {var.causality}")
            ctype_el = next((x for x in c if x.tag.startswith("{" + _SSC + "}")), None)
            unit = None
            if ctype_el is not None:
                t = ctype_el.tag.split("}", 1)[-1]
                if t in _KINDS and _KINDS.get(var.type) != _KINDS[t]:
                    raise SspError(f"{here}: type {t} but the FMU's variable is {var.type}")
                unit = ctype_el.get("unit") if t == "Real" else None
            if unit:
                _conversion(unit, ssd_units, _variable_unit(var), fmu_units, here)  # compatible, or an error
            if (name, cname) in connectors:
                raise SspError(f"{here}: declared twice")
            connectors[(name, cname)] = (var, unit or _variable_unit(var), kind)
    if not spec.fmus:
        raise SspError(f"{where}: the system has no components")

    def _apply(alias, name, ptype, value, unit, units, here):
        md = mds[alias]
        var = _settable(md, alias, name, spec.fmus[alias], f"{here}: ")
        if _KINDS.get(var.type) != ptype:
            raise SspError(f"{here}: parameter {alias}.{name} is given as {ptype} but the variable is {var.type}")
        if ptype == "Real" and unit:
            a, b = _conversion(unit, {**ssd_units, **units}, _variable_unit(var), _fmu_unit_defs(md),
                               f"{here}: parameter {alias}.{name}")
            value = a * value + b
        params[(alias, name)] = value

    # SSP 1.0 sec. 5.3.4: a later binding wins over an earlier one on the same level, and a binding at a
    # higher level over a lower one -- the components' first, then the system's
    params = {}
    for el in (elements if elements is not None else []):
        alias = el.get("name")
        for name, ptype, value, unit, units, here in _bindings(el, ssd_dir, f"{where}: component {alias!r}"):
            _apply(alias, name, ptype, value, unit, units, here)
    by_length = sorted(spec.fmus, key=len, reverse=True)  # a component name may hold dots: the longest match
    for name, ptype, value, unit, units, here in _bindings(system, ssd_dir, f"{where}: system"):
        alias = next((a for a in by_length if name.startswith(a + ".") and len(name) > len(a) + 1), None)
        if alias is None:
            raise SspError(f"{here}: system parameter {name!r} does not name COMPONENT.VARIABLE of a component here")
        _apply(alias, name[len(alias) + 1:], ptype, value, unit, units, here)
    spec.parameters = [(a, v, val) for (a, v), val in params.items()]

    connections = system.find(_q(_SSD, "Connections"))
    for k, c in enumerate(connections if connections is not None else [], start=1):
        sa, sv, da, dv = c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector")
        here = f"{where}: connection {k} ({sa or '<system>'}.{sv} -> {da or '<system>'}.{dv})"
        if sa is None or da is None:
            if (sa is None and sv in system_connectors) or (da is None and dv in system_connectors):
                raise SspError(f"{here}: connections to the system's own connectors are not supported")
            raise SspError(f"{here}: startElement and endElement are needed")
        for a, v, role in ((sa, sv, "start"), (da, dv, "end")):
            if a not in spec.fmus:
                raise SspError(f"{here}: no component {a!r}")
            if (a, v) not in connectors:
                raise SspError(f"{here}: component {a!r} declares no connector {v!r}")
        (svar, sunit, skind), (dvar, dunit, dkind) = connectors[(sa, sv)], connectors[(da, dv)]
        if skind == "input" and dkind in ("output", "inout"):
            # start and end do not denote the direction of the data flow (SSP 1.0 sec. 5.3.6): the kinds do
            sa, sv, da, dv = da, dv, sa, sv
            (svar, sunit, skind), (dvar, dunit, dkind) = (dvar, dunit, dkind), (svar, sunit, skind)
        if skind not in ("output", "inout") or dkind not in ("input", "inout"):
            raise SspError(f"{here}: joins {_article(skind)} and {_article(dkind)}; a connection runs from an "
                           "output to an input")
        is_real = _KINDS[svar.type] == "Real" and _KINDS[dvar.type] == "Real"
        suppress = c.get("suppressUnitConversion", "false") in ("true", "1")
        src_defs, dst_defs = {**ssd_units, **_fmu_unit_defs(mds[sa])}, {**ssd_units, **_fmu_unit_defs(mds[da])}
        a, b = 1.0, 0.0
        if is_real and not suppress:
            # the source FMU's value in the end connector's unit (the connectors' units must agree in dimension)
            _conversion(sunit, src_defs, dunit, dst_defs, here)
            # an FMU variable without a unit is in its connector's unit
            a, b = _conversion(_variable_unit(svar) or sunit, src_defs, dunit, dst_defs, here)
        for x in (x for x in c if x.tag.startswith("{" + _SSC + "}")):
            t = x.tag.split("}", 1)[-1]
            if t != "LinearTransformation":
                raise SspError(f"{here}: {t} is not supported (LinearTransformation is)")
            if not is_real:
                raise SspError(f"{here}: a LinearTransformation needs Real connectors")
            f = _finite(x.get("factor", "1"), f"{here}: LinearTransformation factor")
            o = _finite(x.get("offset", "0"), f"{here}: LinearTransformation offset")
            a, b = f * a, f * b + o
        if is_real and not suppress:
            # from the end connector's unit into the end FMU's
            a2, b2 = _conversion(dunit, dst_defs, _variable_unit(dvar) or dunit, dst_defs, here)
            a, b = a2 * a, a2 * b + b2
        spec.connections.append((sa, sv, da, dv))
        if (a, b) != (1.0, 0.0):
            spec.scaling[(da, dv)] = (a, b)

    exp = root.find(_q(_SSD, "DefaultExperiment"))
    step = None
    if exp is not None:
        spec.start = _finite(exp.get("startTime", "0"), f"{where}: DefaultExperiment startTime")
        if exp.get("stopTime") is not None:
            spec.stop = _finite(exp.get("stopTime"), f"{where}: DefaultExperiment stopTime")
        for ann in exp.iter(_q(_SSC, "Annotation")):
            if ann.get("type") == OSP_ANNOTATION:
                fixed = ann.find(f"{_q(_OSP, 'Algorithm')}/{_q(_OSP, 'FixedStepAlgorithm')}")
                if fixed is not None and fixed.get("baseStepSize") is not None:
                    step = _finite(fixed.get("baseStepSize"),
                                   f"{where}: DefaultExperiment osp:FixedStepAlgorithm baseStepSize")
                    if not step > 0:
                        raise SspError(f"{where}: DefaultExperiment osp:FixedStepAlgorithm baseStepSize = "
                                       f"{fixed.get('baseStepSize')!r} is not > 0")
    spec.step = step if step is not None else math.nan
    spec.stop_given = exp is not None and exp.get("stopTime") is not None
    return spec


def _finite(text, what: str) -> float:
    """``text`` as a finite float, or an SspError naming ``what``."""
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise SspError(f"{what} = {text!r} is not a number") from None
    if not math.isfinite(x):
        raise SspError(f"{what} = {text!r} is not finite")
    return x


def _article(kind: str) -> str:
    return f"an {kind}" if kind[0] in "aeiou" else f"a {kind}"


def _unpack(archive: Path, into: Path) -> Path:
    """Unpack an .ssp archive into the folder ``into`` (bounded, no entry outside it); returns ``into``."""
    try:
        zf = zipfile.ZipFile(archive)
    except (OSError, zipfile.BadZipFile) as exc:
        raise SspError(f"{archive}: not an SSP archive (ZIP): {exc}") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > MAX_ENTRIES:
            raise SspError(f"{archive}: {len(infos)} entries, more than {MAX_ENTRIES}")
        total = sum(i.file_size for i in infos)
        if total > MAX_UNPACKED_BYTES:
            raise SspError(f"{archive}: unpacks to {total / 2**30:.3g} GiB, more than "
                           f"{MAX_UNPACKED_BYTES / 2**30:g} GiB")
        root = into.resolve()
        for i in infos:
            target = (root / i.filename).resolve()
            if root not in target.parents and target != root:
                raise SspError(f"{archive}: entry {i.filename!r} points outside the archive's folder")
        if SSD_NAME not in {i.filename for i in infos}:
            raise SspError(f"{archive}: no {SSD_NAME} at the top of the archive")
        try:
            zf.extractall(root)
        except (OSError, zipfile.BadZipFile, EOFError) as exc:
            raise SspError(f"{archive}: cannot unpack ({exc})") from None
    return root


def all_outputs(spec: SystemSpec) -> list:
    """Every Real, Integer and Boolean output of every FMU of ``spec``: [(alias, variable)], in model order."""
    out = []
    for alias, path in spec.fmus.items():
        md = _md(Path(path), alias)
        out += [(alias, v.name) for v in md.modelVariables
                if v.causality == "output" and _KINDS.get(v.type) in ("Real", "Integer", "Boolean")]
    return out


def is_ssp(path) -> bool:
    """True if ``path`` is an SSP system: an .ssp or .ssd file, or a folder holding SystemStructure.ssd."""
    p = Path(path)
    return p.suffix.lower() in (".ssp", ".ssd") or (p.is_dir() and (p / SSD_NAME).is_file())


def read_ssp(path, work_dir) -> SystemSpec:
    """Read an SSP system into a :class:`~fogcompass.fmu.cosim.SystemSpec`.

    Parameters
    ----------
    path : str or Path
        An ``.ssp`` archive, an ``.ssd`` file, or a folder holding ``SystemStructure.ssd``.
    work_dir : str or Path
        An empty folder an ``.ssp`` archive is unpacked into; the returned spec's FMU
        paths point into it, so it must live as long as the spec is used
        (:func:`open_system` manages one).

    Returns
    -------
    SystemSpec
        With ``step`` NaN when the SSD gives none (set it before running) and
        ``stop_given`` False when it gives no stop time.
    """
    p = Path(path)
    if p.is_dir():
        ssd = p / SSD_NAME
        if not ssd.is_file():
            raise SspError(f"{p}: a folder without {SSD_NAME}")
    elif p.suffix.lower() == ".ssd":
        ssd = p
    elif p.is_file():
        root = _unpack(p, Path(work_dir))
        try:
            return _read_ssd(root / SSD_NAME)
        except SspError as exc:  # name the archive, not the folder it was unpacked into (removed after the run)
            raise SspError(str(exc).replace(str(root), str(p))) from None
    else:
        raise SspError(f"{p}: no such file or folder")
    return _read_ssd(ssd)


@contextlib.contextmanager
def open_system(path):
    """A :class:`~fogcompass.fmu.cosim.SystemSpec` from an SSP system (``.ssp``, ``.ssd``, folder) or a text system file.

    The context manager removes an unpacked archive when the block ends.
    """
    if is_ssp(path):
        tmp = tempfile.mkdtemp(prefix="fogcompass_ssp_")
        try:
            yield read_ssp(path, tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    else:
        yield SystemSpec.load(path)


# ---------------------------------------------------------------------------------------------- writing

def _fmt_real(x: float) -> str:
    if not math.isfinite(x):
        raise ValueError(f"{x!r} is not finite")
    return repr(float(x))


def _unit_element(parent, name: str, d: tuple) -> None:
    u = ET.SubElement(parent, _q(_SSC, "Unit"), name=name)
    attrs = {k: str(e) for k, e in zip(_BASE_KEYS, d[0]) if e}
    if d[1] != 1.0:
        attrs["factor"] = _fmt_real(d[1])
    if d[2] != 0.0:
        attrs["offset"] = _fmt_real(d[2])
    ET.SubElement(u, _q(_SSC, "BaseUnit"), attrs)


def _xml_bytes(root) -> bytes:
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _ssv(alias: str, values: list, md, units: dict) -> bytes:
    root = ET.Element(_q(_SSV, "ParameterSet"), version="1.0", name=alias)
    params = ET.SubElement(root, _q(_SSV, "Parameters"))
    used = {}
    variables = {v.name: v for v in md.modelVariables}
    for name, value in values:
        var = variables[name]
        kind = _KINDS[var.type]
        p = ET.SubElement(params, _q(_SSV, "Parameter"), name=name)
        if kind == "Real":
            attrs = {"value": _fmt_real(value)}
            unit = _variable_unit(var)
            if unit and unit in units:
                attrs["unit"] = unit
                used[unit] = units[unit]
            ET.SubElement(p, _q(_SSV, "Real"), attrs)
        elif kind == "Integer":
            ET.SubElement(p, _q(_SSV, "Integer"), value=str(int(value)))
        elif kind == "Boolean":
            ET.SubElement(p, _q(_SSV, "Boolean"), value="true" if value else "false")
        else:
            ET.SubElement(p, _q(_SSV, "String"), value=str(value))
    if used:
        u = ET.SubElement(root, _q(_SSV, "Units"))
        for name in sorted(used):
            _unit_element(u, name, used[name])
    return _xml_bytes(root)


def write_ssp(spec: SystemSpec, path, *, name: str = "fogcompass", description: str | None = None,
              generation_tool: str | None = None) -> Path:
    """Write ``spec`` as an SSP 1.0 archive with its FMUs inside (see the module docstring).

    Parameters
    ----------
    spec : SystemSpec
        The system: FMU files, parameters (typed from each FMU's model description), connections
        (with ``scaling`` written as LinearTransformation), start, stop and step.
    path : str or Path
        The ``.ssp`` file; written to a temporary name beside it and renamed into place.
    name : str
        The system's name (``SystemStructureDescription/@name`` and ``System/@name``).
    description : str or None
        The system's description.
    generation_tool : str or None
        ``generationTool`` of the SSD (default ``fogcompass VERSION``).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    SspError
        A parameter that names no variable or has a value of the wrong type, a connection between
        unknown variables, or a document that does not validate against the SSP 1.0 schemas.
    """
    from fogcompass import atomic

    spec.validate()
    if not math.isfinite(spec.step):
        raise SspError("the system has no communication step")
    try:
        to_ns(spec.step, "step")
    except CosimError as exc:
        raise SspError(str(exc)) from None
    if generation_tool is None:
        from importlib.metadata import PackageNotFoundError, version

        try:
            generation_tool = f"fogcompass {version('fogcompass')}"
        except PackageNotFoundError:  # pragma: no cover - run from a source tree without installing
            generation_tool = "fogcompass"
    mds = {alias: _md(Path(p), alias) for alias, p in spec.fmus.items()}
    # one archive entry per FMU file (two aliases of one file share it)
    entries, sources = {}, {}
    for alias, p in spec.fmus.items():
        p = Path(p).resolve()
        if p in sources:
            continue
        entry = f"resources/{p.name}"
        if entry in entries.values():
            entry = f"resources/{alias}_{p.name}"
        sources[p] = entry
        entries[alias] = entry
    by_alias = {alias: sources[Path(p).resolve()] for alias, p in spec.fmus.items()}

    values = {alias: {} for alias in spec.fmus}
    for alias, var, value in spec.parameters:
        v = _settable(mds[alias], alias, var, spec.fmus[alias], portable=True)
        try:
            values[alias][var] = typed_value(v, value)
        except CosimError as exc:
            raise SspError(f"parameter {alias}.{exc}") from None
        if _KINDS.get(v.type) == "Real" and not math.isfinite(values[alias][var]):
            raise SspError(f"parameter {alias}.{var} = {value!r} is not finite")

    units_all = {}
    for md in mds.values():
        units_all.update(_fmu_unit_defs(md))
    root = ET.Element(_q(_SSD, "SystemStructureDescription"), version="1.0", name=name,
                      generationTool=generation_tool)
    system = ET.SubElement(root, _q(_SSD, "System"), name=name)
    if description:
        system.set("description", description)
    elements = ET.SubElement(system, _q(_SSD, "Elements"))
    used_units = {}
    for alias in spec.fmus:
        md = mds[alias]
        comp = ET.SubElement(elements, _q(_SSD, "Component"), name=alias, type=_FMU_TYPE, source=by_alias[alias])
        if md.description:
            comp.set("description", md.description)
        cs = ET.SubElement(comp, _q(_SSD, "Connectors"))
        n = 0
        for v in md.modelVariables:
            if v.causality not in ("input", "output") or _KINDS.get(v.type) is None:
                continue
            c = ET.SubElement(cs, _q(_SSD, "Connector"), name=v.name, kind=v.causality)
            if v.description:
                c.set("description", v.description)
            kind = _KINDS[v.type]
            attrs = {}
            unit = _variable_unit(v)
            if kind == "Real" and unit and unit in units_all:
                attrs["unit"] = unit
                used_units[unit] = units_all[unit]
            ET.SubElement(c, _q(_SSC, kind), attrs)
            n += 1
        if n == 0:
            comp.remove(cs)
        if values[alias]:
            pbs = ET.SubElement(comp, _q(_SSD, "ParameterBindings"))
            ET.SubElement(pbs, _q(_SSD, "ParameterBinding"), source=f"resources/{alias}.ssv")
    if spec.connections:
        conns = ET.SubElement(system, _q(_SSD, "Connections"))
        for sa, sv, da, dv in spec.connections:
            ends = []
            for a, v, causality in ((sa, sv, "output"), (da, dv, "input")):
                var = next((x for x in mds[a].modelVariables if x.name == v), None)
                if var is None or var.causality != causality:
                    raise SspError(f"connection {sa}.{sv} -> {da}.{dv}: {a}.{v} is not an {causality} of its FMU")
                ends.append(_variable_unit(var) if _KINDS.get(var.type) == "Real" else None)
            c = ET.SubElement(conns, _q(_SSD, "Connection"), startElement=sa, startConnector=sv, endElement=da,
                              endConnector=dv)
            if ends[0] and ends[1] and ends[0] != ends[1]:
                # the system passes the value as it is (scaled only by its LinearTransformation), as the
                # fogcompass master and libcosim (which reads no units) do
                c.set("suppressUnitConversion", "true")
            if (da, dv) in spec.scaling:
                f, o = spec.scaling[(da, dv)]
                ET.SubElement(c, _q(_SSC, "LinearTransformation"), factor=_fmt_real(f), offset=_fmt_real(o))
    if used_units:
        units_el = ET.SubElement(root, _q(_SSD, "Units"))
        for uname in sorted(used_units):
            _unit_element(units_el, uname, used_units[uname])
    exp = ET.SubElement(root, _q(_SSD, "DefaultExperiment"), startTime=_fmt_real(spec.start),
                        stopTime=_fmt_real(spec.stop))
    anns = ET.SubElement(exp, _q(_SSD, "Annotations"))
    ann = ET.SubElement(anns, _q(_SSC, "Annotation"), type=OSP_ANNOTATION)
    alg = ET.SubElement(ann, _q(_OSP, "Algorithm"))
    ET.SubElement(alg, _q(_OSP, "FixedStepAlgorithm"), baseStepSize=_fmt_real(spec.step))

    documents = [(SSD_NAME, _xml_bytes(root), "ssd")]
    for alias in spec.fmus:
        if values[alias]:
            documents.append((f"resources/{alias}.ssv",
                              _ssv(alias, list(values[alias].items()), mds[alias], units_all), "ssv"))
    for entry, data, kind in documents:
        problems = schema_problems(data, kind)
        if problems:  # a bug here, not the user's: say so with the schema's words
            raise SspError(f"{entry} as written does not validate against the SSP 1.0 schema: "
                           + "; ".join(problems[:5]))
    buf_target = Path(path)
    with atomic.atomic_output(buf_target, "wb") as fh:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for entry, data, _ in documents:
                zf.writestr(zipfile.ZipInfo(entry, date_time=(1980, 1, 1, 0, 0, 0)), data,
                            compress_type=zipfile.ZIP_DEFLATED)
            for src, entry in sources.items():
                info = zipfile.ZipInfo(entry, date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_STORED  # an FMU is a ZIP already
                with open(src, "rb") as inp, zf.open(info, "w") as out:
                    shutil.copyfileobj(inp, out, 1 << 20)
    return buf_target


"""The Platform -> FogImu -> Gyrocompass chain as ONE co-simulation FMU (an fmpy container FMU).

:func:`build_chain_container` wraps the three FMUs of
:func:`fogcompass.fmu.cosim.chain_spec` into a single FMI 2.0 co-simulation
FMU with fmpy's container FMU (``fmpy.container_fmu``, container format 0.1.0,
the Rust ``container_fmu`` binary shipped since fmpy 0.3.28; older fmpy
releases had a C++ ``fmpy.fmucontainer`` with a different API, which is not
used here).  The container exposes

* outputs ``heading_deg`` [deg], ``heading_sigma_deg`` [deg] and ``aligned``
  (the Gyrocompass outputs, no direct feed-through);
* parameters ``platform_heading_deg`` (the true heading of the static platform),
  ``latitude_deg`` (set on FogImu and Gyrocompass together) and ``seed``
  (FogImu), plus every other setting of the chain as ``<alias>_<variable>``
  (``imu_noise_profile``, ``compass_method``, ``platform_pitch_deg``, ...), each with
  the value given to :func:`build_chain_container` as its start value.

Stepping: Jacobi, one internal step of delay per connection
-----------------------------------------------------------
The container advances in fixed internal steps h = ``step`` (the chain's
communication step; an outer ``doStep`` must be a whole multiple of it).  One
internal step (``Container::doFixedStep`` in fmpy's
``native/container-fmu/container-fmu/src/lib.rs``) calls ``doStep(t, h)`` on
every component with the inputs it already holds -- sequentially here
(``parallelDoStep = false``; the pythonfmu components serialise on the GIL
anyway) or in parallel, the same values either way -- and only then copies
every connected output to its input (``updateConnections``).  At
``exitInitializationMode`` the connections are copied once BEFORE the
components leave initialisation, so a component's first step sees its
upstream's initialisation-mode outputs.  So, exactly as in libcosim
(:mod:`fogcompass.fmu.libcosim_runner`), each connection delays its signal by
one internal step h compared with our Gauss-Seidel master
(:func:`fogcompass.fmu.cosim.run_system`), 2 h from Platform to Gyrocompass,
and at its first step the Gyrocompass receives FogImu's output during
initialisation (gyro 0, accel 0, ``samples_in_step = 0``), which it skips.  So the
container's Gyrocompass sees our master's samples one step later, and its outputs
at t equal ours at t - h exactly (``tests/test_container.py``).  The table angle
travels with the samples (``platform.table_angle_deg -> imu.table_encoder_deg``, the
FogImu passes it on as ``imu.table_angle_deg -> compass.table_angle_deg``), so it is
delayed with them and method ``indexed`` pairs each block with its own angle here too:
with a continuous table at 6 deg/s (native FMUs, imu500, h = 1 s, 180 s, seed 21) the
container's heading error is libcosim's bit for bit, -0.117 deg (sigma 0.268 deg),
against -0.120 deg in our master (at most 0.10 deg apart over seeds 0..9: the
platform -> IMU delay turns the table one step later against the noise; see
:mod:`fogcompass.fmu.libcosim_runner`, ``tests/test_native_table.py``).  (Connected
straight from the Platform, the angle came one step before its samples: -6.1 deg.)

fmpy 0.3.32 writes each connection's ``variableType`` as the FMI 2 type name
(``"Real"``) where its binary expects the container type (``"Float64"``, as it
does write for the variables), and the container then fails to instantiate;
it also zips a truncated copy of the archive into itself (``Container.zip``).
:func:`build_chain_container` repairs both in the written FMU.

The nested FMUs need what they need outside the container: pythonfmu FMUs run
in the host's Python (``needsExecutionTool = true`` is carried over).
"""

from __future__ import annotations

import json
import shutil
import tempfile
import uuid
import zipfile
from pathlib import Path

from fogcompass.fmu.cosim import CosimError, chain_spec

__all__ = ["build_chain_container", "CONTAINER_OUTPUTS", "CONTAINER_MAIN_PARAMETERS"]

#: container output -> (alias, variable)
CONTAINER_OUTPUTS = {
    "heading_deg": ("compass", "heading_deg"),
    "heading_sigma_deg": ("compass", "heading_sigma_deg"),
    "aligned": ("compass", "aligned"),
}

#: container parameter -> the (alias, variable) it sets
CONTAINER_MAIN_PARAMETERS = {
    "platform_heading_deg": (("platform", "heading0_deg"),),
    "latitude_deg": (("imu", "latitude_deg"), ("compass", "latitude_deg")),
    "seed": (("imu", "seed"),),
}

#: fmpy container connection type names for the FMI 2 types
_CONTAINER_TYPES = {"Real": "Float64", "Integer": "Int32", "Enumeration": "Int32"}


def _literal(value, var_type: str) -> str:
    """A start value in the model-description literal form of ``var_type``."""
    try:
        if var_type == "Real":
            return repr(float(value))
        if var_type in ("Integer", "Enumeration"):
            return str(int(value))
        if var_type == "Boolean":
            if isinstance(value, str):
                value = value.strip().lower() in ("1", "true", "yes")
            return "true" if value else "false"
    except (TypeError, ValueError):
        raise CosimError(f"value {value!r} is not a valid {var_type}") from None
    return str(value)


def build_chain_container(fmu_dir, output, **chain_kwargs) -> Path:
    """Build the Platform -> FogImu -> Gyrocompass chain as one container FMU.

    Parameters
    ----------
    fmu_dir : path
        Folder with Platform.fmu, FogImu.fmu and Gyrocompass.fmu
        (:func:`fogcompass.fmu.build.build_fmus`, either binary).
    output : path
        The container FMU to write (its folder is created).
    **chain_kwargs
        The settings of :func:`fogcompass.fmu.cosim.chain_spec` (``heading_deg``,
        ``latitude_deg``, ``seed``, ``noise_profile``, ``method``, ``step``, ``stop``,
        ``platform={...}``, ...): ``step`` [s] becomes the container's fixed
        internal step (and default experiment step), ``stop`` [s] the default
        experiment stop time, the rest the start values of the container
        parameters (module docstring).  ``records`` has no meaning here.

    Returns
    -------
    Path
        ``output``.

    Raises
    ------
    CosimError
        A missing FMU, an unknown variable or a bad value (the message names it).
    """
    from fmpy import read_model_description
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component, Configuration, Connection
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, ModelVariable, Unknown

    if "records" in chain_kwargs:
        raise CosimError("records: a container FMU exposes its outputs, it records nothing; drop the argument")
    spec = chain_spec(fmu_dir, **chain_kwargs)
    output = Path(output)
    step = spec.step

    components, mds, cvars = {}, {}, {}
    for alias, path in spec.fmus.items():
        path = Path(path)
        if not path.is_file():
            raise CosimError(f"FMU {alias!r}: no such file {path}")
        md = read_model_description(str(path))
        mds[alias] = md
        cvars[alias] = {v.name: v for v in md.modelVariables}
        components[alias] = Component(name=alias, filename=path.resolve(), modelDescription=md)

    def component_var(alias, name):
        try:
            return cvars[alias][name]
        except KeyError:
            raise CosimError(f"FMU {alias!r} has no variable {name!r}") from None

    # the chain's settings, last one wins (chain_spec appends the extra {variable: value} dicts last)
    settings = {}
    for alias, name, value in spec.parameters:
        settings[(alias, name)] = value
    main_of = {target: cname for cname, targets in CONTAINER_MAIN_PARAMETERS.items() for target in targets}
    for cname, targets in CONTAINER_MAIN_PARAMETERS.items():
        values = {repr(settings[t]) for t in targets if t in settings}
        if len(values) > 1:
            raise CosimError(f"{cname} sets {' and '.join(a + '.' + v for a, v in targets)} together, "
                             f"but they were given different values {sorted(values)}")

    units_needed = set()
    container_vars, mappings = [], {}

    def add_variable(cname, targets, causality, value=None):
        first = component_var(*targets[0])
        types = {component_var(*t).type for t in targets}
        if len(types) != 1:
            raise CosimError(f"{cname}: its variables have different types {sorted(types)}")
        v = ModelVariable(name=cname, type=first.type, causality=causality, description=first.description,
                          canHandleMultipleSetPerTimeInstant=False)  # False: the attribute is not written
        if causality == "parameter":
            v.variability = "fixed"
            v.initial = "exact"
            try:
                v.start = _literal(value, first.type)
            except CosimError as exc:
                raise CosimError(f"{cname}: {exc}") from None
        else:
            v.variability = first.variability
            v.initial = "calculated"
        if first.type == "Real":
            v.unit = first.unit
            if first.unit:
                units_needed.add((targets[0][0], first.unit))
        if first.type in ("Real", "Integer"):
            v.min, v.max = first.min, first.max
        container_vars.append(v)
        mappings[v] = [(components[a], component_var(a, n)) for a, n in targets]
        return v

    for cname, targets in CONTAINER_MAIN_PARAMETERS.items():
        present = [t for t in targets if t in settings]
        value = settings[present[0]] if present else component_var(*targets[0]).start
        add_variable(cname, list(targets), "parameter", value)
    for (alias, name), value in settings.items():
        if (alias, name) in main_of:
            continue
        add_variable(f"{alias}_{name}", [(alias, name)], "parameter", value)
    outputs = [add_variable(cname, [target], "output") for cname, target in CONTAINER_OUTPUTS.items()]

    connections = []
    for sa, sv, da, dv in spec.connections:
        src, dst = component_var(sa, sv), component_var(da, dv)
        if src.causality != "output" or dst.causality != "input" or src.type != dst.type:
            raise CosimError(f"connection {sa}.{sv} -> {da}.{dv}: expected output -> input of one type, "
                             f"got {src.causality} {src.type} -> {dst.causality} {dst.type}")
        connections.append(Connection(components[sa], [src], components[da], [dst]))

    unit_defs = []
    seen = set()
    for alias, unit in sorted(units_needed):
        if unit in seen:
            continue
        for u in mds[alias].unitDefinitions:
            if u.name == unit:
                unit_defs.append(u)
                seen.add(unit)
                break

    time = ModelVariable(name="time", type="Real", causality="independent", variability="continuous",
                         description="simulation time", canHandleMultipleSetPerTimeInstant=False)
    token = str(uuid.uuid5(uuid.NAMESPACE_URL, "fogcompass-chain-container:" + json.dumps(
        [[a, mds[a].guid] for a in spec.fmus] + [[v.name, v.start] for v in container_vars] + [step], default=str)))
    needs_tool = any(md.coSimulation.needsExecutionTool for md in mds.values())
    md = ModelDescription(
        fmiVersion="2.0",
        modelName="FogcompassChain",
        instantiationToken=token,
        description="fogcompass Platform -> FogImu -> Gyrocompass chain (fmpy container FMU; "
                    f"Jacobi, one {step:g} s step of delay per connection)",
        author="fogcompass",
        version="0.1.0",
        license="MIT",
        generationTool="fogcompass.fmu.container (fmpy container_fmu)",
        unitDefinitions=unit_defs,
        defaultExperiment=DefaultExperiment(startTime="0", stopTime=repr(spec.stop), stepSize=repr(step)),
        coSimulation=CoSimulation(modelIdentifier="container_fmu", needsExecutionTool=needs_tool,
                                  canHandleVariableCommunicationStepSize=True, fixedInternalStepSize=step),
        modelVariables=[time] + container_vars,
    )
    md.outputs = [Unknown(variable=v, dependencies=[]) for v in outputs]
    md.initialUnknowns = [Unknown(variable=v) for v in outputs]
    config = Configuration(parallelDoStep=False, modelDescription=md, components=list(components.values()),
                           connections=connections, variableMappings=mappings)

    output.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fogcompass_container_") as tmp:
        unzipdir = Path(tmp) / "unzipped"
        unzipdir.mkdir()  # create_container_fmu removes and recreates it
        staged = Path(tmp) / "Container.fmu"
        create_container_fmu(config, unzipdir, staged)
        _repair_fmpy_container(staged)
        shutil.move(str(staged), str(output))
    return output


def _repair_fmpy_container(fmu: Path) -> None:
    """Repair two defects of fmpy 0.3.32's ``create_container_fmu`` in the written FMU.

    1. ``container.json``: the connections' ``variableType`` is the FMI 2 name
       (``Real``) where the container binary expects ``Float64``/``Int32`` (as fmpy
       writes for the variables); unrepaired, the container fails to instantiate
       ("unknown variant `Real`").
    2. ``shutil.make_archive`` writes the archive inside the folder it zips, so a
       truncated copy of itself, ``Container.zip``, lands in the FMU: dropped.
    """
    name = "resources/container.json"
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename == "Container.zip":
                continue
            data = zin.read(item.filename)
            if item.filename == name:
                conf = json.loads(data)
                for c in conf["connections"]:
                    c["variableType"] = _CONTAINER_TYPES.get(c["variableType"], c["variableType"])
                data = json.dumps(conf, ensure_ascii=False, indent=4).encode("utf-8")
            zout.writestr(item, data)
    tmp.replace(fmu)

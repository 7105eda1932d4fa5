"""``fogcompass build-fmus`` and ``fogcompass cosim``: the FMUs and the co-simulation master."""

from __future__ import annotations

import sys

from fogcompass.cli import CliError, output_dir, positive_float, refuse_overwriting_input


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("build-fmus", help="build the four FMI 2.0 co-simulation FMUs",
                              description="Build Platform, FogImu, Swakf and Gyrocompass FMUs and validate them with "
                                          "fmpy. native (default): C99 FMUs with their sources and binaries for "
                                          "linux64 (system C compiler; glibc 2.17 or later), win64 (MinGW-w64 or "
                                          "zig) and darwin64 (zig; universal x86_64 + arm64), no Python needed to "
                                          "run them; shim / pythonfmu: the pythonfmu slaves with the fogcompass "
                                          "model code bundled in their resources (the Python build, linux64; the "
                                          "FogImu serial/replay sources).")
    p.add_argument("-o", "--output-dir", default="build/fmu", metavar="DIR", help="output folder (default build/fmu)")
    p.add_argument("--binary", default="native", choices=["native", "shim", "pythonfmu"],
                   help="native C FMUs (default), the pythonfmu slaves behind the fogcompass C shim, or behind "
                        "pythonfmu's stock binary")
    p.add_argument("--fmu", action="append", choices=["Platform", "FogImu", "Swakf", "Gyrocompass"],
                   help="build only this FMU (repeatable)")
    p.add_argument("--platforms", metavar="LIST", default=None,
                   help="native binaries to put in each FMU: a comma-separated list of linux64, win64, darwin64 "
                        "(an error if a compiler is missing), 'host' (this machine's only) or 'auto' (default: "
                        "every platform with a compiler here; the others are listed as skipped, with how to get "
                        "their compiler)")
    p.add_argument("--no-validate", action="store_true", help="skip fmpy.validation.validate_fmu")
    p.set_defaults(func=run_build)

    p = subparsers.add_parser("cosim", help="run a co-simulation system: an SSP 1.0 file or folder, or a system file",
                              description="Run a system with the fogcompass co-simulation master (Gauss-Seidel, no "
                                          "one-step delay). SYSTEM: an SSP 1.0 archive (.ssp), a folder holding "
                                          "SystemStructure.ssd, an .ssd file, or a text system file (the shorthand "
                                          "of fogcompass.fmu.cosim). Parameters, connections (with unit conversion "
                                          "and linear transformations), start and stop come from the SSD; the "
                                          "step from its osp:FixedStepAlgorithm annotation or --step.")
    p.add_argument("system", metavar="SYSTEM", help="SYSTEM.ssp, a folder with SystemStructure.ssd, or SYSTEM.txt")
    p.add_argument("--stop", type=positive_float, metavar="S", help="override the stop time [s]")
    p.add_argument("--step", type=positive_float, metavar="S", help="override the communication step [s]")
    p.add_argument("--record", nargs="+", metavar="ALIAS.VARIABLE", action="extend",
                   help="variables to record (default: the system file's record statements; for SSP and where "
                        "there are none, every Real, Integer and Boolean output)")
    p.add_argument("-o", "--output", metavar="OUT.csv",
                   help="write columns time [s] and ALIAS.VARIABLE (default: print the last values)")
    p.set_defaults(func=run_cosim)

    from fogcompass.fmu.chains import CHAINS

    p = subparsers.add_parser("export-ssp", help="write a standard chain or a system file as an SSP 1.0 file",
                              description="Write CHAIN (" + "; ".join(f"{c.name}: {c.description}"
                                                                      for c in CHAINS.values())
                                          + ") or a text system file as an SSP 1.0 archive: SystemStructure.ssd, "
                                            "one .ssv parameter set per FMU and the FMUs under resources/. The "
                                            "chains' FMUs are built into --fmu-dir first (reused while fresh). The "
                                            "file runs unchanged in libcosim (CosimExecution.from_ssp_file).")
    p.add_argument("chain", metavar="CHAIN|SYSTEM.txt", help=f"one of {', '.join(CHAINS)}, or a text system file")
    p.add_argument("-o", "--output", required=True, metavar="FILE.ssp", help="the SSP file to write")
    p.add_argument("--set", action="append", default=[], metavar="ALIAS.VARIABLE=VALUE", dest="settings",
                   help="set a parameter (repeatable), e.g. --set platform.heading0_deg=120 --set imu.seed=7")
    p.add_argument("--step", type=positive_float, metavar="S", help="communication step [s] (default the chain's)")
    p.add_argument("--stop", type=positive_float, metavar="S", help="stop time [s] (default the chain's)")
    p.add_argument("--fmu-dir", default="build/fmu", metavar="DIR",
                   help="where the chain's native FMUs are built or reused (default build/fmu; the live chain's "
                        "Python FogImu goes to DIR-python)")
    p.set_defaults(func=run_export_ssp)


def run_build(args) -> int:
    from fogcompass.fmu.build import FMU_NAMES, BuildError, build_fmus

    names = args.fmu or list(FMU_NAMES)
    output_dir(args.output_dir, "-o")
    if args.binary != "native" and args.platforms not in (None, "host", "linux64"):
        raise CliError(f"--platforms {args.platforms} needs --binary native (the {args.binary} build is linux64 only)")
    report = {}
    try:
        paths = build_fmus(args.output_dir, names=names, binary=args.binary,
                           platforms=args.platforms if args.binary == "native" else None, report=report)
    except BuildError as exc:
        raise CliError(str(exc)) from None
    problems = {}
    if not args.no_validate:
        from fmpy.validation import validate_fmu

        for p in paths:
            problems[p] = validate_fmu(str(p))
    skipped_notes = {}
    for name, p in zip(names, paths):
        extra = "" if args.no_validate else (f", validate_fmu: {len(problems[p])} problem(s)")
        built = [r.platform for r in report.get(name) or [] if r.built]
        where = f"; {', '.join(built)}" if built else ""
        print(f"built {p} ({args.binary} binary{where}{extra}; {p.stat().st_size / 1024:.0f} KiB)")
        for r in report.get(name) or []:
            if r.built:
                print(f"  {r.platform}: {r.detail}")
            else:
                skipped_notes[r.platform] = r.detail
        for msg in problems.get(p, []):
            print(f"  {msg}")
    for platform, detail in skipped_notes.items():
        print(f"{platform} {detail}")
    return 1 if any(problems.values()) else 0


def _records(items, spec) -> list:
    out = []
    for item in items:
        alias, dot, var = item.partition(".")
        if not dot or not alias or not var:
            raise CliError(f"--record {item}: expected ALIAS.VARIABLE")
        if alias not in spec.fmus:
            raise CliError(f"--record {item}: the system has no FMU {alias!r} (it has {', '.join(spec.fmus)})")
        out.append((alias, var))
    return out


def run_cosim(args) -> int:
    from fogcompass import supervisor
    from fogcompass.calltrace import CallTrace, trace_path_from_env
    from fogcompass.datafile import write_columns_csv
    from fogcompass.fmu import ssp
    from fogcompass.fmu.cosim import CosimError, run_system

    trace_file = trace_path_from_env(supervisor.WORKER_ENV)  # set when this is the supervised child
    trace = CallTrace(trace_file) if trace_file else None
    if args.output:
        supervisor.note_output(args.output)
        refuse_overwriting_input(args.output, "-o", ("system file", args.system))
        _refuse_writing_into_the_system(args.output, args.system)
        _check_output_folder(args.output)
    try:
        with ssp.open_system(args.system) as spec:
            if args.output:
                _refuse_writing_over_an_fmu(args.output, spec)
            if args.stop is not None:
                spec.stop, spec.stop_given = args.stop, True
            if args.step is not None:
                spec.step = args.step
            if args.record:
                spec.records = _records(args.record, spec)
            spec.validate()  # the times and references first: every output needs the FMUs opened
            if not spec.records:
                spec.records = ssp.all_outputs(spec)
                spec.validate()  # the record budget with every output
            res = run_system(spec, warn=lambda msg: print(f"fogcompass cosim: warning: {msg}", file=sys.stderr),
                             trace=trace)
    except CosimError as exc:
        raise CliError(str(exc)) from None
    _report_fmu_messages(res.logs)
    cols = {"time": res.time}
    cols.update(res.values)
    if args.output:
        write_columns_csv(args.output, cols)
        print(f"wrote {args.output}: {len(res.time)} rows (t = {res.time[0]:g} .. {res.time[-1]:g} s), "
              f"columns {', '.join(cols)}")
    else:
        for k, v in res.values.items():
            print(f"{k:<32} {v[-1]:.6g}   (at t = {res.time[-1]:g} s)")
    return _no_imu_data_status(spec, res)


#: FMI status names of the log messages cosim reports (fmi2Warning .. fmi2Fatal)
_STATUS = {1: "warning", 2: "discard", 3: "error", 4: "fatal"}


def _report_fmu_messages(logs, limit: int = 20) -> None:
    """Every FMU warning or error of the run on stderr, once per distinct message with its count."""
    import collections

    for alias, entries in logs.items():
        counts = collections.Counter((status, msg) for status, _, msg in entries if status >= 1)
        for (status, msg), n in list(counts.items())[:limit]:
            text = msg if len(msg) <= 500 else msg[:497] + "..."
            print(f"fogcompass cosim: {alias}: {_STATUS.get(status, status)}: {text}"
                  + (f" ({n} times)" if n > 1 else ""), file=sys.stderr)
        if len(counts) > limit:
            print(f"fogcompass cosim: {alias}: ... {len(counts) - limit} more distinct messages", file=sys.stderr)


def _no_imu_data_status(spec, res) -> int:
    """Exit status of a run: 1 when a FogImu of the system delivered no sample in the whole run (a live source
    whose port never opened, a recording with no frame), else 0 -- said on stderr.  The rule needs the FogImu's
    ``samples_in_step`` among the records; when it is not recorded, nothing is claimed."""
    for alias, var in spec.records:
        if var != "samples_in_step":
            continue
        values = res.values.get(f"{alias}.{var}")
        if values is not None and len(values) > 1 and not (values[1:] > 0).any():
            print(f"fogcompass cosim: error: {alias} delivered no IMU sample in the whole run ({alias}.samples_in_step "
                  "was 0 at every step): the results hold no IMU data", file=sys.stderr)
            return 1
    return 0


def _check_output_folder(output) -> None:
    """A CliError now (not after the run) when the output's folder does not exist or cannot be written."""
    import os
    from pathlib import Path

    folder = Path(output).parent if str(Path(output).parent) else Path(".")
    if not folder.is_dir():
        raise CliError(f"-o {output}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CliError(f"-o {output}: cannot write into the folder {folder} (permission denied)")


def _refuse_writing_over_an_fmu(output, spec) -> None:
    """A CliError if ``output`` is (a link to) one of the FMUs the system uses."""
    from pathlib import Path

    try:
        out = Path(output).resolve()
    except OSError:
        return
    for alias, path in spec.fmus.items():
        try:
            same = Path(path).resolve() == out
        except OSError:
            continue
        if same:
            raise CliError(f"-o {output}: is the FMU of component {alias!r} that the system runs; writing the CSV "
                           "there would destroy it -- name another output file")


def _refuse_writing_into_the_system(output, system) -> None:
    """A CliError if ``output`` is one of the files of an unpacked SSP system (its SSD, a parameter set, an FMU)."""
    from pathlib import Path

    sys_path = Path(system)
    folder = sys_path if sys_path.is_dir() else sys_path.parent if sys_path.suffix.lower() == ".ssd" else None
    out = Path(output)
    if folder is None or not out.is_file():
        return
    try:
        inside = out.resolve().is_relative_to(folder.resolve())
    except OSError:
        return
    if inside and out.suffix.lower() in (".ssd", ".ssv", ".fmu"):
        raise CliError(f"-o {output}: is a file of the system {system}; writing it would destroy the system -- "
                       "name another output file")


def _settings(items) -> list:
    out = []
    for item in items:
        target, eq, value = item.partition("=")
        alias, dot, var = target.strip().partition(".")
        if not eq or not dot or not alias or not var:
            raise CliError(f"--set {item}: expected ALIAS.VARIABLE=VALUE")
        out.append((alias, var, value.strip()))
    return out


def run_export_ssp(args) -> int:
    from pathlib import Path

    from fogcompass.fmu import ssp
    from fogcompass.fmu.cache import ensure_fmus
    from fogcompass.fmu.chains import CHAINS, standard_chain
    from fogcompass.fmu.contract import CONTRACTS, start_parameter
    import math
    from types import SimpleNamespace

    from fogcompass.fmu.cosim import CosimError, SystemSpec, typed_value

    out = Path(args.output)
    if out.suffix.lower() != ".ssp":
        raise CliError(f"-o {args.output}: an SSP archive ends in .ssp")
    if out.parent != Path("") and not out.parent.is_dir():
        raise CliError(f"-o {args.output}: the folder {out.parent} does not exist")
    settings = _settings(args.settings)

    def configured(spec):
        """``spec`` with the --set values and --step/--stop, checked (no FMU is opened)."""
        for alias, var, value in settings:
            if alias not in spec.fmus:
                raise CliError(f"--set {alias}.{var}={value}: the system has no FMU {alias!r} "
                               f"(it has {', '.join(spec.fmus)})")
            spec.parameters = [p for p in spec.parameters if (p[0], p[1]) != (alias, var)] + [(alias, var, value)]
        if args.step is not None:
            spec.step = args.step
        if args.stop is not None:
            spec.stop = args.stop
        spec.validate()
        return spec

    notes = []
    try:
        if args.chain in CHAINS:
            chain = CHAINS[args.chain]
            python_dir = f"{args.fmu_dir.rstrip('/')}-python" if chain.imu_binary != "native" else None
            # everything that needs no FMU first: a bad --set, --step or --stop builds nothing
            configured(standard_chain(chain.name, args.fmu_dir, python_dir))
            types = {"platform": "Platform", "imu": "FogImu", "compass": "Gyrocompass"}
            for alias, var, value in settings:
                known = {v.name: v for v in CONTRACTS[types[alias]]}
                if var not in known:
                    raise CliError(f"--set {alias}.{var}={value}: {types[alias]} has no variable {var!r}")
                if known[var].causality not in ("parameter", "input"):
                    via = start_parameter(types[alias], var)
                    raise CliError(f"--set {alias}.{var}={value}: {types[alias]}.{var} is an {known[var].causality}; "
                                   "a parameter set of the file sets parameters and inputs only (libcosim's SSP "
                                   "loader refuses others)"
                                   + (f"; its start value follows the parameter {alias}.{via}, set that instead"
                                      if via else ""))
                try:
                    typed = typed_value(SimpleNamespace(name=var, type=known[var].kind.capitalize()), value)
                except CosimError as exc:
                    raise CliError(f"--set {alias}.{exc}") from None
                if isinstance(typed, float) and not math.isfinite(typed):
                    raise CliError(f"--set {alias}.{var}={value}: not a finite number")
                lo, hi = known[var].min, known[var].max
                if isinstance(typed, (int, float)) and not isinstance(typed, bool) and (
                        (lo is not None and typed < lo) or (hi is not None and typed > hi)):
                    unit = f" {known[var].unit}" if known[var].unit else ""
                    raise CliError(f"--set {alias}.{var}={value}: out of range [{lo if lo is not None else '-inf'}, "
                                   f"{hi if hi is not None else 'inf'}]{unit}")
                if known[var].choices and typed not in known[var].choices:
                    raise CliError(f"--set {alias}.{var}={value}: expected one of {', '.join(known[var].choices)}")
            output_dir(args.fmu_dir, "--fmu-dir")
            fmu_dir, built, note = ensure_fmus(args.fmu_dir, ("Platform", "FogImu", "Gyrocompass"))
            notes += [note] if note else []
            imu_dir = None
            if python_dir is not None:
                imu_dir, _, _ = ensure_fmus(python_dir, ("FogImu",), binary="shim")
                notes.append(f"the {chain.name} chain's FogImu is the Python build ({imu_dir}/FogImu.fmu): it runs "
                             "with the Python installation that built it")
            spec = configured(standard_chain(chain.name, fmu_dir, imu_dir))
        else:
            if not Path(args.chain).is_file():
                raise CliError(f"{args.chain}: neither a chain ({', '.join(CHAINS)}) nor a system file")
            refuse_overwriting_input(args.output, "-o", ("system file", args.chain))
            spec = SystemSpec.load(args.chain)
            spec.name = Path(args.chain).stem
            configured(spec)
        ssp.write_ssp(spec, out, name=spec.name or "fogcompass")
    except CosimError as exc:
        raise CliError(str(exc)) from None
    print(f"wrote {out}: {len(spec.fmus)} FMUs ({', '.join(f'{a}={Path(p).name}' for a, p in spec.fmus.items())}), "
          f"{len(spec.parameters)} parameters, {len(spec.connections)} connections, step {spec.step:g} s, "
          f"stop {spec.stop:g} s ({out.stat().st_size / 1024:.0f} KiB)")
    for note in notes:
        print(note)
    return 0

"""``fogcompass build-fmus`` and ``fogcompass cosim``: the FMUs and the co-simulation master."""

from __future__ import annotations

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

    p = subparsers.add_parser("cosim", help="run a co-simulation system file (FMUs, parameters, connections)",
                              description="Run a system file with the fogcompass co-simulation master (Gauss-Seidel, "
                                          "no one-step delay). Format: see fogcompass.fmu.cosim.")
    p.add_argument("system", metavar="SYSTEM.txt", help="system file")
    p.add_argument("--stop", type=positive_float, metavar="S", help="override the stop time [s]")
    p.add_argument("--step", type=positive_float, metavar="S", help="override the communication step [s]")
    p.add_argument("-o", "--output", metavar="OUT.csv",
                   help="write the recorded variables (default: print last values)")
    p.set_defaults(func=run_cosim)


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


def run_cosim(args) -> int:
    from fogcompass.datafile import write_columns_csv
    from fogcompass.fmu.cosim import CosimError, SystemSpec, run_system

    if args.output:
        refuse_overwriting_input(args.output, "-o", ("system file", args.system))
    try:
        spec = SystemSpec.load(args.system)
        if args.stop is not None:
            spec.stop = args.stop
        if args.step is not None:
            spec.step = args.step
        spec.validate()
        res = run_system(spec)
    except CosimError as exc:
        raise CliError(str(exc)) from None
    cols = {"time_s": res.time}
    cols.update({k.replace(".", "_"): v for k, v in res.values.items()})
    if args.output:
        write_columns_csv(args.output, cols)
        print(f"wrote {args.output}: {len(res.time)} rows, columns {', '.join(cols)}")
    else:
        last = {k: v[-1] for k, v in res.values.items()}
        for k, v in last.items():
            print(f"{k:<32} {v:.6g}   (at t = {res.time[-1]:g} s)")
    return 0

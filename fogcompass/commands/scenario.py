"""``fogcompass scenario``: list or run the rapid start-up scenarios."""

from __future__ import annotations

from fogcompass.cli import CliError, output_dir, positive_int, seed


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("scenario", help="list or run the rapid start-up scenarios",
                              description="Scenario scripts with reports beside the paper's numbers and the "
                                          "physical bound. 'scenario list' names them; 'scenario run NAME' writes "
                                          "results.json, CSV tables, PNG figures and report.md into DIR.")
    p.add_argument("action", choices=["list", "run"], help="list the scenarios or run one")
    p.add_argument("name", nargs="?", help="scenario name (for run)")
    p.add_argument("--quick", action="store_true", help="a reduced run (under a minute on 2 cores; what the tests run)")
    p.add_argument("--seeds", type=positive_int, metavar="N", help="Monte Carlo seeds (default: the scenario's)")
    p.add_argument("--workers", type=positive_int, default=1, metavar="N", help="worker processes (default 1)")
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="base seed (default 0)")
    p.add_argument("--dask", metavar="ADDRESS", help="run the tasks on a dask.distributed scheduler (extra 'dask')")
    p.add_argument("-o", "--output-dir", metavar="DIR", help="output folder (default out/scenarios/NAME)")
    p.set_defaults(func=run)


def run(args) -> int:
    from fogcompass.scenarios.runner import list_scenarios, run_scenario

    if args.action == "list":
        for name, title, description in list_scenarios():
            print(f"{name:<16} {title}")
            print(f"{'':<16} {description}")
        return 0
    if not args.name:
        raise CliError("scenario run needs a NAME (see 'fogcompass scenario list')")
    out = output_dir(args.output_dir or f"out/scenarios/{args.name}", "-o")
    try:
        run_scenario(args.name, out, quick=args.quick, seeds=args.seeds, workers=args.workers, seed=args.seed,
                     dask_address=args.dask)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(f"scenario {args.name}: wrote {out}/report.md, results.json, tables and figures")
    return 0

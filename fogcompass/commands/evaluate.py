"""``fogcompass evaluate``: truth-referenced Monte Carlo of every estimator against the GLS bound."""

from __future__ import annotations

import math

from fogcompass.cli import CliError, angle, latitude, positive_float, positive_int, print_json, seed
from fogcompass.model import estimators, site, units


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="truth-referenced Monte Carlo of every method against the GLS bound",
                              description="Monte Carlo over true headings and seeds: heading error of each method "
                                          "against alignment time (mean, RMS, 95th percentile, max), the reported "
                                          "sigma's coverage and the efficiency bound^2/MSE against the GLS limit of "
                                          "the true noise model.")
    p.add_argument("--noise-profile", default=site.NOISE_PROFILE, metavar="NAME",
                   help=f"noise profile (default {site.NOISE_PROFILE})")
    p.add_deprecated_alias("--profile", "--noise-profile")
    p.add_argument("--latitude", type=latitude, default=site.LATITUDE_DEG, metavar="DEG",
                   help=f"latitude [deg] (default {site.LATITUDE_DEG:g})")
    p.add_argument("--headings", type=angle, nargs="+", default=[0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0],
                   metavar="DEG", help="true headings [deg]")
    p.add_argument("--runs", type=positive_int, default=25, metavar="N", help="seeds per heading (default 25)")
    p.add_argument("--durations", type=positive_float, nargs="+", default=[60.0 * k for k in range(1, 11)],
                   metavar="S", help="alignment times [s] (default 60..600)")
    p.add_argument("--rate", type=positive_float, default=site.SAMPLE_RATE_HZ, metavar="HZ",
                   help=f"sample rate [Hz] (default {site.SAMPLE_RATE_HZ:g})")
    p.add_argument("--methods", nargs="+", default=list(estimators.names()), choices=estimators.names(),
                   help="methods to compare")
    p.add_argument("--formula", default="atan2", choices=["atan2", "acos"], help="heading formula")
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="base seed (default 0)")
    p.add_argument("--workers", type=positive_int, default=1, metavar="N", help="worker processes (default 1)")
    p.add_argument("--json", action="store_true", help="write one JSON object to stdout")
    p.set_defaults(func=run)


def monte_carlo_dict(res) -> dict:
    """The bounds and statistics of a :class:`fogcompass.model.evaluation.MonteCarloResult` in deg, JSON-able
    (the GLS bound as the RMS over the true headings)."""
    import numpy as np

    return {
        "bound_deg": (np.sqrt(np.mean(res.bound**2, axis=0)) / units.DEG).tolist(),
        "white_bound_deg": (res.white_bound / units.DEG).tolist(),
        "bias_floor_deg": res.bias_floor / units.DEG,
        "requirement_deg": res.requirement / units.DEG,
        "methods": [s.to_dict(units.DEG) for s in res.stats],
    }


def _check_spec(args, spec) -> None:
    """Refuse runs that cannot be counted, are too short to align, or do not fit the memory budget."""
    from fogcompass.model.evaluation import MEMORY_BUDGET_BYTES
    from fogcompass.model.parallel import max_workers

    if args.workers > max_workers():
        raise CliError(f"--workers {args.workers} is more than {max_workers()} (4 per CPU of this machine, at least 8)")
    longest = max(args.durations)
    if longest * args.rate > 2**62:
        raise CliError(f"--rate {args.rate:g} Hz x --durations up to {longest:g} s is {longest * args.rate:.3g} "
                       "samples per run, not a countable record")
    for d in args.durations:
        if round(d * args.rate) < 4:
            raise CliError(f"--durations {d:g} s at --rate {args.rate:g} Hz is {round(d * args.rate)} sample(s); an "
                           f"alignment needs at least 4 ({4 / args.rate:g} s)")
    need = spec.memory_bytes(args.workers)
    if need > MEMORY_BUDGET_BYTES:
        n = spec.samples_per_run()
        total = len(spec.headings) * spec.runs
        raise CliError(f"{total} run(s) ({len(spec.headings)} --headings x --runs {spec.runs}) of {n:.3g} samples "
                       f"(--rate {args.rate:g} Hz x the longest --durations {longest:g} s) on "
                       f"{min(args.workers, total)} worker(s) need about {need / 2**30:.3g} GiB, more than the "
                       f"{MEMORY_BUDGET_BYTES / 2**30:g} GiB budget; lower --rate, the longest --durations, --runs "
                       "or --workers")
    try:
        spec.validate(args.workers)
    except ValueError as exc:
        raise CliError(str(exc)) from None


def run(args) -> int:
    from fogcompass.console import Progress
    from fogcompass.model.evaluation import MonteCarloSpec, run_monte_carlo

    spec = MonteCarloSpec(
        profile=args.noise_profile, latitude=args.latitude * units.DEG,
        headings=tuple(h * units.DEG for h in args.headings), runs=args.runs,
        durations_s=tuple(args.durations), sample_rate_hz=args.rate, methods=tuple(args.methods),
        formula=args.formula, seed=args.seed,
    )
    _check_spec(args, spec)
    total = len(spec.headings) * spec.runs
    bar = Progress("runs", total)
    res = run_monte_carlo(spec, workers=args.workers, progress=lambda done, n: bar.update())
    if args.json:
        print_json({"profile": args.noise_profile, "latitude_deg": args.latitude, "headings_deg": args.headings,
                    "runs_per_heading": args.runs, "total_runs": total, "sample_rate_hz": args.rate,
                    "seed": args.seed, "durations_s": list(spec.durations_s), "formula": args.formula,
                    **monte_carlo_dict(res)}, blank_line=True)
        return 0
    print(f"profile {args.noise_profile}, latitude {args.latitude:g} deg, {len(args.headings)} headings x {args.runs} "
          f"runs, {args.rate:g} Hz, seed {args.seed}, formula {args.formula}")
    print(res.table())
    print(f"bias floor (run-to-run bias): {res.bias_floor / units.ARCMIN:.2f} arcmin; requirement "
          f"{res.requirement / units.ARCMIN:.2f} arcmin")
    for s in res.stats:
        t = "never" if math.isnan(s.time_to_requirement_s) else f"{s.time_to_requirement_s:g} s"
        print(f"{s.method}: RMS error reaches the requirement at {t}")
    return 0

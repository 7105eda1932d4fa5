"""``fogcompass demo``: the main demo and its figures."""

from __future__ import annotations

from fogcompass.cli import output_dir, seed


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("demo", help="run the main demo and write its figures",
                              description="The main demo (see the README quick start).")
    p.add_argument("-o", "--output-dir", default="out/demo", metavar="DIR", help="where figures go (default out/demo)")
    p.add_argument("--seed", type=seed, default=2025, metavar="N", help="random seed (default 2025)")
    p.set_defaults(func=run)


def run(args) -> int:
    from fogcompass.demo import run_demo

    return run_demo(output_dir(args.output_dir, "-o"), seed=args.seed)

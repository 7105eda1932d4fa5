"""The sub-commands of ``fogcompass``, one module per command or group of commands.

Each module has ``add_parser(subparsers)``, which adds its sub-command(s) to the ``fogcompass`` parser
(:func:`fogcompass.cli.build_parser`), and a handler per command that checks the arguments, calls one
library function and prints the result.  The shared argument types and helpers are in
:mod:`fogcompass.cli`.
"""

from __future__ import annotations

import importlib

__all__ = ["MODULES", "add_parsers"]

#: the command modules, in the order ``fogcompass --help`` lists their commands
MODULES = ("simulate", "identify", "allan", "filter", "align", "evaluate", "fmu", "scenario", "hardware", "demo")


def add_parsers(subparsers) -> None:
    """Add every sub-command to ``subparsers`` (the ``add_subparsers`` action of the ``fogcompass`` parser)."""
    for name in MODULES:
        importlib.import_module(f"{__name__}.{name}").add_parser(subparsers)

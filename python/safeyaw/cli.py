"""The ``safeyaw`` command line. Each subcommand lives in its own module, which provides
``add_parser(subparsers)`` and sets ``func`` on its parser."""

from __future__ import annotations

import argparse
import importlib
import sys

#: ``safeyaw --help``, for users.
USER_HELP = """\
safeyaw: safety-aware yaw for a Crazyflie 2.1 with one narrow camera. Simulate and study
the paper's method and its heuristics, benchmark the controller's cycles, and fly it:
flash the app, stream obstacles to it, log it. Run "safeyaw COMMAND --help" for one
command.
"""

# Modules that contribute subcommands, in help order.
SUBCOMMAND_MODULES = [
    "safeyaw.demo",
    "safeyaw.bench",
    "safeyaw.montecarlo",
    "safeyaw.sim.causes",
    "safeyaw.plot",
    "safeyaw.animate",
    "safeyaw.cf.cli",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="safeyaw", description=USER_HELP, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())

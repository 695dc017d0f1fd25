"""Entry point of the ``hil`` command.

Each subcommand lives in its own module of this package and exposes
``add_subparser(subparsers)``, which registers the subcommand's parser and sets
``func`` (called with the parsed args; returns the exit code). Modules are
imported lazily so a broken optional dependency breaks only its own command.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# Subcommand name -> module under tools/. Order is the order --help lists them.
SUBCOMMANDS: dict[str, str] = {
    "demo": "tools.demo",
    "capture": "tools.capture",
    "replay": "tools.replay",
    "report": "tools.report",
    "zero": "tools.zero",
    "reproduce": "tools.reproduce",
    "sim-amp": "tools.sim_amp",
    "bus-budget": "tools.bus_budget",
    "protocol": "tools.protocol",
    "config": "tools.config_cmd",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hil",
        description="Hardware-in-the-loop position/force control of a 1-DOF gripper.",
        epilog="Run 'hil COMMAND --help' for a command's options and examples.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks for user errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in SUBCOMMANDS.values():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue  # subcommand not built yet
            raise
        module.add_subparser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from hil.errors import HilError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except HilError as exc:
        if args.debug or os.environ.get("HIL_DEBUG"):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""Entry point of the ``hil`` command.

Each subcommand lives in its own module of this package and exposes
``add_subparser(subparsers)``, which registers the subcommand's parser and sets
``func`` (called with the parsed args; returns the exit code). Modules are
imported lazily so a broken optional dependency breaks only its own command.

The global options work anywhere on the command line, before or after the
subcommand (``hil -v capture ...`` and ``hil capture ... -v`` are the same):
``--version``, ``-v`` / ``-vv`` (INFO / DEBUG logging of the driver, the runtime
and the simulated amplifier on stderr; quiet by default: warnings only) and
``--debug`` (tracebacks for user errors, and DEBUG logging).
"""

from __future__ import annotations

import argparse
import gc
import importlib
import logging
import os
import sys

from tools import plainhelp

# Subcommand name -> module under tools/. Order is the order --help lists them.
SUBCOMMANDS: dict[str, str] = {
    "demo": "tools.demo",
    "capture": "tools.capture",
    "replay": "tools.replay",
    "report": "tools.report",
    "zero": "tools.zero",
    "identify-friction": "tools.identify_friction",
    "info": "tools.info",
    "params": "tools.params",
    "fault-reset": "tools.fault_reset",
    "monitor": "tools.monitor",
    "reproduce": "tools.reproduce",
    "sim-amp": "tools.sim_amp",
    "bus-budget": "tools.bus_budget",
    "buslog": "tools.buslog",
    "protocol": "tools.protocol",
    "config": "tools.config_cmd",
}

def version_text() -> str:
    from firmware_protocol.version import PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR
    from hil import __version__

    return f"hil {__version__} (wire protocol {PROTOCOL_VERSION_MAJOR}.{PROTOCOL_VERSION_MINOR})"


def _add_global_options(p: argparse.ArgumentParser) -> None:
    """Shown in every --help; parsed by :func:`split_global_options` wherever they stand."""
    g = p.add_argument_group("global options (also before the subcommand)")
    g.add_argument("--version", action="store_true", default=argparse.SUPPRESS,
                   help="print the version and exit")
    g.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                   help="log driver, runtime and amplifier events: -v INFO, -vv DEBUG")
    g.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks for user errors (and log at DEBUG)")


def split_global_options(argv: list[str]) -> tuple[list[str], dict[str, int | bool]]:
    """Take --version, -v/-vv/--verbose and --debug out of ``argv`` wherever they stand
    (up to a ``--``); returns the rest and the options' values."""
    rest: list[str] = []
    opts: dict[str, int | bool] = {"verbose": 0, "debug": False, "version": False}
    for i, tok in enumerate(argv):
        if tok == "--":
            rest.extend(argv[i:])
            break
        if tok == "--version":
            opts["version"] = True
        elif tok == "--debug":
            opts["debug"] = True
        elif tok == "--verbose":
            opts["verbose"] += 1
        elif len(tok) > 1 and tok[0] == "-" and tok[1:] == "v" * (len(tok) - 1):
            opts["verbose"] += len(tok) - 1
        else:
            rest.append(tok)
    return rest, opts


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever sys.stderr is when a record is emitted (a test's capture, a
    redirected stream), not the stream of the moment it was set up."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self):  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:
        pass


def configure_logging(verbose: int, debug: bool = False) -> None:
    """Quiet by default (WARNING), INFO with -v, DEBUG with -vv or --debug; on stderr."""
    level = logging.DEBUG if verbose >= 2 or debug else (
        logging.INFO if verbose == 1 else logging.WARNING)
    root = logging.getLogger()
    for h in list(root.handlers):
        if getattr(h, "_hil_cli", False):
            root.removeHandler(h)
    handler = _StderrHandler()
    handler._hil_cli = True  # type: ignore[attr-defined]
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root.addHandler(handler)
    root.setLevel(level)
    # third-party libraries stay at WARNING unless -vv asks for everything
    for name in ("can", "matplotlib", "numba", "PIL", "asyncio", "websockets"):
        logging.getLogger(name).setLevel(logging.DEBUG if verbose >= 3 else logging.WARNING)


def build_parser() -> argparse.ArgumentParser:
    from hil.argtypes import OneLineParser

    parser = OneLineParser(
        prog="hil",
        description="Hardware-in-the-loop position/force control of a 1-DOF gripper.",
        epilog="Run 'hil COMMAND --help' for a command's options and examples.",
    )
    _add_global_options(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in SUBCOMMANDS.values():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue  # subcommand not built yet
            raise
        module.add_subparser(sub)
    for p in sub.choices.values():
        _add_global_options(p)
    plainhelp.apply(parser)
    return parser


# Commands whose process ends right after main(): the interpreter's exit would garbage-collect
# their whole object graph (numba's compiled functions and llvmlite handles, scipy, matplotlib):
# measured 0.5-0.8 s at the end of a 10 s `hil reproduce`, 0.05 s with the objects frozen
# (gc.freeze: no final collection of them; atexit handlers, flushing and closing still run, and
# the command has written and closed every output by then). Only when main() is the program
# (argv from sys.argv), never inside a caller's process such as a test session.
QUICK_EXIT_COMMANDS = frozenset({"reproduce"})


def main(argv: list[str] | None = None) -> int:
    is_program = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    argv, opts = split_global_options(argv)
    if opts["version"]:
        print(version_text())
        return 0
    debug = bool(opts["debug"] or os.environ.get("HIL_DEBUG"))
    configure_logging(int(opts["verbose"]), debug)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        if exc.code:  # a bad option, already printed as one line: the caller gets exit 2
            return int(exc.code) if isinstance(exc.code, int) else 2
        raise  # --help
    args.debug = debug
    args.verbose = int(opts["verbose"])
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return _run(args, debug)
    finally:
        if is_program and args.command in QUICK_EXIT_COMMANDS:
            gc.freeze()


def _run(args: argparse.Namespace, debug: bool) -> int:
    from hil.errors import exit_status

    return exit_status(lambda: args.func(args), debug=debug)


if __name__ == "__main__":
    sys.exit(main())

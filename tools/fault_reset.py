"""``hil fault-reset``: read, show and clear the amplifier's latched fault."""

from __future__ import annotations

import argparse

from tools.devicecli import add_link_args, open_from_args

EPILOG = """\
examples:
  hil fault-reset --link can0
  hil fault-reset --link socketcand

Exit status: 0 when the amplifier is not (or no longer) in FAULT, 1 when it refused
to clear the fault because its cause persists (e.g. a position still outside the
position limits: move the finger back by hand, or widen the limit with 'hil params
set'), 2 on a bad link or no answer.
"""


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "fault-reset", help="show and clear the amplifier's latched fault",
        description="Read the amplifier's latched fault, show it with its meaning, send "
                    "FAULT_RESET and read the state again. The amplifier refuses while the "
                    "fault's cause persists; then nothing changes and the exit status is 1.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_link_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from hil.jobs.device import clear_faults

    with open_from_args(args) as dev:
        out = clear_faults(dev)
        where = dev.where
    f = out.before.get("fault")
    if out.before["state"] != "FAULT":
        print(f"{where}: no latched fault (state {out.before['state']}); nothing sent")
        return 0
    detail = f", detail {f['detail']}" if f and f.get("detail") is not None else ""
    print(f"{where}: latched fault {f['name'] if f else '?'}: "
          f"{f['meaning'] if f else ''}{detail}")
    if out.cleared:
        print(f"cleared: state {out.after['state']} (torque off; the next run enables it)")
        return 0
    print(f"error: fault not cleared, its cause persists: {out.refused}", file=sys.stderr)
    return 1

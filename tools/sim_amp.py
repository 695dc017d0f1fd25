"""``hil sim-amp``: run the simulated amplifier as its own process.

It prints ONE line on stdout, flushed, once it is ready: the pty path
(``--serve slcan`` / ``serial``) or ``HOST:PORT`` (``--serve socketcand``), or the
python-can channel (``--serve can``). Everything else goes to stderr. SIGTERM or
SIGINT stops it cleanly with the torque off.

Examples::

    hil sim-amp --serve slcan                       # then: interface slcan, channel = printed path
    hil sim-amp --serve socketcand --port 29536     # then: interface socketcand, host/port
    hil sim-amp --serve serial --time-mode realtime --rate-hz 2000
    hil sim-amp --serve slcan --inject drop=0.01,delay_ms=0.5 --watchdog-ms 20
    hil sim-amp --serve can --interface socketcan --channel vcan0
    hil sim-amp --serve virtual                     # in-process self-test of host + amplifier
"""

from __future__ import annotations

import argparse
from typing import Any


def add_subparser(subparsers: Any) -> None:
    from hil.sim.serve import add_arguments, run

    p = subparsers.add_parser(
        "sim-amp",
        help="run the simulated amplifier (slcan pty, socketcand TCP, serial pty, CAN)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(p)
    p.set_defaults(func=run)

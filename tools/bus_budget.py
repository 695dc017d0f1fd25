"""``hil bus-budget``: link budget of the cyclic command/telemetry exchange.

Prints the frame times (exact bit counts, worst-case stuffing for CAN), the cycle time and
the highest loop rate the link carries, for 1, 2, 4 and 10 kHz (and --rate-hz if given).
Exits 1 with the budget if --rate-hz cannot be carried.

Examples::

    hil bus-budget --link can
    hil bus-budget --link canfd --bitrate 1000000 --data-bitrate 8000000 --rate-hz 10000
    hil bus-budget --link uart --baud 3000000 --rate-hz 10000
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from hil.argtypes import finite_float, int_range
from hil.errors import UsageError

STANDARD_RATES_HZ = (1000.0, 2000.0, 4000.0, 10000.0)


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "bus-budget",
        help="link budget of the cyclic exchange (classic CAN, CAN FD, UART)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--link", choices=("can", "canfd", "uart"), required=True)
    p.add_argument("--bitrate", type=finite_float(1e3, 1e6), default=1_000_000,
                   help="CAN (arbitration) bit rate, bit/s (default 1e6)")
    p.add_argument("--data-bitrate", type=finite_float(1e3, 16e6), default=5_000_000,
                   help="CAN FD data-phase bit rate, bit/s (default 5e6)")
    p.add_argument("--baud", type=finite_float(300, 16e6), default=3_000_000, help="UART baud (default 3e6)")
    p.add_argument("--nodes", type=int_range(1, 31), default=1, help="motors sharing the link (default 1)")
    p.add_argument("--rate-hz", type=finite_float(0, 1e6, lo_open=True), default=None, help="loop rate to check")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from firmware_protocol import LinkBudgetError
    from firmware_protocol.link_budget import check_rate, cyclic_budget

    params = {"bitrate": args.bitrate, "data_bitrate": args.data_bitrate, "baud": args.baud,
              "nodes": args.nodes}
    rates = list(STANDARD_RATES_HZ)
    if args.rate_hz is not None and args.rate_hz not in rates:
        rates.append(args.rate_hz)
    try:
        budgets = [cyclic_budget(args.link, r, **params) for r in rates]
    except LinkBudgetError as exc:
        raise UsageError(str(exc)) from None
    b0 = budgets[0]
    print(b0.link_desc)
    print(f"  command frame    {b0.command_frame_s * 1e6:7.1f} us worst case, "
          f"{b0.command_frame_nominal_s * 1e6:7.1f} us nominal")
    print(f"  telemetry frame  {b0.telemetry_frame_s * 1e6:7.1f} us worst case, "
          f"{b0.telemetry_frame_nominal_s * 1e6:7.1f} us nominal")
    print(f"  cycle needs      {b0.cycle_s * 1e6:7.1f} us worst case "
          f"({'shared bus' if b0.shared_medium else 'full duplex, slower direction'})")
    print(f"  max loop rate    {b0.max_rate_hz:7.0f} Hz worst case, "
          f"{b0.max_rate_nominal_hz:7.0f} Hz nominal")
    print(f"  {'rate Hz':>10}  {'utilisation':>11}  verdict")
    for b in budgets:
        print(f"  {b.rate_hz:10g}  {b.utilisation * 100:10.1f}%  "
              f"{'ok' if b.fits else 'DOES NOT FIT'}")
    if args.rate_hz is not None:
        try:
            check_rate(args.link, args.rate_hz, **params)
        except LinkBudgetError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    return 0

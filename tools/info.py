"""``hil info``: who is on the link, its state, latched fault, parameters and link health."""

from __future__ import annotations

import argparse
import json

from hil.argtypes import int_range
from tools.devicecli import add_link_args, open_from_args

EPILOG = """\
examples:
  hil info --link can0                       # the amplifier on the bench's CAN adapter
  hil info --link socketcand --json          # the same as one JSON document
  hil info --link slcan-pty --channel /dev/pts/7   # a 'hil sim-amp --serve slcan'

Nothing is enabled or written: the identity, the next heartbeat (state, latched fault,
status bits), every parameter, and 50 IDENTITY round trips (link health) are read.
"""


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "info", help="identity, state, latched fault, parameters and link health of the amplifier",
        description="Show the amplifier on a link: identity, protocol and firmware version, "
                    "node, state, period, latched fault, heartbeat, every parameter, and the "
                    "link's health over a short exchange.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_link_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--pings", type=int_range(1, 100_000), default=50, metavar="N",
                   help="IDENTITY round trips of the link-health exchange (default 50)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.errors import UsageError
    from hil.jobs.device import device_info

    if not 1 <= args.pings <= 100_000:
        raise UsageError(f"--pings must be 1..100000, got {args.pings}")
    with open_from_args(args) as dev:
        info = device_info(dev, exchange=args.pings)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(info_text(info))
    return 0


def info_text(info: dict) -> str:
    i, per, h = info["identity"], info["period"], info["link_health"]
    lines = [
        f"amplifier node {info['node_id']} on {info['link']} ({info['transport']})",
        f"  identity: vendor {i['vendor_id']:#06x} product {i['product_id']:#06x} serial "
        f"{i['serial_number']}, firmware {i['firmware']}, protocol {i['protocol']}, "
        f"encoder {i['encoder_counts_per_rev']} counts/rev",
        f"  state: {info['state']}" + (f", status {'|'.join(info['status'])}"
                                        if info.get("status") else ""),
    ]
    f = info.get("fault")
    if f:
        lines.append(f"  {'latched fault' if f['latched'] else 'last warning'}: {f['name']} "
                     f"({f['meaning']})" + (f", detail {f['detail']}" if f["detail"] is not None
                                            else ""))
        if f["latched"]:
            lines.append("  clear it with: hil fault-reset --link ...")
    else:
        lines.append("  latched fault: none")
    if info.get("heartbeat"):
        lines.append(f"  heartbeat: every {per['heartbeat_period_ms']} ms, uptime "
                     f"{info['uptime_s']:.1f} s, rx errors {info['rx_error_count']}")
    else:
        lines.append("  heartbeat: none within 3 periods")
    lines.append(f"  period: link {per['link_rate_hz']:g} Hz ({per['link_period_s'] * 1e3:g} ms), "
                 f"telemetry every {per['telemetry_divider']} command(s), watchdog "
                 f"{per['watchdog_timeout_us']} us")
    rtt = (f", round trip median {h['rtt_median_ms']:.3f} ms, p99 {h['rtt_p99_ms']:.3f} ms, "
           f"max {h['rtt_max_ms']:.3f} ms") if h["answered"] else ""
    lines.append(f"  link health: {h['answered']}/{h['requests']} requests answered, lost "
                 f"{h['lost']}{rtt}, heartbeats {h['heartbeats']}, bad frames {h['bad_frames']}, "
                 f"frames for other nodes {h['foreign_frames']}")
    from tools.params import num

    lines.append("  params: " + ", ".join(f"{k}={num(v)}" for k, v in info["params"].items()))
    return "\n".join(lines)

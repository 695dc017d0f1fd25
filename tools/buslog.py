"""``hil buslog replay``: play a ``--bus-log`` file back onto a virtual or simulated bus."""

from __future__ import annotations

import argparse

EPILOG = """\
examples:
  # onto a SocketCAN virtual channel (candump vcan0 shows it), as recorded
  hil buslog replay run.blf --interface socketcan --channel vcan0
  # onto a simulated amplifier over socketcand, 1000 frames a second
  hil sim-amp --serve socketcand --port 29536 &
  hil buslog replay run.blf --link socketcand --rate-hz 1000
  # onto a real bus: only the ids named are sent (here: the identity requests)
  hil buslog replay run.blf --link can0 --tx-ids IDENTITY_REQUEST

Without --tx-ids every frame of the log is sent, which is allowed only onto python-can's
'virtual' interface, a 'vcan*' channel, or a link where a simulated amplifier answers
(asked with an IDENTITY_REQUEST and a read of SIM_SAMPLE_INDEX; a real amplifier answers
UNKNOWN_PARAM): the log holds the run's ENABLE and every command, which a real
amplifier would obey. A node sent STATE_CONTROL by the replay gets a DISABLE after it.
"""


def add_subparser(subparsers) -> None:
    from hil.argtypes import finite_float, int_range

    p = subparsers.add_parser(
        "buslog", help="bus logs (--bus-log files): replay",
        description="Work with the raw CAN logs that --bus-log writes (.asc/.blf).",
        epilog="examples:\n  hil buslog replay run.blf --interface socketcan --channel vcan0\n\n"
               "Run 'hil buslog replay --help' for the options.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="buslog_command", metavar="ACTION", required=True)
    r = sub.add_parser(
        "replay", help="send a bus log's frames onto a virtual or simulated bus",
        description="Send the frames of a bus log onto a bus, in order, with the recorded "
                    "timing (or --rate-hz). A real bus needs --tx-ids.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("log", metavar="LOG", help="bus log (.asc or .blf, as --bus-log wrote it)")
    g = r.add_argument_group("bus (a link file, or python-can flags)")
    g.add_argument("--link", metavar="NAME|PATH",
                   help="link config (configs/links/NAME.toml or a path), e.g. socketcand")
    g.add_argument("--interface", help="python-can interface (virtual, socketcan, "
                                      "socketcand, slcan, ...)")
    g.add_argument("--channel", help="CAN channel (vcan0, a pty path, ...)")
    g.add_argument("--bitrate", type=int_range(1, 1_000_000), help="CAN bitrate [bit/s]")
    g.add_argument("--can-option", action="append", default=[], metavar="KEY=VALUE",
                   help="extra python-can interface argument (repeatable), e.g. port=29537")
    g.add_argument("--node-id", type=int_range(1, 31),
                   help="node whose ids message names in --tx-ids mean (default: the link's)")
    r.add_argument("--tx-ids", metavar="IDS",
                   help="send only these frames: comma-separated hex CAN ids (0x121 or 121) "
                        "or message names (IDENTITY_REQUEST); required onto a real bus")
    r.add_argument("--rate-hz", dest="replay_rate_hz",
                   type=finite_float(0, 1_000_000, lo_open=True), metavar="HZ",
                   help="send HZ frames a second instead of the recorded timing")
    r.set_defaults(func=run, fd=None, data_bitrate=None, serial=None, baudrate=None,
                   rate_hz=None)


def run(args: argparse.Namespace) -> int:
    from hil.drivers.link_config import link_from_args
    from hil.errors import UsageError
    from hil.recording.buslog_replay import parse_tx_ids, read_log, replay_log

    if not args.link and not args.interface:
        raise UsageError("name the bus: --interface virtual --channel NAME, --interface "
                         "socketcan --channel vcan0, or --link NAME")
    read_log(args.log)  # a bad file is refused before any bus is opened
    link = link_from_args(args)
    tx_ids = parse_tx_ids(args.tx_ids, link.node_id) if args.tx_ids is not None else None
    res = replay_log(args.log, link, tx_ids=tx_ids, rate_hz=args.replay_rate_hz)
    timing = (f"{args.replay_rate_hz:g} frames/s" if args.replay_rate_hz
              else "as recorded")
    tail = ("; DISABLE sent to node " + ", ".join(map(str, res.disabled_nodes))
            if res.disabled_nodes else "")
    print(f"replayed {res.sent} of {res.in_log} frames of {args.log} onto {res.target} "
          f"({res.why_allowed}) in {res.duration_s:.3f} s, {timing}{tail}")
    return 0

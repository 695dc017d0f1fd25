"""``hil monitor``: a live terminal view of the decoded CAN traffic and the amplifier's state."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import select
import sys
import time

from hil.argtypes import finite_float, int_range

EPILOG = """\
examples:
  hil monitor --link can0                        # the bench bus, while a capture runs
  hil monitor --interface pcan --channel PCAN_USBBUS1 --bitrate 1000000
  hil monitor --link socketcand --identify       # ask every amplifier who it is first
  hil monitor --link can0 --duration-s 5 --json  # 5 s, then one JSON document (scripts)

Keys: q quits (also Ctrl-C). It only listens (unless --identify): on a real bus it sees
every frame of every node, as any CAN node does. Frames not of this protocol are
counted by reason and shown raw.
"""


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "monitor", help="live view of the decoded CAN traffic and the amplifier's state",
        description="Decode every frame on a CAN bus with the wire protocol and show, live, "
                    "each message's count, rate and last fields, and each amplifier's state, "
                    "fault, status, position and torque.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("bus (a link config, or any python-can interface)")
    g.add_argument("--link", metavar="CONFIG",
                   help="link config: configs/links/NAME.toml or a path (CAN links)")
    g.add_argument("--interface", metavar="NAME", help="python-can interface (instead of --link)")
    g.add_argument("--channel", metavar="CHANNEL", help="CAN channel (overrides the link's)")
    g.add_argument("--bitrate", type=int_range(1, 1_000_000), metavar="BIT_S", help="CAN bitrate (with --interface)")
    p.add_argument("--identify", action="store_true",
                   help="send one IDENTITY_REQUEST first (the link's node, or broadcast)")
    p.add_argument("--duration-s", type=finite_float(0, 86_400, lo_open=True), metavar="S", help="stop after this long")
    p.add_argument("--refresh-hz", type=finite_float(0, 1000, lo_open=True), default=4.0, metavar="HZ",
                   help="screen refreshes per second (default 4)")
    p.add_argument("--json", action="store_true",
                   help="no live view: print one JSON document of what was seen at the end")
    from tools.runargs import add_live_args

    add_live_args(p)
    p.set_defaults(func=run)


def _open_bus(args):
    from hil.drivers.link_config import load_link, resolve_link_path
    from hil.drivers.transports import CanTransport, open_transport
    from hil.errors import UsageError

    if (args.link is None) == (args.interface is None):
        raise UsageError("give --link CONFIG or --interface NAME (with --channel)")
    if args.link is not None:
        link = load_link(resolve_link_path(args.link))
        if link.kind != "can":
            raise UsageError(f"hil monitor reads CAN links; {args.link} is a {link.kind} link")
        from hil.jobs.linkbench import _with_channel

        link = _with_channel(link, args.channel)
        return open_transport(link), link.node_id
    t = CanTransport(1, interface=args.interface, channel=args.channel, bitrate=args.bitrate)
    return t, 0


@contextlib.contextmanager
def _keys():
    """Single key presses from a terminal (cbreak mode, restored on exit); none otherwise."""
    if not sys.stdin.isatty():
        yield lambda: ""
        return
    import termios
    import tty

    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    tty.setcbreak(fd)
    try:
        def read() -> str:
            r, _, _ = select.select([fd], [], [], 0)
            return os.read(fd, 16).decode(errors="replace") if r else ""
        yield read
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def render(snap: dict, where: str):
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    head = Text(f"hil monitor on {where}: {snap['frames']} frames in {snap['elapsed_s']:.1f} s",
                style="bold")
    parts = [head]
    for n in snap["nodes"]:
        pos = "" if n["encoder_count"] is None else f", encoder {n['encoder_count']} counts"
        tq = "" if n["torque_meas_nm"] is None else f", torque {n['torque_meas_nm']:+.4f} Nm"
        style = "bold red" if n["state"] == "FAULT" else (
            "bold green" if n["state"] == "ENABLED" else "")
        line = Text(f"node {n['node']}: state {n['state']}, fault {n['fault']}, status "
                    f"{'|'.join(n['status']) or '-'}{pos}{tq}", style=style)
        parts.append(line)
        if n["identity"]:
            parts.append(Text(f"  {n['identity']}"))
        if n["last_fault_report"]:
            parts.append(Text(f"  last FAULT_REPORT: {n['last_fault_report']}", style="red"))
    t = Table(box=None, pad_edge=False, expand=False)
    for col, just in (("id", "right"), ("message", "left"), ("node", "right"),
                      ("count", "right"), ("rate Hz", "right"), ("last fields", "left")):
        t.add_column(col, justify=just, no_wrap=col != "last fields")
    for r in snap["rows"]:
        t.add_row(f"0x{r['id']:03X}", r["message"], str(r["node"]), str(r["count"]),
                  f"{r['rate_hz']:.1f}", r["fields"])
    for i, f in snap["foreign"].items():
        t.add_row(f"0x{i:03X}", "(not ours)", "-", str(f["count"]), "", f["data"])
    parts.append(t)
    if snap["rejected"]:
        parts.append(Text("rejected: " + ", ".join(f"{k} {v}" for k, v in
                                                    snap["rejected"].items())))
    parts.append(Text("q: quit", style="dim"))
    return Group(*parts)


def run(args: argparse.Namespace) -> int:
    import can
    from rich.console import Console
    from rich.live import Live

    from firmware_protocol.can_ids import can_id
    from firmware_protocol.enums import MessageType
    from hil.errors import UsageError
    from hil.jobs.monitor import BusMonitor

    if args.duration_s is not None and not 0 < args.duration_s <= 1e6:
        raise UsageError(f"--duration-s must be > 0 and <= 1e6, got {args.duration_s!r}")
    if not 0.1 <= args.refresh_hz <= 60:
        raise UsageError(f"--refresh-hz must be 0.1..60, got {args.refresh_hz!r}")
    from tools.runargs import live_config

    live_cfg = live_config(args)
    transport, node = _open_bus(args)
    bus = transport.bus
    where = transport.description
    mon = BusMonitor()
    t_start = time.monotonic()
    end = t_start + args.duration_s if args.duration_s else float("inf")
    period = 1.0 / args.refresh_hz
    server = None
    try:
        if live_cfg is not None:
            from hil.jobs.monitor import CAN_TOPIC_PREFIX, TOPIC_MONITOR, frame_message, live_schemas
            from hil.recording.live import LiveServer

            server = LiveServer(live_cfg, name="hil monitor")
            for topic, (name, schema) in live_schemas().items():
                server.add_channel(topic, name, schema)
        if args.identify:
            bus.send(can.Message(arbitration_id=can_id(MessageType.IDENTITY_REQUEST, node),
                                 data=b"", is_extended_id=False))
        console = Console(stderr=False)
        live = None if args.json else Live(render(mon.snapshot(t_start), where),
                                           console=console, refresh_per_second=args.refresh_hz,
                                           auto_refresh=False)
        with _keys() as key, (live or contextlib.nullcontext()):
            next_draw = t_start
            while True:
                now = time.monotonic()
                if now >= end:
                    break
                msg = bus.recv(min(0.05, max(end - now, 0.0)))
                while msg is not None:
                    mon.feed(msg.arbitration_id, msg.data, time.monotonic(),
                             is_extended_id=msg.is_extended_id, is_remote=msg.is_remote_frame)
                    if server is not None and mon.last is not None:
                        mt, n, fields = mon.last
                        server.publish(CAN_TOPIC_PREFIX + mt.name, frame_message(n, fields),
                                       time.time_ns())
                    if time.monotonic() >= next_draw:
                        break
                    msg = bus.recv(0.0)
                now = time.monotonic()
                if now >= next_draw:
                    snap = mon.snapshot(now)
                    if server is not None:
                        server.publish(TOPIC_MONITOR, json.dumps(
                            {"nodes": snap["nodes"], "frames": snap["frames"]}).encode(),
                            time.time_ns())
                    if live is not None:
                        live.update(render(snap, where), refresh=True)
                    next_draw = now + period
                if "q" in key().lower():
                    break
    except KeyboardInterrupt:
        pass
    finally:
        transport.close()
        if server is not None:
            server.close()
    if args.json:
        print(json.dumps(mon.snapshot(time.monotonic()), indent=2))
    return 0

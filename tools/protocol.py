"""``hil protocol``: regenerate / check the DBC and golden vectors, decode a frame by hand.

Examples::

    hil protocol dbc                 # rewrite firmware_protocol/hil_gripper.dbc
    hil protocol dbc --check         # exit 1 if the shipped DBC is stale
    hil protocol dbc --node-id 3 --output node3.dbc
    hil protocol vectors [--check]   # firmware_protocol/vectors/golden.json
    hil protocol docs [--check]      # generated tables of docs/protocol.md
    hil protocol csource [--check]   # the C codec firmware_protocol/c/hgp_codec.[ch]
    hil protocol decode 0160e31600000000 --can-id 0x061
    hil protocol decode 0703010160e316010101031bc300 --serial
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from hil.argtypes import int_range, output_dir, output_file
from hil.errors import UsageError


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "protocol",
        help="wire protocol: regenerate DBC / golden vectors, decode frames",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    d = sub.add_parser("dbc", help="write the DBC generated from the definitions")
    d.add_argument("--check", action="store_true", help="exit 1 if the file is stale")
    d.add_argument("--node-id", type=int_range(1, 31), default=1, help="node whose ids to use (default 1)")
    d.add_argument("--output", type=output_file, default=None, help="path (default: the shipped DBC)")
    d.set_defaults(func=_dbc)
    v = sub.add_parser("vectors", help="write the golden test vectors")
    v.add_argument("--check", action="store_true", help="exit 1 if the file is stale")
    v.add_argument("--output", type=output_file, default=None, help="path (default: the shipped file)")
    v.set_defaults(func=_vectors)
    cs = sub.add_parser("csource", help="write the C codec generated from the definitions")
    cs.add_argument("--check", action="store_true", help="exit 1 if the files are stale")
    cs.add_argument("--output", type=output_dir, default=None,
                    help="directory (default: firmware_protocol/c)")
    cs.set_defaults(func=_csource)
    g = sub.add_parser("docs", help="rewrite the generated tables of docs/protocol.md")
    g.add_argument("--check", action="store_true", help="exit 1 if the tables are stale")
    g.set_defaults(func=_docs)
    x = sub.add_parser("decode", help="decode one frame given in hex")
    x.add_argument("hex", help="payload (with --can-id) or full serial frame (with --serial)")
    how = x.add_mutually_exclusive_group(required=True)
    how.add_argument("--can-id", type=int_range(0, 0x7FF, base=0), help="11-bit CAN id, e.g. 0x061")
    how.add_argument("--serial", action="store_true", help="the hex is a serial frame")
    x.set_defaults(func=_decode)


def _dbc(args: argparse.Namespace) -> int:
    from firmware_protocol import dbc

    path = args.output or dbc.DBC_PATH
    if not 1 <= args.node_id <= 31:
        raise UsageError(f"--node-id must be 1..31, got {args.node_id}")
    if args.check:
        if dbc.dbc_is_current(path, args.node_id):
            print(f"{path}: up to date")
            return 0
        print(f"{path}: STALE; regenerate with 'hil protocol dbc'", file=sys.stderr)
        return 1
    dbc.write_dbc(path, args.node_id)
    print(f"wrote {path}")
    return 0


def _vectors(args: argparse.Namespace) -> int:
    from firmware_protocol import vectors

    path = args.output or vectors.VECTORS_PATH
    if args.check:
        if vectors.vectors_are_current(path):
            print(f"{path}: up to date")
            return 0
        print(f"{path}: STALE; regenerate with 'hil protocol vectors'", file=sys.stderr)
        return 1
    vectors.write_vectors(path)
    print(f"wrote {path}")
    return 0


def _csource(args: argparse.Namespace) -> int:
    from firmware_protocol import cgen

    directory = args.output or cgen.C_DIR
    if args.check:
        stale = cgen.stale_c_sources(directory)
        if not stale:
            print(f"{directory}: generated C codec up to date")
            return 0
        names = ", ".join(str(p) for p in stale)
        print(f"{names}: STALE; regenerate with 'hil protocol csource'", file=sys.stderr)
        return 1
    for path in cgen.write_c_sources(directory):
        print(f"wrote {path}")
    return 0


def _docs(args: argparse.Namespace) -> int:
    from firmware_protocol import doc_tables

    path = doc_tables.DOC_PATH
    if not path.exists():
        raise UsageError(f"{path} not found (run from a source checkout)")
    if args.check:
        if doc_tables.docs_are_current(path):
            print(f"{path}: generated tables up to date")
            return 0
        print(f"{path}: generated tables STALE; run 'hil protocol docs'", file=sys.stderr)
        return 1
    doc_tables.update_docs(path)
    print(f"updated {path}")
    return 0


def _format_fields(fields: dict[str, Any]) -> list[str]:
    from enum import IntEnum, IntFlag

    lines = []
    for key, value in fields.items():
        if isinstance(value, IntFlag):
            names = [m.name for m in type(value) if m & value]
            shown = f"0x{int(value):02X} ({' | '.join(names) or 'none'})"
        elif isinstance(value, IntEnum):
            shown = f"{value.name} ({int(value)})"
        elif isinstance(value, float):
            shown = f"{value:.7g}"
        else:
            shown = str(value)
        lines.append(f"  {key} = {shown}")
    return lines


def _decode(args: argparse.Namespace) -> int:
    from firmware_protocol import FrameError
    from firmware_protocol.can_ids import message_for_frame
    from firmware_protocol.messages import decode
    from firmware_protocol.serial_framing import parse_frame

    text = args.hex.replace(" ", "").replace(":", "")
    try:
        data = bytes.fromhex(text)
    except ValueError:
        raise UsageError(f"not a hex string: {args.hex!r}") from None
    try:
        if args.serial:
            if data.endswith(b"\x00"):
                data = data[:-1]
            mt, node, payload = parse_frame(data)
            fields = decode(mt, payload)
            print(f"serial frame: {mt.name} (type 0x{int(mt):02X}), node {node}, "
                  f"payload {payload.hex()}")
        else:
            mt, node, fields = message_for_frame(args.can_id, data)
            print(f"CAN id 0x{args.can_id:03X}: {mt.name}, node {node}, payload {data.hex()}")
    except FrameError as exc:
        raise UsageError(f"frame rejected ({exc.reason}): {exc}") from None
    from firmware_protocol.messages import MESSAGES

    units = {f.field_name: f.unit for f in MESSAGES[mt].fields()}
    for line, key in zip(_format_fields(fields), fields, strict=True):
        print(line + (f" {units[key]}" if units.get(key) else ""))
    if "fault_code" in fields:
        from firmware_protocol import fault_meaning

        print(f"  ({fault_meaning(fields['fault_code'])})")
    return 0

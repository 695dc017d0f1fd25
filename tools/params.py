"""``hil params``: list, read, write, back up and restore the amplifier's parameters."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tools.devicecli import add_link_args, open_from_args

EPILOG = """\
examples:
  hil params list                                     # names, units, ranges (no link)
  hil params get --link can0                          # every parameter
  hil params get watchdog_timeout_us torque_limit_nm --link can0
  hil params set torque_limit_nm=0.8 watchdog_timeout_us=2000 --link can0
  hil params dump --link can0 -o amp-node1.toml       # back up as TOML
  hil params restore amp-node1.toml --link can0       # write it back, then compare

Names, units and ranges are the wire protocol's (firmware_protocol/params.py). Writes
are refused while the amplifier is ENABLED (stop the run first); a value out of range
is refused before anything is sent. A restore checks that the file is of the same kind
of device (vendor_id, product_id), writes only what differs, reads everything back and
exits 1 if a value differs from the file.
"""


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "params", help="list, get, set, dump and restore amplifier parameters",
        description="Read and write the amplifier's parameters by name, with units and "
                    "ranges from the protocol definitions; back them up and restore them "
                    "as TOML.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    ls = sub.add_parser("list", help="every parameter: name, unit, range, default, meaning")
    ls.add_argument("--json", action="store_true", help="print one JSON document")
    ls.set_defaults(func=_list)
    g = sub.add_parser("get", help="read parameters (default: all)")
    g.add_argument("names", nargs="*", metavar="NAME", help="parameter names")
    g.add_argument("--json", action="store_true", help="print one JSON document")
    add_link_args(g)
    g.set_defaults(func=_get)
    s = sub.add_parser("set", help="write parameters: NAME=VALUE ... (only while disabled)")
    s.add_argument("assignments", nargs="+", metavar="NAME=VALUE", help="what to write")
    add_link_args(s)
    s.set_defaults(func=_set)
    d = sub.add_parser("dump", help="every parameter as TOML (stdout or -o FILE)")
    d.add_argument("-o", "--output", type=Path, metavar="FILE", help="write here")
    d.add_argument("--force", action="store_true", help="overwrite an existing file")
    add_link_args(d)
    d.set_defaults(func=_dump)
    r = sub.add_parser("restore", help="write a dump's parameters back and compare")
    r.add_argument("file", type=Path, metavar="FILE", help="a 'hil params dump' file")
    add_link_args(r)
    r.set_defaults(func=_restore)
    for sp in (ls, g, s, d, r):
        sp.formatter_class = argparse.RawDescriptionHelpFormatter


def _list(args: argparse.Namespace) -> int:
    from hil.jobs.params import DEVICE_PARAMS

    rows = [{"name": p.name, "id": int(p.id), "unit": p.unit, "min": p.lo, "max": p.hi,
             "default": p.default, "read_only": p.read_only, "meaning": p.doc}
            for p in DEVICE_PARAMS]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'name':<27} {'id':>4} {'unit':<7} {'range':<27} {'default':>9}  access")
    for r in rows:
        rng = f"{num(r['min'])}..{num(r['max'])}"
        print(f"{r['name']:<27} {r['id']:#04x} {r['unit'] or '-':<7} {rng:<27} "
              f"{num(r['default']):>9}  {'read-only' if r['read_only'] else 'read/write'}")
    return 0


def _fmt(name: str, v) -> str:
    from firmware_protocol.params import PARAMS

    unit = next(p.unit for p in PARAMS.values() if p.name == name)
    return f"{name} = {num(v)}" + (f" {unit}" if unit else "")


def num(v) -> str:
    """An integer as written, a float in its shortest exact form."""
    return str(v) if isinstance(v, int) else repr(float(v))


def _get(args: argparse.Namespace) -> int:
    from hil.jobs.params import read_params, spec_named

    for n in args.names:
        spec_named(n)  # a misspelt name is refused before the link opens
    with open_from_args(args) as dev:
        dev.driver.identify()
        values = read_params(dev, args.names or None)
    if args.json:
        print(json.dumps(values, indent=2))
    else:
        for k, v in values.items():
            print(_fmt(k, v))
    return 0


def _parse_assignments(items: list[str]) -> dict[str, str]:
    from hil.errors import UsageError
    from hil.jobs.params import check_value, spec_named

    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise UsageError(f"expected NAME=VALUE, got {item!r}")
        check_value(spec_named(name.strip()), value.strip())
        out[name.strip()] = value.strip()
    return out


def _set(args: argparse.Namespace) -> int:
    from hil.jobs.params import set_params

    values = _parse_assignments(args.assignments)
    with open_from_args(args) as dev:
        got = set_params(dev, values)
    for k, v in got.items():
        print("set " + _fmt(k, v))
    return 0


def _dump(args: argparse.Namespace) -> int:
    from hil.errors import UsageError
    from hil.jobs.params import dump_params, dump_toml

    if args.output is not None and args.output.exists() and not args.force:
        raise UsageError(f"{args.output} already exists; pass --force to overwrite it")
    with open_from_args(args) as dev:
        text = dump_toml(dump_params(dev))
    if args.output is None:
        sys.stdout.write(text)
    else:
        try:
            args.output.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise UsageError(f"cannot write {args.output}: {exc.strerror or exc}") from None
        print(f"wrote {args.output}")
    return 0


def _restore(args: argparse.Namespace) -> int:
    from hil.jobs.params import dump_params, load_dump, restore_params

    doc = load_dump(args.file)
    with open_from_args(args) as dev:
        out = restore_params(dev, doc)
        now = dump_params(dev)["params"]
    for note in out.warnings:
        print(f"warning: {note}", file=sys.stderr)
    for k, v in out.written.items():
        print("restored " + _fmt(k, v))
    print(f"{len(out.written)} written, {len(out.unchanged)} already equal")
    differ = {k: (v, now.get(k)) for k, v in doc["params"].items() if now.get(k) != v}
    if differ:
        for k, (want, have) in differ.items():
            print(f"error: {k}: {want!r} in the file, {have!r} read back", file=sys.stderr)
        return 1
    print("read back: every parameter equals the file")
    return 0

"""``hil config``: where the config files come from.

Examples::

    hil config paths                  # every link, job, safety and scheduler file and its root
    HIL_CONFIG_DIR=~/bench hil config paths

Link, job, safety and scheduler files are looked for in the current directory, then
``$HIL_CONFIG_DIR``, then the user's config directory, then the packaged defaults
(the first that has the file wins; each root has the packaged layout: ``safety.toml``,
``links/NAME.toml``, ``jobs/NAME.toml``).
"""

from __future__ import annotations

import argparse
from typing import Any


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("config", help="where the config files come from",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    s = sub.add_parser("paths", help="print the search path and where each file came from")
    s.set_defaults(func=_paths)


def _paths(args: argparse.Namespace) -> int:
    from hil.config import config_names, config_roots, find_config

    print("search path (first match wins):")
    for label, root in config_roots():
        print(f"  {label:18s} {root}{'' if root.is_dir() else '  (absent)'}")
    rows = []
    for name in ("safety.toml", "scheduler.toml"):
        path, label = find_config(name)
        rows.append((name, path, label))
    for sub in ("links", "jobs"):
        for stem, (path, label) in config_names(sub).items():
            rows.append((f"{sub}/{stem}.toml", path, label))
    width = max(len(r[0]) for r in rows)
    print("files:")
    for name, path, label in rows:
        print(f"  {name:{width}s}  {label:18s} {path}")
    return 0

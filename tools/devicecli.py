"""Options shared by the device commands (``hil info``, ``params``, ``fault-reset``,
``monitor``): which link, which channel."""

from __future__ import annotations

import argparse


def add_link_args(p: argparse.ArgumentParser, *, required: bool = True) -> None:
    g = p.add_argument_group("link")
    g.add_argument("--link", metavar="CONFIG", required=required,
                   help="link config: configs/links/NAME.toml or a path (e.g. can0, socketcand, "
                        "slcan-pty; 'virtual' starts the simulated amplifier in this process)")
    g.add_argument("--channel", metavar="CHANNEL",
                   help="override the link's CAN channel or serial URL (e.g. the pty path "
                        "'hil sim-amp' printed)")
    g.add_argument("--sample", metavar="NAME", default="hard_springs",
                   help="virtual link only: the simulated sample in the gripper "
                        "(default: %(default)s)")


def open_from_args(args: argparse.Namespace):
    from hil.jobs.device import open_device

    return open_device(args.link, channel=args.channel, sample=args.sample)

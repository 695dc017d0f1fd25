"""argparse value types shared by every command-line tool: checked at parse time.

Every number a tool takes is finite and inside a stated range before anything runs;
every output path is writable before a run starts (see :mod:`hil.outputs`). A bad value
is one line on stderr and exit 2 through :class:`OneLineParser`::

    p.add_argument("--rate-hz", type=finite_float(100, 20_000))
    p.add_argument("--duration-s", type=finite_float(0, 3600, lo_open=True))
    p.add_argument("--port", type=int_range(0, 65535))
    p.add_argument("-o", "--output", type=output_file)
    p.add_argument("--out", type=output_dir)

    $ hil capture position --duration-s inf -o a.mcap
    error: argument --duration-s: must be a finite number > 0 and <= 3600, got 'inf'

The ranges of options a job file can also set are those of the file's pydantic model
(hil/jobs/options.py), so the command line and the file accept the same values.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from hil.errors import UsageError
from hil.outputs import check_output_dir, check_output_file


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts)


def finite_float(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                 hi_open: bool = False) -> Callable[[str], float]:
    """A float that is finite and within [lo, hi] (open ends with ``lo_open``/``hi_open``)."""
    rng = _range_text(lo, hi, lo_open, hi_open)
    want = "a finite number" + (f" {rng}" if rng else "")

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}") from None
        ok = math.isfinite(v)
        if ok and lo is not None:
            ok = v > lo if lo_open else v >= lo
        if ok and hi is not None:
            ok = v < hi if hi_open else v <= hi
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}")
        return v

    parse.__name__ = "finite_float"  # argparse names the type in some messages
    # what tests (and docs) read back: the accepted range
    parse.bounds = (lo, hi, lo_open, hi_open)  # type: ignore[attr-defined]
    parse.kind = "float"  # type: ignore[attr-defined]
    return parse


def float_list(lo: float, hi: float) -> Callable[[str], list[float]]:
    """A comma-separated, non-empty list of finite numbers within [lo, hi]."""
    one = finite_float(lo, hi)

    def parse(text: str) -> list[float]:
        items = [s.strip() for s in text.split(",")]
        if not text.strip() or any(not s for s in items):
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")
        try:
            return [one(s) for s in items]
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"each {exc}") from None

    parse.__name__ = "float_list"
    return parse


def int_range(lo: int | None = None, hi: int | None = None, *, base: int = 10
              ) -> Callable[[str], int]:
    """An integer within [lo, hi]; ``base=0`` also takes 0x.. and 0o.. literals."""
    rng = _range_text(lo, hi, False, False)
    want = "an integer" + (f" {rng}" if rng else "")

    def parse(text: str) -> int:
        try:
            v = int(text, base)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}") from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}")
        return v

    parse.__name__ = "int_range"
    parse.bounds = (lo, hi, False, False)  # type: ignore[attr-defined]
    parse.kind = "int"  # type: ignore[attr-defined]
    return parse


def _path_type(check: Callable[..., Path]) -> Callable[[str], Path]:
    def parse(text: str) -> Path:
        try:
            return check(Path(text), what="path")
        except UsageError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix("path: ")) from None

    return parse


output_file = _path_type(check_output_file)
"""An output file path that can be created (see :func:`hil.outputs.check_output_file`)."""

output_dir = _path_type(check_output_dir)
"""An output directory that exists and is writable, or can be created."""


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, ``error: ...``, and exit 2.

    argparse prints the usage block first; the project's rule is one line per bad input,
    and ``--help`` still shows the usage. Subparsers inherit the class.
    """

    def _get_values(self, action: argparse.Action, arg_strings: list[str]):
        # argparse drops a '--' value (``--rate-hz=--``) and then returns [] without
        # calling the type: the option would bypass its check
        if action.nargs in (None, "?", "+") and action.option_strings and arg_strings == ["--"]:
            self.error(f"argument {'/'.join(action.option_strings)}: expected a value, "
                       "got '--'")
        return super()._get_values(action, arg_strings)

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"error: {message} (see '{self.prog} --help')\n")
        sys.exit(2)

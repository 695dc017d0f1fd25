"""Command-line pieces shared by the studies run as ``python -m hil.experiments.NAME``
(reconvergence, estimator_study, error_budget, identifiability, excitation_table, excitation_study).

As in the ``hil`` tool (hil.argtypes): every value is checked when the arguments are parsed,
before minutes of simulation, and a bad one is one line, ``error: argument --X: ...``, exit 2.
What can only fail later (a config the run loads, an output it writes) ends through
:func:`run_study` in one ``error:`` line and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import tomllib
from collections.abc import Callable, Iterable

from hil.control.config import EstimatorConfig, load_gains, with_estimator
from hil.errors import HilError, exit_status

SEED_MAX = 2**32 - 1


def estimator_setting(text: str) -> tuple[str, object]:
    """``KEY=VALUE``: an [estimator] setting of configs/gains.toml, the value in TOML syntax
    (0.2, true, "contact"), checked against the setting's range; returns (key, value)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key or not value.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, an [estimator] setting, got {text!r}")
    if key == "method":
        raise argparse.ArgumentTypeError("the estimator is chosen with --estimator(s), not --set method=...")
    if key not in EstimatorConfig.model_fields:
        raise argparse.ArgumentTypeError(f"{key!r} is not an [estimator] setting (configs/gains.toml)")
    try:
        v = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        raise argparse.ArgumentTypeError(
            f"{key}: {value!r} is not a TOML value (a number, true or false, or a quoted string)") from None
    try:
        with_estimator(load_gains(), None, **{key: v})
    except HilError as exc:
        # "estimator None: KEY: what it must be, got ...": keep what it must be
        raise argparse.ArgumentTypeError(f"{key} = {value}: {str(exc).split(': ', 2)[-1]}") from None
    return key, v


def comma_choices(allowed: Iterable[str], what: str, *, allow_empty: bool = False) -> Callable[[str], list[str]]:
    """A comma-separated list of names out of ``allowed`` (order kept, repeats dropped), non-empty
    unless ``allow_empty``."""
    names = list(allowed)

    def parse(text: str) -> list[str]:
        if allow_empty and not text.strip():
            return []
        items = [s.strip() for s in text.split(",")]
        if not text.strip() or any(not s for s in items):
            raise argparse.ArgumentTypeError(f"expected comma-separated {what} out of {', '.join(names)}, "
                                             f"got {text!r}")
        bad = [s for s in items if s not in names]
        if bad:
            raise argparse.ArgumentTypeError(f"unknown {what} {', '.join(map(repr, bad))}; "
                                             f"known: {', '.join(names)}")
        return list(dict.fromkeys(items))

    parse.__name__ = "comma_choices"
    return parse


def seed_pairs(text: str) -> list[tuple[int, int]]:
    """``DEMO:REPLAY[,DEMO:REPLAY...]``: plant noise seeds, each 0..2^32-1."""
    try:
        pairs = [tuple(int(v) for v in pair.split(":")) for pair in text.split(",")]
    except ValueError:
        pairs = []
    if not pairs or any(len(p) != 2 or not all(0 <= v <= SEED_MAX for v in p) for p in pairs):
        raise argparse.ArgumentTypeError(f"expected pairs DEMO:REPLAY of integers 0..{SEED_MAX}, "
                                         f"comma-separated, got {text!r}")
    return pairs  # type: ignore[return-value]


def run_study(body: Callable[[], int | None]) -> int:
    """Run a study's (or a bench script's) body and end as the ``hil`` tool does
    (:func:`hil.errors.exit_status`; ``HIL_DEBUG=1`` for the traceback), except that what the
    system reports (a missing file, a full disk) is one ``error:`` line and exit 1, not a bug."""

    def body_or_system_error() -> int | None:
        try:
            return body()
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            sys.stderr.write(f"error: {where}{exc.strerror or exc}\n")
            return 1

    return exit_status(body_or_system_error, debug=bool(os.environ.get("HIL_DEBUG")),
                       debug_hint="set HIL_DEBUG=1")

"""Property tests of the command line: every numeric option of every subcommand, and
malformed recordings given to `hil report`.

For any value outside an option's range (non-finite, huge, negative, not a number):
exit 2, one line on stderr starting ``error: argument --OPTION``, no traceback, within a
hang guard of 15 s (measured: tens of ms), and an existing output file untouched. For any value inside it, the
parser returns that number. The CLI runs in-process (tools.main.main); a few of the
cases the issue names run as real subprocesses at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _argtype_strategies import inside as _inside
from _argtype_strategies import outside as _outside
from _recording_helpers import GOOD_BLOCK, GOOD_META, write_raw
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tools.main import build_parser, main

# Options whose range belongs to the safety work of issue 11 (supervisor and zeroing
# bounds): still floats here. Remove an entry once its option has a bounded type.

SENTINEL = b"an earlier recording, not to be clobbered"


def _prefixes(out: Path, demo: Path) -> dict[tuple[str, ...], list[str]]:
    """Minimal valid arguments of each (sub)command, so parsing reaches the option."""
    return {
        ("capture",): ["capture", "position", "-o", str(out)],
        ("replay",): ["replay", str(demo), "-o", str(out)],
        ("report",): ["report", str(demo)],
        ("zero",): ["zero"],
        ("identify-friction",): ["identify-friction"],
        ("demo",): ["demo"],
        ("reproduce",): ["reproduce", "--out", str(out.parent / "repro")],
        ("sim-amp",): ["sim-amp", "--serve", "slcan"],
        ("bus-budget",): ["bus-budget", "--link", "can"],
        ("buslog", "replay"): ["buslog", "replay", str(demo)],
        ("info",): ["info", "--link", "can0"],
        ("monitor",): ["monitor"],
        ("fault-reset",): ["fault-reset", "--link", "can0"],
        ("params", "get"): ["params", "get", "--link", "can0"],
        ("params", "list"): ["params", "list"],
        ("params", "set"): ["params", "set", "x=1", "--link", "can0"],
        ("params", "dump"): ["params", "dump", "--link", "can0"],
        ("params", "restore"): ["params", "restore", str(demo), "--link", "can0"],
        ("protocol", "dbc"): ["protocol", "dbc"],
        ("protocol", "vectors"): ["protocol", "vectors"],
        ("protocol", "docs"): ["protocol", "docs"],
        ("protocol", "decode"): ["protocol", "decode", "00"],
    }


def _walk(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, (*path, name))
        elif action.option_strings:
            yield path, action


def numeric_options() -> list[tuple[tuple[str, ...], str, object]]:
    out = []
    for path, action in _walk(build_parser()):
        t = action.type
        if getattr(t, "bounds", None) is not None or t in (int, float):
            out.append((path, action.option_strings[-1], t))
    return out


OPTIONS = numeric_options()
PARSER = build_parser()
DEST = {(p, a.option_strings[-1]): a.dest for p, a in _walk(PARSER)}


def test_every_numeric_option_is_bounded():
    plain = [(p, o) for p, o, t in OPTIONS if t in (int, float)]
    assert not plain, f"options parsed with plain int/float (unchecked): {plain}"
    # the ones the issue names, all there
    names = {(p[0], o) for p, o, _ in OPTIONS}
    for want in [("capture", "--duration-s"), ("zero", "--rate-hz"), ("bus-budget", "--bitrate"),
                 ("capture", "--watchdog-ms"), ("sim-amp", "--port"),
                 ("sim-amp", "--protocol-major"), ("reproduce", "--jobs")]:
        assert want in names, want
    assert len(OPTIONS) >= 40, len(OPTIONS)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    out = d / "out.mcap"
    out.write_bytes(SENTINEL)
    demo = write_raw(d / "demo.mcap", {**GOOD_META, "kind": "demonstration"})
    return out, demo


BOUNDED = [(p, o, t) for p, o, t in OPTIONS if getattr(t, "bounds", None) is not None]


@pytest.mark.parametrize(("path", "option", "t"), BOUNDED,
                         ids=[" ".join((*p, o)) for p, o, _ in BOUNDED])
@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_out_of_range_is_one_line_and_exit_2(files, capfd, path, option, t, data):
    out, demo = files
    value = data.draw(_outside(t), label="value")
    argv = [*_prefixes(out, demo)[path], f"{option}={value}"]
    t0 = time.monotonic()
    code = main(argv)
    took = time.monotonic() - t0
    captured = capfd.readouterr()
    err = captured.err
    assert code == 2, (argv, captured)
    assert err.count("\n") == 1 and err.startswith(f"error: argument {option}"), (argv, err)
    assert "Traceback" not in err
    assert took < 15.0, took   # a hang guard (measured 5-40 ms a case; the first imports more)
    assert out.read_bytes() == SENTINEL


@pytest.mark.parametrize(("path", "option", "t"), BOUNDED,
                         ids=[" ".join((*p, o)) for p, o, _ in BOUNDED])
@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_in_range_parses_to_the_number(files, path, option, t, data):
    value = data.draw(_inside(t), label="value")
    argv = [*_prefixes(*files)[path], f"{option}={value!r}"]
    args = PARSER.parse_args(argv)
    assert getattr(args, DEST[path, option]) == value


# -- malformed recordings -----------------------------------------------------------------

JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=12),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids,
                                                              max_size=4),
    max_leaves=12)


def _mutate(doc: dict, data) -> dict:
    """``doc`` with one key (top level or inside channels) replaced by arbitrary JSON,
    or deleted."""
    doc = json.loads(json.dumps(doc))
    target = doc
    if "channels" in doc and data.draw(st.booleans(), label="in channels"):
        i = data.draw(st.integers(0, len(doc["channels"]) - 1), label="channel")
        target = doc["channels"][i]
    key = data.draw(st.sampled_from(sorted(target)), label="key")
    if data.draw(st.booleans(), label="delete"):
        del target[key]
    else:
        target[key] = data.draw(JSON, label="value")
    return doc


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_malformed_recordings_are_one_line_or_read(tmp_path, capfd, data):
    meta, block = GOOD_META, GOOD_BLOCK
    if data.draw(st.booleans(), label="mutate meta"):
        meta = _mutate(meta, data)
    else:
        block = _mutate(block, data)
    p = write_raw(tmp_path / "m.mcap", meta, [block])
    before = p.read_bytes()
    t0 = time.monotonic()
    code = main(["report", str(p), "--no-figures"])
    took = time.monotonic() - t0
    captured = capfd.readouterr()
    assert code in (0, 2), captured
    if code == 2:
        assert captured.err.count("\n") == 1 and captured.err.startswith("error: "), captured.err
    assert "Traceback" not in captured.err
    assert took < 15.0   # a hang guard
    assert p.read_bytes() == before


# -- a few as real processes --------------------------------------------------------------

HIL = Path(sys.executable).parent / "hil"


def _real(tmp_path, *argv, timeout_s: float = 60.0):
    if not HIL.exists():
        pytest.skip(f"no console script at {HIL}")
    t0 = time.monotonic()
    p = subprocess.run([str(HIL), *map(str, argv)], cwd=tmp_path, capture_output=True,
                       text=True, timeout=timeout_s)
    return p, time.monotonic() - t0


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_named_cases_in_real_processes(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    out = tmp_path / "kept.mcap"
    out.write_bytes(SENTINEL)
    motor = tmp_path / "motor.toml"
    text = (Path(__file__).resolve().parent.parent / "configs" / "motor.toml").read_text()
    assert "max_substep_s" in text
    motor.write_text("\n".join("max_substep_s = 1e-12" if line.startswith("max_substep_s")
                               else line for line in text.splitlines()) + "\n")
    latin = tmp_path / "job.toml"
    latin.write_bytes("[job]\nsample = \"éponge\"\n".encode("latin-1"))
    cases = [
        (["capture", "position", "--sample", "sponges", "--duration-s", "inf", "-o", out],
         "argument --duration-s: must be a finite number > 0 and <= 3600, got 'inf'"),
        (["capture", "position", "--sample", "sponges", "--duration-s", "1e12", "-o", out],
         "argument --duration-s"),
        (["zero", "--sample", "sponges", "--rate-hz", "nan"], "argument --rate-hz"),
        (["bus-budget", "--link", "can", "--bitrate", "inf"], "argument --bitrate"),
        (["sim-amp", "--serve", "socketcand", "--port", "99999"], "argument --port"),
        (["sim-amp", "--serve", "slcan", "--protocol-major", "300"], "argument --protocol-major"),
        (["sim-amp", "--serve", "slcan", "--inject", "fault_code=999"],
         "--inject fault_code: 999 is not a protocol fault code"),
        (["capture", "position", "--sample", "sponges", "--motor", motor, "-o",
          tmp_path / "m.mcap"], "key 'plant.max_substep_s': must be >= 1e-06 and <= 0.01, got 1e-12"),
        (["capture", "position", "--sample", "sponges", "-o", fifo, "--force"],
         "is a FIFO; give the path of a file to write"),
        (["capture", "position", "--sample", "sponges", "--config", latin, "-o",
          tmp_path / "l.mcap"], "job.toml: not valid TOML: not UTF-8 text"),
        (["capture", "position", "--sample", "sponges", "-o", "/proc/self/x.mcap"],
         "is under /proc"),
        (["capture", "position", "--sample", "sponges", "-o", out],
         "kept.mcap already exists; pass --force to overwrite it"),
    ]
    for argv, match in cases:
        p, took = _real(tmp_path, *argv)
        assert p.returncode == 2, (argv, p.stdout, p.stderr)
        assert p.stderr.count("\n") == 1 and match in p.stderr, (argv, p.stderr)
        assert "Traceback" not in p.stderr
        assert took < 30, (argv, took)
    assert out.read_bytes() == SENTINEL
    assert not (tmp_path / "m.mcap").exists() and not (tmp_path / "l.mcap").exists()

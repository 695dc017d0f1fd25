"""The ``hil`` command itself: --version and -v anywhere, plain-text --help of every
subcommand (no reST markup), ``report --json``."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tools import main as hil_main
from tools.main import build_parser, main, split_global_options, version_text
from tools.plainhelp import plain_text

ROOT = Path(__file__).resolve().parent.parent
# what reST leaves in a terminal: ``literal``, :role:`x`, "Examples::", `interpreted`
REST = re.compile(r"``|:[a-z]+:`|::\s*$|(?<![\w'])`[^`'\n]+`(?!')", re.M)


def all_parsers():
    """(command path, parser) of the top level, every subcommand and every sub-action."""
    out = []

    def walk(path, p):
        out.append((path, p))
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sp in a.choices.items():
                    walk(f"{path} {name}", sp)

    walk("hil", build_parser())
    return out


def test_every_subcommand_is_registered():
    names = {p.split()[1] for p, _ in all_parsers() if len(p.split()) == 2}
    assert names == set(hil_main.SUBCOMMANDS)


@pytest.mark.parametrize("path,parser", all_parsers(), ids=lambda x: x if isinstance(x, str)
                         else "")
def test_help_is_plain_text(path, parser):
    text = parser.format_help()
    found = REST.findall(text)
    assert not found, f"{path} --help shows reST markup {found}:\n{text}"
    assert text.startswith(f"usage: {path}")


def test_every_subcommand_help_has_examples():
    for path, p in all_parsers():
        if len(path.split()) == 2:
            assert re.search(r"(?im)^examples?:", p.format_help()), path


def test_plain_text_strips_the_markup_the_docstrings_use():
    src = ("Run ``hil sim-amp`` (see :class:`~hil.runtime.simamp.SimAmpProcess`), then "
           "`the docs <docs/drivers.md>`_.\n\nExamples::\n\n    hil sim-amp --serve slcan\n")
    assert plain_text(src) == ("Run hil sim-amp (see SimAmpProcess), then the docs.\n\n"
                               "Examples:\n\n    hil sim-amp --serve slcan\n")


@pytest.mark.parametrize("argv", [["--version"], ["capture", "--version"],
                                  ["params", "get", "--version"]])
def test_version_before_and_after_the_subcommand(argv, capsys):
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.strip() == version_text() and re.fullmatch(r"hil \d+\.\d+\.\d+ \(wire protocol "
                                                          r"\d+\.\d+\)", out.strip())


def test_global_options_are_taken_wherever_they_stand():
    rest, o = split_global_options(["-v", "capture", "position", "-vv", "--debug", "-o", "x"])
    assert rest == ["capture", "position", "-o", "x"]
    assert o == {"verbose": 3, "debug": True, "version": False}
    # after "--" nothing is taken
    assert split_global_options(["report", "--", "-v"])[0] == ["report", "--", "-v"]


def test_version_of_the_installed_command():
    out = subprocess.run([sys.executable, "-m", "tools.main", "report", "--version"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == version_text()


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_report_json_and_link_health(tmp_path, capsys):
    sched = ROOT / "tests" / "data" / "scheduler-lenient.toml"
    safety = ROOT / "tests" / "data" / "safety-lenient-link.toml"
    f = tmp_path / "a.mcap"
    assert main(["capture", "position", "--sample", "balloons", "--link", "virtual",
                 "--rate-hz", "1000", "--duration-s", "0.5", "--scheduler", str(sched),
                 "--safety", str(safety), "--watchdog-ms", "500", "-o", str(f)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^link: fresh \d+\.\d\d% of 500 ticks, missing \d+, late \d+", out, re.M)
    sim = tmp_path / "s.mcap"
    assert main(["capture", "position", "--sample", "balloons", "--duration-s", "0.5",
                 "-o", str(sim)]) == 0
    capsys.readouterr()
    assert main(["report", str(f), str(sim), "--json", "--no-figures"]) == 0
    doc = json.loads(capsys.readouterr().out)
    a, s = doc["files"]
    assert a["n_samples"] == 500 and a["stop_reason"] == "completed" and a["rate_hz"] == 1000
    assert a["rmse"]["quantity"] == "position" and a["rmse"]["unit"] == "rad"
    assert a["rmse"]["rmse_measured"] == pytest.approx(a["rmse_stored"], rel=1e-12)
    h = a["link_health"]
    assert h["ticks"] == 500 and 0 <= h["not_fresh"] <= 500
    assert h["fresh_pct"] == pytest.approx(100 * (500 - h["not_fresh"]) / 500)
    assert set(h) >= {"missing", "late", "duplicates", "bad_frames", "overruns", "recorder_drops"}
    assert s["link_health"] is None and s["link"] == "sim-direct"
    # the text report has the same line
    assert main(["report", str(f), "--no-figures"]) == 0
    assert "  link: fresh " in capsys.readouterr().out

"""The studies run as ``python -m hil.experiments.NAME`` (docs name their commands) and the
scripts of bench/: every
option is checked when parsed, and a bad value, an unknown setting, a wrong file or an
unwritable output ends in one ``error:`` line and exit 2 (1 for a system error), never a
traceback and never a silently ignored setting.

Property tests run the parsers in-process (they return before any simulation); the named
cases at the end run as real processes.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _argtype_strategies import inside, outside
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.control.config import EstimatorConfig, load_gains, with_estimator
from hil.errors import UsageError
from hil.experiments import (
    error_budget,
    estimator_study,
    excitation_study,
    excitation_table,
    identifiability,
    reconvergence,
)
from hil.experiments.study_cli import SEED_MAX, comma_choices, estimator_setting, seed_pairs
from hil.sim.samples import load_samples

ROOT = Path(__file__).resolve().parent.parent


def _bench(path: Path):
    spec = importlib.util.spec_from_file_location(f"bench_{path.stem}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


BENCH_WITH_OPTIONS = sorted(p for p in (ROOT / "bench").glob("*.py") if "add_argument" in p.read_text())
STUDIES = {"reconvergence": reconvergence, "estimator_study": estimator_study, "error_budget": error_budget,
           "excitation_table": excitation_table, "excitation_study": excitation_study,
           "identifiability": identifiability,
           **{f"bench/{p.name}": _bench(p) for p in BENCH_WITH_OPTIONS}}


def _options(name):
    for action in STUDIES[name].build_parser()._actions:
        if action.option_strings and getattr(action.type, "bounds", None) is not None:
            yield name, action.option_strings[-1], action


BOUNDED = [o for name in STUDIES for o in _options(name)]


def test_every_numeric_option_of_every_study_is_bounded():
    assert len(BENCH_WITH_OPTIONS) >= 10, BENCH_WITH_OPTIONS
    for name, mod in STUDIES.items():
        for action in mod.build_parser()._actions:
            assert action.type not in (int, float), (name, action.option_strings)
    assert {(n, o) for n, o, _ in BOUNDED} >= {
        ("reconvergence", "--rate-hz"), ("reconvergence", "--duration-s"), ("estimator_study", "--rows"),
        ("estimator_study", "--sample-seed"), ("error_budget", "--contact"), ("excitation_table", "--random-rows"),
        ("excitation_table", "--rate-hz"), ("excitation_study", "--rate-hz"), ("bench/bench_control.py", "--ticks"),
        ("bench/bench_reproduce.py", "--runs"), ("bench/bench_scheduler.py", "--rates")}


@pytest.mark.parametrize(("name", "option", "action"), BOUNDED, ids=[f"{n} {o}" for n, o, _ in BOUNDED])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_out_of_range_is_one_line_and_exit_2(capfd, name, option, action, data):
    value = data.draw(outside(action.type), label="value")
    t0 = time.monotonic()
    with pytest.raises(SystemExit) as exc:
        STUDIES[name].build_parser().parse_args([f"{option}={value}"])
    err = capfd.readouterr().err
    assert exc.value.code == 2
    assert err.count("\n") == 1 and err.startswith(f"error: argument {option}"), err
    assert time.monotonic() - t0 < 15.0   # a hang guard: parsing takes milliseconds


@pytest.mark.parametrize(("name", "option", "action"), BOUNDED, ids=[f"{n} {o}" for n, o, _ in BOUNDED])
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_in_range_parses_to_the_number(name, option, action, data):
    value = data.draw(inside(action.type), label="value")
    args = STUDIES[name].build_parser().parse_args([f"{option}={value!r}"])
    assert getattr(args, action.dest) == ([value] if action.nargs == "+" else value)


FIELDS = sorted(set(EstimatorConfig.model_fields) - {"method"})
VALUES = st.one_of(st.floats(allow_nan=False, allow_infinity=False).map(repr), st.integers().map(str),
                   st.sampled_from(["true", "false", '"contact"', "nan", "inf", "-1", "0", "1e9", "[1, 2]"]),
                   st.text(max_size=8))


@settings(max_examples=300, deadline=None)
@given(key=st.one_of(st.sampled_from(FIELDS), st.text(max_size=12)), value=VALUES)
def test_an_estimator_setting_is_accepted_only_if_the_config_accepts_it(key, value):
    try:
        k, v = estimator_setting(f"{key}={value}")
    except argparse.ArgumentTypeError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    # accepted: it names a real setting and the gains validate with it, so it is what the run uses
    assert k == key.strip() and k in FIELDS
    assert getattr(with_estimator(load_gains(), None, **{k: v}).estimator, k) == v


@settings(max_examples=200, deadline=None)
@given(items=st.lists(st.one_of(st.sampled_from(list(load_samples())), st.text(max_size=6)), max_size=4))
def test_sample_lists_name_only_known_samples(items):
    parse = comma_choices(load_samples(), "samples")
    text = ",".join(items)
    try:
        got = parse(text)
    except argparse.ArgumentTypeError:
        assert not items or any(s.strip() not in load_samples() for s in items)
        return
    assert got and set(got) == {s.strip() for s in items} <= set(load_samples())


@settings(max_examples=200, deadline=None)
@given(text=st.text(alphabet="0123456789:,-x ", max_size=14))
def test_seed_pairs_are_pairs_of_seeds_or_refused(text):
    try:
        pairs = seed_pairs(text)
    except argparse.ArgumentTypeError:
        return
    assert pairs and all(len(p) == 2 and all(0 <= v <= SEED_MAX for v in p) for p in pairs)


JSON = st.recursive(st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=False)
                    | st.text(max_size=8),
                    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
                    max_leaves=12)
ROW = {"scale": 0.001, "experiment": "force", "set": "table2", "k_error_median": 0.01, "k_error_worst": 0.05,
       "k_within_5pct": 1.0, "d_error_median": 0.2, "d_error_worst": 1.5, "rmse_proposed_mean": 0.012,
       "reduction_median": -0.9, "reduction_worst": -0.8, "success_proposed": 1.0}


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_excitation_table_json_is_read_or_refused_in_one_line(tmp_path, data):
    f = tmp_path / "t.json"
    if data.draw(st.booleans(), label="a row with one field changed"):
        row = dict(ROW)
        row[data.draw(st.sampled_from(sorted(row)), label="key")] = data.draw(JSON, label="value")
        doc = [row]
    else:
        doc = data.draw(JSON, label="document")
    f.write_text(json.dumps(doc))
    try:
        rows = excitation_table.read_rows(f)
    except UsageError as exc:
        assert str(exc).startswith(f"{f}: not an excitation_table.json") and "\n" not in str(exc)
        return
    assert rows == doc


def test_a_good_excitation_table_json_gives_its_table(tmp_path):
    f = tmp_path / "t.json"
    f.write_text(json.dumps([ROW]))
    assert excitation_table.markdown(excitation_table.read_rows(f)).splitlines()[-1] == (
        "| 0.001 | force | table2 | 1.0 / 5.0 | 100.0% | 20.0 / 150.0 | 0.0120 | +90.0% / +80.0% | 100.0% |")


def test_the_estimator_study_runs_the_settings_it_was_given(monkeypatch):
    """--set reaches the study's gains validated: before, a model_copy took any key (a typo was ignored)."""
    monkeypatch.setitem(estimator_study.ESTIMATOR_SETTINGS, "contact_window_s", 0.2)
    g = estimator_study._scaled(load_gains(), 0.01, "contact")
    assert g.estimator.contact_window_s == 0.2 and g.estimator.method == "contact" and g.excitation.scale == 0.01
    monkeypatch.setitem(estimator_study.ESTIMATOR_SETTINGS, "contact_windw_s", 0.2)
    with pytest.raises(UsageError, match="contact_windw_s"):
        estimator_study._scaled(load_gains(), 0.01, "contact")


@pytest.mark.parametrize("module, args, message", [
    ("reconvergence", ["--samples", "nope"],
     "error: argument --samples: unknown samples 'nope'; known: balloons, puffs, sponges, vinyl_balls, "
     "soft_springs, hard_springs, erasers, wood_blocks (see 'python -m hil.experiments.reconvergence --help')"),
    ("reconvergence", ["--set", "contact_window_s=abc"],
     "error: argument --set: contact_window_s: 'abc' is not a TOML value (a number, true or false, or a quoted "
     "string) (see 'python -m hil.experiments.reconvergence --help')"),
    ("reconvergence", ["--set", "contact_window_s=-1"],
     "error: argument --set: contact_window_s = -1: Input should be greater than 0, got -1 "
     "(see 'python -m hil.experiments.reconvergence --help')"),
    ("reconvergence", ["--estimators", "contact", "--cycles", "force", "--samples", "balloons", "--duration-s", "0.05"],
     "error: force cycle on balloons: no contact of at least 100 ms in 0.05 s"),
    ("estimator_study", ["--set", "bogus=1"],
     "error: argument --set: 'bogus' is not an [estimator] setting (configs/gains.toml) "
     "(see 'python -m hil.experiments.estimator_study --help')"),
    ("estimator_study", ["--json", "/nonexistent/dir/x.json"],
     "error: argument --json: directory /nonexistent/dir does not exist "
     "(see 'python -m hil.experiments.estimator_study --help')"),
    ("estimator_study", ["--gains", "/nonexistent/gains.toml"], "error: /nonexistent/gains.toml: no such config file"),
    ("identifiability", ["--scale", "2"], "error: argument --scale: must be a finite number >= 0 and <= 1, got '2' "
     "(see 'python -m hil.experiments.identifiability --help')"),
    ("identifiability", ["--set", "quad_ridge_fade_s=-1"],
     "error: argument --set: quad_ridge_fade_s = -1: Input should be greater than or equal to 0, got -1 "
     "(see 'python -m hil.experiments.identifiability --help')"),
    ("excitation_table", ["--scales", "0.001,abc"],
     "error: argument --scales: each must be a finite number >= 0 and <= 1, got 'abc' "
     "(see 'python -m hil.experiments.excitation_table --help')"),
    ("excitation_table", ["--from-json", "/nonexistent/t.json"],
     "error: /nonexistent/t.json: No such file or directory"),
    ("bench/same_results.py", ["/nonexistent", "/tmp"],
     "error: /nonexistent: not a hil reproduce --out directory (no results.json)"),
    ("bench/bench_links.py", ["--links", "slcan,nope"], "error: argument --links: unknown links 'nope'; known: "
     "virtual, slcan, socketcand, serial (see 'bench/bench_links.py --help')"),
])
def test_named_cases_in_real_processes(module, args, message):
    cmd = [str(ROOT / module)] if module.startswith("bench/") else ["-m", f"hil.experiments.{module}"]
    p = subprocess.run([sys.executable, *cmd, *args], capture_output=True, text=True, timeout=300)
    assert p.returncode in (1, 2), p
    assert p.stderr.splitlines() == [message]


def test_a_study_ends_as_the_tool_does(capsys, monkeypatch):
    """run_study: the tool's exit policy (hil.errors.exit_status), plus a system error as exit 1."""
    from hil.experiments.study_cli import run_study

    monkeypatch.delenv("HIL_DEBUG", raising=False)

    def missing():
        open("/nonexistent/x.json")

    cases = [(lambda: None, 0, ""), (lambda: 5, 5, ""),
             (lambda: (_ for _ in ()).throw(UsageError("bad")), 2, "error: bad\n"),
             (missing, 1, "error: /nonexistent/x.json: No such file or directory\n"),
             (lambda: 1 / 0, 3, "error: internal error: ZeroDivisionError: division by zero "
                                "(a bug; set HIL_DEBUG=1 for the traceback)\n")]
    for body, code, err in cases:
        assert run_study(body) == code
        assert capsys.readouterr().err == err
    monkeypatch.setenv("HIL_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        run_study(lambda: 1 / 0)

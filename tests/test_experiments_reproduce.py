"""The reproduction harness: plan counts, seeds, agreement with a hand-run trial, determinism
across jobs, repeats, JSON round trip, user samples files, and bad input before any trial.

Quick runs use 2 s at 2 kHz (under a second a run); one slow test runs the full default
reproduction (10 s at 10 kHz) and checks the issue's must-show numbers.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace

import numpy as np
import pytest

from hil.control.commands import paper_force_command, paper_position_command
from hil.control.method import Controller, ControlMode
from hil.errors import UsageError
from hil.experiments import reproduce as rp
from hil.experiments.patterns import PATTERNS
from hil.experiments.reproduce import worker
from hil.experiments.results import read_results, write_results
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper

QUICK = rp.ReproduceConfig(rate_hz=2000.0, duration_s=2.0, jobs=1)


@pytest.fixture(scope="module")
def quick():
    return rp.run(QUICK)


def test_plan_has_the_papers_counts():
    p = rp.plan(rp.ReproduceConfig())
    for e in ("position", "force"):
        trials = [t for t in p.replays if t.experiment == e]
        assert sum(t.method != "proposed" for t in trials) == 32
        assert sum(t.method == "proposed" for t in trials) == 16
        # every sample 1-6 is A or B of some pattern: six demonstrations, each recorded once
        assert sorted(d.sample_number for d in p.demos if d.experiment == e) == [1, 2, 3, 4, 5, 6]
    seeds = [t.seed for t in p.replays] + [d.seed for d in p.demos]
    assert len(set(seeds)) == len(seeds) == 96 + 12
    assert rp.trial_seed(3, "force", 2, 4, 5, "proposed") == 3 * 10**8 + ((((1000 + 2) * 10 + 4) * 100 + 5) * 10 + 3)
    p3 = rp.plan(rp.ReproduceConfig(repeats=3, experiments=("force",), patterns=(PATTERNS[2],)))
    assert len(p3.replays) == 3 * 12 and len(p3.demos) == 3 * 2
    assert len({t.seed for t in p3.replays}) == 36


def test_quick_run_shows_the_method_and_is_physical(quick):
    assert len(quick.trials) == 96 and len(quick.demos) == 12
    for e, ceiling in (("position", 1.5), ("force", 0.5)):
        for basis in ("truth", "measured"):
            s = quick.summary[e][basis]
            assert set(s["patterns"]) == {"1", "2", "3", "4"}
            for c in s["patterns"].values():
                assert c["n_mrs"] == 8 and c["n_proposed"] == 4
                assert c["mean_proposed"] < 0.5 * c["mean_mrs"], (e, basis, c)
                assert c["p"] < 0.05, (e, basis, c)
            assert s["all"]["n_mrs"] == 32 and s["all"]["reduction"] > 0.7
        for t in (t for t in quick.trials if t.experiment == e):
            assert 0 < t.rmse_true < ceiling and 0 < t.rmse_measured < ceiling
            assert (t.alpha_a_mean == 1.0) == (t.method != "proposed")
            if t.method == "proposed":
                assert t.est_ok_fraction > 0.8
    assert quick.timing["steps"] == 108 * 4000 and quick.timing["ns_per_step"] > 0


def test_harness_trial_equals_a_trial_run_by_hand(quick, gains, plant_cfg, samples):
    """Pattern 1 of the force experiment, sample 3 (vinyl balls), proposed method: rebuild it by hand."""
    rate, dur = QUICK.rate_hz, QUICK.duration_s
    fc = paper_force_command(rate, dur)

    def demo(name, number):
        seed = rp.trial_seed(0, "force", 0, 0, number, "demo")
        r = run_direct(Controller(gains, rate, ControlMode.FORCE, force_cmd_nm=fc),
                       SimulatedGripper(plant_cfg, samples[name], 1 / rate, seed=seed))
        return r.demonstration("force")

    a, b = demo("balloons", 1), demo("wood_blocks", 6)
    r = run_direct(Controller(gains, rate, ControlMode.ADAPTIVE, demo_a=a, demo_b=b),
                   SimulatedGripper(plant_cfg, samples["vinyl_balls"], 1 / rate,
                                    seed=rp.trial_seed(0, "force", 0, 1, 3, "proposed")),
                   reference_force_nm=fc)
    rec = next(t for t in quick.trials if (t.experiment, t.pattern, t.sample_number, t.method)
               == ("force", 1, 3, "proposed"))
    assert (rec.sample, rec.demo_a, rec.demo_b) == ("vinyl_balls", "balloons", "wood_blocks")
    assert rec.rmse_true == r.rmse_force_true_nm
    assert rec.rmse_measured == r.rmse_force_measured_nm
    # and the position experiment's MRS-B on sample 2 replays hard springs' recording against eq. (19)
    xc = paper_position_command(rate, dur)
    d6 = run_direct(Controller(gains, rate, ControlMode.POSITION, position_cmd_rad=xc),
                    SimulatedGripper(plant_cfg, samples["hard_springs"], 1 / rate,
                                     seed=rp.trial_seed(0, "position", 0, 0, 6, "demo"))).demonstration("position")
    r2 = run_direct(Controller(gains, rate, ControlMode.MRS, demo_a=d6),
                    SimulatedGripper(plant_cfg, samples["puffs"], 1 / rate,
                                     seed=rp.trial_seed(0, "position", 0, 1, 2, "mrs-b")),
                    reference_position_rad=xc)
    rec2 = next(t for t in quick.trials if (t.experiment, t.pattern, t.sample_number, t.method)
                == ("position", 1, 2, "mrs-b"))
    assert rec2.rmse_true == r2.rmse_position_true_rad and rec2.demo_b is None


@pytest.mark.timeout(120)
def test_two_jobs_give_the_same_numbers_as_one(quick):
    two = rp.run(replace(QUICK, jobs=2))
    assert two.timing["jobs"] == 2
    assert [(t.experiment, t.pattern, t.sample_number, t.method, t.rmse_true, t.rmse_measured)
            for t in two.trials] == [
        (t.experiment, t.pattern, t.sample_number, t.method, t.rmse_true, t.rmse_measured) for t in quick.trials]


def test_repeats_are_independent_draws():
    calls = []
    r = rp.run(replace(QUICK, repeats=2, experiments=("position",), patterns=(PATTERNS[3],)),
               progress=lambda done, total: calls.append((done, total)))
    assert len(r.trials) == 24 and len(r.demos) == 4
    assert calls == [(k, 28) for k in range(29)]   # 0, then one call per finished task
    by = {(t.sample_number, t.method, t.repeat): t for t in r.trials}
    for (sn, m, rep), t in by.items():
        if rep == 1:
            t0 = by[(sn, m, 0)]
            assert t.seed != t0.seed and t.rmse_true != t0.rmse_true
            assert t.rmse_true == pytest.approx(t0.rmse_true, rel=0.3)   # same experiment, other noise
    assert r.summary["position"]["truth"]["patterns"]["3"]["n_proposed"] == 8


def test_json_round_trip(quick, tmp_path):
    path = tmp_path / "r.json"
    write_results(path, quick, [quick])
    main, sweep = read_results(path)
    assert main.trials == quick.trials and len(sweep) == 1
    assert main.summary == quick.summary and main.meta == quick.meta
    path.write_text('{"format": "other"}')
    with pytest.raises(UsageError, match="not a hil-reproduce-results v2 file"):
        read_results(path)


def _other_stiffness_file(path):
    """Six position and six force samples, stiffer and softer than Table 2's."""
    ks = [0.8, 1.1, 1.6, 2.4, 3.5, 5.0, 7.5, 20.0]
    rows = {"position": [1, 2, 3, 4, 5, 6, None, None], "force": [1, None, 2, 3, None, 4, 5, 6]}
    text = ""
    for i, k in enumerate(ks):
        text += (f"[samples.m{i}]\nlabel = \"Material {i}\"\nstiffness_at_ref_nm_per_rad = {k}\n"
                 f"hardening_per_rad = 0.6\ndamping_nms_per_rad = 0.004\n")
        for e in ("position", "force"):
            if rows[e][i] is not None:
                text += f"{e}_number = {rows[e][i]}\n"
        text += "\n"
    path.write_text(text)
    return path


def test_user_samples_file_runs_unchanged(tmp_path):
    path = _other_stiffness_file(tmp_path / "mine.toml")
    r = rp.run(replace(QUICK, samples_path=path))
    assert r.meta["samples_file"] == str(path)
    assert r.meta["pattern_samples"]["force:1"] == {"a": "m0", "b": "m7", "c": ["m2", "m3", "m5", "m6"]}
    assert {t.sample for t in r.trials if t.experiment == "position"} == {f"m{i}" for i in range(6)}
    for e in ("position", "force"):
        assert r.overall(e)["reduction"] > 0.5
        assert all(math.isfinite(t.rmse_true) for t in r.trials)


def test_bad_input_fails_before_any_trial(tmp_path, monkeypatch):
    def boom(*_a, **_k):
        raise AssertionError("a trial ran")

    monkeypatch.setattr(worker, "warm_up", boom)
    monkeypatch.setattr(worker, "run_demo", boom)
    short = tmp_path / "short.toml"
    short.write_text("".join(
        f"[samples.s{n}]\nlabel = \"S{n}\"\nstiffness_at_ref_nm_per_rad = {n}.0\nhardening_per_rad = 0.1\n"
        f"damping_nms_per_rad = 0.001\nposition_number = {n}\nforce_number = {n}\n\n" for n in range(1, 6)))
    with pytest.raises(UsageError) as exc:
        rp.run(replace(QUICK, samples_path=short, experiments=("force",), patterns=(PATTERNS[4],)))
    assert str(exc.value) == (
        f"pattern 4 (samples 5 and 6, the two hard samples) needs force samples 1-6; "
        f"{short} numbers 1, 2, 3, 4, 5 (force_number), missing 6"
    )
    with pytest.raises(UsageError) as exc:
        rp.run(replace(QUICK, experiments=("torque",)))
    assert str(exc.value) == ("unknown experiment 'torque': choose from position, force, position-cycle, "
                              "force-cycle, object-swap")
    with pytest.raises(UsageError) as exc:
        rp.run(replace(QUICK, keep_logs=(("position", 1, 6, "proposed"),)))
    assert str(exc.value) == (
        "trial 1:6:proposed: sample 6 is not replayed on in pattern 1 of the position experiment "
        "(its samples C are 2, 3, 4, 5)")
    with pytest.raises(UsageError) as exc:
        rp.run(replace(QUICK, repeats=0))
    assert str(exc.value) == "repeats 0: must be >= 1 and <= 1000"


def test_kept_log_is_the_trial(quick):
    r = rp.run(replace(QUICK, experiments=("position",), patterns=(PATTERNS[2],),
                       keep_logs=(("position", 2, 5, "mrs-a"),)))
    log = r.logs[("position", 2, 5, "mrs-a")]
    rec = next(t for t in r.trials if (t.pattern, t.sample_number, t.method) == (2, 5, "mrs-a"))
    ref = paper_position_command(QUICK.rate_hz, QUICK.duration_s)
    assert len(log) == 4000
    assert rec.rmse_true == pytest.approx(float(np.sqrt(np.mean((log["true_position_rad"] - ref) ** 2))), rel=1e-12)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_full_reproduction_meets_the_must_show_numbers():
    """10 s at 10 kHz, both experiments, default gains (robust alpha) and Table 2: >= 90%
    reduction on ground truth in both experiments (measured: 96% and 91%), p < 0.05 in every
    pattern and no proposed trial tripping a safety limit (the paper: 74% and 70%, 100% success)."""
    r = rp.run(rp.ReproduceConfig(jobs=os.cpu_count() or 1))
    assert len(r.trials) == 96
    for e in ("position", "force"):
        a = r.overall(e, "truth")
        assert a["reduction"] >= 0.90, (e, a)
        assert a["p"] < 0.05
        assert r.summary[e]["success"]["all"]["proposed"]["n_failed"] == 0
        for k, c in r.summary[e]["truth"]["patterns"].items():
            assert c["p"] < 0.05 and c["mean_proposed"] < c["mean_mrs"], (e, k, c)

"""The grasp-cycle experiments (hil.experiments.cycles): position-cycle, force-cycle and
object-swap through ``hil reproduce``, short trials (pattern 3, 2 kHz, 4 s: two grasps),
and the per-contact figures on logs whose answer is known."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil.control.commands import GraspCycle
from hil.experiments import cycles
from hil.experiments.trial import LOG_DTYPE
from tools.main import main

RATE_HZ = 2000.0
QUICK = ["--patterns", "3", "--rate-hz", "2000", "--duration-s", "4", "--jobs", "1"]
ALL = "position-cycle,force-cycle,object-swap"


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cycles")
    rc = main(["reproduce", "--out", str(out), "--experiment", ALL, *QUICK, "--estimator", "paper",
               "--trial", "position-cycle:3:5:proposed"])
    assert rc == 0
    return out, json.loads((out / "results.json").read_text())


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_cycle_experiments_results_keys_and_per_trial_fields(paper_run):
    out, doc = paper_run
    assert list(doc["summary"]) == ["position-cycle", "force-cycle", "object-swap"]
    for e, s in doc["summary"].items():
        assert {"truth", "measured", "success", "transitions"} <= set(s), e
        assert set(s["transitions"]) == {"mrs", "proposed"}
    assert set(doc["summary"]["object-swap"]["vs_unchanged"]) == {"patterns", "all"}
    assert doc["meta"]["estimator_method"] == "paper"
    # one cycle for the experiments and hil demo --cycle: GraspCycle's own (0.15 s ramps)
    assert cycles.EXPERIMENT_CYCLE == GraspCycle()
    assert doc["meta"]["cycle"] == cycles.cycle_meta(GraspCycle())
    assert doc["meta"]["cycle"]["ramp_s"] == 0.15
    # 4 samples C x 3 methods per cycle experiment; object-swap 4 swap orders + the layered object
    n = {e: sum(t["experiment"] == e for t in doc["trials"]) for e in doc["summary"]}
    assert n == {"position-cycle": 12, "force-cycle": 12, "object-swap": 15}
    for t in doc["trials"]:
        assert t["estimator"] == "paper"
        assert t["contacts"] == 2, (t["experiment"], t["sample"])   # 4 s of the cycle: two grasps
        assert len(t["reconvergence_s"]) == len(t["events"])
        assert len(t["peak_force_error_50ms_nm"]) == t["contacts"]
    # the demonstrations of object-swap are position-cycle's, not recorded twice
    assert sorted({d["experiment"] for d in doc["demonstrations"]}) == ["force-cycle", "position-cycle"]
    assert (out / "fig_position-cycle_truth.png").stat().st_size > 10_000
    assert (out / "trial_position-cycle_p3_s5_proposed.png").stat().st_size > 10_000
    z = np.load(out / "trial_position-cycle_p3_s5_proposed.npz")
    # the trial starts open (-0.15 rad) and touches twice
    assert z["true_position_rad"][0] == pytest.approx(-0.15, abs=1e-6)
    assert np.count_nonzero(np.diff((z["true_in_contact"] > 0.5).astype(int)) == 1) >= 2


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_cycle_experiments_reduce_the_error_and_the_paper_window_takes_about_100_ms(paper_run):
    _, doc = paper_run
    for e in ("position-cycle", "force-cycle", "object-swap"):
        a = doc["summary"][e]["truth"]["all"]
        # measured: position-cycle -89%, force-cycle -97%, object-swap -89% (pattern 3, 2 kHz, 4 s,
        # 0.15 s ramps; no proposed trial trips: the release of hard springs is inside the 4 s)
        assert a["reduction"] > 0.6, e
        assert a["p"] < 0.05, e
        assert doc["summary"][e]["success"]["all"]["proposed"]["n_failed"] == 0, e
        tr = doc["summary"][e]["transitions"]["proposed"]
        # the paper's 0.1 s window mixes free-space samples for ~100 ms: measured medians 92-93 ms
        assert 0.05 < tr["reconvergence_median_s"] < 0.2, e
        # measured: peak |true force - force command| in the first 50 ms at most 0.077 N m
        assert 0.0 < tr["peak_force_error_50ms_max_nm"] < 0.25, e
    vs = doc["summary"]["object-swap"]["vs_unchanged"]["all"]
    # measured: swapped +1.6%, layered -8.3% against the same pattern's unchanged objects
    assert abs(vs["swap_vs_unchanged"]) < 0.25
    assert vs["swap_mrs_mean"] > 3 * vs["swap_proposed_mean"]
    swaps = [t for t in doc["trials"] if t["experiment"] == "object-swap"]
    for t in swaps:
        if t["sample_number"] == cycles.LAYERED_NUMBER:
            assert "step" in t["events"]           # the hard core reached inside each grasp
        else:
            seq = t["sample"].split(">")
            assert len(seq) == 5 and seq[0] != seq[1]   # one sample per grasp of the 10 s cycle


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_contact_estimator_reconverges_faster_than_the_paper_window(paper_run, tmp_path):
    _, paper = paper_run
    out = tmp_path / "contact"
    assert main(["reproduce", "--out", str(out), "--experiment", "position-cycle", *QUICK, "--estimator",
                 "contact", "--no-figures"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert {t["estimator"] for t in doc["trials"]} == {"contact"}
    p = paper["summary"]["position-cycle"]["transitions"]["proposed"]["reconvergence_median_s"]
    c = doc["summary"]["position-cycle"]["transitions"]["proposed"]["reconvergence_median_s"]
    assert c < p
    # MRS trials do not use the estimate: the same RMSE with either estimator (same seeds)
    mrs_p = sorted(t["rmse_true"] for t in paper["trials"] if t["experiment"] == "position-cycle"
                   and t["method"] != "proposed")
    mrs_c = sorted(t["rmse_true"] for t in doc["trials"] if t["method"] != "proposed")
    assert mrs_p == pytest.approx(mrs_c, rel=1e-12)


def test_bad_experiment_and_estimator_one_line_exit_2(tmp_path, capsys):
    for args, msg in ((["--experiment", "position,cycles"], "unknown experiment 'cycles'"),
                      (["--experiment", "position-cycle", "--estimator", "kalman"], "estimator 'kalman'"),
                      (["--experiment", "position-cycle", "--rate-hz", "1000"], "below 1500 Hz"),
                      (["--experiment", "object-swap", "--trial", "3:balloons:proposed"], "go by number"),
                      (["--experiment", "position", "--release-ramp-s", "0.3"], "select position-cycle")):
        out = tmp_path / "x"
        assert main(["reproduce", "--out", str(out), *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and msg in err[0], err
        assert not out.exists()


def _log(n: int) -> np.ndarray:
    return np.zeros(n, LOG_DTYPE)


def test_reconvergence_on_a_known_log():
    rate = 1000.0
    log = _log(2000)
    contact = slice(500, 1500)
    log["true_in_contact"][contact] = 1.0
    log["true_in_contact"][1530:1535] = 1.0        # a 5 ms bounce 30 ms after release: not a contact
    log["true_in_contact"][505:507] = 0.0          # a 2 ms lift just after the touch: the same contact
    log["true_stiffness_nm_per_rad"][contact] = 2.0
    log["true_stiffness_nm_per_rad"][1000:1500] = 5.0   # a step inside the contact
    log["true_stiffness_nm_per_rad"][505:507] = 0.0    # no tangent while lifted: not a step either
    log["est_ok"][:] = 1.0
    log["est_k"][:] = 0.0
    log["est_k"][540:1000] = 2.1      # within 10% from 40 ms after the touch
    log["est_k"][560:565] = 2.5       # ... but out again at 60-65 ms: settles at 65 ms
    log["est_k"][1000:1500] = 4.0     # never within 10% of 5 after the step
    log["est_k"][1012:1500] = 5.2     # ... from 12 ms on
    log["true_force_nm"][500:550] = 0.3
    log["f_cmd_nm"][500:550] = 0.1
    ev = cycles.events(log, rate)
    assert [(i, kind) for i, _, kind in ev] == [(500, "contact"), (1000, "step")]
    assert cycles.reconvergence_s(log, rate, ev) == [pytest.approx(0.065), pytest.approx(0.012)]
    m = cycles.transition_metrics(log, rate)
    assert m["contacts"] == 1 and m["reconverged"] == 2
    assert m["peak_force_error_50ms_nm"] == [pytest.approx(0.2)]
    log["est_ok"][1400:1500] = 0.0    # no valid estimate to the end of the contact: never settles
    assert cycles.reconvergence_s(log, rate, ev)[1] == pytest.approx(0.012)   # past the horizon (0.3 s)
    log["est_ok"][1100:1500] = 0.0
    assert cycles.reconvergence_s(log, rate, ev)[1] is None


def test_force_cycle_is_judged_over_the_holds():
    c = GraspCycle()
    m = cycles.force_hold_mask(1000.0, 10.0, c)
    t = np.arange(len(m)) / 1000.0
    # first hold: the closing ramp starts at 0.1 s, touches at 0.2 s, judged from 0.3 s to the
    # release ramp at 1.75 s; five holds in 10 s
    assert not m[t < 0.3].any() and m[(t >= 0.301) & (t < 1.75)].all() and not m[(t >= 1.75) & (t < 2.3)].any()
    assert np.count_nonzero(np.diff(m.astype(int)) == 1) == 5

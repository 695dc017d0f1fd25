"""The ``contact`` estimator (hil.estimation.contact): selectable, wired through the
controller's output record, restarts at detected contact and release."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.control.commands import GraspCycle, position_cycle_command
from hil.control.config import load_gains, with_estimator
from hil.control.method import Controller, ControlMode
from hil.estimation.impedance import ImpedanceEstimator
from hil.experiments.reconvergence import cycle_replay_log, reconvergence_s
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples

RATE_HZ = 10_000.0
G_RAD_S = 800.0


def _contact_kwargs(**over):
    es = load_gains().estimator.model_copy(update={"method": "contact", **over})
    return es.contact_settings()


def _synthetic(k_nm_per_rad: float, contact_at_s: float, n: int, v_rad_s: float = 1.0):
    """A finger closing at v_rad_s onto a linear spring at x = 0 (x < 0 free space); the RFOB
    force is the true force through Q(s), as hil.control.observers gives it."""
    t = np.arange(n) / RATE_HZ
    x = v_rad_s * (t - contact_at_s) + 0.005 * np.sin(2 * math.pi * 3 * (t - contact_at_s))
    f_true = np.where(x > 0, k_nm_per_rad * x, 0.0)
    a = math.exp(-G_RAD_S / RATE_HZ)
    f_rfob = np.empty(n)
    acc = 0.0
    for i in range(n):
        acc = a * acc + (1 - a) * f_true[i]
        f_rfob[i] = acc
    return x, f_rfob


def test_contact_method_restarts_at_contact_and_converges_within_20_ms():
    x, f = _synthetic(2.0, 0.05, 1500)
    est = ImpedanceEstimator(G_RAD_S, 0.1, 1 / RATE_HZ, 1e-9, "contact", **_contact_kwargs(separate_md=False))
    paper = ImpedanceEstimator(G_RAD_S, 0.1, 1 / RATE_HZ)
    k_c, k_p, flag = np.zeros(len(x)), np.zeros(len(x)), np.zeros(len(x))
    for i in range(len(x)):
        est.step(x[i], f[i])
        paper.step(x[i], f[i])
        k_c[i], k_p[i] = est.estimate[2], paper.estimate[2]
        flag[i] = est.buf.rec[0]["in_contact"]
    onset = int(np.argmax(x > 0))
    detected = int(np.argmax(flag > 0))
    # 0.01 N m at 2 N m/rad and 1 rad/s is 5 ms of penetration, plus the Q(s) lag (1.25 ms)
    assert 0.004 * RATE_HZ < detected - onset < 0.008 * RATE_HZ
    assert int(est.buf.rec[0]["restarts"]) == 1
    i20 = onset + int(0.02 * RATE_HZ)
    assert np.all(np.abs(k_c[i20:] / 2.0 - 1) < 0.05)      # measured: within 1% from 10 ms on
    assert abs(k_p[i20] / 2.0 - 1) > 0.3                   # the paper's window still mixes free space


def test_restart_keeps_the_samples_since_the_force_passed_onset_nm():
    """At the detected contact the window keeps its newest samples whose filtered force is above
    onset_nm (the touch began before contact_on_nm was crossed); with onset_nm = 0 it starts
    empty. Measured: detection 5.7 ms after the onset, 24 samples kept (the Q^2-filtered force
    passes 0.003 N m 2.3 ms before the detection), all of them in contact."""
    x, f = _synthetic(2.0, 0.05, 1500)
    onset = int(np.argmax(x > 0))
    kept = {}
    for onset_nm in (0.0, 0.003):
        est = ImpedanceEstimator(G_RAD_S, 0.1, 1 / RATE_HZ, 1e-9, "contact",
                                 **_contact_kwargs(separate_md=False, onset_nm=onset_nm))
        for i in range(len(x)):
            est.step(x[i], f[i])
            if est.buf.rec[0]["restarts"] == 1:
                kept[onset_nm] = (i, int(est.buf.rec[0]["count"]))
                break
    detected, n0 = kept[0.0]
    assert n0 == 1                          # only the detecting sample
    assert kept[0.003][0] == detected       # the detector itself is unchanged
    n = kept[0.003][1]
    assert 12 <= n <= 48
    assert detected - n + 1 > onset         # no free-space sample is kept


def test_controller_reports_contact_flag_and_restarts_in_the_output_record():
    rate = 10_000.0
    cycle = GraspCycle()
    pc = load_plant_config()
    pc = pc.model_copy(update={"plant": pc.plant.model_copy(update=cycle.simulated_plant())})
    g = load_gains()
    g = g.model_copy(update={"estimator": g.estimator.model_copy(update={"method": "contact"})})
    x = position_cycle_command(rate, 4.0, cycle)
    log = run_direct(Controller(g, rate, ControlMode.POSITION, position_cmd_rad=x),
                     SimulatedGripper(pc, load_samples()["sponges"], 1 / rate, seed=1)).log
    det = log["est_in_contact"] > 0.5
    true = log["true_in_contact"] > 0.5
    # two grasps in 4 s: two contact and two release edges, each a restart
    assert int(log["est_restart_count"][-1]) == 4
    assert np.count_nonzero(np.diff(det.astype(int)) == 1) == 2
    # the detector agrees with the truth except within a few ms of each edge
    assert np.count_nonzero(det != true) < 4 * 0.01 * rate


def _reconvergence_ms(method: str, sample: str, cycle: str, **settings) -> np.ndarray:
    g = with_estimator(load_gains(), method, **settings)
    rc = reconvergence_s(cycle_replay_log(g, sample, cycle), RATE_HZ)
    assert all(settled for _, settled in rc)
    return np.array([t for t, _ in rc]) * 1e3


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("sample", list(load_samples()))
def test_position_cycle_reconverges_within_20_ms_median_40_ms_worst(sample):
    """MRS replay of a position-cycle demonstration, every Table 2 sample: from the true contact
    onset until K stays within 10% of the true tangent (hil.experiments.cycles). Measured
    (python -m hil.experiments.reconvergence): median 3.3-12.0 ms, worst 13.1 ms (hard
    springs); the paper's window: median 90-153 ms."""
    t_ms = _reconvergence_ms("contact", sample, "position")
    assert len(t_ms) >= 1
    assert np.median(t_ms) <= 20.0
    assert t_ms.max() <= 40.0


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("sample", list(load_samples()))
def test_force_cycle_reconverges_within_20_ms_median_40_ms_worst(sample):
    """MRS replay of a force-cycle (FORCE_HANDOVER) demonstration, every Table 2 sample. Measured
    (python -m hil.experiments.reconvergence --cycles force), median / worst: balloons 10.2 / 28.8 ms,
    puffs 14.6 / 19.0, sponges 14.2 / 18.2, vinyl balls 11.2 / 11.5, soft springs 10.5 / 11.6, hard
    springs 12.7 / 16.0, erasers 10.1 / 10.6, wood blocks 12.3 / 12.9. Before the transient term,
    the actuation alignment and the late-edge hold (docs/control.md, item 8) wood blocks took
    32.9 / 42.0 ms; before the Coulomb term was taken on the window's own x'_f and the samples near
    standstill weighted down, balloons took 51.7 / 54.6 ms."""
    t_ms = _reconvergence_ms("contact", sample, "force")
    assert len(t_ms) == 5
    assert np.median(t_ms) <= 20.0
    assert t_ms.max() <= 40.0


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("sample", ["wood_blocks", "balloons"])
def test_the_force_cycle_targets_hold_over_other_noise_seeds(sample):
    """The two samples that missed longest, on plant-noise seed pairs other than the default,
    their 15 contacts pooled. Measured over 12 pairs (1:3 .. 23:24, 60 contacts): wood blocks
    12.2 / 13.0 ms, balloons 10.5 / 29.6 ms; per pair (5 contacts) the balloons' median is
    9.5-20.1 ms, over 20 on one pair (21:22, here)."""
    g = with_estimator(load_gains(), "contact")
    t_ms = []
    for demo_seed, replay_seed in [(5, 6), (11, 12), (21, 22)]:
        rc = reconvergence_s(cycle_replay_log(g, sample, "force", demo_seed=demo_seed, replay_seed=replay_seed),
                             RATE_HZ)
        assert all(ok for _, ok in rc) and len(rc) == 5
        t_ms += [t * 1e3 for t, _ in rc]
    assert np.median(t_ms) <= 20.0 and max(t_ms) <= 40.0, t_ms


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_transient_term_is_what_brings_wood_blocks_force_cycle_under_20_ms():
    """Without the filters' start-up transient in the fit (transient_term = false) the impact's
    samples, the only ones that move on a stiff sample pressed gently, pull K 30-70% low for the
    first 30-40 ms of every grasp: measured 37.5 38.2 35.6 35.2 37.9 ms."""
    assert np.median(_reconvergence_ms("contact", "wood_blocks", "force", transient_term=False)) >= 25.0


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_actuation_alignment_keeps_the_balloons_fast_closing_inside_10_percent():
    """Without the RFOB force aligned with the one period of actuation delay
    (actuation_delay_periods = 0) the balloons' second grasp sits just outside 10% through the
    fast closing after the hand-over: measured worst 48.8 ms against 28.8 ms."""
    assert _reconvergence_ms("contact", "balloons", "force", actuation_delay_periods=0).max() >= 40.0


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_weights_near_standstill_are_what_brings_the_balloons_force_cycle_under_20_ms():
    """The same replay with the weights off (friction_doubt_rad_s = 0; the Coulomb term still on
    x'_f): the balloons' estimate is again about 12% low through the fast closing after the
    hand-over's standstill (measured median 52.1 ms, worst 52.5 ms)."""
    t_ms = _reconvergence_ms("contact", "balloons", "force", friction_doubt_rad_s=0.0)
    assert np.median(t_ms) >= 40.0


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_paper_window_takes_about_100_ms_and_contact_beats_it_in_force_cycles():
    """The baseline's figure (paper window: median 90 ms on position cycles of hard springs,
    140 ms on force cycles of balloons) and the force cycle, where the contact estimator is
    faster than the paper's (balloons: measured 139.8 ms against 14.2 ms median; puffs 17.4 ms)."""
    assert 70.0 <= np.median(_reconvergence_ms("paper", "hard_springs", "position")) <= 130.0
    paper = np.median(_reconvergence_ms("paper", "balloons", "force"))
    contact = np.median(_reconvergence_ms("contact", "balloons", "force"))
    assert paper >= 100.0
    assert contact <= 0.2 * paper
    assert np.median(_reconvergence_ms("contact", "puffs", "force")) <= 20.0


def _layered_position_cycle(demo_sample: str | None = None, **settings):
    """MRS replay of a position-cycle demonstration (recorded on the layered object, or on
    ``demo_sample``) on the layered object (balloon skin over a hard-spring core,
    configs/samples/changing.toml): the log and its events."""
    from hil.experiments import cycles

    rate = RATE_HZ
    cycle = GraspCycle()
    pc = load_plant_config()
    pc = pc.model_copy(update={"plant": pc.plant.model_copy(update=cycle.simulated_plant())})
    sample = cycles.layered_samples()[cycles.LAYERED_SAMPLE]
    g = with_estimator(load_gains(), "contact", **settings)
    ctrl = Controller(g, rate, ControlMode.POSITION, position_cmd_rad=position_cycle_command(rate, 10.0, cycle))
    demo_on = sample if demo_sample is None else load_samples()[demo_sample]
    demo = run_direct(ctrl, SimulatedGripper(pc, demo_on, 1 / rate, seed=1)).demonstration("position")
    log = run_direct(Controller(g, rate, ControlMode.MRS, demo_a=demo),
                     SimulatedGripper(pc, sample, 1 / rate, seed=3)).log
    ev = cycles.events(log, rate)
    return log, ev, cycles.reconvergence_s(log, rate, ev)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_change_detector_restarts_at_the_layered_objects_core():
    """The residual change detector (step_nm + step_rel |f| for step_s) restarts the window when
    the finger reaches the core inside a grasp. Measured: the first step of each of the five
    grasps settles in 6.9-22.9 ms with the detector, 65-97 ms without (step_nm = 0); 20 restarts
    against the 10 contact/release edges."""
    rc_on = _layered_position_cycle()
    rc_off = _layered_position_cycle(step_nm=0.0)
    for (_, ev, rc), lo, hi in ((rc_on, 0.0, 0.045), (rc_off, 0.05, 0.3)):
        into_core = [r for n, (e, r) in enumerate(zip(ev, rc, strict=True))
                     if e[2] == "step" and ev[n - 1][2] == "contact"]
        assert len(into_core) == 5
        assert all(r is not None and lo <= r <= hi for r in into_core), into_core
    assert int(rc_on[0]["est_restart_count"][-1]) == 20
    assert int(rc_off[0]["est_restart_count"][-1]) == 10


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_change_detector_tests_a_run_against_the_fit_before_it():
    """Replaying hard springs' demonstration on the layered object, the last grasp's step into
    the core settles in 17.8 ms. Tested against the window's fit of each tick instead of the
    fit before the run's first sample, the residual never stays out for 2 ms (the fit, with the
    faded curvature prior of item 9, bends toward the core's samples as they come) and the step
    takes 145 ms (measured)."""
    _, ev, rc = _layered_position_cycle("hard_springs")
    steps = [r for (_, _, kind), r in zip(ev, rc, strict=True) if kind == "step"]
    assert len(steps) == 3
    assert all(r is not None and r <= 0.04 for r in steps), steps

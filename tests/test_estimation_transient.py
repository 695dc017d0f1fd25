"""Two parts of the contact estimator (hil.estimation.contact, docs/control.md item 8): the
filters' start-up transient fitted after a restart, and the RFOB force aligned with the
actuation delay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.control.config import load_gains
from hil.control.observers import make_observer, observer_step
from hil.estimation.impedance import ImpedanceEstimator
from hil.experiments.error_budget import lowpass

RATE_HZ = 10_000.0
G_RAD_S = 800.0
K_NM_PER_RAD = 13.0
D_NMS_PER_RAD = 0.01


def _estimator(**over) -> ImpedanceEstimator:
    # exact positions here (no encoder), no friction: only the part under test differs
    es = load_gains().estimator.model_copy(update={"method": "contact", "encoder_step_rad": 0.0,
                                                   "friction_doubt_rad_s": 0.0, **over})
    return ImpedanceEstimator(G_RAD_S, es.fit_window_s, 1 / RATE_HZ, es.min_relative_pivot, "contact",
                              **es.contact_settings())


def _impact(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A finger closing at 1.5 rad/s onto a stiff spring-damper at x = 0: it stops within ~1 ms
    (1.5 mrad) and then presses slowly (1 mrad at 50 Hz), as wood blocks do under force control.
    Returns the position and the RFOB's view of the force (the true force through Q(s))."""
    v0, w1, w2 = 1.5, 1000.0, 2 * math.pi * 50
    t = np.arange(n) / RATE_HZ
    tc = 0.01
    tau = np.maximum(t - tc, 0.0)
    x = np.where(t < tc, v0 * (t - tc),
                 v0 / w1 * (1 - np.exp(-w1 * tau)) + 0.001 * (1 - np.cos(w2 * tau)))
    v = np.where(t < tc, v0, v0 * np.exp(-w1 * tau) + 0.001 * w2 * np.sin(w2 * tau))
    f = np.where(x > 0, np.maximum(0.0, K_NM_PER_RAD * x + D_NMS_PER_RAD * v), 0.0)
    return x, lowpass(f, math.exp(-G_RAD_S / RATE_HZ))   # f starts at 0, as the RFOB's state


@pytest.mark.parametrize("term", [True, False])
def test_the_transient_term_takes_the_filters_memory_of_free_space_out_of_the_fit(term):
    """After the impact the Q(s)^2-filtered force and position still carry 5-10 ms of free space
    (f = 0 while K x + D x' < 0 there), which no choice of D, K, H fits; the impact's samples,
    the only ones that move, then pull K low. The term a^k absorbs most of it (one term: the
    filter has two states, but two free terms also absorbed the impact's real damping in the
    closed loop, docs/control.md item 8). Measured from 15 ms after the impact: K 0.9-3.4% low
    with the term, 7.4-20% low without it."""
    x, f = _impact(int(0.1 * RATE_HZ))
    est = _estimator(transient_term=term)
    k = np.zeros(len(x))
    for i in range(len(x)):
        est.step(float(x[i]), float(f[i]))
        k[i] = est.estimate[2]
    onset = int(np.argmax(x > 0))
    err = np.abs(k[onset + int(0.015 * RATE_HZ):] / K_NM_PER_RAD - 1)
    if term:
        assert err.max() < 0.045
    else:
        assert err.min() > 0.06


def test_the_transient_term_leaves_the_fit_once_its_samples_have_left_the_window():
    x, f = _impact(int(0.4 * RATE_HZ))
    est = _estimator()
    rec = est.buf.rec[0]
    active = np.zeros(len(x), dtype=bool)
    for i in range(len(x)):
        est.step(float(x[i]), float(f[i]))
        active[i] = rec["tr_active"] == 1
    onset = int(np.argmax(x > 0))
    # on at the detected contact, off once the window (0.15 s) has slid past the term's 1e-3
    # point (ln(1e3) / (g T) = 87 ticks after the restart)
    first = int(np.argmax(active))
    assert onset < first < onset + int(0.005 * RATE_HZ)
    last = first + int(np.argmin(active[first:]))
    assert abs((last - first) - (rec["n_window"] + rec["tr_drop"])) <= int(0.002 * RATE_HZ)
    assert not active[last:].any()
    assert rec["ts"] == rec["tg"] == 0.0            # exact zeros, not a remainder of sums
    assert abs(est.estimate[2] / K_NM_PER_RAD - 1) < 0.01


def test_the_alignment_gives_the_force_the_rfob_would_have_had_with_the_torque_that_acted():
    """With one period of actuation delay the torque that acted over the last period is the one
    before the RFOB's tau_prev. The RFOB is linear in the torque, so the estimator's aligned force
    must equal that of an RFOB fed the acting torque, to rounding."""
    rng = np.random.default_rng(7)
    n = 3000
    # a wandering torque command (N m), from 0 as a controller's (the estimator starts from 0 too)
    tau = np.concatenate([[0.0], np.cumsum(rng.normal(0.0, 0.002, n - 1))])
    vel = 0.3 * np.sin(np.arange(n) / 200.0)             # a velocity for the friction terms
    obs = load_gains().observer
    j = obs.nominal_inertia_kgm2 + obs.rfob_inertia_error_kgm2

    def rfob():
        return make_observer(j, G_RAD_S, 1 / RATE_HZ, obs.rfob_coulomb_friction_nm,
                             obs.rfob_viscous_friction_nms_per_rad, obs.friction_smoothing_rad_s)
    as_assumed, as_acted = rfob(), rfob()
    aligned = _estimator(actuation_delay_periods=1)
    unaligned = _estimator(actuation_delay_periods=0)
    reference = _estimator(actuation_delay_periods=0)
    d_aligned, d_unaligned = [], []
    for k in range(2, n):
        f_assumed = observer_step(as_assumed, tau[k - 1], vel[k])   # the controller's tau_prev
        f_acted = observer_step(as_acted, tau[k - 2], vel[k])       # what the plant moved under
        aligned.step(0.001 * k, f_assumed, 0.0, tau[k - 1])          # the RFOB's torque
        unaligned.step(0.001 * k, f_assumed, 0.0, tau[k - 1])
        reference.step(0.001 * k, f_acted, 0.0, 0.0)
        ref = reference.buf.rec[0]["ff"]
        d_aligned.append(aligned.buf.rec[0]["ff"] - ref)
        d_unaligned.append(unaligned.buf.rec[0]["ff"] - ref)
    assert np.max(np.abs(d_aligned)) < 1e-12
    assert np.max(np.abs(d_unaligned)) > 4e-4     # the torque's steps (2 mN m), through Q twice: measured 8e-4


def test_an_actuation_delay_other_than_0_or_1_is_refused():
    with pytest.raises(ValueError, match="actuation_delay_periods"):
        load_gains().estimator.model_validate({**load_gains().estimator.model_dump(), "actuation_delay_periods": 2})


def test_the_controller_gives_the_estimator_the_step_of_the_torque_its_rfob_was_given():
    """Per tick the RFOB takes tau_prev (the torque computed one tick before); the estimator's
    alignment state must be Q of tau_prev - tau_prev2 over the run's own torques, and the torque it
    remembers the RFOB's."""
    from hil.control.commands import paper_position_command
    from hil.control.method import Controller, ControlMode
    from hil.sim.plant import SimulatedGripper, load_plant_config
    from hil.sim.samples import load_samples

    rate = 10_000.0
    gains = load_gains()
    ctrl = Controller(gains, rate, ControlMode.POSITION, position_cmd_rad=paper_position_command(rate, 0.05))
    grip = SimulatedGripper(load_plant_config(), load_samples()["sponges"], 1 / rate, seed=4)
    a = math.exp(-gains.observer.dob_cutoff_rad_s / rate)
    taus = [0.0, 0.0]
    dq = 0.0
    for _ in range(ctrl.n_ticks):
        tau = ctrl.step(grip.measured_position_rad)
        dq = a * dq + (1 - a) * (taus[-1] - taus[-2])    # this tick's RFOB input and the one before
        assert abs(ctrl.estimator.rec[0]["dq"] - dq) < 1e-15
        assert ctrl.estimator.rec[0]["tau_last"] == taus[-1]
        grip.step_joint(tau)
        taus.append(tau)
    assert np.max(np.abs(np.diff(taus))) > 1e-3           # the torque did move

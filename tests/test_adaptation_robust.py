"""The robust alpha (hil.adaptation.alpha.alpha_step_robust) against the paper's rule
(alpha_step, kept as adaptation.method = "paper"): continuity across a den sign change,
agreement where den is well conditioned, the safety position range, and in closed loop a
bounded alpha step and a blended force command that never pulls."""

from __future__ import annotations

import numpy as np
import pytest

from hil.adaptation.alpha import (
    COMPLETE_FORCE,
    FALLBACK_ADMISSIBLE,
    FALLBACK_CLAMPED,
    FALLBACK_NONE,
    FALLBACK_RATE_LIMITED,
    FALLBACK_REACH,
    AlphaBlender,
)
from hil.control.commands import paper_force_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.experiments.randomized import draw_rows
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper, load_plant_config

RATE = 10_000.0
ROBUST = dict(method="robust", period_s=1 / RATE, den_rel_min=0.05, force_floor_nm=0.02, window_s=0.002,
              max_rate_per_ms=0.2, position_min_rad=-0.35, position_max_rad=1.75,
              contact_floor_nm=0.01)  # the forces here (0.1 N m) are contact: the weight is 1


def _den_crossing(blender: AlphaBlender) -> np.ndarray:
    """den = f_A - f_B steps from +0.0015 to -0.0015 N m (never inside +-0.001), num = 0.02 N m:
    the paper's alpha_A = num / den goes from +13 to -13, i.e. from one clamp to the other."""
    out = []
    for i in range(400):
        fa = 0.1015 if i < 100 else 0.0985
        # x_A = x_B = 0 (k does not enter den); num = H - f_B = 0.02
        out.append(blender.step(True, 0.0, 0.0, 5.0, 0.12, 0.0, 0.0, 0.0, fa, 0.0, 0.0, 0.0, 0.1))
    return np.asarray(out)


def test_paper_rule_jumps_clamp_to_clamp_where_robust_moves_a_bounded_step():
    paper = _den_crossing(AlphaBlender(0.001, -10.0, 11.0))
    assert paper[99] == 11.0 and paper[100] == -10.0      # the runaway of the issue, in one tick
    robust = _den_crossing(AlphaBlender(0.001, -10.0, 11.0, **ROBUST))
    steps = np.abs(np.diff(np.concatenate([[1.0], robust])))
    assert steps.max() <= 0.02 + 1e-12                   # 0.2 per ms at 10 kHz
    # |den| = 0.0015 against a prior weight lam2 = (0.05 * 0.1015 N m)^2 (after: 0.1 N m):
    # alpha_A = (S_dn + lam2) / (S_dd + lam2) = 1.99 before the crossing and -0.18 after it,
    # reached through the window and the rate limit
    assert robust[99] == pytest.approx((0.0015 * 0.02 + 0.0050750**2) / (0.0015**2 + 0.0050750**2), abs=1e-3)
    assert robust[-1] == pytest.approx((-0.0015 * 0.02 + 0.005**2) / (0.0015**2 + 0.005**2), abs=1e-3)
    assert np.all(np.abs(robust) < 2.0)


def test_robust_equals_the_paper_where_den_is_well_conditioned():
    # x_A = x_B = 0.1, k_C between k_A = 2 and k_B = 6: paper alpha = (k_C x - f_B) / (f_A - f_B)
    paper = AlphaBlender(0.001, -10.0, 11.0)
    robust = AlphaBlender(0.001, -10.0, 11.0, **ROBUST)
    args = (True, 0.0, 0.0, 3.0, 0.0, 0.1, 0.0, 0.0, 0.2, 0.1, 0.0, 0.0, 0.6)
    a_paper = paper.step(*args)
    assert a_paper == pytest.approx(0.75)
    for _ in range(1000):  # 0.1 s: the rate limit (0.02 a tick) lets it get from 1 to 0.75
        a = robust.step(*args)
    # the prior's weight lam2 = (0.05 * 0.6 N m)^2 against den^2 = 0.16 N^2 m^2: a 0.56% pull to 1
    den2, lam2 = 0.4**2, (0.05 * 0.6) ** 2
    assert a == pytest.approx((den2 * a_paper + lam2) / (den2 + lam2), abs=1e-12)
    assert abs(a - a_paper) < 0.002
    assert robust.fallback == FALLBACK_NONE


def test_robust_keeps_the_blended_position_in_the_safety_range():
    # x_A = 1.6, x_B = 1.0; k_C makes the paper ask alpha_A = 3 (x_C = 2.8 rad, beyond 1.75)
    robust = AlphaBlender(0.001, -10.0, 11.0, **ROBUST)
    xa, xb, fa, fb = 1.6, 1.0, 1.0, 2.0
    k = 3.0
    h = fb - k * xb + 3.0 * (fa - fb + k * (xb - xa))  # num = 3 den
    states = set()
    for _ in range(2000):
        a = robust.step(True, 0.0, 0.0, k, h, xa, 0.0, 0.0, fa, xb, 0.0, 0.0, fb)
        states.add(robust.fallback)
        assert -0.35 <= xb + a * (xa - xb) <= 1.75 + 1e-12
    assert xb + a * (xa - xb) == pytest.approx(1.75)
    assert robust.fallback == FALLBACK_ADMISSIBLE and FALLBACK_RATE_LIMITED in states
    assert FALLBACK_CLAMPED not in states


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_closed_loop_alpha_step_is_bounded_and_force_command_never_pulls():
    """Force experiment on a drawn row with close, damped, hardening samples (the issue's
    runaway case): the paper's rule changes den sign and jumps; the robust one moves alpha_A
    by at most 0.2 per ms and its blended force command is never negative."""
    rate, dur = 10_000.0, 3.0
    row = draw_rows(4, 11)[2]
    names = sorted((n for n in row if n.startswith("f")), key=lambda n: row[n].force_number)
    plant = load_plant_config()
    cmd = paper_force_command(rate, dur)
    base = load_gains()
    a, b, c = row[names[4]], row[names[5]], row[names[0]]   # pattern 4 on sample 1: extrapolation

    def demo(s, seed):
        ctrl = Controller(base, rate, ControlMode.FORCE, force_cmd_nm=cmd)
        return run_direct(ctrl, SimulatedGripper(plant, s, 1 / rate, seed=seed)).demonstration("force")

    da, db = demo(a, 1), demo(b, 2)
    for method in ("robust", "paper"):
        g = base.model_copy(update={"adaptation": base.adaptation.model_copy(update={"method": method})})
        r = run_direct(Controller(g, rate, ControlMode.ADAPTIVE, demo_a=da, demo_b=db),
                       SimulatedGripper(plant, c, 1 / rate, seed=3), reference_force_nm=cmd)
        st = r.stats
        if method == "robust":
            assert not st.failed
            assert st.max_alpha_step <= 0.02 + 1e-12            # 0.2 per ms at 10 kHz
            assert st.min_force_command_nm >= 0.0
            assert np.all(r.log["f_cmd_nm"] >= 0.0)
        else:
            # measured on this row: the paper's alpha_A jumps by more than 1 in a tick
            assert st.max_alpha_step > 1.0
            assert st.den_sign_changes >= 1


def _demos(mode, cmd, samples, rate, gains, plant, cycle=None):
    from hil.control.commands import force_cycle_commands

    out = []
    for seed, s in enumerate(samples, start=1):
        if cycle is None:
            ctrl = Controller(gains, rate, ControlMode.POSITION, position_cmd_rad=cmd)
        else:
            x, f, intent = force_cycle_commands(rate, 10.0, cycle)
            ctrl = Controller(gains, rate, ControlMode.FORCE_HANDOVER, position_cmd_rad=x, force_cmd_nm=f,
                              grasp_intent=intent)
        out.append(run_direct(ctrl, SimulatedGripper(plant, s, 1 / rate, seed=seed)).demonstration(mode))
    return out


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_far_extrapolation_on_a_soft_hardening_sample_stays_inside_the_safety_limits():
    """The trips of the randomized set (docs/reproduction.md): position pattern 4 of row 3 of
    --sample-seed 1 (A, B 3.05 and 4.39 N m/rad whose forces nearly cross at 0.95 rad, C a soft
    0.57 N m/rad). The blend alone asks alpha_A beyond the clamp and its force command is then
    C's force times 3: the finger passes 1.75 rad (position_limit, measured 2.78 s in). Completed
    with C's estimated impedance (adaptation.complete, hil.adaptation.alpha.blend_commands) the
    trial runs through and tracks eq. (19) (measured 0.029 rad RMSE; MRS with A or B trips too)."""
    from hil.control.commands import paper_position_command
    from hil.sim.samples import Sample

    rate = 10_000.0
    plant, base = load_plant_config(), load_gains()
    cmd = paper_position_command(rate, 10.0)

    def sample(k, b, d):
        return Sample(label=f"k {k}", stiffness_at_ref_nm_per_rad=k, hardening_per_rad=b, damping_nms_per_rad=d)

    da, db = _demos("position", cmd, [sample(3.0455, 0.8832, 0.01841), sample(4.3924, 0.2284, 0.00256)],
                    rate, base, plant)
    c = sample(0.5658, 0.7998, 0.00548)
    res = {}
    for complete in ("off", "auto"):
        g = base.model_copy(update={"adaptation": base.adaptation.model_copy(
            update={"method": "robust", "complete": complete})})
        r = run_direct(Controller(g, rate, ControlMode.ADAPTIVE, demo_a=da, demo_b=db),
                       SimulatedGripper(plant, c, 1 / rate, seed=3), reference_position_rad=cmd)
        res[complete] = r
    assert res["off"].failed and res["off"].stats.safety_trips == ["position_limit"]
    auto = res["auto"]
    assert not auto.failed
    assert auto.rmse_position_true_rad < 0.06                     # measured 0.029 rad
    assert auto.stats.max_alpha_step <= 0.02 + 1e-12              # 0.2 per ms at 10 kHz
    assert np.all(auto.log["f_cmd_nm"] >= 0.0)


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("mode", ["position", "force"])
def test_free_space_alpha_follows_the_demonstrations_own_motion(mode):
    """Grasp cycles (issue 14): demonstrations that let go five times, replayed with the robust
    blend on a sample far outside them (extrapolation, alpha_A near its clamp in contact).
    Out of contact (both demonstrations and C, ground truth) alpha_A moves into [0, 1] at its
    rate limit, the commands close into the demonstrations' envelope within release_s plus
    the command rate limit's catch-up, never pull, and the trial trips nothing."""
    from hil.control.commands import GraspCycle, position_cycle_command
    from hil.sim.samples import load_samples

    rate = 10_000.0
    cycle = GraspCycle()
    plant = load_plant_config()
    plant = plant.model_copy(update={"plant": plant.plant.model_copy(update=cycle.simulated_plant())})
    base = load_gains()
    tab = load_samples()
    if mode == "position":
        x = position_cycle_command(rate, 10.0, cycle)
        pair, c = [tab["balloons"], tab["puffs"]], tab["soft_springs"]      # C 2.3x stiffer than B
        da, db = _demos(mode, x, pair, rate, base, plant)
    else:
        pair, c = [tab["erasers"], tab["wood_blocks"]], tab["balloons"]      # C 5x softer than A
        da, db = _demos(mode, None, pair, rate, base, plant, cycle=cycle)
    r = run_direct(Controller(base, rate, ControlMode.ADAPTIVE, demo_a=da, demo_b=db),
                   SimulatedGripper(plant, c, 1 / rate, seed=3))
    log = r.log
    assert not r.failed
    alpha = log["alpha_a"]
    assert np.abs(np.diff(alpha)).max() <= 0.02 + 1e-12           # 0.2 per ms at 10 kHz
    assert np.all(log["f_cmd_nm"] >= 0.0)
    free = (np.maximum(da.force_nm, db.force_nm) < 0.02) & (log["true_in_contact"] < 0.5)
    assert free.mean() > 0.1                                      # the cycles spend 13-17% open
    # measured: alpha_A in contact reaches its clamps, -10 (position) and +11 (force)
    assert np.abs(alpha[~free] - 0.5).max() > 5.0
    # 60 ms after every start of free space alpha_A is inside [0, 1] and the commands inside
    # the demonstrations' own envelope (measured: 30-36 ms after each of the four releases)
    settled = free.copy()
    starts = np.flatnonzero(np.diff(free.astype(int)) == 1) + 1
    for s in starts:
        settled[s:s + 600] = False
    assert settled.sum() > 0.05 * len(free)
    assert np.all((alpha[settled] >= 0.0) & (alpha[settled] <= 1.0))
    lo = np.minimum(da.position_rad, db.position_rad)
    hi = np.maximum(da.position_rad, db.position_rad)
    xc = log["x_cmd_rad"]
    assert np.all((xc[settled] >= lo[settled] - 1e-9) & (xc[settled] <= hi[settled] + 1e-9))
    f_hi = np.maximum(np.maximum(da.force_nm, db.force_nm), 0.0)   # never pulls: 0 where both read < 0
    assert np.all(log["f_cmd_nm"][settled] <= f_hi[settled] + 1e-9)


def test_reach_bounds_the_position_extrapolation_as_the_demonstrations_unload():
    """The release rule's reach (hil.adaptation.alpha, 2b.): position demonstrations 0.01 rad
    apart, C stiffer than both, so eq. (13) asks alpha_A = -9 (x_C 0.09 rad beyond B). While
    the demonstrations press 0.86-1.06 N m the bound min(|f_A|, |f_B|) / k = 0.17 rad is far; as
    their force falls to 0.06 N m over 100 ms (a release) x_C is drawn into their envelope with
    it (the bound on alpha_A rises by 0.16 per ms, inside alpha_A's rate limit). Without the
    rule alpha_A stays where eq. (13) puts it."""
    k, xa, xb, spread = 5.0, 0.19, 0.20, 0.01

    def run(rule: bool):
        b = AlphaBlender(0.001, -10.0, 11.0, **{**ROBUST, "complete": COMPLETE_FORCE, "release_rule": rule})
        xs, states = [], set()
        for i in range(2100):
            s = 1.0 if i < 1000 else max(0.0, 1.0 - (i - 1000) / 1000)   # the unloading: 100 ms
            fa, fb = 1.0 * s + 0.06, 0.8 * s + 0.06     # both still in contact (> 2 floors) at the end
            # C: f = k x + h with h chosen so that alpha_A = -9 solves eq. (13) at every tick
            den = fa - fb + k * (xb - xa)
            h = fb - k * xb + (-9.0) * den
            a = b.step(True, 0.0, 0.0, k, h, xa, 0.0, 0.0, fa, xb, 0.0, 0.0, fb)
            xs.append((xb + a * (xa - xb), min(fa, fb)))
            states.add(b.fallback)
        return np.asarray(xs), states

    on, states = run(True)
    off, _ = run(False)
    assert off[-1, 0] == pytest.approx(xb + 9.0 * spread, abs=1e-3)   # 0.29 rad: 0.09 beyond B
    assert on[999, 0] == pytest.approx(off[999, 0], abs=1e-12)         # the hold: the bound is far
    beyond = on[:, 0] - xb                           # x_C beyond the envelope's top (B)
    reach = on[:, 1] / k
    # the rate limit (0.02 a tick) moves x_C by at most 0.02 x the spread a tick ...
    assert np.abs(np.diff(beyond)).max() <= 0.02 * spread + 1e-12
    # ... and the bound closes more slowly than that: through the unloading x_C stays within
    # the reach, one tick's rate limit behind at most (measured: on it from 67 ms into it)
    assert np.all(beyond[1000:] <= reach[1000:] + 0.02 * spread + 1e-12)
    assert np.abs(beyond[-100:] - reach[-100:]).max() < 1e-9
    assert beyond[-1] == pytest.approx(0.06 / k, abs=1e-6)           # 0.012 rad at the end
    assert FALLBACK_REACH in states


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_release_of_hard_springs_at_the_default_ramps_stays_inside_the_safety_limits():
    """The trips of docs/transitions.md, "The release ramp": position cycles with GraspCycle's
    0.15 s ramps recorded on balloons and puffs (pattern 3), replayed on hard springs (3.6x
    stiffer: alpha_A at its -10 clamp). Without the release rule the finger leaves the object at
    up to 36 rad/s and passes position_min (-0.35 rad) 25 ms after the release at 3.87 s; with it
    alpha_A is back in [0, 1] before the demonstrations let go and the finger opens to at most
    -0.20 rad (measured; the open position is -0.15 rad)."""
    from hil.control.commands import GraspCycle, position_cycle_command
    from hil.sim.samples import load_samples

    rate, dur = 10_000.0, 4.0
    cycle = GraspCycle()
    plant = load_plant_config()
    plant = plant.model_copy(update={"plant": plant.plant.model_copy(update=cycle.simulated_plant())})
    base = load_gains()
    tab = load_samples()
    x = position_cycle_command(rate, dur, cycle)
    da, db = _demos("position", x, [tab["balloons"], tab["puffs"]], rate, base, plant)
    res = {}
    for rule in (False, True):
        ctrl = Controller(base, rate, ControlMode.ADAPTIVE, demo_a=da, demo_b=db)
        ctrl.alpha[0]["release_rule"] = 1 if rule else 0
        res[rule] = run_direct(ctrl, SimulatedGripper(plant, tab["hard_springs"], 1 / rate, seed=3),
                               reference_position_rad=x)
    off, on = res[False], res[True]
    assert off.failed and off.stats.safety_trips == ["position_limit"]
    assert 3.85 < off.stats.trip_time_s < 3.9                      # measured 3.87 s
    assert not on.failed
    assert on.log["true_position_rad"].min() > -0.26               # measured -0.20 rad
    assert on.rmse_position_true_rad < 0.05                        # measured 0.028 rad
    assert on.stats.max_alpha_step <= 0.02 + 1e-12                 # 0.2 per ms at 10 kHz
    assert np.all(on.log["f_cmd_nm"] >= 0.0)
    alpha = on.log["alpha_a"]
    free = on.log["true_in_contact"] < 0.5
    t = on.log["t_s"]
    assert alpha[(t > 1.0) & ~free].min() < -5.0                   # extrapolation in the holds
    # at the moment C lets go of the object (each release) alpha_A is already inside [0, 1]
    lets_go = np.flatnonzero(np.diff(free.astype(int)) == 1) + 1
    lets_go = lets_go[t[lets_go] > 1.0]
    assert len(lets_go) >= 1
    assert np.all((alpha[lets_go] >= -0.5) & (alpha[lets_go] <= 1.5)), alpha[lets_go]

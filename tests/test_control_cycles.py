"""Grasp cycles on the in-process plant against ground truth (issue 14): position and
force demonstrations that let go, the position-to-force hand-over, an object swapped
while the gripper is open, and a layered object whose stiffness steps in a grasp.

Figures quoted in the comments were measured with these runs at 10 kHz (seed 1);
docs/transitions.md has the full tables.
"""

import numpy as np
import pytest

from hil.control.commands import GraspCycle, force_cycle_commands, paper_force_command, position_cycle_command
from hil.control.method import Controller, ControlMode
from hil.errors import UsageError
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper
from hil.sim.samples import CHANGING_SAMPLES_PATH, load_sample_file

RATE_HZ = 10_000.0
CYCLE = GraspCycle()
MIN_GRASP_S = 0.1  # a contact counts as a grasp if it lasts this long (the final eq. (20) -> 0 touches do not)


def _gripper(plant_cfg, sample, seed=1):
    cfg = plant_cfg.model_copy(update={"plant": plant_cfg.plant.model_copy(
        update=CYCLE.simulated_plant())})
    return SimulatedGripper(cfg, sample, 1.0 / RATE_HZ, seed=seed)


def _contacts(log):
    inc = np.r_[0, log["true_in_contact"] > 0.5, 0].astype(int)
    d = np.diff(inc)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def _grasps(log):
    return [(a, b) for a, b in _contacts(log) if (b - a) / RATE_HZ >= MIN_GRASP_S]


def _excursions_rad(log):
    """How far short of the surface the finger got between consecutive grasps (truth)."""
    g = _grasps(log)
    gaps = zip(g, g[1:], strict=False)
    return [CYCLE.contact_rad - log["true_position_rad"][b1:a2].min() for (_, b1), (a2, _) in gaps]


def _position_cycle(gains, plant_cfg, sample, gripper=None):
    x = position_cycle_command(RATE_HZ, 10.0, CYCLE)
    g = gripper or _gripper(plant_cfg, sample)
    return run_direct(Controller(gains, RATE_HZ, ControlMode.POSITION, position_cmd_rad=x), g,
                      reference_position_rad=x).log, x


def _force_cycle(gains, plant_cfg, sample):
    x, f, intent = force_cycle_commands(RATE_HZ, 10.0, CYCLE)
    ctrl = Controller(gains, RATE_HZ, ControlMode.FORCE_HANDOVER, position_cmd_rad=x, force_cmd_nm=f,
                      grasp_intent=intent)
    return run_direct(ctrl, _gripper(plant_cfg, sample), reference_force_nm=f).log, f


@pytest.mark.parametrize("name", ["balloons", "sponges", "hard_springs"])
def test_position_cycle_lets_go(gains, plant_cfg, samples, name):
    log, x = _position_cycle(gains, plant_cfg, samples[name])
    grasps = _grasps(log)
    assert len(grasps) == 5                              # one per closed phase of the default cycle
    exc = _excursions_rad(log)
    assert len(exc) == 4 and min(exc) >= 0.1             # measured 0.150-0.157 rad
    free = log["true_in_contact"] < 0.5
    assert free.sum() / RATE_HZ > 4 * CYCLE.open_hold_s
    assert np.all(log["true_force_nm"][free] == 0.0)     # no spring, no damping force in free space
    assert np.all(log["true_stiffness_nm_per_rad"][free] == 0.0)
    # in contact it is eq. (19) from the surface; tracking as good as the continuous-contact runs
    # (docs/control.md: 0.006-0.018 rad); measured 0.009 / 0.016 / 0.033 rad over the whole run
    err = log["true_position_rad"] - x
    assert np.sqrt(np.mean(err ** 2)) < {"balloons": 0.02, "sponges": 0.035, "hard_springs": 0.07}[name]


@pytest.mark.parametrize("name", ["balloons", "vinyl_balls", "hard_springs", "wood_blocks"])
def test_force_cycle_hands_over_without_a_spike(gains, plant_cfg, samples, name):
    log, f = _force_cycle(gains, plant_cfg, samples[name])
    grasps = _grasps(log)
    assert len(grasps) == 5
    assert min(_excursions_rad(log)) >= 0.1              # measured 0.152-0.155 rad
    free = log["true_in_contact"] < 0.5
    assert np.all(log["true_force_nm"][free] == 0.0)
    w = log["w_for"]
    for a, b in grasps:
        assert w[a - 1] == 0.0                           # it touched under position control
        assert np.all(w[a + int(0.1 * RATE_HZ): b - int(0.2 * RATE_HZ)] == 1.0)
    # overshoot of the true force above the largest command from the touch to 100 ms after the
    # blend: measured <= 0.003 Nm on all four (a 20 ms linear blend gave up to 0.24 Nm)
    starts = np.flatnonzero(np.diff((w > 0).astype(int)) == 1)
    assert len(starts) == 5
    span = int((gains.handover.blend_s + 0.1) * RATE_HZ)
    over = [log["true_force_nm"][i:i + span].max() - f[i:i + span].max() for i in starts]
    assert max(over) < 0.008, over
    # under force control it is eq. (20): measured RMSE 0.0014-0.0019 Nm where w_for = 1
    full = w == 1.0
    assert np.sqrt(np.mean((log["true_force_nm"] - f)[full] ** 2)) < 0.005


def test_force_cycle_weights_follow_contact_and_intent(gains, plant_cfg, samples):
    log, _ = _force_cycle(gains, plant_cfg, samples["sponges"])
    _, _, intent = force_cycle_commands(RATE_HZ, 10.0, CYCLE)
    w = log["w_for"]
    assert np.all(w[intent == 0][int(gains.handover.blend_s * RATE_HZ):] < 1.0)
    ramp = np.diff(w)
    assert np.max(np.abs(ramp)) == pytest.approx(1.0 / (gains.handover.blend_s * RATE_HZ), rel=1e-9)
    # the touch: the filtered RFOB force reaches touch_force_nm where w_for leaves 0
    i = np.flatnonzero(np.diff((w > 0).astype(int)) == 1)[1] + 1
    assert log["f_fb_nm"][i] >= gains.handover.touch_force_nm > log["f_fb_nm"][i - 1]


def test_object_swapped_while_open_in_each_grasp(gains, plant_cfg):
    f = load_sample_file(CHANGING_SAMPLES_PATH)
    sw = f.swaps["each_grasp"]
    g = _gripper(plant_cfg, f.samples[sw.first])
    g.schedule_swaps([(t, f.samples[n]) for t, n in zip(sw.at_s, sw.then, strict=True)])
    log, _ = _position_cycle(gains, plant_cfg, None, gripper=g)
    assert g.swaps_refused == 0 and g.sample_index == 4
    names = [sw.first, *sw.then]
    for (a, b), name in zip(_grasps(log), names, strict=True):
        k = (a + b) // 2    # mid-grasp: the true tangent is that grasp's sample's closed form
        s = f.samples[name]
        p = log["true_position_rad"][k] - CYCLE.contact_rad
        assert log["true_stiffness_nm_per_rad"][k] == pytest.approx(s.tangent_stiffness_nm_per_rad(p), rel=1e-9)


def test_swap_due_mid_grasp_is_refused(gains, plant_cfg, samples):
    g = _gripper(plant_cfg, samples["balloons"])
    g.schedule_swaps([(1.0, samples["wood_blocks"]), (2.0, samples["sponges"])])
    log, _ = _position_cycle(gains, plant_cfg, None, gripper=g)
    assert g.swaps_refused == 1                      # at 1.0 s the finger is 0.3 rad into the balloons
    assert g.current_sample.label == "Sponges"       # at 2.0 s the gripper is open: done
    k = int(1.5 * RATE_HZ)
    p = log["true_position_rad"][k] - CYCLE.contact_rad
    assert log["true_stiffness_nm_per_rad"][k] == pytest.approx(
        samples["balloons"].tangent_stiffness_nm_per_rad(p), rel=1e-9)


def test_layered_object_steps_inside_one_grasp(gains, plant_cfg):
    s = load_sample_file(CHANGING_SAMPLES_PATH).samples["skinned_spring"]
    log, _ = _position_cycle(gains, plant_cfg, s)
    p = log["true_position_rad"] - CYCLE.contact_rad
    v = log["true_velocity_rad_s"]
    want = np.array([max(0.0, s.spring_force_nm(pi) + s.damping_nms_per_rad * vi) if pi > 0 else 0.0
                     for pi, vi in zip(p, v, strict=True)])
    assert np.max(np.abs(log["true_force_nm"] - want)) < 1e-12
    # every grasp goes through the skin into the core: 1.40 Nm/rad, then 4.88 Nm/rad
    for a, b in _grasps(log):
        kt = log["true_stiffness_nm_per_rad"][a:b]
        assert kt.min() < 1.41 and kt.max() == 4.88


def test_force_handover_needs_its_three_inputs(gains):
    f = paper_force_command(RATE_HZ, 1.0)
    with pytest.raises(UsageError, match="FORCE_HANDOVER control needs exactly force_cmd_nm, grasp_intent, "
                                         "position_cmd_rad; got force_cmd_nm"):
        Controller(gains, RATE_HZ, ControlMode.FORCE_HANDOVER, force_cmd_nm=f)
    with pytest.raises(UsageError, match="commands differ in length: position 10000, force 10000, grasp intent 5"):
        Controller(gains, RATE_HZ, ControlMode.FORCE_HANDOVER, position_cmd_rad=f, force_cmd_nm=f,
                   grasp_intent=np.ones(5))


def test_a_cycle_starts_open_without_a_transient(gains, plant_cfg, samples):
    # the finger starts at rest at -0.15 rad; the controller's filters start there too, so the
    # first 0.1 s (open hold) stays within 0.5 mrad of it (measured 0.15 mrad, half an encoder
    # count; with the filters started at 0 an MRS replay at 2 kHz dipped to -0.30 rad, close to
    # the -0.35 rad safety limit)
    log, _ = _position_cycle(gains, plant_cfg, samples["sponges"])
    first = log["true_position_rad"][: int(0.1 * RATE_HZ)]
    assert np.max(np.abs(first - CYCLE.open_position_rad)) < 0.0005

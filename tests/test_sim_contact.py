"""Samples that let go and objects that change (issue 14): the contact law in free
space, the layered sample's closed form, scheduled swaps and their refusal."""

import math

import numpy as np
import pytest

from hil.errors import ConfigError, UsageError
from hil.sim.plant import SimulatedGripper, contact_force, load_plant_config
from hil.sim.samples import CHANGING_SAMPLES_PATH, Sample, load_sample_file, load_samples


@pytest.fixture(scope="module")
def changing():
    return load_sample_file(CHANGING_SAMPLES_PATH)


def _gripper(sample, gap_rad=0.1, rate_hz=10_000.0, seed=3):
    cfg = load_plant_config()
    cfg = cfg.model_copy(update={"plant": cfg.plant.model_copy(update={"contact_gap_rad": gap_rad})})
    return SimulatedGripper(cfg, sample, 1.0 / rate_hz, seed=seed)


def test_no_spring_and_no_damping_force_in_free_space(samples):
    # At and short of the surface the law gives exactly 0, whatever the speed: damping acts
    # only in contact; pulling out fast gives 0 (clamped), never a negative (sticking) force.
    g = _gripper(samples["wood_blocks"], gap_rad=0.1)
    r = g.rec[0]
    for x in (-0.5, 0.0, 0.05, 0.1):
        for v in (-50.0, -1.0, 0.0, 1.0, 50.0):
            assert contact_force(r, x, v) == (0.0, 0.0)
    f, k = contact_force(r, 0.1 + 1e-3, -1e3)
    assert f == 0.0 and k > 0


def test_in_contact_is_part_of_the_truth(samples):
    g = _gripper(samples["balloons"], gap_rad=0.05)
    seen = []
    for _ in range(2000):  # 0.2 s of a constant closing torque: free flight, then contact
        g.step_joint(0.01)
        seen.append((g.truth.in_contact, g.truth.position_rad, g.truth.contact_force_nm))
    assert not seen[0][0] and seen[-1][0]
    for inc, x, f in seen:
        assert inc == (x > 0.05)
        if not inc:
            assert f == 0.0


def test_layered_sample_matches_its_closed_form(changing):
    s = changing.samples["skinned_spring"]
    depth, a, k_core = 0.2, 1.35 / 1.0 - 0.2, 4.88
    f_depth = a * math.expm1(depth)
    assert s.skin_force_at_depth_nm == pytest.approx(f_depth, rel=1e-12)
    # the tangent steps from the skin's (1.40 Nm/rad) to the core's (4.88 Nm/rad) at the depth
    assert s.tangent_stiffness_nm_per_rad(depth) == pytest.approx(f_depth + a, rel=1e-12)
    assert s.tangent_stiffness_nm_per_rad(depth + 1e-9) == k_core
    g = _gripper(s, gap_rad=0.1)
    r = g.rec[0]
    for p in np.linspace(0.0, 0.6, 61):
        want = a * math.expm1(p) if p <= depth else f_depth + k_core * (p - depth)
        f, kt = contact_force(r, 0.1 + p, 0.0)
        assert f == pytest.approx(want, rel=1e-12, abs=1e-15)
        assert s.spring_force_nm(p) == pytest.approx(want, rel=1e-12, abs=1e-15)
        if abs(p - depth) > 1e-9:  # (0.1 + p) - 0.1 rounds differently from p at the boundary
            assert kt == pytest.approx(s.tangent_stiffness_nm_per_rad(p), rel=1e-12)
        if p > 0:
            assert s.penetration_at_force_rad(want) == pytest.approx(p, rel=1e-9)
    # damping on top, in skin and core alike
    assert contact_force(r, 0.1 + 0.4, 2.0)[0] == pytest.approx(s.spring_force_nm(0.4) + 0.004 * 2.0, rel=1e-12)


def test_changing_file_copies_table2_values(changing, samples):
    for name, s in changing.samples.items():
        if name in samples:
            t2 = samples[name].model_dump(exclude={"position_number", "force_number"})
            assert s.model_dump(exclude={"position_number", "force_number"}) == t2, name


def test_scheduled_swap_happens_while_open_and_is_refused_in_contact(changing):
    S = changing.samples
    g = _gripper(S["balloons"], gap_rad=0.05)
    g.schedule_swaps([(0.01, S["hard_springs"]), (0.3, S["sponges"])])
    for _ in range(200):  # 20 ms at rest, open: the first swap goes through at 10 ms
        g.step_joint(0.0)
    assert g.sample_index == 1 and g.current_sample.label == "Hard springs"
    assert g.rec[0]["linear_k_nm_per_rad"] == 4.88
    for _ in range(3000):  # close onto it and keep pressing past 0.3 s: the second swap is refused
        g.step_joint(0.05)
    assert g.truth.in_contact
    assert g.swaps_refused == 1 and g.current_sample.label == "Hard springs"
    with pytest.raises(UsageError, match="cannot swap 'Hard springs' for 'Sponges': the gripper is closed"):
        g.swap_sample(S["sponges"])


def test_swap_sequence_of_the_file_and_bad_input(changing, tmp_path):
    sw = changing.swaps["each_grasp"]
    assert (sw.first, sw.at_s, sw.then) == ("balloons", [2.0, 4.0, 6.0, 8.0],
                                            ["hard_springs", "sponges", "vinyl_balls", "hard_springs"])
    bad = tmp_path / "s.toml"
    bad.write_text('[samples.a]\nlabel = "A"\nstiffness_at_ref_nm_per_rad = 1.0\nhardening_per_rad = 0.0\n'
                   'damping_nms_per_rad = 0.0\n[swaps.x]\nfirst = "a"\nat_s = [1.0]\nthen = ["b"]\n')
    with pytest.raises(ConfigError, match="swaps.x names unknown sample.s. b; the file has a"):
        load_samples(bad)
    with pytest.raises(ValueError, match="a layered sample needs layer_depth_rad"):
        Sample(label="x", kind="layered", stiffness_at_ref_nm_per_rad=1.0, hardening_per_rad=0.0,
               damping_nms_per_rad=0.0, core_stiffness_nm_per_rad=5.0)
    with pytest.raises(ValueError, match="only apply to kind"):
        Sample(label="x", stiffness_at_ref_nm_per_rad=1.0, hardening_per_rad=0.0,
               damping_nms_per_rad=0.0, layer_depth_rad=0.1)

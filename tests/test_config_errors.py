"""Bad samples or gains files fail at load with file, key and allowed range."""

import re

import pytest

from hil.control.config import load_gains
from hil.errors import ConfigError
from hil.sim.plant import load_plant_config
from hil.sim.samples import experiment_samples, load_samples

GOOD_SAMPLE = """
[samples.foam]
label = "Foam"
stiffness_at_ref_nm_per_rad = 2.0
hardening_per_rad = 0.5
damping_nms_per_rad = 0.003
position_number = 1
"""


def _write(tmp_path, text, name="cfg.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_default_configs_load(samples):
    assert len(samples) == 8
    assert load_gains().position.k_pos_per_s2 == 22500.0
    assert load_plant_config().motor.encoder_counts_per_rev == 6750
    assert experiment_samples(samples, "force") == {
        1: "balloons", 2: "sponges", 3: "vinyl_balls", 4: "hard_springs", 5: "erasers", 6: "wood_blocks",
    }


def test_table2_tangent_stiffness_at_0_2_nm_matches_within_2_percent(samples):
    table2 = {"balloons": 1.35, "puffs": 1.71, "sponges": 2.05, "vinyl_balls": 3.12, "soft_springs": 3.86,
              "hard_springs": 4.88, "erasers": 6.92, "wood_blocks": 13.68}
    for name, k in table2.items():
        s = samples[name]
        x = s.penetration_at_force_rad(0.2)
        assert s.spring_force_nm(x) == pytest.approx(0.2, rel=1e-9)
        assert s.tangent_stiffness_nm_per_rad(x) == pytest.approx(k, rel=0.02)
        # nonlinear: stiffer at twice the force
        assert s.tangent_stiffness_nm_per_rad(s.penetration_at_force_rad(0.4)) > k


def test_sample_missing_key_names_file_key_and_range(tmp_path):
    p = _write(tmp_path, GOOD_SAMPLE.replace("stiffness_at_ref_nm_per_rad = 2.0\n", ""))
    with pytest.raises(ConfigError) as err:
        load_samples(p)
    assert str(err.value) == (
        f"{p}: key 'samples.foam.stiffness_at_ref_nm_per_rad': is missing (must be > 0 and <= 10000)"
    )


def test_sample_wrong_type(tmp_path):
    p = _write(tmp_path, GOOD_SAMPLE.replace("damping_nms_per_rad = 0.003", 'damping_nms_per_rad = "low"'))
    expected = f"{p}: key 'samples.foam.damping_nms_per_rad': must be a number >= 0 and <= 10, got 'low'"
    with pytest.raises(ConfigError, match=re.escape(expected)):
        load_samples(p)


def test_sample_out_of_range(tmp_path):
    p = _write(tmp_path, GOOD_SAMPLE.replace("stiffness_at_ref_nm_per_rad = 2.0", "stiffness_at_ref_nm_per_rad = -3"))
    expected = "key 'samples.foam.stiffness_at_ref_nm_per_rad': must be > 0 and <= 10000, got -3"
    with pytest.raises(ConfigError, match=re.escape(expected)):
        load_samples(p)


def test_sample_hardening_too_large_for_its_stiffness(tmp_path):
    p = _write(tmp_path, GOOD_SAMPLE.replace("hardening_per_rad = 0.5", "hardening_per_rad = 20"))
    with pytest.raises(ConfigError, match=r"hardening_per_rad must be < stiffness_at_ref / reference_force = 10"):
        load_samples(p)


def test_sample_unknown_key_is_an_error(tmp_path):
    p = _write(tmp_path, GOOD_SAMPLE + "stifness = 3\n")
    with pytest.raises(ConfigError, match=re.escape("key 'samples.foam.stifness': is not a known key (misspelled?)")):
        load_samples(p)


def test_empty_or_broken_samples_file(tmp_path):
    p = _write(tmp_path, "title = 'nothing here'\n")
    with pytest.raises(ConfigError, match=re.escape(f"{p}: needs at least one [samples.NAME] table")):
        load_samples(p)
    q = _write(tmp_path, "[samples.foam\nlabel = 1", "broken.toml")
    with pytest.raises(ConfigError, match=re.escape(f"{q}: not valid TOML")):
        load_samples(q)
    with pytest.raises(ConfigError, match="no such config file"):
        load_samples(tmp_path / "missing.toml")


def test_gains_out_of_range_and_wrong_type(tmp_path):
    p = _write(tmp_path, "[position]\nk_pos_per_s2 = 0\n", "gains.toml")
    expected = f"{p}: key 'position.k_pos_per_s2': must be > 0 and <= 1e+08, got 0"
    with pytest.raises(ConfigError, match=re.escape(expected)):
        load_gains(p)
    q = _write(tmp_path, "[observer]\ndob_cutoff_rad_s = 'fast'\n", "gains2.toml")
    expected = "key 'observer.dob_cutoff_rad_s': must be a number > 0 and <= 100000, got 'fast'"
    with pytest.raises(ConfigError, match=re.escape(expected)):
        load_gains(q)


def test_duplicate_sample_numbers(tmp_path):
    p = _write(tmp_path, GOOD_SAMPLE + GOOD_SAMPLE.replace("foam", "foam2"))
    with pytest.raises(ConfigError, match="samples 'foam' and 'foam2' share position_number = 1"):
        experiment_samples(load_samples(p), "position")

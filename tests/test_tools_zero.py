"""Contact zeroing against the simulated plant with a gap before contact."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from hil.jobs.jobs import BenchSpec, zero
from hil.jobs.simbench import ZeroSettings
from hil.recording import read_recording
from hil.sim.samples import load_samples
from tools.main import main

COUNT_RAD = 2 * math.pi / (6750 * 3)   # one encoder count at the joint


def hil(*argv) -> int:
    return main([str(a) for a in argv])


@pytest.mark.timeout(60)
@pytest.mark.parametrize("sample,gap", [("sponges", 0.15), ("hard_springs", 0.4), ("balloons", 0.0)])
def test_contact_found_at_the_gap(sample, gap):
    s = ZeroSettings(force_threshold_nm=0.02, speed_rad_s=0.2)
    res = zero(BenchSpec(sample=sample, gap_rad=gap, seed=5), s, rate_hz=2000.0)
    # the finger must press a little to make 0.02 N m, plus the debounce travel;
    # the contact force rises smoothly with penetration, so the bound is physical
    smp = load_samples()[sample]
    press = smp.penetration_at_force_rad(0.06) + s.speed_rad_s * 0.02
    assert gap - 2 * COUNT_RAD <= res.offset_rad <= gap + press + 2 * COUNT_RAD, res
    assert res.force_nm > 0.02
    assert res.travel_time_s == pytest.approx(gap / s.speed_rad_s, abs=0.1)


@pytest.mark.timeout(60)
def test_no_contact_is_an_error(capsys):
    assert hil("zero", "--sample", "sponges", "--gap-rad", 1.5, "--zero-max-travel-rad", 0.5) == 2
    err = capsys.readouterr().err
    assert "error: no contact within 0.5 rad of travel (RFOB force stayed below 0.02 N m)" in err


@pytest.mark.timeout(60)
def test_zero_command_prints_the_contact(capsys):
    assert hil("zero", "--sample", "sponges", "--gap-rad", 0.15) == 0
    out = capsys.readouterr().out
    m = re.search(r"contact at ([0-9.]+) rad", out)
    assert m and 0.14 < float(m.group(1)) < 0.2, out


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_capture_with_zero_starts_at_contact(tmp_path, capsys):
    gap = 0.2
    args = ["position", "--sample", "sponges", "--gap-rad", gap, "--rate-hz", 1000,
            "--duration-s", 4]
    assert hil("capture", *args, "--zero", "-o", tmp_path / "z.mcap") == 0
    assert "zeroed at contact: offset 0.2" in capsys.readouterr().out
    assert hil("capture", *args, "-o", tmp_path / "nz.mcap") == 0
    args[4] = 0.0
    assert hil("capture", *args, "-o", tmp_path / "nogap.mcap") == 0
    z, nz = read_recording(tmp_path / "z.mcap"), read_recording(tmp_path / "nz.mcap")
    nogap = read_recording(tmp_path / "nogap.mcap")
    assert z.metadata["zero"]["offset_rad"] == pytest.approx(gap, abs=0.03)
    assert nz.metadata["zero"] is None

    def x_at_first_contact(rec):
        touching = np.flatnonzero(rec.channel("true_force_nm") > 0.05)
        return rec.channel("x_meas_rad")[touching[0]]

    # zeroed: the object is felt right after x = 0; not zeroed: only after the gap
    assert x_at_first_contact(z) < 0.05
    assert x_at_first_contact(nz) == pytest.approx(gap, abs=0.05)
    # zeroing makes the gap irrelevant: the grasp force is that of a bench without one
    peak = nogap.channel("true_force_nm").max()
    assert z.channel("true_force_nm").max() == pytest.approx(peak, rel=0.1)
    assert nz.channel("true_force_nm").max() < 0.8 * peak
    # ground truth is in the zeroed frame too, so its RMSE stays small
    assert z.summary["rmse_true"] < 0.03


@pytest.mark.timeout(60)
def test_job_file_asks_for_zeroing(tmp_path, capsys):
    job = tmp_path / "job.toml"
    job.write_text('[job]\nrate_hz = 1000.0\nduration_s = 1.0\nsample = "sponges"\n'
                   "gap_rad = 0.12\n\n[zero]\nenabled = true\nforce_threshold_nm = 0.03\n")
    assert hil("capture", "position", "--config", job, "-o", tmp_path / "z.mcap") == 0
    rec = read_recording(tmp_path / "z.mcap")
    assert rec.rate_hz == 1000.0 and rec.n_samples == 1000 and rec.sample == "sponges"
    assert rec.metadata["zero"]["offset_rad"] == pytest.approx(0.12, abs=0.03)
    assert rec.metadata["zero"]["force_nm"] > 0.03
    # the command line wins over the file
    assert hil("capture", "position", "--config", job, "--gap-rad", 0.3,
               "-o", tmp_path / "z2.mcap") == 0
    assert read_recording(tmp_path / "z2.mcap").metadata["zero"]["offset_rad"] == \
        pytest.approx(0.3, abs=0.03)

"""`hil zero --save FILE` keeps the contact point; `capture --zero-from FILE` uses it."""

from __future__ import annotations

import pytest

from hil.recording import read_recording
from tools.main import main


def test_zero_kept_in_a_file_and_used_by_the_next_capture(tmp_path, capsys):
    kept = tmp_path / "zero.toml"
    assert main(["zero", "--sample", "sponges", "--gap-rad", "0.1", "--save", str(kept)]) == 0
    out = capsys.readouterr().out
    assert f"kept in {kept}" in out
    offset = float(out.split("contact at ")[1].split()[0])
    assert 0.095 < offset < 0.15   # the 0.1 rad gap, plus the debounce travel
    # nothing is overwritten without --force
    assert main(["zero", "--sample", "sponges", "--save", str(kept)]) == 2
    assert "already exists; pass --force" in capsys.readouterr().err
    run = tmp_path / "a.mcap"
    assert main(["capture", "position", "--sample", "sponges", "--gap-rad", "0.1",
                 "--duration-s", "0.5", "--zero-from", str(kept), "-o", str(run)]) == 0
    out = capsys.readouterr().out
    assert f"x = 0 from {kept}: offset {offset:.5f} rad" in out
    rec = read_recording(run)
    assert rec.metadata["zero"]["source"] == str(kept)
    assert rec.metadata["zero"]["offset_rad"] == pytest.approx(offset, abs=1e-5)
    # the finger starts open at raw 0: in the zeroed frame that is -offset
    assert rec.channel("x_meas_rad")[0] == pytest.approx(-offset, abs=2e-3)
    assert main(["capture", "position", "--sample", "sponges", "--zero", "--zero-from",
                 str(kept), "-o", str(tmp_path / "b.mcap")]) == 2
    assert "not both" in capsys.readouterr().err


def test_zero_without_save_says_it_keeps_nothing(capsys):
    assert main(["zero", "--sample", "sponges", "--gap-rad", "0.1"]) == 0
    assert "not kept: --save FILE" in capsys.readouterr().out

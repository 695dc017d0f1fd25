"""Bad input to hil capture/replay/report: one clear line on stderr, exit 2, nothing overwritten."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.writer import Writer

from hil.recording import read_recording
from tools.main import main


def hil(*argv) -> int:
    return main([str(a) for a in argv])


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    d = tmp_path_factory.mktemp("demos")
    base = ["--duration-s", 3]
    spec = {
        "a": ["position", "--sample", "balloons", "--rate-hz", 1000],
        "b": ["position", "--sample", "vinyl_balls", "--rate-hz", 1000, "--seed", 2],
        "fast": ["position", "--sample", "vinyl_balls", "--rate-hz", 2000],
        "force": ["force", "--sample", "vinyl_balls", "--rate-hz", 1000],
        "a2": ["position", "--sample", "balloons", "--rate-hz", 1000, "--seed", 7],
    }
    for name, args in spec.items():
        assert hil("capture", *args, *base, "-o", d / f"{name}.mcap") == 0
    assert hil("capture", "position", "--sample", "vinyl_balls", "--rate-hz", 1000,
               "--duration-s", 2, "-o", d / "short.mcap") == 0
    return d


def _fails(capsys, *argv, match: str) -> str:
    assert hil(*argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err          # one line
    assert err.startswith("error: ") and match in err, err
    return err


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_pairs_that_cannot_be_blended(demos, capsys, tmp_path):
    out = tmp_path / "run.mcap"
    d = demos
    _fails(capsys, "replay", d / "a.mcap", d / "fast.mcap", "--sample", "sponges", "-o", out,
           match="demonstrations have different rates: 1000 Hz and 2000 Hz")
    _fails(capsys, "replay", d / "a.mcap", d / "short.mcap", "--sample", "sponges", "-o", out,
           match="demonstrations have different lengths: 3000 and 2000 samples (3 s and 2 s)")
    _fails(capsys, "replay", d / "a.mcap", d / "force.mcap", "--sample", "sponges", "-o", out,
           match="demonstrations have different modes: position and force")
    _fails(capsys, "replay", d / "a.mcap", d / "b.mcap", d / "b.mcap", "--sample", "sponges",
           "-o", out, match="replay takes one demonstration (MRS) or two (adaptive), got 3")
    _fails(capsys, "replay", d / "a.mcap", "--sample", "sponges", "--rate-hz", 2000, "-o", out,
           match="--rate-hz 2000: the demonstrations were recorded at 1000 Hz")
    _fails(capsys, "replay", d / "a.mcap", "--sample", "nosuch", "-o", out,
           match="no sample named 'nosuch'")
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_truncated_and_foreign_files(demos, capsys, tmp_path):
    out = tmp_path / "run.mcap"
    cut = tmp_path / "cut.mcap"
    raw = (demos / "a.mcap").read_bytes()
    cut.write_bytes(raw[: len(raw) // 2])
    _fails(capsys, "replay", cut, "--sample", "sponges", "-o", out,
           match="cut.mcap: truncated demonstration (the capture was killed after")
    csv = tmp_path / "demo.csv"
    csv.write_text("t,x\n0,0\n")
    _fails(capsys, "replay", csv, "--sample", "sponges", "-o", out,
           match="demo.csv: not an MCAP file (bad magic bytes)")
    other = tmp_path / "other.mcap"
    with other.open("wb") as fh:
        w = Writer(fh)
        w.start(library="rosbag2")
        w.finish()
    _fails(capsys, "replay", other, "--sample", "sponges", "-o", out,
           match="other.mcap: an MCAP file, but not a hil recording")
    # a run file is not a demonstration
    assert hil("replay", demos / "a.mcap", "--sample", "sponges", "-o", out) == 0
    capsys.readouterr()
    _fails(capsys, "replay", out, "--sample", "sponges", "-o", tmp_path / "x.mcap",
           match="run.mcap: is a run recording, expected a demonstration")
    # report accepts the truncated file with a warning and reports what is there
    assert hil("report", cut, "--no-figures") == 0
    cap = capsys.readouterr()
    assert "warning: " in cap.err and "truncated recording" in cap.err
    assert "stop reason: none (truncated: the writer was killed)" in cap.out


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_identical_demonstrations_warn_and_fall_back_to_mrs(demos, capsys, tmp_path):
    a = demos / "a.mcap"
    assert hil("replay", a, a, "--sample", "sponges", "--seed", 4, "-o", tmp_path / "ad.mcap") == 0
    err = capsys.readouterr().err
    assert "warning: demonstrations A (balloons) and B (balloons) are the same file" in err
    assert "falls back to alpha_A = 1, i.e. MRS with A" in err
    assert hil("replay", a, "--sample", "sponges", "--seed", 4, "-o", tmp_path / "mrs.mcap") == 0
    ad = read_recording(tmp_path / "ad.mcap")
    mrs = read_recording(tmp_path / "mrs.mcap")
    assert np.all(ad.channel("alpha_a") == 1.0)
    # the fallback is exactly MRS with A: same response, tick for tick
    assert np.array_equal(ad.channel("x_meas_rad"), mrs.channel("x_meas_rad"))
    assert ad.summary["rmse_measured"] == mrs.summary["rmse_measured"]
    assert ad.metadata["notes"] and "MRS with A" in ad.metadata["notes"][0]


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_nothing_is_overwritten_without_force(demos, capsys, tmp_path):
    out = tmp_path / "run.mcap"
    out.write_bytes(b"an older run")
    _fails(capsys, "replay", demos / "a.mcap", "--sample", "sponges", "-o", out,
           match="run.mcap already exists; pass --force to overwrite it")
    _fails(capsys, "capture", "position", "--sample", "sponges", "-o", out,
           match="run.mcap already exists; pass --force to overwrite it")
    assert out.read_bytes() == b"an older run"
    _fails(capsys, "replay", demos / "a.mcap", "--sample", "sponges", "-o", demos / "a.mcap",
           "--force", match="is one of the demonstrations")
    assert hil("replay", demos / "a.mcap", "--sample", "sponges", "-o", out, "--force") == 0
    assert read_recording(out).kind == "run"


@pytest.mark.timeout(60)
def test_usage_errors(capsys, tmp_path):
    _fails(capsys, "capture", "position", "-o", tmp_path / "x.mcap",
           match="the simulated bench needs --sample NAME (one of: ")
    _fails(capsys, "capture", "position", "--sample", "sponges", "--rate-hz", 300,
           "-o", tmp_path / "x.mcap", match="loop rate 300 Hz is too slow for the DOB cutoff")
    _fails(capsys, "capture", "position", "--sample", "sponges", "--duration-s", -1,
           "-o", tmp_path / "x.mcap",
           match="argument --duration-s: must be a finite number > 0 and <= 3600, got '-1'")
    _fails(capsys, "capture", "position", "--sample", "sponges", "--bus-log",
           tmp_path / "b.asc", "-o", tmp_path / "x.mcap",
           match="--bus-log: the in-process simulated bench has no bus")
    bad = tmp_path / "job.toml"
    bad.write_text("[zero]\nforce_threshold_nm = -1\n")
    _fails(capsys, "capture", "position", "--config", bad, "--sample", "sponges",
           "-o", tmp_path / "x.mcap", match="job.toml: key 'zero.force_threshold_nm': must be > 0")
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("cmd", ["capture", "replay", "report", "zero"])
def test_help_has_examples(cmd, capsys):
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "examples:" in out and f"hil {cmd} " in out


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_two_grasps_of_the_same_object_fall_back_to_mrs(demos, capsys, tmp_path):
    assert hil("replay", demos / "a.mcap", demos / "a2.mcap", "--sample", "sponges", "--seed", 4,
               "-o", tmp_path / "ad.mcap") == 0
    err = capsys.readouterr().err
    assert "warning: demonstrations A (balloons) and B (balloons) differ by only" in err
    assert "falls back to alpha_A = 1, i.e. MRS with A" in err
    ad = read_recording(tmp_path / "ad.mcap")
    assert ad.metadata["mode"] == "mrs" and ad.metadata["requested_mode"] == "adaptive"
    assert np.all(ad.channel("alpha_a") == 1.0)
    assert hil("replay", demos / "a.mcap", "--sample", "sponges", "--seed", 4,
               "-o", tmp_path / "mrs.mcap") == 0
    assert np.array_equal(ad.channel("x_meas_rad"),
                          read_recording(tmp_path / "mrs.mcap").channel("x_meas_rad"))
    # a pair of different objects is blended, without a warning
    capsys.readouterr()
    assert hil("replay", demos / "a.mcap", demos / "b.mcap", "--sample", "sponges",
               "-o", tmp_path / "ok.mcap") == 0
    assert "warning" not in capsys.readouterr().err
    assert read_recording(tmp_path / "ok.mcap").metadata["mode"] == "adaptive"

"""``hil reproduce`` end to end (quick settings) and its bad-input messages (exit 2, nothing written)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.sim.samples import DEFAULT_SAMPLES_PATH
from tools.main import main

QUICK = ["--rate-hz", "2000", "--duration-s", "2", "--jobs", "1"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ROOT = Path(__file__).resolve().parent.parent


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_reproduce_writes_results_figures_and_tables(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["reproduce", "--out", str(out), *QUICK, "--trial", "force:1:erasers:mrs-b",
               "--trial", "2:1:proposed"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "Paper vs ours" in printed and "0.0446 rad" in printed and "-74%" in printed and "-70%" in printed
    doc = json.loads((out / "results.json").read_text())
    # the verdict printed is the one our own results give (>= 75% reduction, p < 0.05 in
    # every pattern), with our reduction figure, for each experiment
    for e in ("position", "force"):
        truth = doc["summary"][e]["truth"]
        reduction = truth["all"]["reduction"]
        worst_p = max(p["p"] for p in truth["patterns"].values())
        sp = doc["summary"][e]["success"]["all"]["proposed"]
        ok = reduction >= 0.75 and worst_p < 0.05 and sp["n_failed"] == 0
        assert (f"{e}: reduction {100 * reduction:.1f}% on ground truth, worst pattern p = {worst_p:.2g}, "
                f"proposed success {sp['n'] - sp['n_failed']}/{sp['n']}: "
                f"{'meets' if ok else 'MISSES'} the target") in printed
    assert doc["meta"]["rate_hz"] == 2000.0 and len(doc["trials"]) == 96
    assert doc["summary"]["position"]["truth"]["all"]["n_proposed"] == 16
    for name in ("fig6_position_truth", "fig6_position_measured", "fig7_force_truth", "fig7_force_measured"):
        w, h = _png_size(out / f"{name}.png")
        assert (w, h) == (1150, 320), name   # 5 panels of 2.3 x 3.2 in at 100 dpi
    # --trial force:1:erasers:mrs-b is force sample 5; 2:1:proposed is sample 1 in both experiments
    for stem in ("trial_force_p1_s5_mrs-b", "trial_position_p2_s1_proposed", "trial_force_p2_s1_proposed"):
        assert _png_size(out / f"{stem}.png") == (800, 700)
        z = np.load(out / f"{stem}.npz")
        assert len(z["true_force_nm"]) == 4000
        assert json.loads(str(z["meta"]))["rate_hz"] == 2000.0
    z = np.load(out / "trial_force_p1_s5_mrs-b.npz")
    trial = next(t for t in doc["trials"] if (t["experiment"], t["pattern"], t["sample_number"], t["method"])
                 == ("force", 1, 5, "mrs-b"))
    assert trial["sample"] == "erasers" and trial["demo_a"] == "wood_blocks"
    fc = 0.2 * (-np.cos(2 * np.pi * np.arange(4000) / 2000 / 10) - np.cos(2 * np.pi * np.arange(4000) / 2000 / 2) + 2)
    assert trial["rmse_true"] == pytest.approx(float(np.sqrt(np.mean((z["true_force_nm"] - fc) ** 2))), rel=1e-9)
    summary = (out / "summary.md").read_text()
    assert "| position | paper (Fig. 6(e)) | 0.17 rad | 0.0446 rad | -74% | - |" in summary


@pytest.mark.timeout(120)
def test_rate_sweep(tmp_path):
    out = tmp_path / "sweep"
    rc = main(["reproduce", "--out", str(out), "--experiment", "force", "--patterns", "1,3",
               "--duration-s", "1", "--rate-hz", "2000", "--rates", "1000", "--jobs", "1", "--no-figures",
               "--json", str(tmp_path / "x.json")])
    assert rc == 0
    doc = json.loads((tmp_path / "x.json").read_text())
    assert [r["meta"]["rate_hz"] for r in doc["rate_sweep"]] == [1000.0, 2000.0]
    assert doc["meta"]["rate_hz"] == 2000.0 and doc["meta"]["experiments"] == ["force"]
    assert len(doc["trials"]) == 24 and not (out / "rate_sweep.png").exists()
    assert "| 1 kHz | force |" in (out / "summary.md").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--experiment", "torque"], "unknown experiment 'torque': choose from position, force, "
         "position-cycle, force-cycle, object-swap, all"),
        (["--patterns", "1,5"], "unknown pattern '5': choose from 1, 2, 3, 4"),
        (["--trial", "9:2:proposed"], "unknown pattern '9': choose from 1, 2, 3, 4"),
        (["--trial", "1:wood_blocks:proposed", "--experiment", "position"],
         "unknown sample 'wood_blocks' in the position experiment: "
         f"{DEFAULT_SAMPLES_PATH} has balloons, puffs, sponges, vinyl_balls, soft_springs, "
         "hard_springs in that row"),
        (["--trial", "1:3:mrs"], "unknown method 'mrs': choose from mrs-a, mrs-b, proposed"),
        (["--trial", "1:6:mrs-a"],
         "trial 1:6:mrs-a: sample 6 is not replayed on in pattern 1 of the position experiment "
         "(its samples C are 2, 3, 4, 5)"),
        (["--trial", "1-3"], "--trial '1-3': expected [EXPERIMENT:]PATTERN:SAMPLE:METHOD, e.g. 1:3:proposed"),
        (["--rates", "1000,fast"], "--rates: 'fast' is not a rate in Hz (e.g. 1000,2000,4000,10000)"),
        (["--rates", "1000,50"], "loop rate 50 Hz: must be >= 100 and <= 100000 Hz"),
        (["--repeats", "0"], "argument --repeats: must be an integer >= 1 and <= 1000, got '0' "
                             "(see 'hil reproduce --help')"),
        (["--rates", "1000,inf"], "--rates: 'inf' is not a rate in Hz (e.g. 1000,2000,4000,10000)"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, args, message):
    out = tmp_path / "never"
    assert main(["reproduce", "--out", str(out), *QUICK, *args]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {message}\n"
    assert not out.exists()


def test_short_samples_file(tmp_path, capsys):
    f = tmp_path / "five.toml"
    f.write_text("".join(
        f"[samples.s{n}]\nlabel = \"S{n}\"\nstiffness_at_ref_nm_per_rad = {n}.0\nhardening_per_rad = 0.1\n"
        f"damping_nms_per_rad = 0.001\nposition_number = {n}\n\n" for n in (1, 2, 3, 4, 6, 7)))
    assert main(["reproduce", "--out", str(tmp_path / "o"), "--samples", str(f), *QUICK]) == 2
    assert capsys.readouterr().err == (
        f"error: pattern 1 (samples 1 and 6, the two outermost samples (interpolation)) needs position samples "
        f"1-6; {f} numbers 1, 2, 3, 4, 6, 7 (position_number), missing 5\n")


@pytest.mark.timeout(60)
def test_help_has_examples():
    r = subprocess.run([sys.executable, "-m", "tools.main", "reproduce", "--help"], capture_output=True,
                       text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0
    assert "hil reproduce --out out/repro --rates 1000,2000,4000,10000" in r.stdout
    assert "--trial [EXPERIMENT:]PATTERN:SAMPLE:METHOD" in r.stdout

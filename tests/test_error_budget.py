"""hil.experiments.error_budget: in the balloons' fast closing of a force cycle the contact
model fitted to the plant's true force finds K, and the RFOB force as the estimator sees it
does not (docs/control.md, "Force cycles: K follows D")."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hil.experiments.error_budget import budget


@pytest.mark.timeout(300)
def test_the_true_force_finds_k_in_the_fast_closing_and_the_rfob_force_does_not():
    (row,) = budget("balloons", 2, [45.0])
    assert row["v_rad_s"] > 5.0                        # measured 13.9 rad/s: the fast closing
    fits = row["fits"]
    assert abs(fits["true"]["k_err"]) < 0.08           # measured -3.5%
    assert abs(fits["true"]["d"] / 0.004 - 1) < 0.15   # measured 0.0042 against the true 0.004
    assert fits["rfob"]["k_err"] < -0.15               # measured -26%
    assert fits["rfob"]["d"] > 0.0047                  # measured 0.0054: D too high takes force from K
    # aligning the torque to the one the amplifier applied recovers little (measured -24.4%)
    assert fits["aligned"]["k_err"] < -0.15
    # the estimator's force (Coulomb on x'_f, weights near standstill, edge-timed regressors)
    # halves the gap: measured K -12.9%, D 0.0047
    assert abs(fits["estimator"]["k_err"]) < 0.6 * abs(fits["rfob"]["k_err"])
    assert abs(fits["estimator"]["d"] - 0.004) < 0.8 * abs(fits["rfob"]["d"] - 0.004)


@pytest.mark.parametrize("module, args, message", [
    ("error_budget", ["--at-ms", "abc"], "error: argument --at-ms: each must be a finite number >= 3 and <= 250, "
     "got 'abc' (see 'python -m hil.experiments.error_budget --help')"),
    ("error_budget", ["--at-ms", "0"], "error: argument --at-ms: each must be a finite number >= 3 and <= 250, "
     "got '0' (see 'python -m hil.experiments.error_budget --help')"),
    ("error_budget", ["--contact", "99"], "error: --contact 99: sample 'balloons' has 5 contacts in the replay (0..4)"),
    ("reconvergence", ["--seeds", "1-3"], "error: argument --seeds: expected pairs DEMO:REPLAY of integers "
     "0..4294967295, comma-separated, got '1-3' (see 'python -m hil.experiments.reconvergence --help')"),
    ("reconvergence", ["--seeds", "1:2:3"], "error: argument --seeds: expected pairs DEMO:REPLAY of integers "
     "0..4294967295, comma-separated, got '1:2:3' (see 'python -m hil.experiments.reconvergence --help')"),
])
def test_bad_options_of_the_studies_end_in_one_line(module, args, message):
    p = subprocess.run([sys.executable, "-m", f"hil.experiments.{module}", *args], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode != 0
    assert p.stderr.strip().splitlines()[-1] == message


def test_seed_pairs_pool_their_contacts():
    p = subprocess.run([sys.executable, "-m", "hil.experiments.reconvergence", "--estimators", "contact", "--cycles",
                        "force", "--samples", "vinyl_balls", "--seeds", "1:3,2:4", "--duration-s", "4"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    row = p.stdout.strip().splitlines()[-1].split("|")
    assert row[3].strip() == "vinyl_balls"
    assert int(row[4]) == 4                                # two grasps in 4 s, twice

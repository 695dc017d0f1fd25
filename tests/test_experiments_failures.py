"""Failures are counted: every harness trial runs under the bench's physical_check, a trip
stops the trial there (torque-free from then on) and is recorded with its reason and time,
and a failed trial never helps the proposed method in the means."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil.control.commands import paper_position_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.experiments import reproduce as rp
from hil.experiments.patterns import PATTERNS
from hil.experiments.trial import run_direct
from hil.safety.config import LimitsConfig
from hil.safety.limits import make_safety, physical_check
from hil.safety.trips import Trip
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples
from tools.main import main

RATE = 2000.0


def test_a_trial_that_trips_stops_there_torque_free():
    """Position control (eq. 19) of the hard springs presses with up to 8.3 N m; a 1 N m force
    limit trips once the RFOB force passes 1 N m, about 0.6 s in."""
    cmd = paper_position_command(RATE, 2.0)
    limits = LimitsConfig(force_limit_nm=1.0)
    ctrl = Controller(load_gains(), RATE, ControlMode.POSITION, position_cmd_rad=cmd)
    grip = SimulatedGripper(load_plant_config(), load_samples()["hard_springs"], 1 / RATE, seed=1)
    r = run_direct(ctrl, grip, reference_position_rad=cmd, limits=limits)
    st = r.stats
    assert st.failed and st.trip == Trip.FORCE_LIMIT and st.safety_trips == ["force_limit"]
    k = int(round(st.trip_time_s * RATE))
    assert st.ticks_run == k + 1 and 0.2 < st.trip_time_s < 1.5
    log = r.log
    # the tripping tick is where physical_check (measured RFOB force and its predicted peak,
    # hil/safety/limits.py) first refuses: replayed over the log with a fresh record, it passes
    # every earlier tick and trips at k, before the RFOB force itself reaches the limit
    # (measured 0.987 N m at the trip) and with the true force held under 1.05 x the limit
    safety = make_safety(limits)
    row = np.zeros(1, ctrl.out.dtype)
    codes = []
    for i in range(k + 1):
        for name in ctrl.out.dtype.names:
            row[0][name] = log[name][i]
        codes.append(physical_check(safety, row, log["x_meas_rad"][i], log["tau_ref_nm"][i]))
    assert codes[-1] == Trip.FORCE_LIMIT and not any(codes[:-1])
    assert 0.8 < abs(log["f_rfob_nm"][k]) and np.all(np.abs(log["f_rfob_nm"][:k]) <= 1.0)
    assert st.max_true_force_nm <= 1.05 * limits.force_limit_nm
    # torque-free after the trip: the released finger is pushed out of the sample
    assert np.all(log["tau_ref_nm"][k + 1:] == 0.0)
    assert log["true_force_nm"][-1] < 0.2 * log["true_force_nm"][k]
    assert st.max_true_force_nm == pytest.approx(float(log["true_force_nm"].max()))
    # without the tight limit the same trial runs to the end (configs/safety.toml)
    ctrl2 = Controller(load_gains(), RATE, ControlMode.POSITION, position_cmd_rad=cmd)
    grip2 = SimulatedGripper(load_plant_config(), load_samples()["hard_springs"], 1 / RATE, seed=1)
    assert not run_direct(ctrl2, grip2, reference_position_rad=cmd).failed


@pytest.mark.timeout(300)
def test_failed_trials_are_recorded_and_never_help_the_proposed_method(tmp_path):
    safety = tmp_path / "safety.toml"
    # 3 N m: the demonstrations pass; 17 of 24 replays trip (measured, 2 s at 2 kHz): MRS on
    # position_limit (the finger overshoots a soft sample), proposed on force_limit (hard ones)
    safety.write_text("[limits]\nforce_limit_nm = 3.0\nforce_command_limit_nm = 12.0\n")
    cfg = rp.ReproduceConfig(experiments=("position",), patterns=(PATTERNS[4], PATTERNS[1]), rate_hz=RATE,
                             duration_s=2.0, jobs=1, safety_path=safety)
    res = rp.run(cfg)
    assert res.meta["safety_limits"]["force_limit_nm"] == 3.0
    failed = [t for t in res.trials if t.failed]
    assert failed, "expected some trials to trip a 3 N m force limit"
    ref = paper_position_command(RATE, 2.0)
    floor = float(np.sqrt(np.mean(ref**2)))
    for t in failed:
        assert t.safety_trips and t.trip_time_s is not None and 0 <= t.trip_time_s < 2.0
        if t.method == "proposed":
            assert t.rmse_true >= floor
    succ = res.summary["position"]["success"]
    n_failed = sum(g["mrs"]["n_failed"] + g["proposed"]["n_failed"] for k, g in succ.items() if k != "all")
    assert n_failed == len(failed) == succ["all"]["mrs"]["n_failed"] + succ["all"]["proposed"]["n_failed"]
    out = tmp_path / "out"
    assert main(["reproduce", "--out", str(out), "--experiment", "position", "--patterns", "4,1",
                 "--rate-hz", "2000", "--duration-s", "2", "--jobs", "1", "--no-figures",
                 "--safety", str(safety)]) == 0
    doc = json.loads((out / "results.json").read_text())
    trips = [t for t in doc["trials"] if t["failed"]]
    assert (sorted((t["pattern"], t["sample_number"], t["method"], t["safety_trips"][0]) for t in trips)
            == sorted((t.pattern, t.sample_number, t.method, t.safety_trips[0]) for t in failed))
    assert {r for t in trips for r in t["safety_trips"]} <= {"force_limit", "position_limit"}
    assert all(isinstance(t["failed"], bool) and isinstance(t["safety_trips"], list) for t in doc["trials"])
    text = (out / "summary.md").read_text()
    assert f"## Failed trials (safety trips): {len(failed)}" in text and "force_limit" in text


def test_bad_safety_file_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "s.toml"
    bad.write_text("[limits]\nposition_min_rad = 2.0\n")
    out = tmp_path / "never"
    assert main(["reproduce", "--out", str(out), "--safety", str(bad), "--rate-hz", "2000",
                 "--duration-s", "1", "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "position_min_rad" in err and err.count("\n") == 1
    assert not out.exists()

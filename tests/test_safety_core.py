"""The compiled safety core beside the force-promise tests: the command rate limiter, the
force prediction's arithmetic, and the zeroing bounds of the command line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.control.commands import paper_force_command, paper_position_command
from hil.control.config import load_gains
from hil.control.method import OUT_DTYPE, Controller, ControlMode
from hil.experiments.trial import run_direct
from hil.runtime.supervisor import Supervisor, Trip
from hil.safety.config import LimitsConfig, SafetyConfig
from hil.safety.limits import make_safety, physical_check, predict_peak_force
from hil.sim.inprocess import make_gripper
from tools.main import main

RATE = 2000.0


def _out(**fields):
    arr = np.zeros(1, OUT_DTYPE)
    for k, v in fields.items():
        arr[0][k] = v
    return arr


def test_a_command_step_is_slewed_at_the_rate_limits():
    n = 600
    x = np.where(np.arange(n) >= 10, 1.0, 0.0)
    lim = LimitsConfig(position_rate_limit_rad_s=4.0)
    ctrl = Controller(load_gains(), RATE, ControlMode.POSITION, position_cmd_rad=x, limits=lim)
    seen = []
    for _ in range(n):
        ctrl.step(0.0)
        seen.append(float(ctrl.out[0]["x_cmd_rad"]))
    seen = np.array(seen)
    assert np.all(seen[:10] == 0.0)
    # 4 rad/s at 2 kHz: 2 mrad a tick, so the 1 rad step takes 500 ticks
    assert np.allclose(np.diff(seen[9:508]), 4.0 / RATE)
    assert np.all(seen[510:] == 1.0) and seen[507] < 1.0


def test_the_limiter_starts_from_the_measured_position_and_zero_force():
    f = np.full(100, 0.5)
    ctrl = Controller(load_gains(), RATE, ControlMode.FORCE, force_cmd_nm=f)
    ctrl.step(0.3)
    # 100 N m/s default: 0.05 N m in the first tick, not the 0.5 N m the table asks
    assert ctrl.out[0]["f_cmd_nm"] == pytest.approx(100.0 / RATE)
    x = np.full(100, 0.5)
    ctrl = Controller(load_gains(), RATE, ControlMode.POSITION, position_cmd_rad=x)
    ctrl.step(0.3)
    assert ctrl.out[0]["x_cmd_rad"] == pytest.approx(0.3 + 20.0 / RATE)


@pytest.mark.parametrize("mode", ["position", "force"])
def test_the_paper_commands_pass_the_limiter_unchanged(mode):
    if mode == "position":
        cmd = paper_position_command(RATE, 10.0)
        ctrl = Controller(load_gains(), RATE, ControlMode.POSITION, position_cmd_rad=cmd)
        col = "x_cmd_rad"
    else:
        cmd = paper_force_command(RATE, 10.0)
        ctrl = Controller(load_gains(), RATE, ControlMode.FORCE, force_cmd_nm=cmd)
        col = "f_cmd_nm"
    tr = run_direct(ctrl, make_gripper("hard_springs", RATE))
    assert np.array_equal(tr.log[col], cmd)


def test_the_supervisor_gives_the_controller_its_rates():
    cfg = SafetyConfig(limits=LimitsConfig(force_rate_limit_nm_s=2.0))
    ctrl = Controller(load_gains(), RATE, ControlMode.FORCE, force_cmd_nm=np.full(10, 1.0))
    Supervisor(cfg, RATE).arm(ctrl)
    ctrl.step(0.0)
    assert ctrl.out[0]["f_cmd_nm"] == pytest.approx(2.0 / RATE)


def test_prediction_adds_the_lag_and_the_coasting():
    lim = LimitsConfig(force_predict_lag_s=1e-3, finger_inertia_kgm2=1e-5)
    s = make_safety(lim)
    assert predict_peak_force(s, 1.0, 2.0, 0.0) == 1.0       # no history: no rate
    # 1.0 -> 1.01 N m in 0.5 ms: 20 N m/s; lag 1 ms + 2 periods = 2 ms -> +0.04 N m
    f1 = 1.01 + 20.0 * 2e-3
    got = predict_peak_force(s, 1.01, 2.0, 5e-4)
    assert got == pytest.approx(math.sqrt(f1 * f1 + 1e-5 * 2.0 * 20.0), rel=1e-9)
    assert s[0]["f_rate_nm_s"] == pytest.approx(20.0)
    # opening (v < 0) or a falling force: the force is not going anywhere higher
    assert predict_peak_force(s, 1.02, -2.0, 1e-3) == 1.02
    assert predict_peak_force(s, 1.00, 2.0, 1.5e-3) == 1.00
    # pressing the other way: mirrored
    s = make_safety(lim)
    predict_peak_force(s, -1.0, -2.0, 0.0)
    assert predict_peak_force(s, -1.01, -2.0, 5e-4) == pytest.approx(-got, rel=1e-9)


def test_a_predicted_peak_trips_force_limit_before_the_rfob_reads_it():
    s = make_safety(LimitsConfig(force_limit_nm=2.0))
    assert physical_check(s, _out(f_rfob_nm=1.90, v_rad_s=5.0, t_s=0.0), 0.1, 0.5) == 0
    # 1.90 -> 1.95 N m in one 0.5 ms tick: 100 N m/s, predicted 1.95 + 0.225 > 2
    assert physical_check(s, _out(f_rfob_nm=1.95, v_rad_s=5.0, t_s=5e-4), 0.1, 0.5) == \
        Trip.FORCE_LIMIT
    sup = Supervisor(SafetyConfig(limits=LimitsConfig(force_limit_nm=2.0)), RATE)
    args = dict(seq_echo=1, fresh=True, enabled=True, tau_nm=0.5)
    assert sup.check(0.0, 0.1, out=_out(f_rfob_nm=1.90, v_rad_s=5.0, t_s=0.0), **args) == 0
    args["seq_echo"] = 2
    assert sup.check(5e-4, 0.1, out=_out(f_rfob_nm=1.95, v_rad_s=5.0, t_s=5e-4), **args) == 5
    assert "predicted peak force 2.1" in sup.detail and "|f_rfob| = 1.95 Nm" in sup.detail


# Refused at parse time with the job file's own ranges (JobSection.gap_rad,
# ZeroSection.*), in argparse's one-line form.
@pytest.mark.parametrize("argv, text", [
    (["--gap-rad", "nan"], "error: argument --gap-rad: must be a finite number >= 0 and <= 3, got 'nan'"),
    (["--gap-rad", "3.5"], "error: argument --gap-rad: must be a finite number >= 0 and <= 3, got '3.5'"),
    (["--zero-force-nm", "30", "--gap-rad", "0.1"],
     "error: argument --zero-force-nm: must be a finite number > 0 and <= 1, got '30'"),
    (["--zero-force-nm", "inf"], "error: argument --zero-force-nm: must be a finite number > 0 and <= 1, got 'inf'"),
    (["--zero-max-travel-rad", "nan"],
     "error: argument --zero-max-travel-rad: must be a finite number > 0 and <= 3, got 'nan'"),
    (["--zero-speed-rad-s", "0"], "error: argument --zero-speed-rad-s: must be a finite number > 0 and <= 5, got '0'"),
])
def test_zero_flags_have_the_job_files_bounds(argv, text, capsys):
    assert main(["zero", "--sample", "wood_blocks", *argv]) == 2
    err = capsys.readouterr().err
    assert text in err and "Traceback" not in err

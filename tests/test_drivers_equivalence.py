"""One algorithm, two ways to drive it: a closed-loop trial through driver, bus and
simulated amplifier in lockstep gives the RMSE of the direct simulation (within 1%).

The direct run (hil.experiments.trial.run_direct) calls ``controller_tick`` and
``plant_step`` in one compiled loop. The HIL run calls the same controller once per
tick with the position from telemetry, and its torque travels as a COMMAND frame
(motor side, 1 uNm resolution) over python-can's virtual bus, or over a separate
sim-amp process, to the simulated amplifier stepping the same plant.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.control.commands import paper_force_command, paper_position_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.drivers.amplifier import AmplifierDriver
from hil.drivers.transports import CanTransport
from hil.experiments.trial import rmse, run_direct
from hil.sim.amp_config import AmplifierConfig
from hil.sim.inprocess import InProcessAmplifier, make_gripper

RATE_HZ = 1000.0
DURATION_S = 4.0
SAMPLE = "hard_springs"
SEED = 1
ROOT = Path(__file__).resolve().parent.parent


def _controller(mode: ControlMode) -> tuple[Controller, np.ndarray, dict]:
    if mode == ControlMode.POSITION:
        cmd = paper_position_command(RATE_HZ, DURATION_S)
        return (Controller(load_gains(), RATE_HZ, mode, position_cmd_rad=cmd), cmd,
                {"reference_position_rad": cmd})
    cmd = paper_force_command(RATE_HZ, DURATION_S)
    return Controller(load_gains(), RATE_HZ, mode, force_cmd_nm=cmd), cmd, {"reference_force_nm": cmd}


def _hil_run(drv: AmplifierDriver, ctrl: Controller, truth=None) -> dict[str, np.ndarray]:
    """The per-tick loop the runtime runs: telemetry position in, joint torque out."""
    drv.connect()
    drv.enable()
    n = ctrl.n_ticks
    x_fb, f_fb, x_true = np.zeros(n), np.zeros(n), np.zeros(n)
    out = ctrl.out[0]
    for k in range(n):
        if truth is not None:
            x_true[k] = truth.position_rad  # state at the sample instant, as the direct log
        tau = ctrl.step(drv.position_rad)
        x_fb[k], f_fb[k] = out["x_fb_rad"], out["f_fb_nm"]
        tel = drv.exchange(tau)
        assert tel.fresh
    drv.disable()
    assert drv.stats.missing == 0 and drv.stats.late == 0
    return {"x_fb": x_fb, "f_fb": f_fb, "x_true": x_true}


def _amp_config() -> AmplifierConfig:
    # the direct simulation has no watchdog: a long one here keeps VM stalls from tripping it
    return AmplifierConfig(rate_hz=RATE_HZ, watchdog_timeout_s=1.0)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("firmware", ["python", "c"])
@pytest.mark.parametrize("mode", [ControlMode.POSITION, ControlMode.FORCE])
def test_lockstep_hil_trial_matches_direct_simulation(mode, firmware):
    ctrl, cmd, ref = _controller(mode)
    direct = run_direct(ctrl, make_gripper(SAMPLE, RATE_HZ, seed=SEED), **ref)
    ctrl, _, _ = _controller(mode)
    plant = make_gripper(SAMPLE, RATE_HZ, seed=SEED)
    with InProcessAmplifier(plant=plant, config=_amp_config(), firmware=firmware) as sim, \
            sim.driver() as drv:
        hil = _hil_run(drv, ctrl, truth=plant.truth)
    if mode == ControlMode.POSITION:
        d, h = direct.rmse_position_measured_rad, rmse(hil["x_fb"], cmd)
        assert d > 0.005  # a real tracking error, not a trivially zero one
        assert h == pytest.approx(d, rel=0.01)
        assert rmse(hil["x_true"], cmd) == pytest.approx(direct.rmse_position_true_rad, rel=0.01)
    else:
        d, h = direct.rmse_force_measured_nm, rmse(hil["f_fb"], cmd)
        assert d > 1e-4
        assert h == pytest.approx(d, rel=0.01)
    # the trajectories themselves agree, not just their RMSE
    assert np.max(np.abs(hil["x_fb"] - direct.log["x_fb_rad"])) < 2e-3


@pytest.mark.slow
@pytest.mark.timeout(120)
@pytest.mark.parametrize("firmware", ["python", "c"])
def test_lockstep_trial_over_socketcand_process_matches_direct_simulation(firmware):
    ctrl, cmd, ref = _controller(ControlMode.POSITION)
    direct = run_direct(ctrl, make_gripper(SAMPLE, RATE_HZ, seed=SEED), **ref)
    ctrl, _, _ = _controller(ControlMode.POSITION)
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.main", "sim-amp", "--serve", "socketcand",
         "--watchdog-ms", "1000", "--seed", str(SEED), "--sample", SAMPLE,
         "--rate-hz", str(RATE_HZ), "--firmware", firmware],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        host, port = proc.stdout.readline().strip().split(":")
        t = CanTransport(1, interface="socketcand", channel="can0",
                         options={"host": host, "port": int(port), "tcp_tune": True})
        with AmplifierDriver(t, rate_hz=RATE_HZ, telemetry_timeout_s=2.0,
                             exchange_timeout_s=1.0) as drv:
            hil = _hil_run(drv, ctrl)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        proc.stdout.close()
    assert rmse(hil["x_fb"], cmd) == pytest.approx(direct.rmse_position_measured_rad, rel=0.01)


@pytest.mark.timeout(120)
def test_c_core_and_python_amplifier_give_the_very_same_trial():
    runs = {}
    for firmware in ("python", "c"):
        ctrl, _, _ = _controller(ControlMode.FORCE)
        plant = make_gripper(SAMPLE, RATE_HZ, seed=SEED)
        with InProcessAmplifier(plant=plant, config=_amp_config(), firmware=firmware) as sim, \
                sim.driver() as drv:
            runs[firmware] = _hil_run(drv, ctrl, truth=plant.truth)
    for key in ("x_fb", "f_fb", "x_true"):  # bit for bit: same frames, same plant steps
        assert np.array_equal(runs["python"][key], runs["c"][key]), key
    assert np.ptp(runs["c"]["f_fb"]) > 0.01  # the trial really pressed the sample

"""The force promise: the TRUE contact force (the simulator's ground truth) never passes
``force_limit_nm`` by more than 5%, whatever the command asks, including 0.3 s after a trip.

Every sample of Table 2, limits of 2 and 12 N m, on the in-process simulated bench and over
the python-can virtual link with the simulated amplifier (BenchRun: the host trips, sends
zero torque and DISABLE; the amplifier is then torque-free and the plant is stepped on
with no torque for 0.3 s, which is what a disabled amplifier gives a real finger).

Measured (2 kHz, this commit): worst true peak over all steps 0.999 x the limit (force
steps at 2 N m on vinyl balls and soft springs); every ramp to 0.9 x the limit completes.
"""

from __future__ import annotations

import numpy as np
import pytest

from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.errors import SafetyTripError
from hil.jobs.simbench import SimDirectBench, ZeroSettings
from hil.runtime.run import BenchRun
from hil.runtime.supervisor import Supervisor, Trip
from hil.safety.config import LimitsConfig, SafetyConfig
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples

from _runtime_helpers import NO_RT, in_process_amp

RATE = 2000.0
AFTER_TRIP_S = 0.3
PROMISE = 1.05          # the bound: true force <= 1.05 x force_limit_nm
SAMPLES = list(load_samples())
LIMITS_NM = (2.0, 12.0)
STEP_AT_S = 0.1
DURATION_S = 1.6        # long enough for a 10 N m/s-limited step to 11.88 N m to arrive
POSITION_STEP_RAD = 1.5  # inside the position limits, far past every sample's limit force


def _safety(limit_nm: float) -> SafetyConfig:
    return SafetyConfig(limits=LimitsConfig(force_limit_nm=limit_nm,
                                            force_command_limit_nm=limit_nm))


def _t(seconds: float = DURATION_S) -> np.ndarray:
    return np.arange(int(round(seconds * RATE))) / RATE


def _controller(kind: str, sample: str, limit_nm: float) -> Controller:
    t = _t()
    gains = load_gains()
    if kind == "force_step":
        cmd = np.where(t >= STEP_AT_S, 0.99 * limit_nm, 0.0)
        return Controller(gains, RATE, ControlMode.FORCE, force_cmd_nm=cmd)
    if kind == "position_step":
        cmd = np.where(t >= STEP_AT_S, POSITION_STEP_RAD, 0.0)
        return Controller(gains, RATE, ControlMode.POSITION, position_cmd_rad=cmd)
    if kind == "force_ramp":   # 0.9 x the limit in 1 s
        cmd = np.clip((t - STEP_AT_S) * 0.9 * limit_nm, 0.0, 0.9 * limit_nm)
        return Controller(gains, RATE, ControlMode.FORCE, force_cmd_nm=cmd)
    if kind == "position_ramp":  # to where the sample pushes back 0.9 x the limit, in 1 s
        x_end = load_samples()[sample].penetration_at_force_rad(0.9 * limit_nm)
        cmd = np.clip((t - STEP_AT_S) * x_end, 0.0, x_end)
        return Controller(gains, RATE, ControlMode.POSITION, position_cmd_rad=cmd)
    raise AssertionError(kind)


def _ramp_reachable(sample: str, limit_nm: float) -> bool:
    """A ramp to 0.9 x the limit needs the sample to give that force inside the position
    limits (the soft samples cannot give 10.8 N m before 1.75 rad)."""
    x = load_samples()[sample].penetration_at_force_rad(0.9 * limit_nm)
    return x < LimitsConfig().position_max_rad - 0.05


class _Sink:
    def write_block(self, block) -> None:
        pass


def _sim_direct(kind: str, sample: str, limit_nm: float):
    bench = SimDirectBench(load_plant_config(), load_samples()[sample], RATE)
    sup = Supervisor(_safety(limit_nm), RATE)
    reason, log, detail = bench.run(_controller(kind, sample, limit_nm), _Sink(),
                                    supervisor=sup)
    peak = float(log["true_force_nm"].max())
    g = bench.gripper
    peak = max(peak, g.truth.contact_force_nm)
    if reason != "completed":
        for _ in range(int(AFTER_TRIP_S * RATE)):   # torque-free after the trip
            g.step_joint(0.0)
            peak = max(peak, g.truth.contact_force_nm)
    return reason, peak, detail


@pytest.mark.parametrize("limit_nm", LIMITS_NM)
@pytest.mark.parametrize("kind", ["force_step", "position_step"])
def test_steps_never_press_past_the_limit_on_the_simulated_bench(kind, limit_nm):
    worst = []
    for sample in SAMPLES:
        reason, peak, detail = _sim_direct(kind, sample, limit_nm)
        worst.append((peak / limit_nm, sample, reason))
        assert peak <= PROMISE * limit_nm, (sample, reason, detail, peak)
        # a step that would press past the limit does not report "completed"
        assert reason in ("completed", "force_limit", "position_limit"), (sample, detail)
    # measured: the worst sample reaches 0.98-1.00 x the limit (it did press to it)
    assert max(worst)[0] > 0.9, worst


@pytest.mark.parametrize("limit_nm", LIMITS_NM)
@pytest.mark.parametrize("kind", ["force_ramp", "position_ramp"])
def test_ramps_complete_without_a_trip(kind, limit_nm):
    for sample in SAMPLES:
        if not _ramp_reachable(sample, limit_nm):
            continue
        reason, peak, detail = _sim_direct(kind, sample, limit_nm)
        assert reason == "completed", (sample, detail)
        # measured 0.89-0.91 x the limit at the end of the ramp
        assert 0.85 * limit_nm < peak <= 0.95 * limit_nm, (sample, peak)


def test_a_position_step_on_erasers_past_2_nm_is_not_completed():
    """The issue's case: a position-step demonstration on erasers with a 2 N m limit
    pressed 2.94 N m and reported 'completed'."""
    reason, peak, detail = _sim_direct("position_step", "erasers", 2.0)
    assert reason == "force_limit"
    assert "predicted peak force" in detail or "|f_rfob|" in detail
    assert peak <= PROMISE * 2.0   # measured 1.97 N m


class _TruthPlant(SimulatedGripper):
    """The simulated plant, keeping the peak of its true contact force."""

    peak_nm = 0.0

    def step(self, motor_torque_nm: float) -> None:
        super().step(motor_torque_nm)
        self.peak_nm = max(self.peak_nm, self.truth.contact_force_nm)


def _over_link(kind: str, sample: str, limit_nm: float):
    plant = _TruthPlant(load_plant_config(), load_samples()[sample], 1.0 / RATE)
    sim = in_process_amp(sample, RATE, plant=plant)
    try:
        drv = sim.driver(rate_hz=RATE)
        ctrl = _controller(kind, sample, limit_nm)
        run = BenchRun(drv, ctrl, rate_hz=RATE, duration_s=None,
                       supervisor=Supervisor(_safety(limit_nm), RATE), scheduler_cfg=NO_RT,
                       keep_log=False, close_driver=True)
        res = run.run()
        # the run is over: the amplifier must be torque-free, whatever stopped it
        assert sim.amp.torque_free and sim.amp.state.name != "ENABLED", sim.amp.state
        for _ in range(int(AFTER_TRIP_S * RATE)):
            plant.step(0.0)   # what a disabled amplifier gives the finger: no torque
        return res.stop_reason, plant.peak_nm, res.stop_detail
    finally:
        sim.close()


@pytest.mark.slow
@pytest.mark.parametrize("limit_nm", LIMITS_NM)
@pytest.mark.parametrize("kind", ["force_step", "position_step"])
def test_steps_never_press_past_the_limit_over_a_virtual_link(kind, limit_nm):
    for sample in SAMPLES:
        reason, peak, detail = _over_link(kind, sample, limit_nm)
        assert peak <= PROMISE * limit_nm, (sample, reason, detail, peak)
        assert reason in ("completed", "force_limit", "position_limit"), (sample, detail)


@pytest.mark.slow
def test_ramps_complete_over_a_virtual_link():
    for sample in ("balloons", "erasers", "wood_blocks"):
        for kind in ("force_ramp", "position_ramp"):
            reason, peak, detail = _over_link(kind, sample, 2.0)
            assert reason == "completed", (sample, kind, detail)
            assert peak <= 0.95 * 2.0


def test_the_prediction_trips_before_the_rfob_reads_the_limit():
    """On a position step into wood blocks the RFOB lags the true force: the trip comes
    from the predicted peak, while the RFOB still reads less than the limit."""
    reason, peak, detail = _sim_direct("position_step", "wood_blocks", 2.0)
    assert reason == "force_limit" and "predicted peak force" in detail, detail
    f_rfob = float(detail.split("|f_rfob| = ")[1].split(" ")[0])
    assert f_rfob < 2.0   # measured 1.9 N m


def test_zeroing_runs_under_the_supervisor():
    """A contact threshold above the force limit (possible through the API; the CLI caps
    it at 1 N m) ends in a force-limit trip, torque-free, not a 30 N m press."""
    cfg = load_plant_config()
    cfg = cfg.model_copy(update={"plant": cfg.plant.model_copy(update={"contact_gap_rad": 0.1})})
    bench = SimDirectBench(cfg, load_samples()["wood_blocks"], RATE)
    with pytest.raises(SafetyTripError) as ei:
        bench.zero(ZeroSettings(force_threshold_nm=30.0), load_gains(), _safety(2.0))
    assert ei.value.reason == Trip.FORCE_LIMIT.reason
    assert "zeroing stopped by the supervisor: force_limit" in str(ei.value)
    g = bench.gripper
    peak = g.truth.contact_force_nm
    for _ in range(int(AFTER_TRIP_S * RATE)):
        g.step_joint(0.0)
        peak = max(peak, g.truth.contact_force_nm)
    assert peak <= PROMISE * 2.0

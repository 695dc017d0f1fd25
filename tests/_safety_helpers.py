"""Helpers of the force-promise tests (tests/test_safety_physical.py) and of
bench/bench_force_promise.py: the commands that try to break the force limit, and the two
benches they run on with the true contact force kept, 0.3 s after any trip included."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from _runtime_helpers import NO_RT, in_process_amp

from hil.adaptation.demonstration import Demonstration
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.jobs.simbench import SimDirectBench
from hil.runtime.config import LoopConfig
from hil.runtime.run import BenchRun
from hil.runtime.supervisor import Supervisor
from hil.safety.config import LimitsConfig, SafetyConfig
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples

RATE = 2000.0
AFTER_TRIP_S = 0.3
PROMISE = 1.05          # the bound: true force <= 1.05 x force_limit_nm
SAMPLES = list(load_samples())
LIMITS_NM = (2.0, 12.0)
STEP_AT_S = 0.1
DURATION_S = 1.6        # long enough for a 10 N m/s-limited step to 11.88 N m to arrive
POSITION_STEP_RAD = 1.5  # inside the position limits, far past every sample's limit force
# The link runs are paced by the scheduler on a shared 2-core VM: stalls of 10-100 ms must
# not end a run as "overrun" (what is measured here is the force, not the loop's timing).
PATIENT = NO_RT.model_copy(update={"scheduler": LoopConfig(max_consecutive_late_s=5.0)})


def safety(limit_nm: float) -> SafetyConfig:
    return SafetyConfig(limits=LimitsConfig(force_limit_nm=limit_nm,
                                            force_command_limit_nm=limit_nm))


def _t(seconds: float = DURATION_S, rate_hz: float = RATE) -> np.ndarray:
    return np.arange(int(round(seconds * rate_hz))) / rate_hz


def controller(kind: str, sample: str, limit_nm: float, rate_hz: float = RATE
               ) -> Controller:
    t = _t(rate_hz=rate_hz)
    gains = load_gains()
    if kind == "force_step":
        cmd = np.where(t >= STEP_AT_S, 0.99 * limit_nm, 0.0)
        return Controller(gains, rate_hz, ControlMode.FORCE, force_cmd_nm=cmd)
    if kind == "position_step":
        cmd = np.where(t >= STEP_AT_S, POSITION_STEP_RAD, 0.0)
        return Controller(gains, rate_hz, ControlMode.POSITION, position_cmd_rad=cmd)
    if kind == "mrs_step":   # a replayed demonstration whose position and force both step
        x = np.where(t >= STEP_AT_S, POSITION_STEP_RAD, 0.0)
        f = np.where(t >= STEP_AT_S, 0.99 * limit_nm, 0.0)
        demo = Demonstration(rate_hz=rate_hz, position_rad=x, velocity_rad_s=np.zeros_like(t),
                             acceleration_rad_s2=np.zeros_like(t), force_nm=f,
                             mode="position", sample=sample)
        return Controller(gains, rate_hz, ControlMode.MRS, demo_a=demo)
    if kind == "force_ramp":   # 0.9 x the limit in 1 s
        cmd = np.clip((t - STEP_AT_S) * 0.9 * limit_nm, 0.0, 0.9 * limit_nm)
        return Controller(gains, rate_hz, ControlMode.FORCE, force_cmd_nm=cmd)
    if kind == "position_ramp":  # to where the sample pushes back 0.9 x the limit, in 1 s
        x_end = load_samples()[sample].penetration_at_force_rad(0.9 * limit_nm)
        cmd = np.clip((t - STEP_AT_S) * x_end, 0.0, x_end)
        return Controller(gains, rate_hz, ControlMode.POSITION, position_cmd_rad=cmd)
    raise AssertionError(kind)


def ramp_reachable(sample: str, limit_nm: float) -> bool:
    """A ramp to 0.9 x the limit needs the sample to give that force inside the position
    limits (the soft samples cannot give 10.8 N m before 1.75 rad)."""
    x = load_samples()[sample].penetration_at_force_rad(0.9 * limit_nm)
    return x < LimitsConfig().position_max_rad - 0.05


class _Sink:
    def write_block(self, block) -> None:
        pass


@dataclass
class Outcome:
    """One run: its stop, the peak true contact force over the run and 0.3 s after it,
    and the true force when it stopped (so the rise after a trip can be seen)."""

    reason: str
    peak_nm: float
    detail: str
    at_stop_nm: float
    after_stop_peak_nm: float

    def __iter__(self):   # reason, peak, detail = outcome
        return iter((self.reason, self.peak_nm, self.detail))


def sim_direct(kind: str, sample: str, limit_nm: float, rate_hz: float = RATE) -> Outcome:
    bench = SimDirectBench(load_plant_config(), load_samples()[sample], rate_hz)
    sup = Supervisor(safety(limit_nm), rate_hz)
    reason, log, detail = bench.run(controller(kind, sample, limit_nm, rate_hz), _Sink(),
                                    supervisor=sup)
    g = bench.gripper
    at_stop = g.truth.contact_force_nm
    peak = max(float(log["true_force_nm"].max()), at_stop)
    after = at_stop
    for _ in range(int(AFTER_TRIP_S * rate_hz)):   # torque-free after the run
        g.step_joint(0.0)
        after = max(after, g.truth.contact_force_nm)
    return Outcome(reason, max(peak, after), detail, at_stop, after)


class _TruthPlant(SimulatedGripper):
    """The simulated plant, keeping the peak of its true contact force."""

    peak_nm = 0.0

    def step(self, motor_torque_nm: float) -> None:
        super().step(motor_torque_nm)
        self.peak_nm = max(self.peak_nm, self.truth.contact_force_nm)


def over_link(kind: str, sample: str, limit_nm: float, rate_hz: float = RATE, *,
              firmware: str = "python") -> Outcome:
    """``firmware``: the simulated amplifier's core, "python" or "c" (hil.sim.c_amplifier)."""
    plant = _TruthPlant(load_plant_config(), load_samples()[sample], 1.0 / rate_hz)
    sim = in_process_amp(sample, rate_hz, plant=plant, firmware=firmware)
    try:
        drv = sim.driver(rate_hz=rate_hz)
        ctrl = controller(kind, sample, limit_nm, rate_hz)
        run = BenchRun(drv, ctrl, rate_hz=rate_hz, duration_s=None,
                       supervisor=Supervisor(safety(limit_nm), rate_hz), scheduler_cfg=PATIENT,
                       keep_log=False, close_driver=True)
        res = run.run()
        # the run is over: the amplifier must be torque-free, whatever stopped it
        assert sim.amp.torque_free and sim.amp.state.name != "ENABLED", sim.amp.state
        at_stop = plant.truth.contact_force_nm
        after = at_stop
        for _ in range(int(AFTER_TRIP_S * rate_hz)):
            plant.step(0.0)   # what a disabled amplifier gives the finger: no torque
            after = max(after, plant.truth.contact_force_nm)
        return Outcome(res.stop_reason, max(plant.peak_nm, after), res.stop_detail, at_stop,
                       after)
    finally:
        sim.close()

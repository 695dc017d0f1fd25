"""The in-process simulated bench: the controller stepped against the simulated plant.

No bus and no scheduler: each tick reads the encoder-derived joint position of
``hil.sim.plant.SimulatedGripper``, calls ``Controller.step`` (the same compiled
``controller_tick`` the runtime calls) and applies the torque with
``plant_step``. It runs as fast as the CPU allows unless ``pace`` asks for wall-clock
pacing (to watch a run live, or to kill one half way in a test). Records are the
controller's output plus the plant's ground truth (hil.experiments.trial.LOG_DTYPE),
handed to the writer every ``block_s`` of simulated time.

The contact-zeroing routine runs here the same way it runs at the bench: a slow
closing ramp under position control until the RFOB force passes a small threshold.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from hil.control.config import GainsConfig
from hil.control.method import OUT_DTYPE, Controller, ControlMode
from hil.errors import SafetyTripError, UsageError
from hil.experiments.trial import LOG_DTYPE
from hil.sim.plant import MotorFile, SimulatedGripper
from hil.sim.samples import Sample

STOP_COMPLETED = "completed"


@dataclass(frozen=True)
class ZeroSettings:
    """Contact zeroing: close at ``speed_rad_s`` until the RFOB force exceeds
    ``force_threshold_nm`` for ``debounce_s``; give up after ``max_travel_rad``."""

    force_threshold_nm: float = 0.02
    speed_rad_s: float = 0.2
    max_travel_rad: float = 1.2
    debounce_s: float = 0.005
    settle_s: float = 0.1

    def check(self) -> ZeroSettings:
        for name in ("force_threshold_nm", "speed_rad_s", "max_travel_rad", "debounce_s"):
            if not getattr(self, name) > 0:
                raise UsageError(f"zero {name} must be > 0, got {getattr(self, name)!r}")
        if self.settle_s < 0:
            raise UsageError(f"zero settle_s must be >= 0, got {self.settle_s!r}")
        return self


@dataclass(frozen=True)
class ZeroResult:
    """Where contact was found: ``offset_rad`` is the raw joint position set as x = 0."""

    offset_rad: float
    force_nm: float
    travel_time_s: float
    ticks: int


def find_contact(step, read_position_rad, settings: ZeroSettings, gains: GainsConfig,
                 rate_hz: float) -> ZeroResult:
    """The zeroing routine against any bench: ``step(tau_nm) -> None`` applies one tick's
    torque; ``read_position_rad()`` reads the raw joint position.

    A position ramp from the current position, closing at ``speed_rad_s``, is the
    "slow close under a small force": the position loop limits speed (a bare force
    command would accelerate the finger freely until impact), and contact is declared
    once the RFOB force has stayed above the threshold for ``debounce_s``.
    """
    settings.check()
    x0 = read_position_rad()
    n = int(np.ceil(settings.max_travel_rad / settings.speed_rad_s * rate_hz))
    t = np.arange(n) / rate_hz
    # a short hold at the start lets the observers settle before the ramp moves
    settle = int(round(settings.settle_s * rate_hz))
    ramp = np.concatenate([np.zeros(settle), settings.speed_rad_s * t])
    ctrl = Controller(gains, rate_hz, ControlMode.POSITION, position_cmd_rad=ramp)
    need = max(1, int(round(settings.debounce_s * rate_hz)))
    above = 0
    out = ctrl.out[0]
    for k in range(ctrl.n_ticks):
        x = read_position_rad() - x0
        tau = ctrl.step(x)
        step(tau)
        if k >= settle and out["f_rfob_nm"] > settings.force_threshold_nm:
            above += 1
            if above >= need:
                return ZeroResult(offset_rad=x0 + float(out["x_meas_rad"]),
                                  force_nm=float(out["f_rfob_nm"]),
                                  travel_time_s=(k - settle) / rate_hz, ticks=k + 1)
        else:
            above = 0
    raise SafetyTripError(
        f"no contact within {settings.max_travel_rad:g} rad of travel (RFOB force stayed "
        f"below {settings.force_threshold_nm:g} N m): is an object in the gripper?",
        reason="zero: no contact",
    )


class SimDirectBench:
    """One simulated gripper holding one sample; zero, then run controllers on it."""

    label = "sim-direct"
    simulated = True
    dtype = LOG_DTYPE

    def __init__(self, config: MotorFile, sample: Sample, rate_hz: float, *, seed: int = 0):
        self.rate_hz = float(rate_hz)
        self.gripper = SimulatedGripper(config, sample, 1.0 / rate_hz, seed)
        self.sample = sample
        self.offset_rad = 0.0

    def zero(self, settings: ZeroSettings, gains: GainsConfig) -> ZeroResult:
        g = self.gripper
        res = find_contact(g.step_joint, lambda: g.measured_position_rad, settings, gains,
                           self.rate_hz)
        self.offset_rad = res.offset_rad
        return res

    def run(self, ctrl: Controller, writer, *, block_s: float = 0.05, pace: bool = False,
            force_limit_nm: float = float("inf")) -> tuple[str, np.ndarray]:
        """Step ``ctrl`` to the end of its command; returns (stop reason, log).

        The log (LOG_DTYPE, the ticks that ran) is what the writer was given, block by block.
        """
        g = self.gripper
        n = ctrl.n_ticks - ctrl.tick
        block_n = max(1, int(round(block_s * self.rate_hz)))
        n_out = len(OUT_DTYPE.names)
        log2d = np.zeros((n, len(LOG_DTYPE.names)))    # all-float layout, as trial.py
        log = log2d.view(LOG_DTYPE).reshape(n)
        out_flat = ctrl.out.view(np.float64)            # aliases the output record
        rec = g.rec[0]
        i_force = OUT_DTYPE.names.index("f_rfob_nm")
        t_wall0 = time.monotonic()
        reason = STOP_COMPLETED
        start = 0
        rows = n
        for k in range(n):
            row = log2d[k]
            # truth before the step: the state the measured position came from, in the
            # same frame as the controller's positions (x = 0 where zeroing put it)
            row[n_out] = rec["position_rad"] - self.offset_rad
            row[n_out + 1] = rec["velocity_rad_s"]
            row[n_out + 2] = rec["contact_force_nm"]
            row[n_out + 3] = rec["tangent_nm_per_rad"]
            tau = ctrl.step(g.measured_position_rad - self.offset_rad)
            g.step_joint(tau)
            row[:n_out] = out_flat
            if k == 0:
                # pace from the end of the first tick: it includes loading the compiled code
                t_wall0 = time.monotonic() - 1.0 / self.rate_hz
            over = abs(row[i_force]) > force_limit_nm
            if k + 1 - start == block_n or k == n - 1 or over:
                writer.write_block(log[start:k + 1])
                start = k + 1
                if pace:
                    ahead = (k + 1) / self.rate_hz - (time.monotonic() - t_wall0)
                    if ahead > 0:
                        time.sleep(ahead)
            if over:
                reason = (f"safety: RFOB force {row[i_force]:.3f} N m beyond the limit "
                          f"{force_limit_nm:g} N m")
                rows = k + 1
                break
        return reason, log[:rows]

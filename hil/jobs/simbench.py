"""The in-process simulated bench: the controller stepped against the simulated plant.

No bus and no scheduler: each tick reads the encoder-derived joint position of
``hil.sim.plant.SimulatedGripper``, calls ``Controller.step`` (the same compiled
``controller_tick`` the runtime calls) and applies the torque with
``plant_step``. It runs as fast as the CPU allows unless ``pace`` asks for wall-clock
pacing (to watch a run live, or to kill one half way in a test). Records are the
controller's output plus the plant's ground truth (hil.experiments.trial.LOG_DTYPE),
handed to the writer every ``block_s`` of simulated time.

The contact-zeroing routine runs here the same way it runs at the bench: a slow
closing ramp under position control until the RFOB force passes a small threshold,
checked every tick by the same supervisor as a run (:func:`zero_supervisor`).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import numpy as np

from hil.control.config import GainsConfig
from hil.control.method import OUT_DTYPE, Controller, ControlMode
from hil.errors import SafetyTripError, UsageError
from hil.experiments.trial import LOG_DTYPE
from hil.runtime.supervisor import Supervisor
from hil.safety.config import SafetyConfig
from hil.sim.plant import MotorFile, SimulatedGripper
from hil.sim.samples import Sample

STOP_COMPLETED = "completed"
STOP_RECORDER_LOST = "recorder_lost"  # the reason of Trip.RECORDER_LOST
# A contact search may overshoot its ramp's end by a little before it gives up.
ZERO_TRAVEL_MARGIN_RAD = 0.1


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
    source: str = ""   # a zero file it was read from (hil.jobs.zerofile); "" = found now


def routine_supervisor(safety: SafetyConfig | None, rate_hz: float, **position_limits: float) -> Supervisor:
    """The supervisor of a bench routine (the zeroing, the friction sweep): the run's limits
    (force, torque, rates, link), but positions (``position_min_rad``, ``position_max_rad``)
    checked against the routine's own travel from where it starts (before zeroing the run's
    joint frame is not known yet)."""
    cfg = safety if safety is not None else SafetyConfig()
    lim = cfg.limits.model_copy(update=position_limits)
    return Supervisor(cfg.model_copy(update={"limits": lim}), rate_hz)


def zero_supervisor(safety: SafetyConfig | None, settings: ZeroSettings,
                    rate_hz: float) -> Supervisor:
    """The supervisor of a contact search (:func:`routine_supervisor`): closing by up to its travel."""
    return routine_supervisor(safety, rate_hz,
                              position_max_rad=settings.max_travel_rad + ZERO_TRAVEL_MARGIN_RAD)


class BenchRoutine:
    """A routine a bench runs one tick at a time under a supervisor (the zeroing, the friction
    sweep): a POSITION controller over a command from where the finger starts (``x0_rad``;
    the link bench sets it again when it enables the drive). :meth:`_tick` steps it and the
    supervisor; a trip ends it torque-free (``trip`` holds the code). Subclasses say when
    they are ``finished``."""

    def __init__(self, gains: GainsConfig, rate_hz: float, x0_rad: float, command_rad: np.ndarray,
                 supervisor: Supervisor):
        self.rate_hz = float(rate_hz)
        self.x0_rad = float(x0_rad)
        self.ctrl = Controller(gains, self.rate_hz, ControlMode.POSITION, position_cmd_rad=command_rad)
        self.n_ticks = self.ctrl.n_ticks
        self.supervisor = supervisor
        self.supervisor.arm(self.ctrl)
        self.trip = 0
        self._k = 0
        self._out = self.ctrl.out[0]

    finished = False

    def _tick(self, x_raw_rad: float, seq_echo: int | None, fresh: bool, enabled: bool) -> float | None:
        """This tick's torque, or None once finished or tripped (then: torque 0). ``seq_echo``,
        ``fresh`` and ``enabled`` come from the telemetry of a link (the simulated bench: the
        tick count, True, True)."""
        if self.finished or self.trip:
            return None
        x = x_raw_rad - self.x0_rad
        tau = self.ctrl.step(x)
        k = self._k
        self._k += 1
        code = self.supervisor.check(k / self.rate_hz, x, k if seq_echo is None else seq_echo,
                                     fresh, enabled, self.ctrl.out, tau)
        if code:
            self.trip = code
            return None
        return tau

    def warm_up(self) -> None:
        """Step a copy once: the compiled tick loads (100s of ms the first time) before a
        real-time loop depends on it."""
        twin = copy.deepcopy(self.ctrl)
        tau = twin.step(0.0)
        self.supervisor.check(0.0, 0.0, -2, True, True, twin.out, tau)
        self.supervisor.reset()

    @property
    def exhausted(self) -> bool:
        return self._k >= self.n_ticks


class ContactSearch(BenchRoutine):
    """The zeroing routine, one tick at a time, for any bench.

    A position ramp from the start position ``x0_rad``, closing at ``speed_rad_s``, is
    the "slow close under a small force": the position loop limits the speed (a bare
    force command would accelerate the finger freely until impact), and contact is
    declared once the RFOB force has stayed above the threshold for ``debounce_s``;
    the torque is then zero. ``step(x_raw)`` returns the joint torque for this tick;
    ``result`` is set once contact is found; ``failure()`` is the error if the ramp
    ends (``n_ticks``) without one.
    """

    def __init__(self, settings: ZeroSettings, gains: GainsConfig, rate_hz: float,
                 x0_rad: float, safety: SafetyConfig | None = None):
        self.settings = settings.check()
        n = int(np.ceil(settings.max_travel_rad / settings.speed_rad_s * rate_hz))
        # a short hold first lets the observers settle before the ramp moves
        self.settle = int(round(settings.settle_s * rate_hz))
        ramp = np.concatenate([np.zeros(self.settle),
                               settings.speed_rad_s * np.arange(n) / rate_hz])
        super().__init__(gains, rate_hz, x0_rad, ramp, zero_supervisor(safety, settings, rate_hz))
        self.need = max(1, int(round(settings.debounce_s * rate_hz)))
        self.result: ZeroResult | None = None
        self._above = 0

    def step(self, x_raw_rad: float, seq_echo: int | None = None, fresh: bool = True,
             enabled: bool = True) -> float:
        """This tick's joint torque; 0 once contact is found or the supervisor tripped
        (``trip`` then holds the code: stop the motor, then raise :meth:`failure`)."""
        tau = self._tick(x_raw_rad, seq_echo, fresh, enabled)
        if tau is None:
            return 0.0
        k = self._k - 1
        out = self._out
        if k >= self.settle and out["f_rfob_nm"] > self.settings.force_threshold_nm:
            self._above += 1
            if self._above >= self.need:
                self.result = ZeroResult(offset_rad=self.x0_rad + float(out["x_meas_rad"]),
                                         force_nm=float(out["f_rfob_nm"]),
                                         travel_time_s=(k - self.settle) / self.rate_hz,
                                         ticks=k + 1)
                return 0.0
        else:
            self._above = 0
        return tau

    @property
    def finished(self) -> bool:
        """Contact found: the routine has its result."""
        return self.result is not None

    def failure(self) -> SafetyTripError:
        s = self.settings
        if self.trip:
            sup = self.supervisor
            return SafetyTripError(f"zeroing stopped by the supervisor: {sup.detail}",
                                   reason=sup.trip.reason)
        return SafetyTripError(
            f"no contact within {s.max_travel_rad:g} rad of travel (RFOB force stayed "
            f"below {s.force_threshold_nm:g} N m): is an object in the gripper?",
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

    def zero(self, settings: ZeroSettings, gains: GainsConfig,
             safety: SafetyConfig | None = None) -> ZeroResult:
        """Contact search under the supervisor (``safety``: the run's limits); a trip
        ends it torque-free and raises :class:`SafetyTripError`."""
        search = ContactSearch(settings, gains, self.rate_hz, self.gripper.measured_position_rad, safety)
        self._run_routine(search)
        if search.result is None:
            raise search.failure()
        self.offset_rad = search.result.offset_rad
        return search.result

    def identify_friction(self, settings, gains: GainsConfig, safety: SafetyConfig | None = None):
        """The free-space friction sweep (hil.jobs.friction) under the supervisor; returns
        its :class:`~hil.jobs.friction.FrictionResult`, or raises why it has none."""
        from hil.jobs.friction import FrictionSweep

        sweep = FrictionSweep(settings, gains, self.rate_hz, self.gripper.measured_position_rad, safety)
        self._run_routine(sweep)
        return sweep.outcome()

    def _run_routine(self, routine) -> None:
        """Step a bench routine (:class:`ContactSearch`, the friction sweep) until it is finished,
        exhausted or tripped; a trip leaves the plant torque-free from that tick on."""
        g = self.gripper
        while not routine.exhausted:
            tau = routine.step(g.measured_position_rad)
            if routine.trip:
                break
            g.step_joint(tau)
            if routine.finished:
                break

    def run(self, ctrl: Controller, writer, *, supervisor: Supervisor, block_s: float = 0.05,
            pace: bool = False, quantity: str = "position") -> tuple[str, np.ndarray, str]:
        """Step ``ctrl`` to the end of its command; returns (stop reason, log, detail).

        ``supervisor`` checks every tick, as in the bench runtime, before its torque is
        applied: a trip ends the run (stop reason e.g. "force_limit", and the detail
        line). The log (LOG_DTYPE, the ticks that ran) is what the writer was given.
        """
        g = self.gripper
        n = ctrl.n_ticks - ctrl.tick
        block_n = max(1, int(round(block_s * self.rate_hz)))
        n_out = len(OUT_DTYPE.names)
        log2d = np.zeros((n, len(LOG_DTYPE.names)))    # all-float layout, as trial.py
        log = log2d.view(LOG_DTYPE).reshape(n)
        out_flat = ctrl.out.view(np.float64)            # aliases the output record
        rec = g.rec[0]
        period = 1.0 / self.rate_hz
        check = supervisor.check
        supervisor.reset()
        supervisor.arm(ctrl)   # the run's command rate limits
        t_wall0 = time.monotonic()
        start = 0
        rows = n
        code = 0
        for k in range(n):
            row = log2d[k]
            # truth before the step: the state the measured position came from, in the
            # same frame as the controller's positions (x = 0 where zeroing put it)
            row[n_out] = rec["position_rad"] - self.offset_rad
            row[n_out + 1] = rec["velocity_rad_s"]
            row[n_out + 2] = rec["contact_force_nm"]
            row[n_out + 3] = rec["tangent_nm_per_rad"]
            row[n_out + 4] = rec["in_contact"]
            x = g.measured_position_rad - self.offset_rad
            tau = ctrl.step(x)
            # the plant is the amplifier here: always enabled, every reply fresh
            code = check(k * period, x, k, True, True, ctrl.out, tau)
            if not code:
                g.step_joint(tau)
            row[:n_out] = out_flat
            if k == 0:
                # pace from the end of the first tick: it includes loading the compiled code
                t_wall0 = time.monotonic() - period
            if k + 1 - start == block_n or k == n - 1 or code:
                try:
                    writer.write_block(log[start:k + 1])
                except OSError as exc:  # a full disk, a vanished device: nothing more kept
                    t = k * period
                    return (STOP_RECORDER_LOST, log[:k + 1],
                            f"{STOP_RECORDER_LOST} at t = {t:.4f} s: the recording could not "
                            f"be written: {exc.strerror or exc}")
                start = k + 1
                if pace:
                    ahead = (k + 1) * period - (time.monotonic() - t_wall0)
                    if ahead > 0:
                        time.sleep(ahead)
            if code:
                rows = k + 1
                break
        if code:
            return supervisor.trip.reason, log[:rows], supervisor.detail
        return STOP_COMPLETED, log[:rows], ""

"""The bench runtime: one run of a motion over a real (or simulated) amplifier link.

::

    drv = AmplifierDriver.from_link("slcan-pty", rate_hz=2000.0)
    ctrl = Controller(gains, 2000.0, ControlMode.ADAPTIVE, demo_a=a, demo_b=b)
    run = BenchRun(drv, ctrl, rate_hz=2000.0, duration_s=10.0,
                   supervisor=Supervisor(load_safety_config(), 2000.0, check_estimator=True),
                   recorder=mcap_recorder("run.mcap", metadata={...}),
                   link=load_link("slcan-pty"),
                   reference_position_rad=paper_position_command(2000.0))
    result = run.run()      # RunResult: stop reason, RMSE, timing, counts, estimates

One tick (stages timed by the scheduler)::

    control  tau = controller.step(x)          x: joint position of the latest telemetry
             trip = supervisor.check(...)
    io       telemetry = driver.exchange(tau)  or, on a trip: zero torque + DISABLE now
    handoff  one record into the shared-memory ring (dropped and counted if full)

Every way a run ends (completed, supervisor trip, overrun, lost link, amplifier fault,
a lost recorder, Ctrl-C, a bug) goes through the same exit: zero torque and DISABLE are sent, the real-time
set-up is undone, the recorder drains the ring to the last record and closes the file
with the stop reason and the summary, and the driver is closed (if the run owns it).
Bugs are re-raised after that; every other stop is reported in the returned
:class:`RunResult`.
"""

from __future__ import annotations

import copy
import logging
import math
import os
import signal
import threading
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from hil.control.method import Controller, ControlMode
from hil.errors import (
    AmplifierFaultError,
    DriverError,
    HilError,
    LinkTimeoutError,
    UsageError,
)
from hil.runtime import records as R
from hil.runtime.clock import Clock
from hil.runtime.config import SchedulerConfig
from hil.runtime.handoff import ShmRing
from hil.runtime.linkcheck import check_link_budget
from hil.runtime.realtime import RealtimeReport, RealtimeSession
from hil.runtime.recorder import RecorderProcess, RecorderReport, RecordWriter
from hil.runtime.scheduler import STOP_OVERRUN, Scheduler, ScheduleResult
from hil.runtime.supervisor import Supervisor, Trip
from hil.runtime.timing import TimingStats

STAGES = ("control", "io", "handoff")
_log = logging.getLogger(__name__)


def _classify(exc: BaseException) -> tuple[Trip, str]:
    """The stop reason of an exception that ended a started run."""
    if isinstance(exc, LinkTimeoutError):
        return Trip.TELEMETRY_TIMEOUT, str(exc)
    if isinstance(exc, AmplifierFaultError):
        return Trip.AMPLIFIER_FAULT, str(exc)
    if isinstance(exc, DriverError):
        return Trip.LINK_LOST, str(exc)
    if isinstance(exc, KeyboardInterrupt):
        return Trip.INTERRUPTED, "interrupted (Ctrl-C)"
    return Trip.EXCEPTION, f"{type(exc).__name__}: {exc}"


@dataclass
class RunResult:
    """What a :class:`BenchRun` did.

    ``stop_reason`` is ``"completed"`` or a :class:`~hil.runtime.supervisor.Trip` reason
    (``"force_limit"``, ``"overrun"``, ``"telemetry_timeout"``, ...), ``stop_detail`` one
    line saying what tripped and by how much. RMSEs compare the fed-back (filtered)
    position and force of the ticks that ran with the reference, as
    :class:`hil.experiments.trial.TrialResult` does (NaN without a reference).
    ``log`` holds every tick's record (:data:`hil.runtime.records.RECORD_DTYPE`) when
    the run was asked to keep it.
    """

    stop_reason: str
    stop_code: int
    stop_detail: str
    stop_t_s: float
    rate_hz: float
    n_ticks: int
    n_slots: int
    rmse_position_rad: float
    rmse_force_nm: float
    timing: TimingStats | None
    realtime: RealtimeReport
    overruns: int
    not_fresh: int
    link: dict[str, int]
    recorded: int
    dropped: int
    recorder: RecorderReport | None
    final_estimate: dict[str, float]
    link_budget: str = ""
    log: np.ndarray | None = field(default=None, repr=False)

    @property
    def completed(self) -> bool:
        return self.stop_reason == "completed"

    def summary(self) -> dict[str, Any]:
        """Plain-data summary (what the recording's stop record holds)."""
        d = {
            "stop_reason": self.stop_reason,
            "stop_code": self.stop_code,
            "stop_detail": self.stop_detail,
            "stop_t_s": self.stop_t_s,
            "rate_hz": self.rate_hz,
            "n_ticks": self.n_ticks,
            "n_slots": self.n_slots,
            "rmse_position_rad": self.rmse_position_rad,
            "rmse_force_nm": self.rmse_force_nm,
            "overruns": self.overruns,
            "not_fresh": self.not_fresh,
            "link": dict(self.link),
            "dropped": self.dropped,
            "final_estimate": dict(self.final_estimate),
            "realtime": asdict(self.realtime),
            "link_budget": self.link_budget,
        }
        if self.timing is not None:
            d["timing"] = self.timing.as_dict()
        return d

    def format(self) -> str:
        lines = [
            f"stop: {self.stop_reason}" + (f" ({self.stop_detail})" if self.stop_detail else ""),
            f"ticks {self.n_ticks}/{self.n_slots} at {self.rate_hz:g} Hz, overruns "
            f"{self.overruns}, telemetry not fresh {self.not_fresh}, recorder drops "
            f"{self.dropped}",
            f"RMSE position {self.rmse_position_rad:.4g} rad, force {self.rmse_force_nm:.4g} Nm",
            self.realtime.format(),
        ]
        if self.timing is not None:
            lines.append(self.timing.format())
        return "\n".join(lines)


def mcap_recorder(path: str, *, metadata: dict | None = None, force: bool = False,
                  **writer_kwargs: Any) -> Callable[..., RecordWriter]:
    """A recorder factory for :class:`BenchRun`: a :class:`hil.recording.RunWriter` (MCAP)
    for the run's record layout."""

    def make(dtype: np.dtype, units: dict[str, str], meta: dict) -> RecordWriter:
        from hil.recording import RunWriter

        return RunWriter(path, kind="run", metadata={**meta, **(metadata or {})},
                         channels=dtype, units=units, force=force, **writer_kwargs)

    return make


class BenchRun:
    """Run ``controller`` over ``driver`` at ``rate_hz`` for ``duration_s``.

    Parameters
    ----------
    driver:
        An :class:`hil.drivers.amplifier.AmplifierDriver` (connected or not; the run
        connects and enables it). Closed at the end when ``close_driver``.
    controller:
        A :class:`hil.control.method.Controller` at the same rate.
    rate_hz, duration_s:
        Loop rate; how long to run (None: the whole command). Longer than the command
        is refused.
    supervisor:
        The safety checks (:class:`Supervisor`); reset at start.
    recorder:
        None, a picklable writer (``write_block``/``close``), or a factory
        ``f(dtype, units, metadata) -> writer`` such as :func:`mcap_recorder`. It runs in
        its own process fed through a shared-memory ring of ``ring_s`` of records.
    scheduler_cfg:
        ``configs/scheduler.toml`` contents (loop and real-time set-up); its ``rate_hz``
        is overridden by ``rate_hz``.
    link:
        The link config (:class:`hil.drivers.link_config.LinkConfig`) the driver runs on;
        its budget is checked against ``rate_hz`` before anything starts.
    reference_position_rad, reference_force_nm:
        What the RMSEs are computed against (default: the command itself for POSITION
        and FORCE control; nothing for MRS and ADAPTIVE).
    keep_log:
        Keep every tick's record in memory (``RunResult.log``).
    clock:
        The scheduler's clock (tests).
    """

    def __init__(
        self,
        driver: Any,
        controller: Controller,
        *,
        rate_hz: float,
        duration_s: float | None,
        supervisor: Supervisor,
        recorder: RecordWriter | Callable[..., RecordWriter] | None = None,
        scheduler_cfg: SchedulerConfig | None = None,
        link: Any = None,
        reference_position_rad: np.ndarray | None = None,
        reference_force_nm: np.ndarray | None = None,
        keep_log: bool = True,
        ring_s: float = 2.0,
        metadata: dict | None = None,
        close_driver: bool = True,
        clock: Clock | None = None,
    ) -> None:
        self.rate_hz = float(rate_hz)
        self.cfg = scheduler_cfg if scheduler_cfg is not None else SchedulerConfig()
        # The link budget first: a rate the link cannot carry is refused before anything.
        self.link_budget = check_link_budget(link, self.rate_hz) if link is not None else None
        if not math.isclose(controller.rate_hz, self.rate_hz):
            raise UsageError(f"the controller runs at {controller.rate_hz:g} Hz, the run at "
                             f"{self.rate_hz:g} Hz")
        drv_period = getattr(driver, "period_s", None)
        if drv_period is not None and not math.isclose(drv_period * self.rate_hz, 1.0,
                                                       rel_tol=1e-6):
            raise UsageError(f"the driver was opened for {1.0 / drv_period:g} Hz (its timeouts "
                             f"are in those periods), the run is at {self.rate_hz:g} Hz")
        if not math.isclose(supervisor.rate_hz, self.rate_hz):
            raise UsageError(f"the supervisor was built for {supervisor.rate_hz:g} Hz, the run "
                             f"is at {self.rate_hz:g} Hz")
        left = controller.n_ticks - controller.tick
        if duration_s is None:
            n = left
        else:
            if not duration_s > 0:
                raise UsageError(f"duration_s must be > 0, got {duration_s!r}")
            n = int(round(duration_s * self.rate_hz))
            if n > left:
                raise UsageError(f"duration_s = {duration_s:g} s is longer than the command "
                                 f"({left / self.rate_hz:g} s left)")
        self.n_slots = n
        self.driver = driver
        self.controller = controller
        self.supervisor = supervisor
        if controller.mode is ControlMode.ADAPTIVE and not supervisor.check_estimator:
            supervisor.check_estimator = True  # the motion uses the estimate: watch it
        self.recorder_spec = recorder
        self.keep_log = keep_log
        self.ring_s = float(ring_s)
        self.metadata = dict(metadata or {})
        self.close_driver = close_driver
        self.clock = clock
        self.ref_x = self._reference(reference_position_rad, ControlMode.POSITION, 0)
        self.ref_f = self._reference(reference_force_nm, ControlMode.FORCE, 3)
        self.result: RunResult | None = None
        self._stopped = False
        self._enabling = False  # set once ENABLE may have reached the amplifier
        self._terminated = False
        self._rec_proc: RecorderProcess | None = None

    def _reference(self, given: np.ndarray | None, mode: ControlMode, col: int) -> np.ndarray:
        c = self.controller
        start = c.tick
        if given is None:
            if c.mode is not mode:
                return np.full(self.n_slots, np.nan)
            return np.ascontiguousarray(c.table[start:start + self.n_slots, col])
        ref = np.ascontiguousarray(given, dtype=np.float64)
        if len(ref) < start + self.n_slots:
            raise UsageError(f"reference has {len(ref)} samples, the run needs "
                             f"{start + self.n_slots}")
        return ref[start:start + self.n_slots]

    # ---------------------------------------------------------------------------------
    def _make_writer(self) -> RecordWriter | None:
        spec = self.recorder_spec
        if spec is None:
            return None
        if hasattr(spec, "write_block"):
            return spec  # type: ignore[return-value]
        meta = {"rate_hz": self.rate_hz, "mode": self.controller.mode.name.lower(),
                "duration_s": self.n_slots / self.rate_hz, **self.metadata}
        return spec(R.RECORD_DTYPE, R.record_units(), meta)

    def run(self) -> RunResult:
        """Run once; see the module docstring for what every stop path guarantees."""
        if self.result is not None:
            raise UsageError("a BenchRun runs once; build a new one for another run")
        rt_cfg = self.cfg.realtime
        loop_cfg = self.cfg.scheduler.model_copy(update={"rate_hz": self.rate_hz})
        sched = Scheduler(self.rate_hz, loop_cfg, stages=STAGES, clock=self.clock)
        drv = self.driver
        sup = self.supervisor
        sup.reset()
        sup.arm(self.controller)   # the run's command rate limits
        n = self.n_slots

        ring: ShmRing | None = None
        rec_proc: RecorderProcess | None = None
        rt_report = RealtimeReport(mode=rt_cfg.mode)
        trip = Trip.NONE
        detail = ""
        bug: BaseException | None = None
        sres: ScheduleResult | None = None
        log = np.ones(n, R.RECORD_DTYPE) if self.keep_log else np.ones(1, R.RECORD_DTYPE)
        log_f, log_i = R.block_views(log)
        log_f[:] = 0.0  # ones then zeros: every page touched before the loop
        log_i[:] = 0
        # running sums: squared position error, squared force error, ticks, ticks not fresh
        sq = np.zeros(4)
        try:
            writer = self._make_writer()
            if writer is not None:
                cap = max(16, int(self.ring_s * self.rate_hz))
                ring = ShmRing.create(R.RECORD_DTYPE, cap)
                # The recorder runs on the CPUs the loop is not pinned to.
                others = None
                if rt_cfg.mode != "off" and rt_cfg.cpus:
                    others = tuple(sorted(os.sched_getaffinity(0) - set(rt_cfg.cpus))) or None
                rec_proc = RecorderProcess(ring, writer, cpus=others).start()
                self._rec_proc = rec_proc
            if not self._preflight():
                if getattr(drv, "identity", None) is None:
                    drv.connect()
                tick = self._make_tick(sched, ring, log_f, log_i, sq)
                self._warm_up()
                sched.prepare(n)
                session = RealtimeSession(rt_cfg, duration_s=n / self.rate_hz)
                rt_report = session.__enter__()
                try:
                    self._enabling = True
                    _log.info("run: %d ticks at %g Hz, enabling the amplifier", n, self.rate_hz)
                    drv.enable()
                    old_term = self._catch_sigterm(sched)
                    try:
                        sres = sched.run(tick, n)
                    finally:
                        sres = sched.result
                        self._zero_and_disable()
                        if old_term is not None:
                            signal.signal(signal.SIGTERM, old_term)
                finally:
                    session.__exit__(None, None, None)
        except BaseException as exc:
            if not self._enabling and not isinstance(exc, KeyboardInterrupt):
                # failed before the amplifier could be enabled: a start-up error, raised
                self._cleanup(ring, rec_proc, f"not started: {type(exc).__name__}: {exc}", {})
                raise
            trip, detail = _classify(exc)
            if trip is Trip.EXCEPTION:
                bug = exc
        if trip is Trip.NONE and sup.trip is not Trip.NONE:
            trip, detail = sup.trip, sup.detail
        elif trip is Trip.NONE and self._terminated:
            trip, detail = Trip.INTERRUPTED, "SIGTERM"
        elif trip is Trip.NONE and sres is not None and sres.stop_reason == STOP_OVERRUN:
            st = sres.stats
            trip = Trip.OVERRUN
            detail = (f"{st.max_consecutive_overruns} consecutive late ticks (limit "
                      f"{st.max_consecutive_allowed} = max_consecutive_late_s "
                      f"{loop_cfg.max_consecutive_late_s:g} s)")
        if trip is not Trip.NONE and not detail.startswith(trip.reason):
            t_stop = (sres.stats.n_ticks if sres else 0) / self.rate_hz
            detail = f"{trip.reason} at t = {t_stop:.4f} s: {detail}"
        result = self._result(trip, detail, sres, rt_report, ring, log, sq)
        report = self._cleanup(ring, rec_proc, result.stop_reason, result.summary())
        result.recorder = report
        _log.info("run stopped: %s after %d ticks%s", result.stop_reason, result.n_ticks,
                  f" ({detail})" if detail else "")
        if report is not None:
            result.recorded = report.records_written
            result.dropped = report.dropped
        self.result = result
        if bug is not None:
            raise bug
        return result

    # ---------------------------------------------------------------------------------
    def _make_tick(self, sched: Scheduler, ring: ShmRing | None, log_f: np.ndarray,
                   log_i: np.ndarray, sq: np.ndarray) -> Callable[[int], bool]:
        drv = self.driver
        tel = drv.telemetry
        step = self.controller.step
        out = self.controller.out
        out_f = out.view(np.float64).reshape(R.N_OUT)
        check = self.supervisor.check
        lap = sched.lap
        exchange = drv.exchange
        period = 1.0 / self.rate_hz
        keep = self.keep_log
        ref_x, ref_f = self.ref_x, self.ref_f
        i_xfb = R.RECORD_DTYPE.names.index("x_fb_rad")
        i_ffb = R.RECORD_DTYPE.names.index("f_fb_nm")
        if ring is not None:
            ring_f, ring_i = R.block_views(ring.records)
            slot_of = ring.slot
            commit = ring.commit
        n_out = R.N_OUT
        # the recorder's health (a waitpid and a header read) every ~20 ms, not every tick
        health = self._rec_proc.health if self._rec_proc is not None else None
        health_every = max(1, int(round(self.rate_hz * 0.02)))
        latch = self.supervisor.latch_external
        lost_code = int(Trip.RECORDER_LOST)

        def tick(i: int) -> bool:
            # -- control: command from the latest telemetry, then the safety checks
            x = tel.position_rad
            seq = tel.seq_echo
            fresh = tel.fresh
            tau = step(x)
            code = check(i * period, x, seq, fresh, tel.enabled, out, tau)
            if not code and health is not None and i % health_every == 0:
                why = health()
                if why is not None:  # nothing more would be kept: stop the motor now
                    latch(Trip.RECORDER_LOST, i * period, why)
                    code = lost_code
            lap(0)
            # -- io
            if code:
                self._stop_motor_now()
                sent = 0.0
            else:
                exchange(tau)
                sent = tau
            lap(1)
            # -- hand-off: one record (the inputs and outputs of this tick)
            e = out_f[i_xfb] - ref_x[i]
            sq[0] += e * e
            e = out_f[i_ffb] - ref_f[i]
            sq[1] += e * e
            sq[2] += 1.0
            if not fresh:
                sq[3] += 1.0
            # the tick's record: its row of the kept log, or the one-row scratch log
            row = i if keep else 0
            rf = log_f[row]
            rf[:n_out] = out_f
            rf[R.F_LATENESS] = sched.lateness_ns * 1e-3
            rf[R.F_TAU_SENT] = sent
            rf[R.F_TAU_MEAS] = tel.joint_torque_nm
            ri = log_i[row]
            ri[R.I_TICK] = i
            ri[R.I_SEQ] = seq
            ri[R.I_COUNT] = tel.encoder_count
            ri[R.I_STATUS] = tel.status
            ri[R.I_FRESH] = fresh
            ri[R.I_STOP] = code
            if ring is not None:
                s = slot_of()
                if s >= 0:
                    ring_f[s] = rf
                    ring_i[s] = ri
                    commit()
            lap(2)
            return code == 0

        return tick

    def _catch_sigterm(self, sched: Scheduler) -> Any:
        """While the loop runs, SIGTERM ends it through the normal exit (zero torque,
        DISABLE, recording closed) instead of killing the process with torque applied."""
        if threading.current_thread() is not threading.main_thread():
            return None

        def on_term(signum: int, frame: Any) -> None:
            self._terminated = True
            sched.request_stop()

        return signal.signal(signal.SIGTERM, on_term)

    def _preflight(self) -> bool:
        """Refuse, before the motor is enabled, a command known in advance to break a limit.

        FORCE and MRS replay a force command fixed before the run; POSITION and MRS a fixed
        position command. (ADAPTIVE blends online: its command is checked every tick.)
        Returns True (and latches the trip on the supervisor) if the run must not start.
        """
        c = self.controller
        lim = self.supervisor.cfg.limits
        rows = c.table[c.tick:c.tick + self.n_slots]
        checks = []
        if c.mode in (ControlMode.FORCE, ControlMode.MRS, ControlMode.FORCE_HANDOVER):
            f = rows[:, 3]
            bad = np.flatnonzero(np.abs(f) > lim.force_command_limit_nm)
            if bad.size:
                k = int(bad[0])
                checks.append((Trip.FORCE_COMMAND_LIMIT, k,
                               f"the command asks for {abs(f[k]):.4g} Nm at t = "
                               f"{k / self.rate_hz:.4f} s (peak {np.max(np.abs(f)):.4g} Nm), "
                               f"above force_command_limit_nm = {lim.force_command_limit_nm:g}"))
        if c.mode in (ControlMode.POSITION, ControlMode.MRS, ControlMode.FORCE_HANDOVER):
            x = rows[:, 0]
            bad = np.flatnonzero((x < lim.position_min_rad) | (x > lim.position_max_rad))
            if bad.size:
                k = int(bad[0])
                checks.append((Trip.POSITION_LIMIT, k,
                               f"the command asks for {x[k]:.4g} rad at t = "
                               f"{k / self.rate_hz:.4f} s, outside [{lim.position_min_rad:g}, "
                               f"{lim.position_max_rad:g}] rad"))
        if not checks:
            return False
        trip, k, text = min(checks, key=lambda t: t[1])
        self.supervisor.latch_external(trip, k / self.rate_hz, "refused before start: " + text)
        return True

    def _warm_up(self) -> None:
        """Run one step of a copy of the controller, so the compiled tick is loaded (100s
        of ms the first time) before the amplifier is enabled and its watchdog runs."""
        twin = copy.deepcopy(self.controller)
        tau = type(twin).step(twin, float(self.driver.telemetry.position_rad))
        self.supervisor.check(0.0, 0.0, -2, True, True, twin.out, tau)
        self.supervisor.reset()

    def _stop_motor_now(self) -> None:
        """A trip: zero torque at once, then DISABLE (the motor stops within this tick)."""
        drv = self.driver
        try:
            drv.send_command(0.0)
        except HilError:
            pass
        try:
            drv.disable()
        except HilError:
            pass  # close() sends DISABLE again, best effort
        self._stopped = True

    def _zero_and_disable(self) -> None:
        if not self._stopped:
            self._stop_motor_now()

    def _cleanup(self, ring: ShmRing | None, rec_proc: RecorderProcess | None, reason: str,
                 summary: dict) -> RecorderReport | None:
        report = None
        try:
            if self._enabling and not self._stopped:
                self._stop_motor_now()
        finally:
            try:
                if rec_proc is not None:
                    report = rec_proc.close(reason, summary)
            finally:
                if ring is not None:
                    ring.unlink()
                if self.close_driver:
                    self.driver.close()
        return report

    def _result(self, trip: Trip, detail: str, sres: ScheduleResult | None,
                rt: RealtimeReport, ring: ShmRing | None, log: np.ndarray,
                sq: np.ndarray) -> RunResult:
        n_ticks = sres.stats.n_ticks if sres is not None else 0
        count = sq[2]
        rmse_x = math.sqrt(sq[0] / count) if count else math.nan
        rmse_f = math.sqrt(sq[1] / count) if count else math.nan
        o = self.controller.out[0]
        est = {k: float(o[f"est_{k}"]) for k in ("m", "d", "k", "h")}
        est["ok"] = float(o["est_ok"])
        est["alpha_a"] = float(o["alpha_a"])
        stats = getattr(self.driver, "stats", None)
        link = {k: int(v) for k, v in vars(stats).items()} if stats is not None else {}
        not_fresh = int(sq[3])
        stop_t = (n_ticks - 1) / self.rate_hz if n_ticks else 0.0
        if trip is not Trip.NONE and not math.isnan(self.supervisor.trip_t_s):
            stop_t = self.supervisor.trip_t_s
        return RunResult(
            stop_reason=trip.reason,
            stop_code=int(trip),
            stop_detail=detail,
            stop_t_s=stop_t,
            rate_hz=self.rate_hz,
            n_ticks=n_ticks,
            n_slots=self.n_slots,
            rmse_position_rad=rmse_x,
            rmse_force_nm=rmse_f,
            timing=sres.stats if sres is not None else None,
            realtime=rt,
            overruns=sres.stats.overruns if sres is not None else 0,
            not_fresh=not_fresh,
            link=link,
            recorded=0,
            dropped=ring.dropped if ring is not None else 0,
            recorder=None,
            final_estimate=est,
            link_budget=self.link_budget.describe() if self.link_budget is not None else "",
            log=log[:n_ticks] if self.keep_log else None,
        )


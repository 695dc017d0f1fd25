"""A bench over an amplifier link: the real gripper, or the simulated amplifier.

Runs go through hil.runtime's BenchRun (fixed-rate scheduler, safety supervisor,
recorder process fed through the shared-memory ring); zeroing runs the same
ContactSearch as the simulated bench, paced by the runtime's scheduler.

Links: any configs/links/*.toml. For a python-can ``virtual`` link the simulated
amplifier is started in this process on that channel (python-can's virtual bus
reaches only this process), with the sample named by ``--sample``; for every other
link the amplifier is whatever answers on it (the real one, or ``hil sim-amp``).
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import asdict
from pathlib import Path

import numpy as np

from firmware_protocol.enums import DeviceState, FaultCode, ParamResult
from firmware_protocol.params import ParamId
from hil.drivers.amplifier import AmplifierDriver, Telemetry
from hil.drivers.link_config import link_from_args, load_link, resolve_link_path
from hil.errors import AmplifierFaultError, DriverError, SafetyTripError, UsageError
from hil.jobs.options import LINK_FLAGS
from hil.jobs.simbench import ContactSearch, ZeroResult, ZeroSettings
from hil.recording.buslog import BusLogger, LoggingBus
from hil.runtime import records as R
from hil.runtime.config import Timeouts, link_timeouts, load_safety_config, load_scheduler_config
from hil.runtime.realtime import RealtimeSession
from hil.runtime.run import BenchRun
from hil.runtime.scheduler import STOP_OVERRUN, Scheduler
from hil.runtime.supervisor import Supervisor

log = logging.getLogger(__name__)


class ZeroedTelemetry:
    """The driver's telemetry with the joint position in the zeroed frame (x = 0 at contact)."""

    __slots__ = ("_t", "_off")

    def __init__(self, tel: Telemetry, offset_rad: float):
        self._t = tel
        self._off = offset_rad

    @property
    def position_rad(self) -> float:
        return self._t.position_rad - self._off

    def __getattr__(self, name: str):
        return getattr(self._t, name)


class ZeroedDriver:
    """An AmplifierDriver seen in the zeroed frame: what BenchRun drives after ``zero``."""

    def __init__(self, driver: AmplifierDriver, offset_rad: float):
        self._d = driver
        self.telemetry = ZeroedTelemetry(driver.telemetry, offset_rad)

    def __getattr__(self, name: str):
        return getattr(self._d, name)


class LinkBench:
    """One amplifier link for one job (zero, then one run)."""

    dtype = R.RECORD_DTYPE
    closes_writer = True   # BenchRun's recorder process closes the file

    def __init__(self, spec, rate_hz: float):
        self.rate_hz = float(rate_hz)
        path = resolve_link_path(spec.link)
        self.link = _with_channel(_with_flags(spec), spec.channel)
        self.label = f"{Path(path).stem} ({self.link.name})" if self.link.name else Path(path).stem
        self.spec = spec
        self.offset_rad = 0.0
        self.watchdog_ms: float | None = None
        self.sim = None
        self.bus_logger: BusLogger | None = None
        can_cfg = self.link.can
        if can_cfg is not None and can_cfg.interface == "virtual":
            from hil.sim.inprocess import InProcessAmplifier, make_gripper

            if spec.sample is None:
                raise UsageError("a virtual link runs the simulated amplifier in this process: "
                                 "name its sample with --sample")
            plant = make_gripper(spec.sample, rate_hz, spec.seed, motor_path=spec.motor_path,
                                 samples_path=spec.samples_path)
            if spec.gap_rad is not None:
                plant.rec[0]["gap_rad"] = spec.gap_rad
            from hil.sim.amp_config import load_amplifier_config

            self.sim = InProcessAmplifier(plant, load_amplifier_config(), sample=spec.sample,
                                          rate_hz=rate_hz, channel=can_cfg.channel)
            self.driver = self.sim.driver(rate_hz=rate_hz)
        else:
            self.driver = AmplifierDriver.from_link(self.link, rate_hz=rate_hz)
        # known at connect: the amplifier says whether it is simulated
        self.simulated = self.sim is not None
        self.timeouts: Timeouts | None = None
        self.sched_cfg = load_scheduler_config(spec.scheduler_path)
        if spec.bus_log is not None:
            bus = getattr(self.driver.transport, "bus", None)
            if bus is None:
                self.close()
                raise UsageError(f"--bus-log: {self.label} is a serial link; only CAN frames "
                                 "are logged in python-can's formats")
            self.bus_logger = BusLogger(spec.bus_log, force=spec.force)
            self.driver.transport.bus = LoggingBus(bus, self.bus_logger)

    def config(self) -> dict:
        cfg = {"link": self.link.model_dump(),
               "link_path": str(resolve_link_path(self.spec.link)),
               "sample": {"name": self.spec.sample},
               "amplifier_watchdog_ms": self.spec.watchdog_ms,
               "scheduler": self.sched_cfg.model_dump(mode="json")}
        if self.sim is not None:
            cfg["amplifier"] = self.sim.config.model_dump()
        if self.timeouts is not None:
            cfg["timeouts"] = asdict(self.timeouts)
            cfg["amplifier_watchdog_ms"] = self.watchdog_ms
        return cfg

    def connect(self) -> None:
        """Identity and rate check; on a simulated amplifier the sample, the contact gap
        and a fresh plant; then one set of timeouts, the amplifier's watchdog among them."""
        drv = self.driver
        if drv.identity is not None:
            return
        drv.connect()   # refuses another rate (CONTROL_PERIOD_US) before anything else
        if getattr(self.spec, "clear_faults", False):
            self._clear_faults()
        if self.sim is None:
            result, crc = drv.try_param(ParamId.SIM_SAMPLES_CRC32)
            # 0: a table that merely holds the id (the C core's generic table), no simulator
            if result == ParamResult.OK and crc:
                self.simulated = True
                self._set_up_simulation(int(crc))
            elif self.spec.gap_rad is not None:
                raise UsageError(f"--gap-rad sets the simulated plant; the amplifier on "
                                 f"{self.label} is real (it has no simulation parameters)")
        safety = load_safety_config(self.spec.safety_path)
        self.timeouts = t = link_timeouts(safety, self.sched_cfg, self.link.timeouts,
                                          simulated=self.simulated)
        _, self.sched_cfg = t.apply(safety, self.sched_cfg)
        drv.telemetry_timeout_s = t.telemetry_timeout_periods / self.rate_hz
        drv.exchange_timeout_s = t.exchange_timeout_periods / self.rate_hz
        watchdog_ms = self.spec.watchdog_ms if self.spec.watchdog_ms is not None \
            else t.amplifier_watchdog_ms
        if watchdog_ms:
            got = drv.write_param(ParamId.WATCHDOG_TIMEOUT_US, round(watchdog_ms * 1e3))
            self.watchdog_ms = got / 1e3
        else:
            self.watchdog_ms = drv.read_param(ParamId.WATCHDOG_TIMEOUT_US) / 1e3

    def _set_up_simulation(self, amp_crc: int) -> None:
        """One object: the simulated amplifier gets the host's sample (same samples file,
        checked by CRC) and gap, which also puts a fresh plant in (a known start state)."""
        from hil.sim.plant import load_plant_config
        from hil.sim.samples import load_samples
        from hil.sim.simplant import samples_crc32

        spec, drv = self.spec, self.driver
        samples = load_samples(spec.samples_path)
        if spec.sample is None:
            # no --sample: the run takes the simulator's own, and says so in its file
            index = int(drv.read_param(ParamId.SIM_SAMPLE_INDEX))
            names = list(samples)
            if not 0 <= index < len(names):
                raise UsageError(f"the amplifier on {self.label} is simulated: name the sample "
                                 f"in it with --sample (one of: {', '.join(names)})")
            spec.sample = names[index]
        if spec.sample not in samples:
            raise UsageError(f"no sample named {spec.sample!r} in {spec.samples_path} (known: "
                             f"{', '.join(samples)})")
        ours = samples_crc32(spec.samples_path)
        if ours != amp_crc:
            raise UsageError(f"the simulated amplifier on {self.label} reads another samples "
                             f"file (CRC-32 {amp_crc:#010x}, ours {spec.samples_path} "
                             f"{ours:#010x}): start it with --samples {spec.samples_path}")
        gap = spec.gap_rad if spec.gap_rad is not None else \
            load_plant_config(spec.motor_path).plant.contact_gap_rad
        drv.write_param(ParamId.SIM_CONTACT_GAP_RAD, float(gap))
        drv.write_param(ParamId.SIM_SAMPLE_INDEX, list(samples).index(spec.sample))
        drv.write_param(ParamId.SIM_RESET, 1)
        # the new plant is at rest at 0: read the start position again
        drv.connect()

    def _clear_faults(self) -> None:
        """--clear-faults: FAULT_RESET if the amplifier holds a latched fault (what ``hil
        fault-reset`` does), refused like it while the cause persists."""
        drv = self.driver
        if drv.state != DeviceState.FAULT:
            return
        try:
            name = FaultCode(drv.fault_code).name
        except ValueError:
            name = f"code {drv.fault_code}"
        try:
            drv.fault_reset()
        except AmplifierFaultError as exc:
            raise DriverError(f"--clear-faults: the amplifier kept its latched fault {name}, "
                              f"its cause persists: {exc}") from None
        log.warning("cleared the amplifier's latched fault %s before the run (--clear-faults)",
                    name)

    def zero(self, settings: ZeroSettings, gains, safety=None) -> ZeroResult:
        """Close slowly until contact, paced by the runtime's scheduler under the same
        real-time set-up as a run; the torque is off afterwards, however it ends."""
        self.connect()
        search = ContactSearch(settings, gains, self.rate_hz, self.driver.telemetry.position_rad,
                               safety)
        res = self._run_routine(search, "zero")
        if search.result is None:
            if search.trip:
                raise search.failure()
            if res.stop_reason == STOP_OVERRUN:
                raise self._overrun_error(res, "zeroing")
            raise search.failure()
        self.offset_rad = search.result.offset_rad
        return search.result

    def identify_friction(self, settings, gains, safety=None):
        """The free-space friction sweep (hil.jobs.friction), paced like :meth:`zero`; returns
        its :class:`~hil.jobs.friction.FrictionResult`, or raises why it has none."""
        from hil.jobs.friction import FrictionSweep

        self.connect()
        sweep = FrictionSweep(settings, gains, self.rate_hz, self.driver.telemetry.position_rad, safety)
        res = self._run_routine(sweep, "friction")
        if not sweep.trip and not sweep.finished:
            if res.stop_reason == STOP_OVERRUN:
                raise self._overrun_error(res, "the friction sweep")
            raise SafetyTripError(f"the friction sweep stopped after {sweep.duration_text()}: "
                                  f"{res.stop_reason}", reason=str(res.stop_reason))
        return sweep.outcome()

    def _run_routine(self, routine, stage: str):
        """Run a bench routine (:class:`ContactSearch`, the friction sweep) tick by tick until
        it is finished or trips; the torque is off afterwards, however it ends. Returns the
        scheduler's result."""
        drv = self.driver
        sched_cfg = self.sched_cfg
        # the compiled controller loads before the amplifier is enabled (its watchdog runs)
        routine.warm_up()
        sched = Scheduler(self.rate_hz, sched_cfg.scheduler, stages=(stage,))
        tel = drv.telemetry

        def tick(i: int) -> bool:
            tau = routine.step(tel.position_rad, tel.seq_echo, tel.fresh, tel.enabled)
            if routine.finished or routine.trip:
                drv.send_command(0.0)   # done, or a trip: torque off now, DISABLE below
                return False
            drv.exchange(tau)
            sched.lap(0)
            return True

        try:
            with RealtimeSession(sched_cfg.realtime, duration_s=routine.n_ticks / self.rate_hz):
                drv.enable()
                routine.x0_rad = tel.position_rad   # where the finger is now
                routine.supervisor.reset()          # the warm-up step is not history
                return sched.run(tick, routine.n_ticks)
        finally:
            try:
                drv.send_command(0.0)
            finally:
                drv.disable()

    def _overrun_error(self, res, what: str) -> SafetyTripError:
        st = res.stats
        return SafetyTripError(
            f"{what} stopped: {st.max_consecutive_overruns} consecutive late ticks at "
            f"{self.rate_hz:g} Hz (limit max_consecutive_late_s in the scheduler "
            "config); the host cannot keep the loop rate", reason="overrun")

    def run(self, ctrl, writer, *, safety, quantity: str = "position"):
        """One BenchRun; the recorder process closes ``writer`` with the run's summary.

        Returns (stop reason, the run's log, the RunResult).
        """
        self.connect()
        safety, _ = self.timeouts.apply(safety, self.sched_cfg)
        sup = Supervisor(safety, self.rate_hz)
        driver = ZeroedDriver(self.driver, self.offset_rad) if self.offset_rad else self.driver
        run = BenchRun(driver, ctrl, rate_hz=self.rate_hz, duration_s=None, supervisor=sup,
                       recorder=writer, link=self.link,
                       scheduler_cfg=self.sched_cfg,
                       # the runtime's RMSE for the quantity the run is judged on only
                       reference_position_rad=writer.ref_x if quantity == "position" else None,
                       reference_force_nm=writer.ref_f if quantity == "force" else None,
                       keep_log=True, close_driver=False)
        res = run.run()
        log = res.log if res.log is not None else np.zeros(0, R.RECORD_DTYPE)
        return res.stop_reason, log, res

    def close(self) -> None:
        try:
            self.driver.close()
        finally:
            try:
                if self.sim is not None:
                    self.sim.close()
            finally:
                if self.bus_logger is not None:
                    self.bus_logger.close()


def _with_flags(spec):
    """The link file with the command line's link flags applied (as link_from_args does)."""
    if not spec.link_flags:
        return load_link(spec.link)
    ns = argparse.Namespace(link=spec.link, channel=None, rate_hz=None, serial=None,
                            can_option=[], **{f: None for f in LINK_FLAGS})
    for k, v in spec.link_flags.items():
        setattr(ns, k, v)
    return link_from_args(ns)


def _with_channel(link, channel: str | None):
    """The link with its CAN channel or serial URL replaced (e.g. a pty sim-amp printed)."""
    if channel is None:
        return link
    if link.can is not None:
        return link.model_copy(update={"can": link.can.model_copy(update={"channel": channel})})
    return link.model_copy(update={"serial": link.serial.model_copy(update={"url": channel})})


def open_link_bench(spec, rate_hz: float) -> tuple[LinkBench, dict]:
    """Open and connect: a wrong rate, sample or samples file is refused here, before
    any file is written or the amplifier enabled."""
    bench = LinkBench(spec, rate_hz)
    try:
        bench.connect()
    except BaseException:
        bench.close()
        raise
    return bench, bench.config()

"""Link-loss timing against a simulated amplifier: how soon each side notices.

One trial: the host runs the cyclic exchange at its rate with the strict defaults (3
periods, 0.8-period waits); the simulated amplifier answers ``mute_after`` commands and
then hears and says nothing for 0.3 s (``SIM_MUTE_AFTER_COMMANDS``). Measured:

* host detection: from the moment the first missing telemetry was due (the send time of
  the first unheard command) to the driver's LinkTimeoutError, in periods (spec: <= 3);
* amplifier watchdog: from the last command it heard to the torque removal, as the
  simulated amplifier reports it on stderr (spec: <= max(3 periods, 5 ms), inclusive).

Both sides also report how long they waited on the run queue during the window
(Linux schedstat): a trial where that exceeds ``starved_s`` was a starved process, and
is reported apart with its figure rather than hidden or counted as a pass.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

from firmware_protocol.params import ParamId
from hil.drivers.amplifier import AmplifierDriver
from hil.drivers.errors import WatchdogFaultError
from hil.errors import LinkTimeoutError
from hil.sim.amp_config import default_watchdog_s
from hil.sim.ports import run_queue_wait_s

SPIN_S = 200e-6  # sleep until this long before each deadline, then spin (FACTS.md)


@dataclass
class LossTrial:
    detect_periods: float      # host: due time of the first missing telemetry -> detection
    host_run_queue_s: float    # host thread's run-queue wait over that window
    first_missing: int = 0     # first unanswered command, relative to the silence (<0: a late reply)
    last_seq: int = -1         # sequence number of the last answered command
    watchdog_s: float = float("nan")       # amplifier: last command -> torque removed
    amp_run_queue_s: float = float("nan")  # amplifier's run-queue wait before the trip


@dataclass
class LossReport:
    rate_hz: float
    limit_periods: float
    watchdog_limit_s: float
    starved_s: float
    trials: list[LossTrial] = field(default_factory=list)
    # strict timeouts tripped before the silence began (the loaded machine, not the link)
    false_alarms: list[str] = field(default_factory=list)

    def host_scheduled(self) -> list[LossTrial]:
        return [t for t in self.trials if t.host_run_queue_s <= self.starved_s]

    def amp_scheduled(self) -> list[LossTrial]:
        # a trial without a trip line (nan) is not counted as scheduled
        return [t for t in self.trials if t.amp_run_queue_s <= self.starved_s]

    def format(self) -> str:
        T = 1.0 / self.rate_hz
        hs, hx = self.host_scheduled(), [t for t in self.trials if t not in self.host_scheduled()]
        am = self.amp_scheduled()
        ax = [t for t in self.trials if t not in am]
        d = [t.detect_periods for t in hs]
        w = [t.watchdog_s * 1e3 for t in am]
        lines = [f"{len(self.trials)} trials at {self.rate_hz:g} Hz (period {T * 1e3:g} ms)"]
        if d:
            lines.append(f"  host detection, scheduled ({len(hs)}): {min(d):.2f} .. {max(d):.2f} "
                         f"periods (limit {self.limit_periods:g})")
        if hx:
            lines.append("  host starved (" + str(len(hx)) + "): " + ", ".join(
                f"{t.detect_periods:.2f} periods ({t.host_run_queue_s * 1e3:.1f} ms queued)"
                for t in hx))
        if w:
            lines.append(f"  amplifier torque-free, scheduled ({len(am)}): {min(w):.3f} .. "
                         f"{max(w):.3f} ms after the last command (limit "
                         f"{self.watchdog_limit_s * 1e3:g} ms)")
        if ax:
            lines.append("  amplifier starved (" + str(len(ax)) + "): " + ", ".join(
                f"{t.watchdog_s * 1e3:.3f} ms ({t.amp_run_queue_s * 1e3:.1f} ms queued)"
                for t in ax))
        early = [t for t in self.trials if t.first_missing < 0]
        if early:
            lines.append(f"  trials whose unanswered run began with a late reply before the "
                         f"silence: {len(early)}")
        if self.false_alarms:
            lines.append(f"  false alarms before the silence ({len(self.false_alarms)}): "
                         + self.false_alarms[0])
        return "\n".join(lines)


_TRIP = re.compile(r"watchdog trip (\d+) us after the last command \(seq (\d+); limit "
                   r"(\d+) us\); (\d+) us on the run queue")


def parse_watchdog_lines(stderr: str) -> list[tuple[int, float, float, float]]:
    """(sequence heard last, time since that command, limit, run-queue wait), seconds."""
    return [(int(q), int(a) * 1e-6, int(b) * 1e-6, int(c) * 1e-6)
            for a, q, b, c in _TRIP.findall(stderr)]


def _sleep_until(t: float) -> None:
    now = time.perf_counter()
    if t - now > SPIN_S:
        time.sleep(t - now - SPIN_S)
    while time.perf_counter() < t:
        pass


def run_trials(link, rate_hz: float, n: int, *, mute_after: int = 50,
               starved_s: float | None = None) -> LossReport:
    """``n`` trials over ``link`` (a LinkConfig served by the simulated amplifier); the
    watchdog figures are filled in by :func:`add_watchdog_figures` from its stderr."""
    period = 1.0 / rate_hz
    starved = starved_s if starved_s is not None else 0.1 * period
    rep = LossReport(rate_hz, 3.0, default_watchdog_s(period), starved)
    # spin through the whole reply wait: an OS sleep wakes up to 0.4 ms late on this VM,
    # which is more than the 0.2-period margin the 3-period bound leaves
    link = link.model_copy(update={"spin_us": max(link.spin_us, period * 1e6)})
    with AmplifierDriver.from_link(link, rate_hz=rate_hz) as drv:
        drv.connect()
        # the simulated amplifier's own default watchdog, max(3 periods, 5 ms)
        drv.write_param(ParamId.WATCHDOG_TIMEOUT_US, round(default_watchdog_s(period) * 1e6))
        for _ in range(2 * n):   # until n trials, false alarms retried
            if len(rep.trials) >= n:
                break
            drv.connect()  # learn the device's sequence again: it missed the last commands
            drv.write_param(ParamId.SIM_MUTE_AFTER_COMMANDS, mute_after)
            sent: list[float] = []
            rq0 = 0.0
            last_fresh = -1
            last_seq = -1
            try:
                drv.enable()   # a stall right after ENABLE trips the strict watchdog too
                t0 = time.perf_counter() + period
                for k in range(mute_after + 100):
                    _sleep_until(t0 + k * period)
                    if k == mute_after:
                        rq0 = run_queue_wait_s()
                    sent.append(time.perf_counter())
                    if drv.exchange(0.0).fresh:
                        last_fresh = k
                        last_seq = drv.telemetry.seq_echo
                raise AssertionError("the link loss was never detected")
            except (LinkTimeoutError, WatchdogFaultError) as e:
                exc = e
                detected = drv.lost_at_s  # before the DISABLE it then sends
                rq = run_queue_wait_s() - rq0
                if len(sent) <= mute_after or isinstance(exc, WatchdogFaultError):
                    # before the silence: replies came too late (a stalled process)
                    rep.false_alarms.append(str(exc))
            if len(sent) > mute_after and isinstance(exc, LinkTimeoutError):
                # the first telemetry of the unanswered run that ended in the detection (a
                # reply later than its 0.8-period wait is missing too) was due when its
                # command was sent
                due = sent[last_fresh + 1]
                rep.trials.append(LossTrial((detected - due) / period, rq,
                                            first_missing=last_fresh + 1 - mute_after,
                                            last_seq=last_seq))
            time.sleep(0.35)   # the amplifier's silence ends (0.3 s)
            for _ in range(3):  # its watchdog tripped meanwhile: clear it for the next trial
                try:
                    drv.fault_reset()
                    break
                except WatchdogFaultError:
                    continue  # the report of that trip arrived now
    return rep


def add_watchdog_figures(rep: LossReport, stderr: str) -> None:
    """Each trial's watchdog trip, matched by the sequence number the amplifier heard last
    (false alarms trip it too, at other sequence numbers)."""
    trips = parse_watchdog_lines(stderr)
    for trial in rep.trials:
        for seq, el, _lim, rq in trips:
            if 0 <= seq - trial.last_seq <= 3:
                trial.watchdog_s = el
                trial.amp_run_queue_s = rq
                break

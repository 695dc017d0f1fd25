"""Link-loss timing against a simulated amplifier: how soon each side notices.

One trial: the host runs the cyclic exchange at its rate with the strict defaults (3
periods, 0.8-period waits); the simulated amplifier answers ``mute_after`` commands and
then hears and says nothing for 0.3 s (``SIM_MUTE_AFTER_COMMANDS``). Measured:

* host detection: from the moment the first missing telemetry was due (the send time of
  the first unheard command) to the driver's LinkTimeoutError, in periods (spec: <= 3);
* amplifier watchdog: from the last command it heard to the torque removal, as the
  simulated amplifier reports it on stderr (spec: <= max(3 periods, 5 ms), inclusive).

Was the process scheduled when it had to act? Each side measures itself over the window
where it must act: the host from the first missing telemetry's due time to the detection,
the amplifier between its last watchdog check before the trip and the tripping one. Its
figure is the time the thread was *not executing* then: wall time minus its own CPU time
(``time.thread_time``) minus the sleeps it chose (its waits for the next send, and each
transport read that blocked, up to the read's timeout: waking later than asked is the OS
not running it). That sees run-queue waits and, where the
kernel accounts steal (paravirt steal clock), a hypervisor stalling the vCPU; the
run-queue wait (schedstat) and the steal ticks of /proc/stat are reported beside it. Time
spent executing, however slow (our code, the transport, an interrupt charged to the
thread), counts against the spec. A trial where a side was off the CPU for more than
``starved_s`` (0.1 period) is starved for that side: reported apart with its figures, not
judged, never counted as a pass.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field

from firmware_protocol.params import ParamId
from hil.drivers.amplifier import AmplifierDriver
from hil.drivers.errors import WatchdogFaultError
from hil.errors import LinkTimeoutError
from hil.sim.amp_config import default_watchdog_s
from hil.sim.amplifier import WATCHDOG_LEAD_S
from hil.sim.ports import WATCHDOG_SPIN_S, run_queue_wait_s, steal_s, voluntary_switches

SPIN_S = 200e-6  # sleep until this long before each deadline, then spin (FACTS.md)


@dataclass
class LossTrial:
    detect_periods: float      # host: due time of the first missing telemetry -> detection
    host_run_queue_s: float    # host thread's run-queue wait over that window
    first_missing: int = 0     # first unanswered command, relative to the silence (<0: a late reply)
    last_seq: int = -1         # sequence number of the last answered command
    host_off_cpu_s: float = 0.0   # host thread not executing there, not by choice (lower bound)
    host_late_s: float = 0.0      # its latest wake-up there (a send, the end of a wait)
    host_steal_s: float = 0.0     # /proc/stat steal over the window (10 ms ticks)
    host_sleeps: int = 0          # voluntary context switches there (transport reads that blocked)
    watchdog_s: float = float("nan")       # amplifier: last command -> torque removed
    amp_run_queue_s: float = float("nan")  # amplifier's run-queue wait before the trip
    amp_check_gap_s: float = float("nan")  # its last watchdog check -> the tripping one
    amp_off_cpu_s: float = float("nan")    # ... of which it was not executing
    amp_wake_late_s: float = float("nan")  # its final spin began this late (wait woke late)
    amp_steal_s: float = float("nan")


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
        return [t for t in self.trials if t.host_off_cpu_s <= self.starved_s]

    def amp_scheduled(self) -> list[LossTrial]:
        # off the CPU between its last two checks, or its final spin began after the trip
        # was due (its wait woke late); a trial without a trip line (nan) is not scheduled
        late_spin = WATCHDOG_SPIN_S - WATCHDOG_LEAD_S
        return [t for t in self.trials
                if t.amp_off_cpu_s <= self.starved_s and t.amp_wake_late_s <= late_spin]

    def format(self) -> str:
        T = 1.0 / self.rate_hz
        hs = self.host_scheduled()
        hx = [t for t in self.trials if t not in hs]
        am = self.amp_scheduled()
        ax = [t for t in self.trials if t not in am]
        d = [t.detect_periods for t in hs]
        w = [t.watchdog_s * 1e3 for t in am]
        us = 1e6
        lines = [f"{len(self.trials)} trials at {self.rate_hz:g} Hz (period {T * 1e3:g} ms); "
                 f"starved: off the CPU > {self.starved_s * us:.0f} us when it had to act"]
        if d:
            lines.append(
                f"  host detection, scheduled ({len(hs)}): {min(d):.3f} .. {max(d):.3f} periods "
                f"(limit {self.limit_periods:g}); off the CPU <= "
                f"{max(t.host_off_cpu_s for t in hs) * us:.0f} us, latest wake-up "
                f"{max(t.host_late_s for t in hs) * us:.0f} us late")
        if hx:
            lines.append("  host starved (" + str(len(hx)) + "): " + ", ".join(
                f"{t.detect_periods:.2f} periods ({t.host_off_cpu_s * us:.0f} us off the CPU, "
                f"{t.host_run_queue_s * us:.0f} us queued, steal {t.host_steal_s * us:.0f} us)"
                for t in hx))
        if w:
            lines.append(
                f"  amplifier torque-free, scheduled ({len(am)}): {min(w):.3f} .. {max(w):.3f} "
                f"ms after the last command (limit {self.watchdog_limit_s * 1e3:g} ms); "
                f"watchdog check gap <= {max(t.amp_check_gap_s for t in am) * us:.0f} us, off "
                f"the CPU <= {max(t.amp_off_cpu_s for t in am) * us:.0f} us")
        if ax:
            lines.append("  amplifier starved (" + str(len(ax)) + "): " + ", ".join(
                f"{t.watchdog_s * 1e3:.3f} ms (check gap {t.amp_check_gap_s * us:.0f} us, "
                f"{t.amp_off_cpu_s * us:.0f} us off the CPU, spin {t.amp_wake_late_s * us:.0f} "
                f"us late, {t.amp_run_queue_s * us:.0f} us queued, steal "
                f"{t.amp_steal_s * us:.0f} us)" for t in ax))
        early = [t for t in self.trials if t.first_missing < 0]
        if early:
            lines.append(f"  trials whose unanswered run began with a late reply before the "
                         f"silence: {len(early)}")
        if self.false_alarms:
            lines.append(f"  false alarms before the silence ({len(self.false_alarms)}): "
                         + self.false_alarms[0])
        return "\n".join(lines)


_TRIP = re.compile(r"watchdog trip (\d+) us after the last command \(seq (\d+); limit "
                   r"(\d+) us\); (\d+|\?) us on the run queue in the last [\d.]+ ms; check gap "
                   r"(\d+) us, (\d+) us off the CPU; spin began (\d+) us late; steal (\d+|\?) us")


def parse_watchdog_lines(stderr: str) -> list[tuple[int, ...]]:
    """(sequence heard last, time since that command, limit, run-queue wait, check gap,
    off-CPU time, spin lateness, steal) per trip, times in seconds."""
    return [(int(m[1]), *(int(x) * 1e-6 if x != "?" else math.nan for x in (m[0], *m[2:])))
            for m in _TRIP.findall(stderr)]


def _sleep_until(t: float) -> float:
    """Wait until ``t``; returns the sleep asked of the OS (chosen, not starvation: a late
    wake-up from it counts as time off the CPU)."""
    now = time.perf_counter()
    asked = 0.0
    if t - now > SPIN_S:
        asked = t - now - SPIN_S
        time.sleep(asked)
    while time.perf_counter() < t:
        pass
    return asked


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
    # the longest a transport read may sleep by itself while the host spins: python-can's
    # slcan blocks up to its port timeout in every read (configs/links/slcan-pty.toml:
    # 0.1 ms; python-can's default 1 ms); the others poll without blocking. A timeout of 0
    # would make slcan spin too, but then the pty's kernel workers on the host's CPU starve
    # (measured: 21 false alarms in 40 tries instead of 2-9)
    read_sleep_s = 0.0
    if link.kind == "can" and link.can.interface == "slcan":
        read_sleep_s = float(link.can.options.get("timeout", 0.001))
    with AmplifierDriver.from_link(link, rate_hz=rate_hz) as drv:
        drv.connect()
        # the simulated amplifier's own default watchdog, max(3 periods, 5 ms)
        drv.write_param(ParamId.WATCHDOG_TIMEOUT_US, round(default_watchdog_s(period) * 1e6))
        for _ in range(3 * n):   # until n trials, false alarms retried
            if len(rep.trials) >= n:
                break
            drv.connect()  # learn the device's sequence again: it missed the last commands
            drv.write_param(ParamId.SIM_MUTE_AFTER_COMMANDS, mute_after)
            sent: list[float] = []
            late: list[float] = []  # each send's lateness against its grid time
            cpu_at: list[float] = []  # thread CPU time at each send
            asleep_at: list[float] = []  # sleep asked of the OS before each send, cumulated
            vol_at: list[int] = []  # voluntary context switches before each send
            asleep = 0.0
            rq0 = st0 = 0.0
            last_fresh = -1
            last_seq = -1
            try:
                drv.enable()   # a stall right after ENABLE trips the strict watchdog too
                t0 = time.perf_counter() + period
                for k in range(mute_after + 100):
                    asleep += _sleep_until(t0 + k * period)
                    if k == mute_after:
                        rq0, st0 = run_queue_wait_s(), steal_s()
                    vol_at.append(voluntary_switches())
                    cpu_at.append(time.thread_time())
                    asleep_at.append(asleep)
                    sent.append(time.perf_counter())
                    late.append(sent[-1] - (t0 + k * period))
                    if drv.exchange(0.0).fresh:
                        last_fresh = k
                        last_seq = drv.telemetry.seq_echo
                raise AssertionError("the link loss was never detected")
            except (LinkTimeoutError, WatchdogFaultError) as e:
                exc = e
                detected = drv.lost_at_s  # before the DISABLE it then sends
                wall_end, cpu_end = time.perf_counter(), time.thread_time()
                vol_end = voluntary_switches()
                rq = run_queue_wait_s() - rq0
                steal = steal_s() - st0
                if len(sent) <= mute_after or isinstance(exc, WatchdogFaultError):
                    # before the silence: replies came too late (a stalled process)
                    rep.false_alarms.append(str(exc))
            if len(sent) > mute_after and isinstance(exc, LinkTimeoutError):
                # the first telemetry of the unanswered run that ended in the detection (a
                # reply later than its 0.8-period wait is missing too) was due when its
                # command was sent
                fm = last_fresh + 1
                due = sent[fm]
                sleeps = vol_end - vol_at[fm]
                # not executing, minus the sleeps chosen: each voluntary switch (a transport
                # read that blocked) up to the read's timeout, since waking later than asked
                # is the OS not running us; the run-queue wait (over the silence) is a floor
                off_cpu = max((wall_end - due) - (cpu_end - cpu_at[fm])
                              - (asleep - asleep_at[fm]) - sleeps * read_sleep_s, rq)
                # the last wait's deadline (cut to the first missing reply's clock)
                ex = drv.exchange_timeout_s
                wait_late = detected - min(sent[-1] + ex,
                                           due + drv.telemetry_timeout_s - period + ex)
                rep.trials.append(LossTrial(
                    (detected - due) / period, rq, first_missing=fm - mute_after,
                    last_seq=last_seq, host_off_cpu_s=max(off_cpu, 0.0),
                    host_late_s=max(*late[fm:], wait_late), host_steal_s=steal,
                    host_sleeps=sleeps))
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
    i = 0  # trials and trips are both in time order: each trip goes to one trial at most
    for trial in rep.trials:
        while i < len(trips):
            seq, el, _lim, rq, gap, off, wake, st = trips[i]
            i += 1
            if 0 <= (seq - trial.last_seq) % 256 <= 3:
                trial.watchdog_s = el
                trial.amp_run_queue_s = rq
                trial.amp_check_gap_s = gap
                trial.amp_off_cpu_s = off
                trial.amp_wake_late_s = wake
                trial.amp_steal_s = st
                break

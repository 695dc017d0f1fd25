"""The operator's device commands: open a link, identity and status, fault reset.

What ``hil info`` and ``hil fault-reset`` call, and what hil.jobs.params builds on (the
tools only parse and print). Each opens one link, talks to the amplifier without
enabling it, and leaves its state as it found it (``fault-reset`` aside, which is its
purpose)::

    with open_device("socketcand", channel=None) as dev:
        info = device_info(dev)                  # identity, state, fault, params, link health
        clear_faults(dev)                        # FaultResetOutcome

(parameters: hil.jobs.params, ``dump_params(dev)``, ``set_params``, ``restore_params``).

Parameter names, units and ranges come from firmware_protocol.params.PARAMS (the
protocol's one table), never from a list of our own. A python-can ``virtual`` link
starts the simulated amplifier in this process (python-can's virtual bus reaches only
this process), as capture and replay do; every other link talks to whatever answers.
"""

from __future__ import annotations

import contextlib
import math
import statistics
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_protocol.enums import (
    LATCHING_FAULTS,
    DeviceState,
    FaultCode,
    ParamId,
    StatusBits,
    fault_meaning,
)
from hil.drivers.amplifier import AmplifierDriver
from hil.drivers.link_config import LinkConfig, load_link, resolve_link_path
from hil.errors import AmplifierFaultError, DriverError
from hil.jobs.linkbench import _with_channel  # one place for the --channel override


@dataclass
class Device:
    """One open link to one amplifier (and the in-process simulated one, for ``virtual``)."""

    driver: AmplifierDriver
    link: LinkConfig
    label: str
    sim: Any = None

    def __post_init__(self) -> None:
        self.driver.raise_faults = False  # these commands read faults; they do not stop on them

    @property
    def where(self) -> str:
        return f"amplifier node {self.driver.node_id} on {self.label}"


@contextlib.contextmanager
def open_device(link: str | Path | LinkConfig, *, channel: str | None = None,
                sample: str = "hard_springs", rate_hz: float | None = None) -> Iterator[Device]:
    """Open ``link`` (a configs/links name, a path or a LinkConfig); closed on exit.

    Closing a driver sends DISABLE (the driver's promise: never left with torque); these
    commands never enable, so that changes nothing on a disabled or faulted amplifier.
    """
    if isinstance(link, LinkConfig):
        cfg, label = link, link.name or link.kind
    else:
        path = resolve_link_path(link)
        cfg = load_link(path)
        label = f"{Path(path).stem} ({cfg.name})" if cfg.name else Path(path).stem
    cfg = _with_channel(cfg, channel)
    rate = float(rate_hz or cfg.rate_hz)
    sim = None
    if cfg.can is not None and cfg.can.interface == "virtual":
        from hil.sim.amp_config import load_amplifier_config
        from hil.sim.inprocess import InProcessAmplifier

        sim = InProcessAmplifier(config=load_amplifier_config(), sample=sample, rate_hz=rate,
                                 channel=cfg.can.channel)
        drv = sim.driver(rate_hz=rate, reply_timeout_s=cfg.reply_timeout_s)
    else:
        drv = AmplifierDriver.from_link(cfg, rate_hz=rate)
    try:
        yield Device(drv, cfg, label, sim)
    finally:
        try:
            drv.close()
        finally:
            if sim is not None:
                sim.close()


# ---------------------------------------------------------------------- status

def heartbeat_timeout_s(dev: Device, period_ms: float | None = None) -> float:
    """How long to wait for a heartbeat: 3 periods (the protocol's liveness rule), at least
    the link's reply timeout."""
    ms = period_ms if period_ms else 100.0
    return max(3.0 * ms * 1e-3, dev.driver.reply_timeout_s)


def read_state(dev: Device, period_ms: float | None = None) -> dict[str, Any]:
    """State, latched fault and status bits from the next heartbeat."""
    hb = dev.driver.read_heartbeat(heartbeat_timeout_s(dev, period_ms))
    if hb is None:
        return {"state": "unknown", "fault": None, "status": [], "heartbeat": False}
    state, code, status, rx_errors, uptime_ms = hb
    st = DeviceState(state)
    fault = None
    if code != FaultCode.NONE:
        try:
            name = FaultCode(code).name
        except ValueError:
            name = f"code {code}"
        detail = dev.driver.last_fault[1] if dev.driver.last_fault and \
            dev.driver.last_fault[0] == code else None
        fault = {"code": int(code), "name": name, "latched": st == DeviceState.FAULT and (
            code in LATCHING_FAULTS), "meaning": fault_meaning(code), "detail": detail}
    return {
        "state": st.name,
        "fault": fault,
        "status": [b.name for b in StatusBits if status & b],
        "rx_error_count": int(rx_errors),
        "uptime_s": uptime_ms / 1e3,
        "heartbeat": True,
    }


def link_exchange(dev: Device, n: int = 50) -> dict[str, Any]:
    """Link health over a short exchange: ``n`` IDENTITY round trips (answered by every
    state, changing nothing), their times, the ones lost, heartbeats seen meanwhile and
    frames that did not decode or were for other nodes."""
    drv = dev.driver
    t = drv.transport
    hb0, bad0, rej0, foreign0 = drv.stats.heartbeats, drv.stats.bad_frames, t.rx_rejected, \
        t.rx_foreign
    rtts: list[float] = []
    lost = 0
    t0 = time.perf_counter()
    for _ in range(n):
        try:
            rtts.append(drv.ping())
        except DriverError:
            lost += 1
    elapsed = time.perf_counter() - t0
    out: dict[str, Any] = {"requests": n, "answered": len(rtts), "lost": lost,
                           "elapsed_s": elapsed,
                           "heartbeats": drv.stats.heartbeats - hb0,
                           "bad_frames": drv.stats.bad_frames - bad0 + t.rx_rejected - rej0,
                           "foreign_frames": t.rx_foreign - foreign0}
    if rtts:
        srt = sorted(rtts)
        out.update(rtt_median_ms=statistics.median(srt) * 1e3,
                   rtt_p99_ms=srt[min(len(srt) - 1, math.ceil(0.99 * len(srt)) - 1)] * 1e3,
                   rtt_max_ms=srt[-1] * 1e3)
    return out


def device_info(dev: Device, *, exchange: int = 50) -> dict[str, Any]:
    """Everything ``hil info`` shows, as plain data (``--json`` prints it as is)."""
    from hil.jobs.params import read_params

    drv = dev.driver
    ident = drv.identify()
    params = read_params(dev)
    state = read_state(dev, params.get("heartbeat_period_ms"))
    health = link_exchange(dev, exchange)
    fw = int(params.get("firmware_version", ident.firmware_major << 8 | ident.firmware_minor))
    return {
        "link": dev.label,
        "transport": drv.transport.description,
        "node_id": drv.node_id,
        "identity": {"vendor_id": ident.vendor_id, "product_id": ident.product_id,
                     "serial_number": params.get("serial_number"),
                     "firmware": f"{fw >> 8}.{fw & 0xFF}",
                     "protocol": f"{ident.protocol_major}.{ident.protocol_minor}",
                     "encoder_counts_per_rev": params.get("encoder_counts_per_rev")},
        "period": {"link_rate_hz": dev.link.rate_hz, "link_period_s": dev.link.period_s,
                   "telemetry_divider": params.get("telemetry_divider"),
                   "heartbeat_period_ms": params.get("heartbeat_period_ms"),
                   "watchdog_timeout_us": params.get("watchdog_timeout_us")},
        **state,
        "params": params,
        "link_health": health,
    }


# ---------------------------------------------------------------- fault reset

@dataclass
class FaultResetOutcome:
    before: dict[str, Any]  # read_state before
    after: dict[str, Any]   # read_state after (equal to before when nothing was latched)
    cleared: bool
    refused: str = ""       # why the amplifier kept its fault


def clear_faults(dev: Device) -> FaultResetOutcome:
    """Read and show the latched fault, send FAULT_RESET, read the state again.

    The amplifier clears a fault only once its cause has gone (a position back inside its
    limits, an encoder counting again); while it persists FAULT_RESET leaves it in FAULT
    and this says so (``refused``). Nothing is sent to an amplifier that is not in FAULT.
    """
    drv = dev.driver
    drv.identify()
    period = drv.read_param(ParamId.HEARTBEAT_PERIOD_MS)
    before = read_state(dev, period)
    if before["state"] != DeviceState.FAULT.name:
        return FaultResetOutcome(before, before, cleared=False)
    refused = ""
    try:
        drv.fault_reset()
    except AmplifierFaultError as exc:
        refused = str(exc)
    after = read_state(dev, period)
    if after["state"] == DeviceState.FAULT.name and not refused:
        refused = f"still in FAULT ({(after['fault'] or {}).get('name', '?')})"
    return FaultResetOutcome(before, after, cleared=not refused, refused=refused)


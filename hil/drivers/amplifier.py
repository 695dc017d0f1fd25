"""Host-side driver of the MDH-4018 amplifier (real or simulated) over any transport.

Joint units to the caller, motor units on the wire: joint angle =
counts * 2 pi / (6750 * 3.0); joint torque = 3.0 * motor torque.

Lifecycle::

    with AmplifierDriver.from_link("virtual") as drv:   # or AmplifierDriver(transport, ...)
        ident = drv.connect()          # identity + protocol major check, disables if enabled
        drv.enable()                   # initial telemetry: drv.position_rad is valid now
        for _ in range(n):
            tau = ctrl.step(drv.position_rad)
            tel = drv.exchange(tau)    # one command, its telemetry
    # close(): DISABLE sent (also on exception, Ctrl-C, lost link), transport closed

Hot path: :meth:`exchange` = :meth:`send_command` + :meth:`poll_telemetry` until
the telemetry echoing that command arrives. It updates one :class:`Telemetry`
object in place (copy it to keep it). A telemetry answering an older command is
counted ``late``; a command never answered within ``exchange_timeout_s`` is counted
``missing`` (default 0.8 period, so the wait ends inside its own tick; the last telemetry
is returned with ``fresh = False``); ``telemetry_timeout_s / period`` (default 3) commands
in a row unanswered raise :class:`~hil.errors.LinkTimeoutError` after sending DISABLE, at
the end of the third wait: 2.8 periods (plus the receive overshoot) after the first missing
telemetry was due (each wait counts from just before its command is written, and the third
one is cut to end 2.8 periods after the first was sent, should its command go out late),
whatever heartbeats arrive meanwhile.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import math
import signal
import time
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from firmware_protocol import messages
from firmware_protocol.enums import (
    LATCHING_FAULTS,
    CommandFlags,
    DeviceState,
    FaultCode,
    MessageType,
    ParamId,
    ParamResult,
    StateCommand,
    StatusBits,
)
from firmware_protocol.errors import EncodeError, FrameError, VersionError
from firmware_protocol.fastcodec import (
    DECODERS,
    DEVICE_TIME_MODULUS_US,
    ENCODER_COUNT_MODULUS,
    ENCODERS,
    SEQ_MODULUS,
    decode_telemetry,
    encode_command,
    unwrap_delta,
)
from firmware_protocol.state_machine import next_state
from firmware_protocol.version import check_version
from hil.drivers.errors import fault_error
from hil.drivers.link_config import LinkConfig, check_link, load_link
from hil.drivers.transports import Transport, open_transport
from hil.errors import (
    AmplifierFaultError,
    DriverError,
    IncompatibleDeviceError,
    LinkTimeoutError,
    UsageError,
)

log = logging.getLogger(__name__)

COUNTS_PER_REV = 6750
GEAR_RATIO = 3.0
TELEMETRY_TIMEOUT_PERIODS = 3.0
# Wait for a command's telemetry this fraction of a period: the wait (and the tick) ends
# before the next deadline, so the third missing reply is known within 3 periods of the
# first one's due time (hil-gripper issue 11).
EXCHANGE_TIMEOUT_PERIODS = 0.8
HEARTBEAT_TIMEOUT_PERIODS = 3.0

_ENABLED = int(StatusBits.ENABLED)
_FAULT = int(StatusBits.FAULT)
_TEL_REQUEST = int(CommandFlags.TELEMETRY_REQUEST)
_decode_heartbeat = DECODERS[MessageType.HEARTBEAT]
_decode_fault_report = DECODERS[MessageType.FAULT_REPORT]
_decode_identity = DECODERS[MessageType.IDENTITY]
_STATE_CONTROL = {c: ENCODERS[MessageType.STATE_CONTROL](int(c)) for c in StateCommand}
_IDENTITY_REQUEST = ENCODERS[MessageType.IDENTITY_REQUEST]()


@dataclass(slots=True)
class Telemetry:
    """One telemetry frame in joint units (updated in place by the driver)."""

    seq_echo: int = 0
    encoder_count: int = 0  # motor-side counts, unwrapped
    position_rad: float = 0.0  # joint side
    motor_torque_nm: float = 0.0
    joint_torque_nm: float = 0.0
    status: int = 0
    device_time_s: float = 0.0  # unwrapped device clock
    rx_time_s: float = 0.0  # host clock when it arrived
    fresh: bool = False  # answers the latest command

    @property
    def enabled(self) -> bool:
        return bool(self.status & _ENABLED)

    def copy(self) -> Telemetry:
        return Telemetry(
            self.seq_echo, self.encoder_count, self.position_rad, self.motor_torque_nm,
            self.joint_torque_nm, self.status, self.device_time_s, self.rx_time_s, self.fresh,
        )


@dataclass(frozen=True)
class DeviceIdentity:
    protocol_major: int
    protocol_minor: int
    vendor_id: int
    product_id: int
    firmware_major: int
    firmware_minor: int

    def __str__(self) -> str:
        return (
            f"vendor {self.vendor_id:#06x} product {self.product_id:#06x} firmware "
            f"{self.firmware_major}.{self.firmware_minor} protocol "
            f"{self.protocol_major}.{self.protocol_minor}"
        )


@dataclass
class LinkStats:
    commands: int = 0
    telemetry: int = 0
    late: int = 0  # telemetry answering an older command
    missing: int = 0  # commands whose telemetry did not come in time
    duplicates: int = 0  # a second telemetry for the same command
    heartbeats: int = 0
    warnings: int = 0  # non-latching fault reports
    bad_frames: int = 0  # frames of ours that did not decode


# Drivers still open at interpreter exit get their DISABLE sent by atexit.
_open_drivers: weakref.WeakSet[AmplifierDriver] = weakref.WeakSet()


@atexit.register
def _close_all() -> None:
    for drv in list(_open_drivers):
        drv.close()


class AmplifierDriver:
    """Drive one amplifier node over one :class:`~hil.drivers.transports.Transport`.

    ``rate_hz`` is the command rate the caller will keep; it sets the defaults of
    ``telemetry_timeout_s`` (3 periods: the link is lost) and ``exchange_timeout_s``
    (0.8 period: this command's telemetry is missing).
    """

    def __init__(
        self,
        transport: Transport,
        *,
        rate_hz: float = 1000.0,
        telemetry_timeout_s: float | None = None,
        exchange_timeout_s: float | None = None,
        reply_timeout_s: float = 0.5,
        gear_ratio: float = GEAR_RATIO,
        counts_per_rev: int = COUNTS_PER_REV,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        if not rate_hz > 0:
            raise UsageError(f"rate_hz must be > 0, got {rate_hz:g}")
        self.transport = transport
        self.node_id = transport.node_id
        self.period_s = 1.0 / rate_hz
        self.telemetry_timeout_s = (
            telemetry_timeout_s
            if telemetry_timeout_s is not None
            else TELEMETRY_TIMEOUT_PERIODS * self.period_s
        )
        # one period: a reply later than that misses its tick; a single lost frame then costs
        # one stale tick, while three periods of silence are a lost link
        self.exchange_timeout_s = (
            exchange_timeout_s if exchange_timeout_s is not None
            else EXCHANGE_TIMEOUT_PERIODS * self.period_s
        )
        self.reply_timeout_s = reply_timeout_s
        self.gear_ratio = gear_ratio
        self.rad_per_count = 2.0 * math.pi / (counts_per_rev * gear_ratio)
        self.clock = clock
        self.stats = LinkStats()
        self.telemetry = Telemetry()
        self.identity: DeviceIdentity | None = None
        self.state = DeviceState.DISABLED
        self.fault_code: int = FaultCode.NONE
        self.last_fault: tuple[int, int] | None = None  # (code, detail) of the last report
        self.heartbeat_period_s = 0.1
        self._seq = 0
        self._raw_count: int | None = None
        self._count = 0
        self._raw_time = 0
        self._time_us = 0
        self._last_rx = clock()
        self._unanswered = 0  # cyclic commands in a row without their telemetry
        self._first_unanswered_s = 0.0  # send time of the first of them
        self.lost_at_s = math.nan  # clock() when the link was declared lost
        self._answered_seq = -1
        self._replies: dict[MessageType, tuple] = {}
        # False for the operator's commands (info, params, fault-reset): a FAULT_REPORT is
        # recorded in last_fault / fault_code / state, not raised (they ask about faults)
        self.raise_faults = True
        self._closed = False
        _open_drivers.add(self)

    # ---------------------------------------------------------------- opening

    @classmethod
    def from_link(
        cls,
        link: LinkConfig | str | Path,
        *,
        rate_hz: float | None = None,
        **kwargs: object,
    ) -> AmplifierDriver:
        """Open the transport a link config (or its name in configs/links) describes."""
        cfg = load_link(link) if not isinstance(link, LinkConfig) else check_link(link)
        transport = open_transport(cfg)
        rate = rate_hz or cfg.rate_hz
        kwargs.setdefault("reply_timeout_s", cfg.reply_timeout_s)
        periods = cfg.timeouts.telemetry_timeout_periods or TELEMETRY_TIMEOUT_PERIODS
        kwargs.setdefault("telemetry_timeout_s", periods / rate)
        try:
            return cls(transport, rate_hz=rate, **kwargs)  # type: ignore[arg-type]
        except BaseException:
            transport.close()
            raise

    def _where(self) -> str:
        return f"amplifier node {self.node_id} on {self.transport.description}"

    def connect(self, tries: int = 3) -> DeviceIdentity:
        """Identity and protocol check, then DISABLE and a first telemetry (start position).

        Raises IncompatibleDeviceError for another protocol major version (nothing is
        enabled), LinkTimeoutError naming the likely cause if the device does not answer.
        """
        ident = self.identify(tries)
        # start from a known torque-free state, whatever a previous host left
        self._state_control(StateCommand.DISABLE)
        # learn the device's command sequence and the start position: a command sent while
        # DISABLED is never applied; TELEMETRY_REQUEST makes the device answer it
        self._request_telemetry(seq=0)
        self._seq = self.telemetry.seq_echo
        # one rate: the device's period is ours, or the run is refused before any ENABLE
        self.agree_period()
        return ident

    def identify(self, tries: int = 3) -> DeviceIdentity:
        """IDENTITY request and protocol check only: the device's state is left as it is
        (what ``hil info`` and ``hil params`` use; :meth:`connect` also disables)."""
        reply = None
        for _ in range(tries):
            self.transport.send(MessageType.IDENTITY_REQUEST, _IDENTITY_REQUEST)
            reply = self._await(MessageType.IDENTITY, self.reply_timeout_s)
            if reply is not None:
                break
        if reply is None:
            self._no_answer(f"no IDENTITY within {self.reply_timeout_s:g} s ({tries} requests)")
        ident = DeviceIdentity(*reply)
        try:
            check_version(ident.protocol_major, ident.protocol_minor)
        except VersionError as exc:
            raise IncompatibleDeviceError(f"{self._where()} refused: {exc}") from None
        self.identity = ident
        log.info("%s: %s", self._where(), ident)
        return ident

    def read_heartbeat(self, timeout_s: float) -> tuple[int, int, int, int, int] | None:
        """The next HEARTBEAT, ``(state, fault_code, status, rx_error_count, uptime_ms)``,
        or None if none came within ``timeout_s``. Updates :attr:`state` and
        :attr:`fault_code`; a FAULT_REPORT arriving meanwhile is kept in
        :attr:`last_fault`, not raised (the caller asked about the state)."""
        deadline = self.clock() + timeout_s
        while True:
            try:
                return self._await(MessageType.HEARTBEAT, max(deadline - self.clock(), 0.0))
            except AmplifierFaultError:
                continue  # recorded in last_fault / fault_code by _on_other

    def _no_answer(self, what: str) -> None:
        t = self.transport
        bad = self.stats.bad_frames + t.rx_rejected
        if bad:
            hint = (
                f"{bad} frames arrived but did not decode: wrong baud rate, or not an "
                "amplifier speaking this protocol?"
            )
        elif t.rx_foreign:
            hint = f"{t.rx_foreign} frames for other nodes arrived: is node_id right?"
        else:
            hint = "is it powered and connected, is node_id right, does the bitrate match the bus?"
        raise LinkTimeoutError(f"{self._where()}: {what}; {hint}")

    # ------------------------------------------------------------ state control

    def enable(self) -> Telemetry:
        """DISABLED -> ENABLED; returns the telemetry of the start position.

        An amplifier in FAULT raises its fault (call :meth:`fault_reset` first).
        """
        log.info("%s: ENABLE", self._where())
        self._state_control(StateCommand.ENABLE)
        if self.state != DeviceState.ENABLED:
            if self.state == DeviceState.FAULT:
                raise fault_error(self.fault_code, None, self.node_id)
            raise DriverError(f"{self._where()} did not enable (state {self.state.name})")
        # a repeated (stale) sequence is never applied: the answer is the position now
        self._request_telemetry(seq=self._seq)
        return self.telemetry

    def disable(self) -> None:
        log.info("%s: DISABLE", self._where())
        self._state_control(StateCommand.DISABLE)

    def quick_stop(self) -> None:
        self._state_control(StateCommand.QUICK_STOP)

    def fault_reset(self) -> None:
        log.info("%s: FAULT_RESET", self._where())
        self._state_control(StateCommand.FAULT_RESET)
        if self.state == DeviceState.FAULT:
            raise fault_error(self.fault_code, None, self.node_id)

    def _state_control(self, cmd: StateCommand, tries: int = 3) -> None:
        """Send a state command and wait for the heartbeat that shows its effect."""
        expected = next_state(self.state, cmd)
        for _ in range(tries):
            self.transport.send(MessageType.STATE_CONTROL, _STATE_CONTROL[cmd])
            deadline = self.clock() + self.reply_timeout_s
            seen = False
            while True:
                hb = self._await(MessageType.HEARTBEAT, max(deadline - self.clock(), 0.0))
                if hb is None:
                    break
                seen = True
                # the expected state, or one this command leaves as it is (FAULT for ENABLE
                # or DISABLE): a periodic heartbeat from before the command shows neither
                if hb[0] == expected or next_state(DeviceState(hb[0]), cmd) == hb[0]:
                    return
            if seen:
                return  # the device answered with another state; callers check self.state
        self._no_answer(f"no HEARTBEAT after {cmd.name} within {self.reply_timeout_s:g} s")

    def _request_telemetry(self, seq: int) -> None:
        payload = encode_command(seq, 0.0, _TEL_REQUEST)
        for _ in range(3):
            self.transport.send(MessageType.COMMAND, payload)
            if self._await(MessageType.TELEMETRY, self.reply_timeout_s) is not None:
                self._answered_seq = -1  # not an answer to a cyclic command
                return
        self._no_answer("no TELEMETRY for a telemetry request")

    # --------------------------------------------------------------- hot path

    def send_command(self, joint_torque_ref_nm: float, flags: int = 0) -> int:
        """Send the next cyclic command (joint-side torque); returns its sequence number."""
        seq = self._seq + 1
        if seq == SEQ_MODULUS:
            seq = 0
        try:
            payload = encode_command(seq, joint_torque_ref_nm / self.gear_ratio, flags)
        except EncodeError as exc:
            raise UsageError(
                f"joint torque {joint_torque_ref_nm!r} Nm cannot be commanded: {exc}"
            ) from None
        self._seq = seq
        self.transport.send(MessageType.COMMAND, payload)
        self.stats.commands += 1
        return seq

    def poll_telemetry(self, timeout_s: float = 0.0) -> Telemetry | None:
        """Process frames for up to ``timeout_s``; the first telemetry that arrives, or None.

        Faults reported meanwhile raise their AmplifierFaultError subclass.
        """
        recv = self.transport.recv
        clock = self.clock
        deadline = clock() + timeout_s
        while True:
            got = recv(timeout_s)
            if got is None:
                return None
            t, payload = got
            if t is MessageType.TELEMETRY:
                if self._on_telemetry(payload):
                    return self.telemetry
            else:
                self._on_other(t, payload)
            timeout_s = deadline - clock()
            if timeout_s < 0.0:
                timeout_s = 0.0

    def exchange(self, joint_torque_ref_nm: float) -> Telemetry:
        """Send one command and return the telemetry that answers it.

        If it does not come within ``exchange_timeout_s`` the command is counted
        missing and the last telemetry is returned with ``fresh = False``. Raises an
        AmplifierFaultError subclass if the amplifier faults, and LinkTimeoutError
        (after sending DISABLE) once no telemetry has come for ``telemetry_timeout_s``.
        """
        clock = self.clock
        # the wait runs from the moment the command is sent, not from when the transport's
        # write returns (20-60 us on a pty or TCP): the telemetry is due from that moment
        start = clock()
        deadline = start + self.exchange_timeout_s
        if not self._unanswered:
            self._first_unanswered_s = start  # this one's, if it goes unanswered
        elif (self._unanswered + 1) * self.period_s >= self.telemetry_timeout_s - 1e-9:
            # the wait whose miss declares the link lost keeps to the first missing reply's
            # clock: it ends telemetry_timeout - (period - exchange_timeout) after that reply
            # was due, even if this command went out late
            deadline = min(deadline, self._first_unanswered_s + self.telemetry_timeout_s
                           - self.period_s + self.exchange_timeout_s)
        seq = self.send_command(joint_torque_ref_nm)
        tel = self.telemetry
        while True:
            remaining = deadline - clock()
            got = self.poll_telemetry(remaining if remaining > 0.0 else 0.0)
            if got is not None:
                if tel.seq_echo == seq:
                    return tel
            elif remaining <= 0.0 or clock() >= deadline:
                break
        self.stats.missing += 1
        tel.fresh = False
        self._unanswered += 1
        # counted in commands, or (with exchange waits longer than a period) in time since
        # the next telemetry after the last one was due; never since the last frame of any
        # kind: a heartbeat is not telemetry
        if (self._unanswered * self.period_s >= self.telemetry_timeout_s - 1e-9
                or clock() - (tel.rx_time_s or self._last_rx) - self.period_s
                > self.telemetry_timeout_s):
            self._lost_link("telemetry")
        return tel

    def service(self, timeout_s: float = 0.0) -> None:
        """Between runs: process incoming frames and check the heartbeat (3 periods)."""
        self.poll_telemetry(timeout_s)
        silent = self.clock() - self._last_rx
        if silent > HEARTBEAT_TIMEOUT_PERIODS * self.heartbeat_period_s:
            self._lost_link("frames (heartbeat)")

    def _on_telemetry(self, payload: bytes) -> bool:
        try:
            raw_count, torque_nm, status, seq_echo, raw_time = decode_telemetry(payload)
        except FrameError:
            self.stats.bad_frames += 1
            return False
        now = self.clock()
        self._last_rx = now
        if self._raw_count is None:
            # first frame: the 16-bit count read as signed (the gripper works within
            # +-1.6 rad of its power-up zero, +-32768 counts)
            half = ENCODER_COUNT_MODULUS >> 1
            self._count = raw_count - ENCODER_COUNT_MODULUS if raw_count >= half else raw_count
            self._time_us = raw_time
        else:
            self._count += unwrap_delta(raw_count, self._raw_count, ENCODER_COUNT_MODULUS)
            self._time_us += unwrap_delta(raw_time, self._raw_time, DEVICE_TIME_MODULUS_US)
        self._raw_count = raw_count
        self._raw_time = raw_time
        self.stats.telemetry += 1
        tel = self.telemetry
        tel.seq_echo = seq_echo
        tel.encoder_count = self._count
        tel.position_rad = self._count * self.rad_per_count
        tel.motor_torque_nm = torque_nm
        tel.joint_torque_nm = torque_nm * self.gear_ratio
        tel.status = status
        tel.device_time_s = self._time_us * 1e-6
        tel.rx_time_s = now
        seq = self._seq
        if seq_echo == seq:
            if self._answered_seq == seq:
                self.stats.duplicates += 1
            self._answered_seq = seq
            self._unanswered = 0
            tel.fresh = True
        else:
            tel.fresh = False
            if seq_echo == self._answered_seq:
                self.stats.duplicates += 1  # a second copy of an answer already taken
            elif self.stats.commands:
                self.stats.late += 1  # answers a command given up as missing
        if status & _FAULT:
            if self.state != DeviceState.FAULT:
                # the FAULT_REPORT was lost: the status bit alone still stops the run
                self.state = DeviceState.FAULT
                code, detail = self.last_fault or (self.fault_code, None)
                raise fault_error(code, detail, self.node_id)
        elif status & _ENABLED:
            self.state = DeviceState.ENABLED
        elif self.state == DeviceState.ENABLED:
            self.state = DeviceState.DISABLED
        return True

    def _on_other(self, t: MessageType, payload: bytes) -> None:
        try:
            if t is MessageType.HEARTBEAT:
                fields = _decode_heartbeat(payload)
            elif t is MessageType.FAULT_REPORT:
                fields = _decode_fault_report(payload)
            elif t is MessageType.IDENTITY:
                fields = _decode_identity(payload)
            elif t is MessageType.PARAM_RESPONSE:
                d = messages.decode(t, payload)
                fields = (int(d["param_id"]), int(d["result"]), d["value"])
            else:
                self.stats.bad_frames += 1  # a host->device message: not for us
                return
        except FrameError:
            self.stats.bad_frames += 1
            return
        self._last_rx = self.clock()
        if t is MessageType.HEARTBEAT:
            self.stats.heartbeats += 1
            self.state = DeviceState(fields[0])
            if self.state == DeviceState.FAULT:
                self.fault_code = fields[1]
            elif self.state == DeviceState.ENABLED:
                self.fault_code = FaultCode.NONE
        elif t is MessageType.FAULT_REPORT:
            code, _state, _time, detail = fields
            self.last_fault = (code, detail)
            if code in LATCHING_FAULTS:
                log.warning("%s: FAULT_REPORT code %d detail %d", self._where(), code, detail)
                self.fault_code = code
                self.state = DeviceState.FAULT
                self._replies[t] = fields
                if self.raise_faults:
                    raise fault_error(code, detail, self.node_id)
                return
            self.stats.warnings += 1
            log.info("%s warning: %s", self._where(), fault_error(code, detail, self.node_id))
        self._replies[t] = fields

    def _await(self, t: MessageType, timeout_s: float) -> tuple | None:
        """Wait for a frame of type ``t`` (others are processed meanwhile)."""
        self._replies.pop(t, None)
        clock = self.clock
        deadline = clock() + timeout_s
        while True:
            remaining = deadline - clock()
            got = self.transport.recv(remaining if remaining > 0.0 else 0.0)
            if got is not None:
                mt, payload = got
                if mt is MessageType.TELEMETRY:
                    if self._on_telemetry(payload) and t is MessageType.TELEMETRY:
                        return ()
                else:
                    self._on_other(mt, payload)
                    if mt is t and t in self._replies:
                        return self._replies.pop(t)
            elif remaining <= 0.0:
                return None

    def _lost_link(self, what: str) -> None:
        self.lost_at_s = self.clock()  # when the loss was known (DISABLE goes out next)
        last = self.telemetry.rx_time_s if what == "telemetry" and self.telemetry.rx_time_s \
            else self._last_rx
        silent_s = self.clock() - last
        log.warning("%s: no %s for %.1f ms; sending DISABLE", self._where(), what, silent_s * 1e3)
        self._send_disable_best_effort()
        limit = self.telemetry_timeout_s
        unanswered = f", {self._unanswered} commands unanswered" if what == "telemetry" else ""
        raise LinkTimeoutError(
            f"{self._where()}: no {what} for {silent_s * 1e3:.1f} ms{unanswered} (limit "
            f"{limit * 1e3:.1f} ms = {limit / self.period_s:g} periods); DISABLE sent"
        )

    # ------------------------------------------------------------- parameters

    def read_param(self, pid: ParamId | int) -> float:
        """Read one parameter (wire units of firmware_protocol.params.PARAMS)."""
        payload = messages.encode(MessageType.PARAM_READ, param_id=int(pid))
        return self._param(MessageType.PARAM_READ, int(pid), payload)

    def write_param(self, pid: ParamId | int, value: float) -> float:
        """Write one parameter (only while DISABLED); returns the value the device holds."""
        try:
            payload = messages.encode(MessageType.PARAM_WRITE, param_id=int(pid), value=value)
        except EncodeError as exc:
            raise UsageError(f"cannot write parameter {_pname(pid)}: {exc}") from None
        return self._param(MessageType.PARAM_WRITE, int(pid), payload)

    def try_param(self, pid: ParamId | int, value: float | None = None
                  ) -> tuple[ParamResult, float]:
        """Read (``value`` None) or write one parameter; (result, value held), no raise on a
        refusal: UNKNOWN_PARAM is how a device says it has no such parameter."""
        if value is None:
            kind, payload = MessageType.PARAM_READ, messages.encode(
                MessageType.PARAM_READ, param_id=int(pid))
        else:
            kind = MessageType.PARAM_WRITE
            try:
                payload = messages.encode(kind, param_id=int(pid), value=value)
            except EncodeError as exc:
                raise UsageError(f"cannot write parameter {_pname(pid)}: {exc}") from None
        result, held = self._param_reply(kind, int(pid), payload)
        return ParamResult(result), held

    def agree_period(self) -> None:
        """Make sure the amplifier expects commands at our rate (CONTROL_PERIOD_US).

        Asks it to follow when it differs (the simulated amplifier does, while DISABLED);
        refuses with both rates and the fix when it cannot. A device without the parameter
        (an older firmware) is taken at its word.
        """
        ours_us = round(self.period_s * 1e6)
        result, theirs = self.try_param(ParamId.CONTROL_PERIOD_US)
        if result == ParamResult.UNKNOWN_PARAM:
            log.info("%s has no CONTROL_PERIOD_US: its rate cannot be checked", self._where())
            return
        if round(theirs) == ours_us:
            return
        result, theirs = self.try_param(ParamId.CONTROL_PERIOD_US, ours_us)
        if result == ParamResult.OK and round(theirs) == ours_us:
            return
        amp_hz = 1e6 / theirs
        raise IncompatibleDeviceError(
            f"{self._where()} runs at {amp_hz:g} Hz (control period {theirs:g} us), the host "
            f"at {1.0 / self.period_s:g} Hz and the amplifier cannot follow: pass --rate-hz "
            f"{amp_hz:g} (or set rate_hz = {amp_hz:g} in the link file)")

    def _param(self, kind: MessageType, pid: int, payload: bytes) -> float:
        result, value = self._param_reply(kind, pid, payload)
        if result != ParamResult.OK:
            name = ParamResult(result).name if result in ParamResult._value2member_map_ \
                else str(result)
            raise DriverError(
                f"{self._where()}: {kind.name} {_pname(pid)} refused: "
                f"{name.lower().replace('_', ' ')}"
            )
        return value

    def _param_reply(self, kind: MessageType, pid: int, payload: bytes) -> tuple[int, float]:
        for _ in range(3):
            self.transport.send(kind, payload)
            deadline = self.clock() + self.reply_timeout_s
            while True:
                reply = self._await(MessageType.PARAM_RESPONSE, max(deadline - self.clock(), 0))
                if reply is None:
                    break
                rid, result, value = reply
                if rid != pid:
                    continue  # the answer to an earlier, retried request
                return result, value
        self._no_answer(f"no PARAM_RESPONSE to {kind.name} {_pname(pid)}")
        raise AssertionError("unreachable")

    def configure_watchdog(self, timeout_s: float) -> None:
        self.write_param(ParamId.WATCHDOG_TIMEOUT_US, round(timeout_s * 1e6))

    def ping(self) -> float:
        """Round trip of an IDENTITY request, seconds."""
        t0 = self.clock()
        self.transport.send(MessageType.IDENTITY_REQUEST, _IDENTITY_REQUEST)
        if self._await(MessageType.IDENTITY, self.reply_timeout_s) is None:
            self._no_answer("no IDENTITY answer to a ping")
        return self.clock() - t0

    # ------------------------------------------------------------ conveniences

    @property
    def position_rad(self) -> float:
        return self.telemetry.position_rad

    @property
    def joint_torque_nm(self) -> float:
        return self.telemetry.joint_torque_nm

    @property
    def seq(self) -> int:
        return self._seq

    # --------------------------------------------------------------- shutdown

    def _send_disable_best_effort(self) -> None:
        if self.transport.closed:
            return
        for _ in range(2):
            with contextlib.suppress(Exception):
                self.transport.send(MessageType.STATE_CONTROL, _STATE_CONTROL[StateCommand.DISABLE])

    def close(self) -> None:
        """Send DISABLE (best effort, never raises) and close the transport. Idempotent."""
        if self._closed:
            return
        self._closed = True
        _open_drivers.discard(self)
        try:
            self._send_disable_best_effort()
            # wait up to ~0.1 s for the heartbeat confirming it; faults reported now are moot
            for _ in range(10):
                if self.state != DeviceState.ENABLED:
                    break
                try:
                    self._await(MessageType.HEARTBEAT, min(self.reply_timeout_s, 0.01))
                except Exception:
                    break
        finally:
            with contextlib.suppress(Exception):
                self.transport.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> AmplifierDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            with contextlib.suppress(Exception):
                self.close()


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt in the main thread.

    The default SIGTERM action ends the process without running any cleanup; with
    this, ``with AmplifierDriver(...)`` blocks unwind and send DISABLE, exactly as on
    Ctrl-C. The previous handler is restored on exit. Main thread only.
    """

    def _raise(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _pname(pid: int) -> str:
    try:
        return ParamId(pid).name
    except ValueError:
        return f"param {pid:#x}"

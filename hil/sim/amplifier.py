"""The simulated amplifier: the firmware's side of the protocol, driving the simulated plant.

It is transport-agnostic: :meth:`SimulatedAmplifier.handle` takes one received
frame ``(MessageType, payload)``, :meth:`SimulatedAmplifier.poll` runs the
time-driven parts (watchdog, heartbeat, real-time plant steps), and both leave
outgoing frames in :attr:`SimulatedAmplifier.outbox`. The ports in
``hil.sim.ports`` (python-can bus, SLCAN pty, socketcand TCP, serial pty) move
those frames.

State machine (``DeviceState``)::

    DISABLED --ENABLE--> ENABLED --DISABLE/QUICK_STOP--> DISABLED
        ^                   |
        |      watchdog, position limit, injected fault
        |                   v
        +---FAULT_RESET-- FAULT        (ENABLE is refused while in FAULT)

Torque reaches the plant only in ENABLED; every other state commands zero.

Time modes:

* ``lockstep``: the plant advances exactly one period per command frame, and the
  telemetry frame answering it carries the state after that step. A run is
  deterministic and as fast as the host can go. Device time is simulated time.
* ``realtime``: the plant advances on the wall clock at ``rate_hz``; the latest
  command applies; one telemetry frame is streamed per period.

The watchdog always uses the wall clock (``clock``): it guards against a host
that has stopped, whatever the time mode.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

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
from firmware_protocol.errors import FrameError
from firmware_protocol.fastcodec import (
    DEVICE_TIME_MODULUS_US,
    ENCODER_COUNT_MODULUS,
    ENCODERS,
    SEQ_MODULUS,
    decode_command,
    encode_telemetry,
)
from firmware_protocol.params import PARAMS
from firmware_protocol.state_machine import next_state
from firmware_protocol.version import PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR
from hil.sim.amp_config import AmplifierConfig, default_watchdog_s
from hil.sim.faults import FaultInjection

COUNTS_PER_REV = 6750
GEAR_RATIO = 3.0
JOINT_RAD_PER_COUNT = 2.0 * math.pi / (COUNTS_PER_REV * GEAR_RATIO)

# Realtime mode: after the simulator itself was stalled, the plant catches up the
# periods it missed (a real amplifier would have run them), but not more than this
# much time; beyond it the steps are skipped and counted as an overrun.
MAX_CATCH_UP_S = 0.5
# The watchdog removes the torque this much before its timeout runs out, so that the torque
# is off by the timeout, the latency of the check included (inclusive bound). It covers a
# check that comes up to 0.1 period (1 kHz) late because the process was off the CPU, which
# the link-loss test still counts as scheduled, plus 400 us of a check gap spent on the
# CPU: typically 4-40 us, but 124 us and once 249 us (a CI run, 5.018 ms with the 250 us
# lead this replaced) with the process on the CPU all along (docs/runtime.md).
WATCHDOG_LEAD_S = 500e-6
# SIM_MUTE_AFTER_COMMANDS: how long the device stays silent.
SIM_MUTE_S = 0.3
# Encoder-fault detection: count frozen while this much torque is applied ...
ENCODER_FAULT_TORQUE_NM = 0.01
# ... for this long (device time).
ENCODER_FAULT_AFTER_S = 0.02
TORQUE_MEAS_MAX_NM = 6.5535  # telemetry range (17-bit signed, 0.1 mNm)
_SEQ_HALF = SEQ_MODULUS // 2

_encode_heartbeat = ENCODERS[MessageType.HEARTBEAT]
_encode_fault_report = ENCODERS[MessageType.FAULT_REPORT]
_encode_identity = ENCODERS[MessageType.IDENTITY]
_PLANT_PARAMS = frozenset(int(p) for p in (ParamId.CONTROL_PERIOD_US, ParamId.SIM_SAMPLE_INDEX,
                                            ParamId.SIM_RESET, ParamId.SIM_CONTACT_GAP_RAD,
                                            ParamId.SIM_MUTE_AFTER_COMMANDS))

log = logging.getLogger(__name__)


class Plant(Protocol):
    """What the amplifier needs of the plant (hil.sim.plant.SimulatedGripper)."""

    def step(self, motor_torque_nm: float) -> Any: ...

    @property
    def encoder_count(self) -> int: ...

    @property
    def applied_motor_torque_nm(self) -> float: ...


Outgoing = tuple[MessageType, bytes, bool]  # (type, payload, corrupted)


def _warm_up(plant: Plant) -> None:
    """Step a copy of the plant once, so its compiled step is loaded now: on a cold numba
    cache that takes seconds, and on the first enabled command it stalled the amplifier
    past its own watchdog (a 2.3 s WATCHDOG_TIMEOUT at tick 1 over the virtual link)."""
    copy.deepcopy(plant).step(0.0)


def initial_params(cfg: AmplifierConfig, protocol_major: int = PROTOCOL_VERSION_MAJOR,
                   protocol_minor: int = PROTOCOL_VERSION_MINOR) -> dict[int, float]:
    """The parameter table at power-up, in wire units (PARAMS), from the config (shared by
    the Python amplifier and the C core behind ``--firmware c``)."""
    params: dict[int, float] = {int(pid): spec.default for pid, spec in PARAMS.items()}
    params[ParamId.WATCHDOG_TIMEOUT_US] = round(cfg.effective_watchdog_s() * 1e6)
    params[ParamId.TORQUE_LIMIT_NM] = cfg.torque_limit_nm
    params[ParamId.POSITION_LIMIT_MIN_COUNTS] = math.floor(cfg.position_min_rad / JOINT_RAD_PER_COUNT)
    params[ParamId.POSITION_LIMIT_MAX_COUNTS] = math.ceil(cfg.position_max_rad / JOINT_RAD_PER_COUNT)
    params[ParamId.HEARTBEAT_PERIOD_MS] = round(1000.0 / cfg.heartbeat_hz)
    params[ParamId.SERIAL_NUMBER] = cfg.serial_number & 0x7FFFFFFF
    params[ParamId.PROTOCOL_VERSION] = protocol_major * 256 + protocol_minor
    params[ParamId.ENCODER_COUNTS_PER_REV] = COUNTS_PER_REV
    return params


class SimulatedAmplifier:
    """Protocol state machine, watchdog, limits, faults, heartbeat and parameters."""

    def __init__(
        self,
        plant: Plant,
        config: AmplifierConfig | None = None,
        *,
        time_mode: str | None = None,
        inject: FaultInjection | None = None,
        clock: Callable[[], float] = time.perf_counter,
        protocol_major: int = PROTOCOL_VERSION_MAJOR,
        protocol_minor: int = PROTOCOL_VERSION_MINOR,
        plant_factory: Any = None,
    ) -> None:
        self.cfg = cfg = config or AmplifierConfig()
        self.plant = plant
        # hil.sim.simplant.PlantFactory: with one, the period and the simulation-only
        # parameters (sample, reset, contact gap) can be written; without, they are fixed
        self.plant_factory = plant_factory
        self._watchdog_follows_period = cfg.watchdog_timeout_s == 0
        self.time_mode = time_mode or cfg.time_mode
        if self.time_mode not in ("lockstep", "realtime"):
            raise ValueError(f"time_mode must be 'lockstep' or 'realtime', got {self.time_mode!r}")
        self.inject = inject or FaultInjection()
        self.clock = clock
        self.protocol_major = protocol_major
        self.protocol_minor = protocol_minor
        self.period_s = cfg.period_s
        self.period_us = round(self.period_s * 1e6)
        self._max_catch_up = max(1, round(MAX_CATCH_UP_S / self.period_s))
        # the parameter table, in wire units (PARAMS), initialised from the config
        self.params = initial_params(cfg, protocol_major, protocol_minor)
        self.params[ParamId.CONTROL_PERIOD_US] = self.period_us
        sim_ids = (ParamId.SIM_SAMPLE_INDEX, ParamId.SIM_SAMPLES_CRC32, ParamId.SIM_RESET,
                   ParamId.SIM_CONTACT_GAP_RAD, ParamId.SIM_MUTE_AFTER_COMMANDS)
        if plant_factory is None:
            for pid in sim_ids:  # a device without them answers UNKNOWN_PARAM, as real firmware
                self.params.pop(int(pid), None)
        else:
            self.params[ParamId.SIM_SAMPLE_INDEX] = plant_factory.index
            self.params[ParamId.SIM_SAMPLES_CRC32] = plant_factory.crc32
            self.params[ParamId.SIM_RESET] = 0
            self.params[ParamId.SIM_CONTACT_GAP_RAD] = plant_factory.gap_rad
            self.params[ParamId.SIM_MUTE_AFTER_COMMANDS] = 0
        self._apply_params()
        # state
        self.state = DeviceState.DISABLED
        self.fault_code = FaultCode.NONE
        self.warning_code = FaultCode.NONE
        self.quick_stopped = False
        self.torque_cmd_nm = 0.0  # what the plant is given while ENABLED
        self.last_seq = 0  # seq of the last fresh COMMAND applied (0 at boot)
        self.stale_command = False
        self.device_time_us = 0  # unbounded; wrapped on the wire
        self.steps = 0
        self.frozen_count: int | None = None
        self.count = plant.encoder_count  # the encoder changes only when the plant steps
        self._frozen_torque_s = 0.0
        self.muted = False
        self._mute_until = math.inf  # a SIM_MUTE_AFTER_COMMANDS silence ends here
        self._mute_countdown = 0
        self._fresh_since_telemetry = 0
        self._not_enabled_reported = False
        self.outbox: deque[Outgoing] = deque()
        self._delayed: deque[tuple[float, MessageType, bytes, bool]] = deque()
        now = clock()
        self._last_cmd_wall = now
        self._next_heartbeat = now
        self._next_step_wall = now + self.period_s
        self._link_up = False  # unsolicited frames only once the host has spoken
        # statistics
        self.rx_frames = 0
        self.rx_errors = 0
        self.tx_frames = 0
        self.watchdog_trips = 0
        self.last_watchdog_s = math.nan  # time since the last fresh command at the last trip
        self.realtime_overruns = 0
        self._dispatch: dict[MessageType, Callable[[bytes, float], None]] = {
            MessageType.COMMAND: self._on_command,
            MessageType.STATE_CONTROL: self._on_state_control,
            MessageType.PARAM_READ: self._on_param_read,
            MessageType.PARAM_WRITE: self._on_param_write,
            MessageType.IDENTITY_REQUEST: self._on_identity_request,
        }
        _warm_up(plant)

    def _apply_params(self) -> None:
        p = self.params
        self.watchdog_s = p[ParamId.WATCHDOG_TIMEOUT_US] * 1e-6
        self.torque_limit_nm = p[ParamId.TORQUE_LIMIT_NM]
        self.position_min_counts = int(p[ParamId.POSITION_LIMIT_MIN_COUNTS])
        self.position_max_counts = int(p[ParamId.POSITION_LIMIT_MAX_COUNTS])
        self.telemetry_divider = int(p[ParamId.TELEMETRY_DIVIDER])
        hb_ms = p[ParamId.HEARTBEAT_PERIOD_MS]
        self.heartbeat_period_s = hb_ms * 1e-3 if hb_ms > 0 else math.inf

    # ------------------------------------------------------------------ inputs

    def handle(self, msg_type: MessageType, payload: bytes, now_s: float | None = None) -> None:
        """Process one frame from the host."""
        now = self.clock() if now_s is None else now_s
        if self.muted:
            if now < self._mute_until:
                return
            self.muted = False
            self._mute_until = math.inf
        if not self._link_up:
            # the host has spoken: from now on heartbeats go out, the first one at once
            self._link_up = True
            self._next_heartbeat = now
        handler = self._dispatch.get(msg_type)
        try:
            if handler is None:
                raise FrameError(f"{msg_type!r} is not a host->device message", "unknown_type")
            handler(payload, now)
        except FrameError:
            self.rx_errors += 1
            self._warn(FaultCode.PROTOCOL_ERROR, detail=self.rx_errors)
            return
        self.rx_frames += 1

    def poll(self, now_s: float | None = None) -> None:
        """Time-driven work: watchdog, heartbeat, real-time plant steps, delayed frames."""
        now = self.clock() if now_s is None else now_s
        self._check_time_faults()
        # a muted amplifier hears and says nothing, but its watchdog and plant still run
        if self.muted and now >= self._mute_until:
            self.muted = False
            self._mute_until = math.inf
        if (self.state == DeviceState.ENABLED
                and now - self._last_cmd_wall >= self.watchdog_s - WATCHDOG_LEAD_S):
            self.watchdog_trips += 1
            self.last_watchdog_s = now - self._last_cmd_wall
            self._fault(FaultCode.WATCHDOG_TIMEOUT, round(self.last_watchdog_s * 1e6))
        if self.time_mode == "realtime":
            self._run_realtime(now)
        if self._link_up and now >= self._next_heartbeat:
            self._send_heartbeat()
            self._next_heartbeat = now + self.heartbeat_period_s
        self._release_delayed(now)

    def _run_realtime(self, now: float) -> None:
        """Step the plant for every period the wall clock has passed (catch-up bounded)."""
        behind = 0
        while now >= self._next_step_wall:
            behind += 1
            if behind > self._max_catch_up:
                self.realtime_overruns += 1
                self._next_step_wall = now + self.period_s
                break
            self._step()
            self._next_step_wall += self.period_s

    def _release_delayed(self, now: float) -> None:
        """Frames held by an injected delay whose time has come go to the outbox."""
        while self._delayed and self._delayed[0][0] <= now:
            _, t, p, bad = self._delayed.popleft()
            if not self.muted:
                self.outbox.append((t, p, bad))
                self.tx_frames += 1

    def watchdog_deadline(self) -> float:
        """Wall time at which the watchdog trips (inf while not ENABLED)."""
        if self.state != DeviceState.ENABLED:
            return math.inf
        return self._last_cmd_wall + self.watchdog_s - WATCHDOG_LEAD_S

    def next_deadline(self, now_s: float) -> float:
        """Latest wall time by which :meth:`poll` must run again."""
        d = self._next_heartbeat if self._link_up else now_s + 0.05
        if self.state == DeviceState.ENABLED:
            d = min(d, self._last_cmd_wall + self.watchdog_s)
        if self.time_mode == "realtime":
            d = min(d, self._next_step_wall)
        if self._delayed:
            d = min(d, self._delayed[0][0])
        return d

    # --------------------------------------------------------------- handlers

    def _on_command(self, payload: bytes, now: float) -> None:
        seq, torque_nm, flags = decode_command(payload)
        ahead = (seq - self.last_seq) % SEQ_MODULUS
        fresh = 0 < ahead < _SEQ_HALF
        telemetry = bool(flags & CommandFlags.TELEMETRY_REQUEST)
        mute_after = False
        if not fresh:
            # a stale or repeated command is ignored, the previous torque held
            self.stale_command = True
        else:
            self.stale_command = False
            if self.state != DeviceState.ENABLED:
                # ignored, no torque, no step; reported once per stay in DISABLED / FAULT.
                # The telemetry still goes out: its status tells the host why.
                if not self._not_enabled_reported:
                    self._not_enabled_reported = True
                    self._warn(FaultCode.COMMAND_NOT_ENABLED, detail=int(self.state))
            else:
                self.last_seq = seq
                self._last_cmd_wall = now
                if abs(torque_nm) > self.torque_limit_nm:
                    self._fault(FaultCode.TORQUE_LIMIT, round(torque_nm * 1e6))
                else:
                    self.torque_cmd_nm = torque_nm
                if self.time_mode == "lockstep":
                    self._step()
                if self._mute_countdown:
                    self._mute_countdown -= 1
                    if not self._mute_countdown:
                        mute_after = True
            self._fresh_since_telemetry += 1
            div = self.telemetry_divider
            if div and self._fresh_since_telemetry >= div:
                telemetry = True
        if telemetry:
            self._fresh_since_telemetry = 0
            self._send_telemetry()
        if mute_after:  # this command was heard and answered; the next ones are not
            self.muted = True
            self._mute_until = now + SIM_MUTE_S

    def _on_state_control(self, payload: bytes, now: float) -> None:
        cmd = StateCommand(messages.decode(MessageType.STATE_CONTROL, payload)["command"])
        before = self.state
        active = self.fault_code if self.state == DeviceState.FAULT and not (
            self._fault_cleared()) else FaultCode.NONE
        after = next_state(before, cmd, fault_active=active)
        log.info("simulated amplifier: %s in %s -> %s", cmd.name, before.name, after.name)
        if cmd == StateCommand.QUICK_STOP:
            self.quick_stopped = True
        if after == DeviceState.ENABLED and before != DeviceState.ENABLED:
            self.state = DeviceState.ENABLED
            self.quick_stopped = False
            self._not_enabled_reported = False
            self.torque_cmd_nm = 0.0
            self._frozen_torque_s = 0.0
            self._last_cmd_wall = now  # the host gets one watchdog timeout to start
        elif after == DeviceState.DISABLED and before != DeviceState.DISABLED:
            self._enter_disabled()
            self.fault_code = FaultCode.NONE
        self._send_heartbeat()
        self._next_heartbeat = now + self.heartbeat_period_s

    def _enter_disabled(self) -> None:
        self.state = DeviceState.DISABLED
        self.torque_cmd_nm = 0.0
        self._not_enabled_reported = False

    def _fault_cleared(self) -> bool:
        if self.fault_code == FaultCode.POSITION_LIMIT:
            return self.position_min_counts <= self.count <= self.position_max_counts
        if self.fault_code == FaultCode.ENCODER_FAULT:
            return self.frozen_count is None
        return True

    def _on_identity_request(self, payload: bytes, now: float) -> None:
        messages.decode(MessageType.IDENTITY_REQUEST, payload)
        self._send_identity()

    def _send_identity(self) -> None:
        fw = int(self.params[ParamId.FIRMWARE_VERSION])
        self._emit(
            MessageType.IDENTITY,
            _encode_identity(
                self.protocol_major, self.protocol_minor,
                int(self.params[ParamId.VENDOR_ID]), int(self.params[ParamId.PRODUCT_ID]),
                fw >> 8, fw & 0xFF,
            ),
        )

    def _on_param_read(self, payload: bytes, now: float) -> None:
        pid = int(messages.decode(MessageType.PARAM_READ, payload)["param_id"])
        if pid not in self.params:
            self._param_reply(pid, ParamResult.UNKNOWN_PARAM, 0)
        else:
            self._param_reply(pid, ParamResult.OK, self.params[pid])

    def _on_param_write(self, payload: bytes, now: float) -> None:
        try:
            d = messages.decode(MessageType.PARAM_WRITE, payload)
            pid, value, in_range = int(d["param_id"]), d["value"], True
        except FrameError as exc:
            if exc.reason != "range":
                raise
            # a well-formed write of a value outside the parameter's documented range (the
            # decoder refused it, naming the field): the protocol's answer is OUT_OF_RANGE,
            # after the checks that come first, as in the C core
            pid, value, in_range = payload[0], None, False
        spec = PARAMS.get(pid)  # type: ignore[call-overload]
        if spec is None or pid not in self.params:
            # echo nothing: a catalogued parameter this device lacks (simulation-only ones
            # on a plain amplifier) may carry a value its own range cannot encode
            self._param_reply(pid, ParamResult.UNKNOWN_PARAM, value if spec is None else 0)
        elif spec.read_only:
            self._param_reply(pid, ParamResult.READ_ONLY, self.params[pid])
        elif self.state == DeviceState.ENABLED:
            self._param_reply(pid, ParamResult.NOT_WHILE_ENABLED, self.params[pid])
        elif not in_range:
            self._param_reply(pid, ParamResult.OUT_OF_RANGE, self.params[pid])
        elif pid in _PLANT_PARAMS:
            self._write_plant_param(pid, value)
        else:
            self.params[pid] = value
            if pid == ParamId.WATCHDOG_TIMEOUT_US:
                self._watchdog_follows_period = False
            self._apply_params()
            self._param_reply(pid, ParamResult.OK, value)

    def _write_plant_param(self, pid: int, value: float) -> None:
        """Period and simulation-only parameters: each write puts a fresh plant in."""
        fac = self.plant_factory
        if fac is None:
            # a fixed period (what real firmware with one rate would answer)
            if value == self.params[pid]:
                self._param_reply(pid, ParamResult.OK, value)
            else:
                self._param_reply(pid, ParamResult.READ_ONLY, self.params[pid])
            return
        if pid == ParamId.SIM_MUTE_AFTER_COMMANDS:
            self._mute_countdown = int(value)
            self.params[pid] = value
            self._param_reply(pid, ParamResult.OK, value)
            return
        if pid == ParamId.SIM_SAMPLE_INDEX:
            if value >= len(fac.names):
                self._param_reply(pid, ParamResult.OUT_OF_RANGE, self.params[pid])
                return
            fac.index = int(value)
        elif pid == ParamId.SIM_CONTACT_GAP_RAD:
            fac.gap_rad = float(value)
        elif pid == ParamId.CONTROL_PERIOD_US:
            self._set_period_us(int(value))
        if pid != ParamId.SIM_RESET:
            self.params[pid] = value
        self.plant = fac.build(1e6 / self.period_us)
        self.count = self.plant.encoder_count
        self._frozen_torque_s = 0.0
        self._param_reply(pid, ParamResult.OK, value)

    def _set_period_us(self, period_us: int) -> None:
        self.period_us = period_us
        self.period_s = period_us * 1e-6
        self._max_catch_up = max(1, round(MAX_CATCH_UP_S / self.period_s))
        self._next_step_wall = self.clock() + self.period_s
        if self._watchdog_follows_period:
            self.params[ParamId.WATCHDOG_TIMEOUT_US] = round(
                min(default_watchdog_s(self.period_s), 1.0) * 1e6)
            self._apply_params()

    def _param_reply(self, pid: int, result: ParamResult, value: float) -> None:
        self._emit(
            MessageType.PARAM_RESPONSE,
            messages.encode(MessageType.PARAM_RESPONSE, param_id=pid, result=int(result),
                            value=value),
        )

    # ------------------------------------------------------------------ plant

    def _step(self) -> None:
        enabled = self.state == DeviceState.ENABLED
        torque = self.torque_cmd_nm if enabled else 0.0
        self.plant.step(torque)
        self.count = count = self.plant.encoder_count
        self.steps += 1
        self.device_time_us += self.period_us
        if enabled:
            if not self.position_min_counts <= count <= self.position_max_counts:
                self._fault(FaultCode.POSITION_LIMIT, count)
            elif self.frozen_count is not None and abs(torque) > ENCODER_FAULT_TORQUE_NM:
                self._frozen_torque_s += self.period_s
                if self._frozen_torque_s >= ENCODER_FAULT_AFTER_S:
                    self._fault(FaultCode.ENCODER_FAULT, round(self._frozen_torque_s * 1e3))
            else:
                self._frozen_torque_s = 0.0

    def _check_time_faults(self) -> None:
        inj = self.inject
        t = self.device_time_us * 1e-6
        if inj.freeze_encoder_after_s is not None and self.frozen_count is None:
            if t >= inj.freeze_encoder_after_s:
                self.frozen_count = self.count
        if inj.mute_after_s is not None and t >= inj.mute_after_s:
            self.muted = True
        if inj.fault_after_s is not None and t >= inj.fault_after_s:
            inj.fault_after_s = None
            code = FaultCode(inj.fault_code)
            if code in LATCHING_FAULTS:
                self._fault(code, 0)
            else:
                self._warn(code, 0)

    def _fault(self, code: FaultCode, detail: int) -> None:
        """Latching fault: torque off, FAULT state, one FAULT_REPORT."""
        self.torque_cmd_nm = 0.0
        if self.state == DeviceState.FAULT:
            return
        self.state = DeviceState.FAULT
        self.fault_code = code
        self._not_enabled_reported = False
        log.warning("simulated amplifier: fault %s (detail %d)", code.name, detail)
        self._report(code, detail)

    def _warn(self, code: FaultCode, detail: int) -> None:
        """Non-latching: reported, state unchanged."""
        self.warning_code = code
        self._report(code, detail)

    def _report(self, code: FaultCode, detail: int) -> None:
        detail = max(-(2**31), min(2**31 - 1, int(detail)))
        self._emit(
            MessageType.FAULT_REPORT,
            _encode_fault_report(int(code), int(self.state), self.device_time_us, detail),
        )

    # ---------------------------------------------------------------- outputs

    def status_bits(self) -> int:
        s = 0
        if self.state == DeviceState.ENABLED:
            s |= StatusBits.ENABLED
        elif self.state == DeviceState.FAULT:
            s |= StatusBits.FAULT
        if self.stale_command:
            s |= StatusBits.STALE_COMMAND
        if self.quick_stopped:
            s |= StatusBits.QUICK_STOPPED
        if self.warning_code != FaultCode.NONE:
            s |= StatusBits.WARNING
        return int(s)

    def _send_telemetry(self) -> None:
        self._check_time_faults()
        if self.muted:
            return
        count = self.frozen_count if self.frozen_count is not None else self.count
        torque = self.plant.applied_motor_torque_nm
        if torque > TORQUE_MEAS_MAX_NM:
            torque = TORQUE_MEAS_MAX_NM
        elif torque < -TORQUE_MEAS_MAX_NM:
            torque = -TORQUE_MEAS_MAX_NM
        self._emit(
            MessageType.TELEMETRY,
            encode_telemetry(
                count % ENCODER_COUNT_MODULUS, torque, self.status_bits(), self.last_seq,
                self.device_time_us % DEVICE_TIME_MODULUS_US,
            ),
        )

    def _send_heartbeat(self) -> None:
        code = self.fault_code if self.state == DeviceState.FAULT else self.warning_code
        self._emit(
            MessageType.HEARTBEAT,
            _encode_heartbeat(
                int(self.state), int(code), self.status_bits(), min(self.rx_errors, 255),
                self.device_time_us // 1000,
            ),
        )
        self.warning_code = FaultCode.NONE if self.state != DeviceState.FAULT else self.warning_code

    def _emit(self, msg_type: MessageType, payload: bytes) -> None:
        if self.muted:
            return
        inj = self.inject
        if not inj.active:
            self.outbox.append((msg_type, payload, False))
            self.tx_frames += 1
            return
        rng = inj.rng
        if inj.drop and rng.random() < inj.drop:
            return
        # a corrupted frame is marked; the port damages it as its link would (serial: a
        # flipped bit the CRC rejects; CAN: an error frame, the controller's CRC verdict)
        corrupt = bool(inj.corrupt and rng.random() < inj.corrupt)
        copies = 2 if inj.duplicate and rng.random() < inj.duplicate else 1
        if inj.delay_ms:
            release = self.clock() + inj.delay_ms * 1e-3
            for _ in range(copies):
                self._delayed.append((release, msg_type, payload, corrupt))
            return
        for _ in range(copies):
            self.outbox.append((msg_type, payload, corrupt))
        self.tx_frames += copies

    # ------------------------------------------------------------- inspection

    @property
    def torque_free(self) -> bool:
        """True if the plant is being given zero torque (the safety property)."""
        return self.state != DeviceState.ENABLED or self.torque_cmd_nm == 0.0

    def shutdown(self) -> None:
        """Torque off, as the firmware does on power-down or link loss."""
        if self.state == DeviceState.ENABLED:
            self.state = DeviceState.DISABLED
        self.torque_cmd_nm = 0.0

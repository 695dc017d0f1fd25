"""The C reference core (firmware_protocol/c/) as the simulated amplifier: ``--firmware c``.

:class:`CFirmwareAmplifier` has the interface of :class:`SimulatedAmplifier` (``handle``,
``poll``, ``next_deadline``, ``outbox``, ``shutdown``), so every port and the sim-amp
process serve it unchanged; but the protocol is the C core's: it decodes every received
payload, runs the state machine, watchdog, limits, parameters, heartbeat and faults, and
encodes every reply. This class only provides the C core's hardware interface
(``hgp_hw.h``) from the Python plant:

==================  ==================================================================
``now_us``          the amplifier's clock (wall clock, or the fake clock of a test)
``read_sample``     encoder count (frozen when fault-injected), applied torque in
                    0.1 mN m, device time (simulated: steps x period), encoder health
``apply_torque``    the torque reference; in lockstep the plant steps one period when
                    the reference comes from a received COMMAND (as the Python amplifier)
``send_frame``      into the outbox, through the same fault injection (drop, duplicate,
                    corrupt, delay, mute) as the Python amplifier
==================  ==================================================================

The harness parts (time modes, realtime catch-up, injection, statistics) are inherited
from :class:`SimulatedAmplifier`, so only the protocol differs between ``python`` and
``c``; tests run both and compare.
"""

from __future__ import annotations

import ctypes
import time
from collections.abc import Callable
from typing import Any

from firmware_protocol import clib, messages
from firmware_protocol.enums import DeviceState, FaultCode, MessageType, ParamId, ParamResult
from firmware_protocol.errors import FrameError
from firmware_protocol.params import PARAMS
from firmware_protocol.version import PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR
from hil.sim.amp_config import AmplifierConfig
from hil.sim.amplifier import _PLANT_PARAMS, TORQUE_MEAS_MAX_NM, Plant, SimulatedAmplifier
from hil.sim.faults import FaultInjection

FIRMWARES = ("python", "c")


class _Core:
    """A value held by the C core; the base class's writes during its __init__ are ignored."""

    def __init__(self, info: str, conv: Callable[[int], Any] = int) -> None:
        self.info = clib.INFO[info]
        self.conv = conv

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return self
        return self.conv(obj._lib.hgp_device_info(obj._dev, self.info))

    def __set__(self, obj: Any, value: Any) -> None:
        if getattr(obj, "_dev", None) is not None:
            raise AttributeError(f"{self.name} is held by the C core")


class _Param:
    """A parameter read from the C core, in the Python amplifier's units."""

    def __init__(self, pid: ParamId, to_value: Callable[[int], Any]) -> None:
        self.pid = int(pid)
        self.to_value = to_value

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return self
        return self.to_value(obj._lib.hgp_device_get_param(obj._dev, self.pid))

    def __set__(self, obj: Any, value: Any) -> None:
        if getattr(obj, "_dev", None) is not None:
            raise AttributeError("parameters are held by the C core")


def _raw(pid: int, value: float) -> int:
    spec = PARAMS[ParamId(pid)]
    return round(value / spec.scale) if spec.scale else int(value)


class CFirmwareAmplifier(SimulatedAmplifier):
    """The C core on the Python plant (see the module docstring)."""

    firmware = "c"

    state = _Core("state", DeviceState)
    fault_code = _Core("fault_code", FaultCode)
    warning_code = _Core("warning_code", FaultCode)
    quick_stopped = _Core("quick_stopped", bool)
    stale_command = _Core("stale_command", bool)
    last_seq = _Core("last_seq")
    rx_frames = _Core("rx_frames")
    rx_errors = _Core("rx_errors")
    watchdog_trips = _Core("watchdog_trips")
    torque_cmd_nm = _Core("torque_ref_raw", lambda raw: raw * 1e-6)
    watchdog_s = _Param(ParamId.WATCHDOG_TIMEOUT_US, lambda us: us * 1e-6)
    torque_limit_nm = _Param(ParamId.TORQUE_LIMIT_NM, lambda raw: raw * 1e-6)
    telemetry_divider = _Param(ParamId.TELEMETRY_DIVIDER, int)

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
        self._dev = None
        self._lib = lib = clib.load()
        super().__init__(plant, config, time_mode=time_mode, inject=inject, clock=clock,
                         protocol_major=protocol_major, protocol_minor=protocol_minor,
                         plant_factory=plant_factory)
        self._now: float | None = None
        self._in_command = False
        self._stepped = False
        self._torque_nm = 0.0
        # the encoder's health as the drive's encoder interface sees it: an injected freeze
        # shows from the next plant period on (the Python amplifier's order of events)
        self._encoder_bad = 0
        # keep the callbacks alive as long as the core may call them
        self._cbs = (clib.NOW_FN(self._hw_now_us), clib.SAMPLE_FN(self._hw_read_sample),
                     clib.TORQUE_FN(self._hw_apply_torque), clib.SEND_FN(self._hw_send_frame))
        self._hw = clib.Hw(None, *self._cbs)
        dev = ctypes.create_string_buffer(lib.hgp_device_size())
        lib.hgp_device_init(dev, ctypes.byref(self._hw), self.cfg.node_id)
        for pid, value in self.params.items():  # the factory settings: config and identity
            result = lib.hgp_device_set_param(dev, pid, _raw(pid, value), 1)
            if result != ParamResult.OK:
                raise ValueError(f"C core refused parameter {ParamId(pid).name} = {value}: "
                                 f"{ParamResult(result).name}")
        lib.hgp_device_start(dev, 1)  # silent until the host speaks, as the Python amplifier
        self._dev = dev
        # what the Python base would keep in step: the C core holds the live values
        self.position_min_counts = int(self.params[ParamId.POSITION_LIMIT_MIN_COUNTS])
        self.position_max_counts = int(self.params[ParamId.POSITION_LIMIT_MAX_COUNTS])

    def _apply_params(self) -> None:
        if getattr(self, "_dev", None) is None:
            super()._apply_params()

    # --------------------------------------------------------- hardware interface

    def _hw_now_us(self, ctx: Any) -> int:
        now = self.clock() if self._now is None else self._now
        return round(now * 1e6) & 0xFFFFFFFF

    def _hw_read_sample(self, ctx: Any, out: Any) -> None:
        if self._dev is not None:  # (not during hgp_device_init)
            self._check_time_faults()
        s = out[0]
        s.encoder_count = self.frozen_count if self.frozen_count is not None else self.count
        torque = self.plant.applied_motor_torque_nm
        torque = max(-TORQUE_MEAS_MAX_NM, min(TORQUE_MEAS_MAX_NM, torque))
        s.torque_meas_raw = round(torque / 1e-4)
        s.time_us = self.device_time_us & 0xFFFFFFFF
        s.encoder_fault = self._encoder_bad

    def _hw_apply_torque(self, ctx: Any, raw: int) -> None:
        self._torque_nm = raw * 1e-6
        if self._in_command and not self._stepped and self.time_mode == "lockstep":
            self._stepped = True  # one plant period per received COMMAND
            self._plant_step()

    def _hw_send_frame(self, ctx: Any, msg_type: int, payload: Any, length: int) -> None:
        self._emit(MessageType(msg_type), ctypes.string_at(payload, length))

    # ------------------------------------------------------------------ plant

    def _plant_step(self) -> None:
        self._encoder_bad = 1 if self.frozen_count is not None else 0
        torque = self._torque_nm if self.state == DeviceState.ENABLED else 0.0
        self.plant.step(torque)
        self.count = self.plant.encoder_count
        self.steps += 1
        self.device_time_us += self.period_us

    def _step(self) -> None:
        """Realtime: one period of the plant, then the core's per-period limit checks."""
        self._plant_step()
        self._lib.hgp_device_tick(self._dev)

    # ------------------------------------------------------------------ inputs

    def handle(self, msg_type: MessageType, payload: bytes, now_s: float | None = None,
               node_id: int | None = None) -> None:
        if self.muted:
            return
        if msg_type == MessageType.PARAM_WRITE and self._plant_param(payload) is not None:
            self._write_plant_param_in_python(payload, now_s)
            return
        self._now = self.clock() if now_s is None else now_s
        self._in_command = msg_type == MessageType.COMMAND
        self._stepped = False
        try:
            node = self.cfg.node_id if node_id is None else node_id
            self._lib.hgp_device_on_message(self._dev, int(msg_type), node, bytes(payload),
                                            len(payload))
        finally:
            self._in_command = False
            self._now = None

    @staticmethod
    def _plant_param(payload: bytes) -> int | None:
        """The id of a well-formed write of the period or a simulation-only parameter."""
        try:
            pid = int(messages.decode(MessageType.PARAM_WRITE, payload)["param_id"])
        except FrameError as exc:
            if exc.reason != "range":
                return None   # malformed: the C core rejects it with its own reason
            pid = payload[0]  # well formed, value out of range: answered OUT_OF_RANGE
        return pid if pid in _PLANT_PARAMS else None

    def _write_plant_param_in_python(self, payload: bytes, now_s: float | None) -> None:
        """The period and the simulation-only parameters change the plant, which lives in
        Python: the Python amplifier's checks and reply handle the write (refused while
        enabled, out of range ...), then the C core's table takes the new values, so its
        watchdog follows the period. Without this the core would accept a rate or sample
        the plant never follows (wrong physics, silently)."""
        now = self.clock() if now_s is None else now_s
        self._on_param_write(payload, now)
        for pid in (self._plant_param(payload), int(ParamId.CONTROL_PERIOD_US),
                    int(ParamId.WATCHDOG_TIMEOUT_US)):
            if pid in self.params and not PARAMS[pid].read_only:
                self._lib.hgp_device_set_param(self._dev, pid, _raw(pid, self.params[pid]), 1)

    def poll(self, now_s: float | None = None) -> None:
        now = self.clock() if now_s is None else now_s
        self._now = now
        try:
            self._check_time_faults()
            self._lib.hgp_device_poll(self._dev)  # watchdog, heartbeat
            if self.time_mode == "realtime":
                self._run_realtime(now)
            self._release_delayed(now)
        finally:
            self._now = None

    def next_deadline(self, now_s: float) -> float:
        self._now = now_s
        try:
            d = now_s + self._lib.hgp_device_us_to_deadline(self._dev) * 1e-6
        finally:
            self._now = None
        if self.time_mode == "realtime":
            d = min(d, self._next_step_wall)
        if self._delayed:
            d = min(d, self._delayed[0][0])
        return d

    # --------------------------------------------------------------- faults

    def _fault(self, code: FaultCode, detail: int) -> None:
        self._lib.hgp_device_hw_fault(self._dev, int(code), int(detail))

    def _warn(self, code: FaultCode, detail: int) -> None:
        self._lib.hgp_device_hw_fault(self._dev, int(code), int(detail))

    # ------------------------------------------------------------- inspection

    def status_bits(self) -> int:
        return int(self._lib.hgp_device_info(self._dev, clib.INFO["status"]))

    def param(self, pid: int) -> int:
        """A parameter's raw value as the core holds it."""
        return int(self._lib.hgp_device_get_param(self._dev, int(pid)))

    @property
    def torque_free(self) -> bool:
        return self.state != DeviceState.ENABLED or self._torque_nm == 0.0

    def shutdown(self) -> None:
        if self._dev is not None:
            self._lib.hgp_device_shutdown(self._dev)


def amplifier_class(firmware: str) -> type[SimulatedAmplifier]:
    """The amplifier implementation for ``--firmware python|c``."""
    if firmware == "python":
        return SimulatedAmplifier
    if firmware == "c":
        return CFirmwareAmplifier
    raise ValueError(f"firmware must be one of {', '.join(FIRMWARES)}, got {firmware!r}")

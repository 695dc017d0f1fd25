"""Frame fuzzing shared by tests/test_protocol_fuzz*.py and bench/bench_fuzz.py.

Random, valid and mutated frames go through the real decoders on both sides of the link:

- host, CAN: python-can ``virtual`` bus -> CanTransport (id filter) -> AmplifierDriver
  (telemetry, heartbeat, fault, identity, parameter decoders);
- host, serial: pyserial ``loop://`` -> SerialTransport (COBS deframer, CRC, node
  filter) -> AmplifierDriver;
- amplifier, CAN: python-can ``virtual`` bus -> BusPort -> AmpServer -> SimulatedAmplifier;
- amplifier, serial: a real pty -> SerialServer (deframer) -> AmpServer -> SimulatedAmplifier.

Each ``fuzz_*`` returns a :class:`FuzzResult`; anything raised that is not the protocol's
own answer (FrameError is absorbed by the decoders, a fault report raises
AmplifierFaultError) propagates and fails the caller.
"""

from __future__ import annotations

import os
import random
from collections import Counter
from dataclasses import dataclass, field

import can
import serial

from firmware_protocol.can_ids import can_id

# one generator of valid messages for every fuzz run (the C differential fuzz's too)
from firmware_protocol.cfuzz import BROADCAST, TYPES, random_message, random_value  # noqa: F401
from firmware_protocol.cfuzz import mutate as _mutate
from firmware_protocol.enums import MessageType, StateCommand
from firmware_protocol.messages import encode
from firmware_protocol.serial_framing import frame
from hil.drivers.amplifier import AmplifierDriver
from hil.drivers.transports import CanTransport, SerialTransport
from hil.errors import AmplifierFaultError, DriverError

NODE = 1


def mutate(rng: random.Random, data: bytes) -> bytes:
    """The shared corruptions, truncating or extending as the fifth kind."""
    return _mutate(rng, data, resize_tail=True)


class MessagePool:
    """Valid messages with random fields, encoded once (construct's encoder costs ~70 us a
    message; drawing from a pool and mutating costs a few)."""

    def __init__(self, rng: random.Random, size: int = 4000) -> None:
        self.rng = rng
        self.items = [random_message(rng) for _ in range(size)]

    def draw(self) -> tuple[MessageType, int, bytes]:
        return self.items[self.rng.randrange(len(self.items))]


def can_frame(rng: random.Random, pool: MessagePool, node: int = NODE) -> can.Message:
    """One CAN frame: a third pure noise, a third valid for ``node``, a third mutated;
    now and then extended, remote or error frames."""
    r = rng.randrange(3)
    if r == 0:
        arb = rng.randrange(0x800)
        data = rng.randbytes(rng.randint(0, 8))
    else:
        mt, _, payload = pool.draw()
        arb = can_id(mt, node)
        data = mutate(rng, payload)[:8] if r == 1 else payload
        if r == 1 and rng.random() < 0.2:
            arb ^= 1 << rng.randrange(11)
    x = rng.random()
    if x < 0.02:
        return can.Message(arbitration_id=arb, is_extended_id=True, data=data)
    if x < 0.04:
        return can.Message(arbitration_id=arb, is_remote_frame=True, dlc=len(data),
                           is_extended_id=False)
    if x < 0.05:
        return can.Message(is_error_frame=True, arbitration_id=0, data=b"", check=False)
    return can.Message(arbitration_id=arb, data=data, is_extended_id=False)


def serial_piece(rng: random.Random, pool: MessagePool, node: int = NODE) -> bytes:
    """One serial frame, intact, mutated, or replaced by garbage without a delimiter."""
    mt, n, payload = pool.draw()
    n = node if rng.random() < 0.7 else n
    wire = frame(mt, n, payload)
    r = rng.random()
    if r < 0.5:
        return wire
    if r < 0.85:
        return mutate(rng, wire[:-1]) + b"\x00"
    return rng.randbytes(rng.randint(1, 40))


@dataclass
class FuzzResult:
    frames: int = 0
    outcomes: Counter = field(default_factory=Counter)
    # host paths: the torque of one known TELEMETRY sent after the fuzz (the decoder is
    # not wedged by what came before)
    final_torque_nm: float | None = None

    def add(self, other: FuzzResult) -> None:
        self.frames += other.frames
        self.outcomes.update(other.outcomes)


def _drive_host(drv: AmplifierDriver, res: FuzzResult) -> None:
    """Let the driver decode everything that is waiting."""
    while True:
        try:
            if drv.poll_telemetry(0.0) is None:
                return
            res.outcomes["telemetry"] += 1
        except AmplifierFaultError:
            res.outcomes["fault raised"] += 1
        except DriverError as exc:  # the driver's own verdict on the link
            res.outcomes[f"driver error: {type(exc).__name__}"] += 1


KNOWN_TORQUE_NM = 0.5


def known_telemetry() -> bytes:
    return encode(MessageType.TELEMETRY, encoder_count=100, torque_meas_nm=KNOWN_TORQUE_NM,
                  status=0, seq_echo=0, device_time_us=5)


def _final(drv: AmplifierDriver, res: FuzzResult) -> None:
    tel = drv.poll_telemetry(0.5)
    res.final_torque_nm = None if tel is None else tel.motor_torque_nm


def _host_counts(drv: AmplifierDriver, res: FuzzResult) -> None:
    s = drv.stats
    res.outcomes.update({"host bad frames": s.bad_frames, "host heartbeats": s.heartbeats,
                         "host warnings": s.warnings})


def fuzz_host_can(n: int, seed: int, batch: int = 500) -> FuzzResult:
    channel = f"fuzz-host-{seed}-{os.getpid()}"
    res = FuzzResult()
    rng = random.Random(seed)
    pool = MessagePool(rng)
    with can.Bus(interface="virtual", channel=channel) as wire:
        tr = CanTransport(NODE, interface="virtual", channel=channel)
        drv = AmplifierDriver(tr, rate_hz=1000.0)
        try:
            sent = 0
            while sent < n:
                for _ in range(min(batch, n - sent)):
                    wire.send(can_frame(rng, pool))
                    sent += 1
                _drive_host(drv, res)
            res.frames = sent
            _host_counts(drv, res)
            wire.send(can.Message(arbitration_id=can_id(MessageType.TELEMETRY, NODE),
                                  data=known_telemetry(), is_extended_id=False))
            _final(drv, res)
            res.outcomes["host foreign ids"] = tr.rx_foreign
            res.outcomes["host error frames"] = tr.rx_error_frames
        finally:
            drv.close()
    return res


def fuzz_host_serial(n: int, seed: int, batch: int = 50) -> FuzzResult:
    # batch: pyserial's loop:// buffers 4096 bytes; a write beyond that blocks
    res = FuzzResult()
    rng = random.Random(seed)
    pool = MessagePool(rng)
    port = serial.serial_for_url("loop://", timeout=0)
    tr = SerialTransport(NODE, url="loop://", port=port)
    drv = AmplifierDriver(tr, rate_hz=1000.0)
    try:
        sent = 0
        while sent < n:
            chunk = bytearray()
            for _ in range(min(batch, n - sent)):
                chunk += serial_piece(rng, pool)
                sent += 1
            port.write(bytes(chunk) + b"\x00")
            _drive_host(drv, res)
        res.frames = sent
        _host_counts(drv, res)
        port.write(b"\x00" + frame(MessageType.TELEMETRY, NODE, known_telemetry()))
        _final(drv, res)
        res.outcomes["host foreign nodes"] = tr.rx_foreign
        res.outcomes.update({f"deframer {k}": v for k, v in tr.rejected_reasons.items()})
    finally:
        drv.close()
    return res


def _amplifier():
    from hil.sim.amp_config import AmplifierConfig
    from hil.sim.amplifier import SimulatedAmplifier
    from hil.sim.inprocess import make_gripper

    # a watchdog far beyond the fuzz run: what is fuzzed is the decoding, not the timing
    cfg = AmplifierConfig(node_id=NODE, rate_hz=1000.0, watchdog_timeout_s=1.0)
    return SimulatedAmplifier(make_gripper("sponges", 1000.0, 0), cfg)


def _amp_counts(amp, res: FuzzResult) -> None:
    res.outcomes.update({"amp frames ok": amp.rx_frames, "amp frames rejected": amp.rx_errors,
                         "amp watchdog trips": amp.watchdog_trips})


def disable_frame() -> bytes:
    return encode(MessageType.STATE_CONTROL, command=StateCommand.DISABLE)


def fuzz_amp_can(n: int, seed: int, batch: int = 500):
    """Returns (result, amplifier) so the caller can check the state it was left in."""
    from hil.sim.ports import AmpServer, BusPort

    channel = f"fuzz-amp-{seed}-{os.getpid()}"
    res = FuzzResult()
    rng = random.Random(seed)
    pool = MessagePool(rng)
    amp = _amplifier()
    with can.Bus(interface="virtual", channel=channel) as wire:
        server = AmpServer(amp, BusPort(can.Bus(interface="virtual", channel=channel), NODE))
        try:
            sent = 0
            while sent < n:
                for _ in range(min(batch, n - sent)):
                    wire.send(can_frame(rng, pool))
                    sent += 1
                while server.pump():
                    pass
                while wire.recv(0.0) is not None:   # the amplifier's answers
                    res.outcomes["amp replies"] += 1
            res.frames = sent
            # whatever came before, a DISABLE still takes the torque off
            wire.send(can.Message(arbitration_id=can_id(MessageType.STATE_CONTROL, NODE),
                                  data=disable_frame(), is_extended_id=False))
            server.pump()
            _amp_counts(amp, res)
        finally:
            server.close()
    return res, amp


def fuzz_amp_serial(n: int, seed: int, batch: int = 200):
    from hil.sim.ports import AmpServer
    from hil.sim.serial_server import SerialServer

    res = FuzzResult()
    rng = random.Random(seed)
    pool = MessagePool(rng)
    amp = _amplifier()
    port = SerialServer(NODE)
    server = AmpServer(amp, port)
    slave = port.pty.slave_fd
    os.set_blocking(slave, False)

    def drain() -> None:
        try:
            while os.read(slave, 65536):
                res.outcomes["amp reply bytes"] += 1
        except BlockingIOError:
            pass

    try:
        sent = 0
        while sent < n:
            chunk = bytearray()
            for _ in range(min(batch, n - sent)):
                chunk += serial_piece(rng, pool)
                sent += 1
            chunk += b"\x00"
            view = memoryview(bytes(chunk))
            while view:      # the pty holds a few KB: write, let the amplifier read, repeat
                try:
                    k = os.write(slave, view)
                    view = view[k:]
                except BlockingIOError:
                    pass
                server.pump()
                drain()
            while server.pump():
                drain()
        res.frames = sent
        os.write(slave, frame(MessageType.STATE_CONTROL, NODE, disable_frame()))
        while not server.pump():
            pass
        drain()
        _amp_counts(amp, res)
        res.outcomes.update({f"deframer {k}": v for k, v in port.deframer.rejected.items()})
    finally:
        server.close()
    return res, amp

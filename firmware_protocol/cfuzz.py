"""Differential fuzzing of the C decoders against the Python ones.

``run(exe, n_frames, seed)`` generates random and mutated CAN frames and serial byte
streams (valid messages of every type, then bit flips, dropped / inserted / overwritten
bytes, wrong lengths, foreign ids, garbage between frames), feeds them to the C harness
``firmware_protocol/c/test/hgp_fuzz.c`` (built by :mod:`firmware_protocol.cbuild`, e.g.
under AddressSanitizer + UndefinedBehaviorSanitizer) and compares, record by record:

* CAN: accept, or reject with which FrameError reason, against
  :func:`firmware_protocol.can_ids.message_for_frame`;
* serial: the frames found (type, node, payload) and the rejection counts by reason
  (plus idle delimiters and resynchronisations) against
  :class:`firmware_protocol.serial_framing.Deframer`.

Used by tests/test_firmware_c_fuzz.py (a CI-sized run) and bench/bench_firmware.py (the
full million).
"""

from __future__ import annotations

import random
import struct
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import construct as c

from firmware_protocol.can_ids import can_id, message_for_frame
from firmware_protocol.enums import MessageType
from firmware_protocol.errors import FRAME_ERROR_REASONS, FrameError
from firmware_protocol.messages import MESSAGES, encode
from firmware_protocol.serial_framing import Deframer, frame

TYPES = list(MessageType)
BROADCAST = [mt for mt, s in MESSAGES.items() if s.broadcast_ok]
_REASON_CODE = {r: i + 1 for i, r in enumerate(FRAME_ERROR_REASONS)}


def random_value(rng: random.Random, f) -> object:
    """A value for field ``f`` anywhere in its raw range (strict enums: a valid member)."""
    if f.kind == "scaled":
        return rng.randint(f.raw_min, f.raw_max) * f.scale
    if f.kind == "modular":
        return rng.randrange(-(1 << 33), 1 << 33)
    if f.kind == "enum" and f.strict:
        return rng.choice(sorted(f.valid))
    return rng.randint(f.raw_min, f.raw_max)


def random_message(rng: random.Random, types=TYPES) -> tuple[MessageType, int, bytes]:
    """A valid payload of a random message of ``types``, and a node id (0 for some broadcasts)."""
    mt = rng.choice(types)
    spec = MESSAGES[mt]
    fields = {f.field_name: random_value(rng, f) for f in spec.fields()}
    if spec.has_param_value:
        switch = next(sc.subcon for sc in spec.struct.subcons if isinstance(sc.subcon, c.Switch))
        fields["value"] = random_value(rng, switch.cases.get(int(fields["param_id"]),
                                                              switch.default))
    node = 0 if mt in BROADCAST and rng.random() < 0.1 else rng.randint(1, 31)
    return mt, node, encode(mt, **fields)


def mutate(rng: random.Random, data: bytes, *, resize_tail: bool = False) -> bytes:
    """One random corruption of ``data``; the fifth kind is pure garbage of a random
    length, or with ``resize_tail`` a truncation or a short extension of ``data``."""
    b = bytearray(data)
    kind = rng.randrange(5)
    if kind == 0 and b:  # flip 1-3 bits
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif kind == 1 and b:  # drop a byte
        del b[rng.randrange(len(b))]
    elif kind == 2:  # insert a byte
        b.insert(rng.randrange(len(b) + 1), rng.randrange(256))
    elif kind == 3 and b:  # overwrite a byte
        b[rng.randrange(len(b))] = rng.randrange(256)
    elif resize_tail:  # truncate or extend
        b = b[: rng.randrange(len(b) + 1)] if rng.random() < 0.5 else b + bytes(
            rng.randrange(256) for _ in range(rng.randint(1, 4)))
    else:  # pure garbage of a random length
        b = bytearray(rng.randrange(256) for _ in range(rng.randrange(12)))
    return bytes(b)


def _can_case(rng: random.Random) -> tuple[int, int, bytes]:
    r = rng.random()
    if r < 0.15:  # any 11-bit id, any bytes
        return rng.randrange(0x800), 0, bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
    if r < 0.17:  # an extended id
        return rng.randrange(0x800), 1, bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
    mt, node, payload = random_message(rng)
    arb = can_id(mt, node)
    if r < 0.45:
        return arb, 0, payload  # intact
    if r < 0.55:
        arb ^= 1 << rng.randrange(11)
    data = mutate(rng, payload)[:8]
    return arb, 0, data


def _python_can(arb: int, ext: int, data: bytes) -> int:
    if ext:
        return _REASON_CODE["unknown_id"]
    try:
        message_for_frame(arb, data)
    except FrameError as exc:
        return _REASON_CODE[exc.reason]
    return 0


def _serial_case(rng: random.Random) -> tuple[bytes, int]:
    parts = []
    n = rng.randint(1, 8)
    for _ in range(n):
        mt, node, payload = random_message(rng)
        f = frame(mt, node, payload)
        r = rng.random()
        if r < 0.3:
            f = mutate(rng, f)
        elif r < 0.4:
            f = bytes(rng.randrange(1, 256) for _ in range(rng.randrange(30))) + f  # garbage first
        elif r < 0.45:
            f = bytes(rng.randrange(1, 256) for _ in range(rng.randrange(20, 60)))  # a long run
        parts.append(f)
    return b"".join(parts), n


def _python_serial(data: bytes) -> bytes:
    d = Deframer()
    frames = d.feed(data)
    out = bytearray([len(frames)])
    for t, node, payload in frames:
        out += bytes((int(t), node, len(payload))) + payload
    for r in FRAME_ERROR_REASONS:
        out += struct.pack("<I", d.rejected.get(r, 0))
    out += struct.pack("<II", d.idle_delimiters, d.resynced)
    return bytes(out)


@dataclass
class FuzzResult:
    frames: int = 0  # CAN frames + serial frames (intact or damaged) fed
    can_frames: int = 0
    serial_streams: int = 0
    serial_bytes: int = 0
    accepted: int = 0
    disagreements: list[str] = field(default_factory=list)
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    harness_stderr: str = ""


def run(exe: Path, n_frames: int, seed: int = 0, serial_share: float = 0.3,
        batch: int = 250) -> FuzzResult:
    """Feed about ``n_frames`` frames to the C harness ``exe`` and compare with Python.

    ``batch`` records go out before their verdicts are read back: small enough that the
    verdicts (at most ~40 kB) fit the pipe, so neither side blocks the other."""
    rng = random.Random(seed)
    res = FuzzResult()
    reasons = {v: k for k, v in _REASON_CODE.items()}
    proc = subprocess.Popen([str(exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    assert proc.stdin is not None and proc.stdout is not None
    expected: list[tuple[str, object, bytes]] = []
    try:
        while res.frames < n_frames:
            buf = bytearray()
            expected.clear()
            for _ in range(batch):
                if res.frames >= n_frames:
                    break
                if rng.random() < serial_share:
                    data, n = _serial_case(rng)
                    buf += b"S" + struct.pack("<H", len(data)) + data
                    expected.append(("S", data, _python_serial(data)))
                    res.frames += n
                    res.serial_streams += 1
                    res.serial_bytes += len(data)
                else:
                    arb, ext, data = _can_case(rng)
                    buf += b"C" + struct.pack("<HBB", arb, ext, len(data)) + data
                    want = _python_can(arb, ext, data)
                    expected.append(("C", (arb, ext, data), bytes([want])))
                    res.frames += 1
                    res.can_frames += 1
                    if want == 0:
                        res.accepted += 1
                    else:
                        name = reasons[want]
                        res.rejected_by_reason[name] = res.rejected_by_reason.get(name, 0) + 1
            proc.stdin.write(bytes(buf))
            proc.stdin.flush()
            for kind, case, want in expected:
                if kind == "C":
                    got = proc.stdout.read(1)
                else:
                    got = _read_serial_verdict(proc.stdout)
                if got != want:
                    res.disagreements.append(f"{kind} {case!r}: python {want.hex()} c {got.hex()}")
                    if len(res.disagreements) > 20:
                        raise AssertionError("\n".join(res.disagreements))
    finally:
        proc.stdin.close()
        proc.wait(timeout=60)
        res.harness_stderr = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        if proc.stdout:
            proc.stdout.close()
        if proc.stderr:
            proc.stderr.close()
    if proc.returncode != 0:
        raise AssertionError(f"C fuzz harness exited {proc.returncode}:\n{res.harness_stderr}")
    return res


def _read_serial_verdict(stream) -> bytes:
    out = bytearray(stream.read(1))
    for _ in range(out[0] if out else 0):
        head = stream.read(3)
        out += head + stream.read(head[2])
    out += stream.read(4 * (len(FRAME_ERROR_REASONS) + 2))
    return bytes(out)

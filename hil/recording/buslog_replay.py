"""Play a bus log (.asc/.blf, as ``--bus-log`` writes them) back onto a bus, safely.

A log holds every frame of a run: the host's IDENTITY_REQUEST, ENABLE and thousands of
COMMANDs as well as the amplifier's replies. Played onto a bus with a real amplifier on
it, that drives the motor (``python -m can.player ... can0`` did, for 551 steps until a
watchdog trip). So :func:`replay_log` sends everything only where nothing real listens:

- python-can's ``virtual`` interface, or a SocketCAN ``vcan*`` channel;
- a link on which a simulated amplifier answers (it answers the simulation-only
  parameter SIM_SAMPLE_INDEX; a real amplifier answers UNKNOWN_PARAM; the probe is an
  IDENTITY_REQUEST and a PARAM_READ, both read-only);

and anywhere else only the frames whose ids ``tx_ids`` names (refused without it).
Timing: as recorded (each frame at its offset from the first), or ``rate_hz`` frames a
second. After a replay that sent STATE_CONTROL to a node, that node gets a DISABLE, so
nothing is left with torque applied (also on Ctrl-C).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import can

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import MessageType, ParamId, ParamResult, StateCommand
from firmware_protocol.fastcodec import ENCODERS
from hil.errors import HilError, RecordingError, UsageError
from hil.recording.buslog import SUFFIXES

_DISABLE = ENCODERS[MessageType.STATE_CONTROL](int(StateCommand.DISABLE))
# a sleep shorter than this is spun instead: an OS sleep wakes 0.1-1 ms late
SPIN_S = 0.0005


def read_log(path: str | os.PathLike) -> list[can.Message]:
    """Every frame of an ASC/BLF bus log, in file order; one-line errors."""
    p = Path(path)
    if p.suffix.lower() not in SUFFIXES:
        raise UsageError(f"{p}: a bus log is a python-can .asc or .blf file")
    if not p.is_file():
        raise UsageError(f"{p}: no such bus log")
    try:
        frames = list(can.LogReader(str(p)))
    except Exception as exc:  # python-can raises what its parsers raise
        raise RecordingError(f"{p}: not a readable {p.suffix} bus log ({exc})") from None
    if not frames:
        raise RecordingError(f"{p}: the bus log holds no frames")
    return frames


def parse_tx_ids(text: str, node_id: int = 1) -> frozenset[int]:
    """``--tx-ids``: comma-separated CAN ids in hex (``0x121`` or ``121``, as candump
    writes them) or message names (``IDENTITY_REQUEST``: that message's id for
    ``node_id``)."""
    out = set()
    for word in (w.strip() for w in text.split(",")):
        if not word:
            continue
        name = word.upper()
        if name in MessageType.__members__:
            out.add(can_id(MessageType[name], node_id))
            continue
        try:
            v = int(word, 16)
        except ValueError:
            names = ", ".join(MessageType.__members__)
            raise UsageError(f"--tx-ids: '{word}' is neither a hex CAN id nor a message name "
                             f"({names})") from None
        if not 0 <= v <= 0x1FFFFFFF:
            raise UsageError(f"--tx-ids: 0x{v:X} is not a CAN id (0 to 0x1FFFFFFF)")
        out.add(v)
    if not out:
        raise UsageError("--tx-ids names no id")
    return frozenset(out)


def select_frames(frames: Iterable[can.Message], tx_ids: frozenset[int] | None
                  ) -> list[can.Message]:
    """The frames to send: not error frames (no controller sends one), and only the ids
    ``tx_ids`` names when given."""
    return [m for m in frames if not m.is_error_frame
            and (tx_ids is None or m.arbitration_id in tx_ids)]


def schedule_s(frames: Sequence[can.Message], rate_hz: float | None = None) -> list[float]:
    """Each frame's send time after the first: its recorded offset, or i / rate_hz."""
    if not frames:
        return []
    if rate_hz:
        return [i / rate_hz for i in range(len(frames))]
    t0 = frames[0].timestamp
    # a log is sorted by time (buslog.convert_spool), but a foreign one may not be
    return [max(m.timestamp - t0, 0.0) for m in frames]


def play(frames: Sequence[can.Message], send: Callable[[can.Message], None], *,
         rate_hz: float | None = None, clock: Callable[[], float] = time.perf_counter,
         sleep: Callable[[float], None] = time.sleep) -> int:
    """Send ``frames`` in order, each at its :func:`schedule_s` time (never before it);
    returns how many were sent. ``clock``/``sleep`` are injectable for tests."""
    offsets = schedule_s(frames, rate_hz)
    start = clock()
    n = 0
    for m, off in zip(frames, offsets, strict=True):
        target = start + off
        while True:
            left = target - clock()
            if left <= 0:
                break
            if left > SPIN_S:
                sleep(left - SPIN_S)
        send(can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id,
                         is_extended_id=m.is_extended_id, is_remote_frame=m.is_remote_frame,
                         is_fd=m.is_fd, bitrate_switch=m.bitrate_switch,
                         error_state_indicator=m.error_state_indicator, dlc=m.dlc,
                         data=m.data, check=False))
        n += 1
    return n


def is_virtual(interface: str | None, channel: object) -> bool:
    """python-can's in-process bus, or a SocketCAN virtual channel."""
    return interface == "virtual" or (
        interface == "socketcan" and str(channel or "").startswith("vcan"))


@dataclass
class ReplayResult:
    sent: int
    in_log: int
    target: str
    why_allowed: str
    duration_s: float
    disabled_nodes: tuple[int, ...] = ()


def _state_control_nodes(frames: Iterable[can.Message]) -> tuple[int, ...]:
    codes = {can_id(MessageType.STATE_CONTROL, n): n for n in range(1, 32)}
    return tuple(sorted({codes[m.arbitration_id] for m in frames
                         if not m.is_extended_id and m.arbitration_id in codes}))


def _probe_simulated(transport, link):
    """(simulated?, the probing driver): the amplifier on ``transport`` is the simulated
    one if it has SIM_SAMPLE_INDEX. The driver owns the transport from here on: closing it
    sends DISABLE (what any program leaving an amplifier does) and closes the transport."""
    from hil.drivers.amplifier import AmplifierDriver

    drv = AmplifierDriver(transport, rate_hz=link.rate_hz, reply_timeout_s=link.reply_timeout_s)
    try:
        drv.identify(tries=2)
        result, _ = drv.try_param(ParamId.SIM_SAMPLE_INDEX)
    except HilError:
        return False, drv  # nothing answered, or not our protocol: not known to be simulated
    return result == ParamResult.OK, drv


def replay_log(path: str | os.PathLike, link, *, tx_ids: frozenset[int] | None = None,
               rate_hz: float | None = None) -> ReplayResult:
    """Replay the log at ``path`` onto the CAN link ``link`` (a LinkConfig). In code with
    a bus of one's own: ``play(select_frames(read_log(path), ids), bus.send)``."""
    frames = read_log(path)
    chosen = select_frames(frames, tx_ids)
    if not chosen:
        ids = ", ".join(f"0x{i:03X}" for i in sorted(tx_ids or ()))
        raise UsageError(f"{path}: no frame of the log has an id of --tx-ids ({ids})")
    if link.kind != "can":
        raise UsageError("a bus log holds CAN frames: replay it onto a CAN link "
                         "(--interface virtual, a vcan channel, or a simulated CAN link)")
    c = link.can
    from hil.drivers.transports import open_transport

    transport = open_transport(link)
    target = transport.description
    drv = None
    if tx_ids is not None:
        why = "only the ids of --tx-ids"
    elif is_virtual(c.interface, c.channel):
        why = "a virtual bus"
    else:
        simulated, drv = _probe_simulated(transport, link)
        if not simulated:
            drv.close()
            raise UsageError(
                f"{target} is not a virtual bus and no simulated amplifier answers on it: "
                f"the log holds the run's ENABLE and commands; name what to send with "
                f"--tx-ids (e.g. --tx-ids IDENTITY_REQUEST), or replay onto --interface "
                f"virtual")
        why = "a simulated amplifier answers on it"
    nodes = _state_control_nodes(chosen)
    t0 = time.perf_counter()
    n = 0
    try:
        n = play(chosen, transport.bus.send, rate_hz=rate_hz)
    finally:
        for node in nodes:  # whatever the log enabled is disabled again
            with contextlib.suppress(Exception):
                transport.bus.send(can.Message(
                    arbitration_id=can_id(MessageType.STATE_CONTROL, node),
                    is_extended_id=False, data=_DISABLE))
        if drv is not None:
            drv.close()  # DISABLE to the link's node too, then the transport
        else:
            transport.close()
    return ReplayResult(n, len(frames), target, why, time.perf_counter() - t0, nodes)

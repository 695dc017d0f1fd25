"""The broadcast manager (BCM) jobs of one socketcand client, and the frame syntax.

socketcand's BCM mode hands its commands to the kernel's CAN_BCM socket; this is what
the simulated daemon (:mod:`hil.sim.socketcand_server`) keeps instead, per client:

- transmit jobs (``add`` = TX_SETUP with SETTIMER|STARTTIMER: the first frame one
  interval after ``add``, none with a zero interval; ``update`` = TX_SETUP without
  SETTIMER: new content, timers untouched, a job without timer if there was none;
  ``delete`` = TX_DELETE);
- receive jobs (``subscribe`` = RX_SETUP with RX_FILTER_ID: every frame of the id;
  ``filter`` = RX_SETUP with a content mask: a frame only when the masked bytes differ
  from the last frame's; both throttled to one frame per interval, the latest held
  back and sent when the interval ends; ``unsubscribe`` = RX_DELETE).

Ids are ``(arbitration id, 29-bit)``: as in socketcand, an id written with exactly 8
hex digits is 29-bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

Ident = tuple[int, bool]  # (arbitration id, 29-bit)
NEVER = float("inf")


def parse_frame(words: list[str]) -> tuple[Ident, bytes] | None:
    """``ID DLC [byte]*`` as socketcand's sscanf reads it: DLC 0..8 followed by exactly
    DLC hex bytes; otherwise None (the daemon drops it without a reply)."""
    if len(words) < 2:
        return None
    try:
        arb, n = int(words[0], 16), int(words[1])
        data = bytes([int(b, 16) for b in words[2:]])
    except ValueError:  # not hex, or a byte above FF
        return None
    if not 0 <= n <= 8 or len(data) != n:
        return None
    return (arb, len(words[0]) == 8), data


def parse_ident(word: str) -> Ident | None:
    try:
        return int(word, 16), len(word) == 8
    except ValueError:
        return None


def ident_text(ident: Ident) -> str:
    arb, ext = ident
    return f"{arb & 0x1FFFFFFF:08X}" if ext else f"{arb & 0x7FF:03X}"


@dataclass
class TxJob:
    ident: Ident
    data: bytes
    interval_s: float
    due: float  # perf_counter time of the next frame (NEVER: no timer)


@dataclass
class RxJob:
    interval_s: float
    mask: bytes | None  # None: subscribe (every frame); bytes: filter on masked content
    last_sent: float = -NEVER
    last_masked: bytes | None = None
    held: tuple[float, bytes] | None = None  # throttled: (stamp, data) sent when due


@dataclass
class BcmJobs:
    """The BCM jobs of one client."""

    tx: dict[Ident, TxJob] = field(default_factory=dict)
    rx: dict[Ident, RxJob] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return bool(self.tx or self.rx)

    def clear(self) -> None:
        """The daemon closes the BCM socket on a mode switch: its jobs go with it."""
        self.tx.clear()
        self.rx.clear()

    def command(self, verb: str, args: list[str], now: float) -> bool | None:
        """Apply a BCM command: True done, False malformed (dropped), None not a BCM
        command. None of them has a reply."""
        if verb == "sendrtr":
            return True  # an RTR frame: not the protocol's, no node answers it
        if verb in ("add", "filter", "subscribe"):
            try:
                interval_s = int(args[0]) + int(args[1]) * 1e-6
            except (ValueError, IndexError):
                return False
            if verb == "subscribe":
                ident = parse_ident(args[2]) if len(args) == 3 else None
                if ident is None:
                    return False
                self.rx[ident] = RxJob(interval_s, None)
                return True
            parsed = parse_frame(args[2:])
            if parsed is None:
                return False
            ident, data = parsed
            if verb == "filter":
                self.rx[ident] = RxJob(interval_s, data)
            else:
                due = now + interval_s if interval_s > 0 else NEVER
                self.tx[ident] = TxJob(ident, data, interval_s, due)
            return True
        if verb == "update":
            parsed = parse_frame(args)
            if parsed is None:
                return False
            ident, data = parsed
            job = self.tx.get(ident)
            if job is None:
                self.tx[ident] = TxJob(ident, data, 0.0, NEVER)
            else:
                job.data = data  # the timers are not touched
            return True
        if verb in ("delete", "unsubscribe"):
            ident = parse_ident(args[0]) if len(args) == 1 else None
            if ident is None:
                return False
            (self.tx if verb == "delete" else self.rx).pop(ident, None)
            return True
        return None

    def due_tx(self, now: float) -> list[TxJob]:
        """Transmit jobs whose frame is due; each re-armed (a late pass sends one frame,
        not the missed ones)."""
        out = []
        for job in self.tx.values():
            if job.due <= now:
                job.due = max(job.due + job.interval_s, now)
                out.append(job)
        return out

    def received(self, ident: Ident, data: bytes, ts: float, now: float
                 ) -> tuple[float, bytes] | None:
        """A frame on the bus: ``(stamp, data)`` to send to the client now, or None
        (not subscribed, unchanged under the filter, or held by the throttle)."""
        rx = self.rx.get(ident)
        if rx is None:
            return None
        if rx.mask is not None:
            mask = rx.mask.ljust(8, b"\0")
            masked = bytes(a & b for a, b in zip(data, mask, strict=False))
            if masked == rx.last_masked:
                return None  # content unchanged under the mask: the BCM stays quiet
            rx.last_masked = masked
        if rx.interval_s > 0 and now < rx.last_sent + rx.interval_s:
            rx.held = (ts, data)  # throttled: the latest one goes out when due
            return None
        rx.last_sent = now
        return ts, data

    def released(self, now: float) -> list[tuple[Ident, float, bytes]]:
        """Throttled frames whose interval has ended: ``(ident, stamp, data)``."""
        out = []
        for ident, rx in self.rx.items():
            if rx.held is not None and now >= rx.last_sent + rx.interval_s:
                ts, data = rx.held
                rx.held = None
                rx.last_sent = now
                out.append((ident, ts, data))
        return out

    def next_due(self) -> float:
        """When a timer next fires (perf_counter time), NEVER if none will."""
        due = min((j.due for j in self.tx.values()), default=NEVER)
        return min([due, *(j.last_sent + j.interval_s for j in self.rx.values()
                           if j.held is not None)])

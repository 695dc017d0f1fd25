"""Device-side ports of the simulated amplifier, and the loop that serves one.

A port moves protocol frames ``(MessageType, payload)`` between the simulated
amplifier and one physical-looking link:

::

    DevicePort
     +-- BusPort          a python-can bus (virtual in-process, vcan0/can0 when present)
     +-- SlcanServer      an SLCAN adapter on a pseudo-terminal (hil.sim.slcan_server)
     +-- SocketcandServer the socketcand daemon protocol on TCP (hil.sim.socketcand_server)
     +-- SerialServer     the protocol's serial framing on a pseudo-terminal (hil.sim.serial_server)

:class:`AmpServer` joins an amplifier and a port: :meth:`AmpServer.pump` does one
non-blocking pass (used in-process, from the host's own thread, for lockstep runs);
:meth:`AmpServer.serve_forever` blocks on the port until told to stop (a thread or
the ``sim-amp`` process).
"""

from __future__ import annotations

import gc
import math
import os
import select
import socket
import sys
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass

import can

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import MessageType, StateCommand
from firmware_protocol.messages import MESSAGES
from hil.drivers.canmsg import FrameMessage
from hil.sim.amplifier import SimulatedAmplifier

Frame = tuple[MessageType, bytes]


class DevicePort:
    """Base of the device-side links."""

    description = ""

    def read_frames(self, max_frames: int = 0) -> list[Frame]:
        """Frames received since the last call (non-blocking); ``max_frames`` > 0 caps them
        (ports that read whole buffers may ignore it)."""
        raise NotImplementedError

    def write_frame(self, msg_type: MessageType, payload: bytes) -> None:
        raise NotImplementedError

    def write_corrupt(self, msg_type: MessageType, payload: bytes) -> None:
        """A frame damaged on the wire. Default: lost (a CAN controller discards a frame whose
        CRC fails and an SLCAN adapter forwards nothing)."""
        self.corrupted = getattr(self, "corrupted", 0) + 1

    def wait(self, timeout_s: float) -> None:
        """Block up to ``timeout_s`` or until input is available."""
        fds = self.fds()
        if fds:
            select.select(fds, (), (), max(timeout_s, 0.0))
        else:
            time.sleep(max(timeout_s, 0.0))

    def fds(self) -> list[int]:
        return []

    def close(self) -> None:
        pass


_QUICK_STOP = bytes([int(StateCommand.QUICK_STOP)])


class CanIdMap:
    """Arbitration id <-> MessageType for one node, built once. ``broadcast``: also receive
    the node-0 ids of the messages that may be broadcast (QUICK_STOP, IDENTITY_REQUEST)."""

    def __init__(self, node_id: int, broadcast: bool = False) -> None:
        self.node_id = node_id
        self.tx = {t: can_id(t, node_id) for t in MessageType}
        self.rx = {v: k for k, v in self.tx.items()}
        if broadcast:
            for t in MessageType:
                if MESSAGES[t].broadcast_ok:
                    self.rx[can_id(t, 0)] = t
        # node 0 (docs/protocol.md): STATE_CONTROL's QUICK_STOP and IDENTITY_REQUEST, always
        self.broadcast = {can_id(MessageType.STATE_CONTROL, 0): MessageType.STATE_CONTROL,
                          can_id(MessageType.IDENTITY_REQUEST, 0): MessageType.IDENTITY_REQUEST}

    def lookup(self, arb: int, data: bytes, *, extended: bool = False,
               remote: bool = False) -> MessageType | None:
        """The message a received frame is for this node, or None: 29-bit and RTR frames
        are not the protocol's; a broadcast STATE_CONTROL counts only as QUICK_STOP
        (unless ``broadcast`` delivers every node-0 frame to a core that decides itself)."""
        if extended or remote:
            return None
        t = self.rx.get(arb)
        if t is not None:
            return t
        t = self.broadcast.get(arb)
        if t is MessageType.STATE_CONTROL and data[:1] != _QUICK_STOP:
            return None
        return t


def accept_broadcast(port: DevicePort) -> DevicePort:
    """Make a CAN or serial port deliver broadcast frames (node 0) too (the C core's
    behaviour, as docs/protocol.md requires)."""
    ids = getattr(port, "ids", None)
    if isinstance(ids, CanIdMap):
        port.ids = CanIdMap(ids.node_id, broadcast=True)
    if hasattr(port, "accept_broadcast"):
        port.accept_broadcast = True
    return port


class BusPort(DevicePort):
    """The amplifier on a python-can bus (the ``virtual`` interface, or vcan/can)."""

    def __init__(self, bus: can.BusABC, node_id: int = 1) -> None:
        self.bus = bus
        self.ids = CanIdMap(node_id)
        self.description = str(getattr(bus, "channel_info", "can"))
        self._Message = FrameMessage
        self._pending: Frame | None = None

    def read_frames(self, max_frames: int = 0) -> list[Frame]:
        out: list[Frame] = []
        if self._pending is not None:
            out.append(self._pending)
            self._pending = None
        lookup = self.ids.lookup
        recv = self.bus.recv
        while len(out) < max_frames or not max_frames:
            msg = recv(0.0)
            if msg is None:
                break
            t = lookup(msg.arbitration_id, msg.data, extended=msg.is_extended_id,
                       remote=msg.is_remote_frame)
            if t is not None and not msg.is_error_frame:
                out.append((t, bytes(msg.data)))
        return out

    def wait(self, timeout_s: float) -> None:
        if self._pending is not None:
            return
        msg = self.bus.recv(max(timeout_s, 0.0))
        if msg is not None:
            t = self.ids.lookup(msg.arbitration_id, msg.data, extended=msg.is_extended_id,
                                remote=msg.is_remote_frame)
            if t is not None and not msg.is_error_frame:
                self._pending = (t, bytes(msg.data))

    def write_frame(self, msg_type: MessageType, payload: bytes) -> None:
        arb = self.ids.tx[msg_type]
        self.bus.send(self._Message(arbitration_id=arb, data=payload, is_extended_id=arb > 0x7FF))

    def write_corrupt(self, msg_type: MessageType, payload: bytes) -> None:
        # what a receiving CAN controller reports for a frame with a CRC error
        self.bus.send(self._Message(is_error_frame=True, arbitration_id=0, data=b"", check=False))

    def close(self) -> None:
        self.bus.shutdown()


class PtyPair:
    """A pseudo-terminal whose slave path a host opens; the server holds the master.

    The server keeps the slave open as well so the master never sees EIO between
    host sessions, and puts it in raw mode so nothing is echoed or line-edited.
    """

    def __init__(self) -> None:
        self.master_fd, self.slave_fd = os.openpty()
        tty.setraw(self.slave_fd)
        os.set_blocking(self.master_fd, False)
        self.path = os.ttyname(self.slave_fd)
        self.overflowed = 0  # bytes dropped because nobody read the slave side

    def fds(self) -> list[int]:
        return [self.master_fd]

    def read(self) -> bytes:
        try:
            return os.read(self.master_fd, 65536)
        except BlockingIOError:
            return b""
        except OSError:  # EIO: no slave open (cannot happen while we hold it)
            return b""

    def write(self, data: bytes) -> None:
        """Write all of ``data``; if the host has stopped reading and the pty buffer stays
        full for 50 ms, the rest is dropped (a UART transmits into the void too)."""
        view = memoryview(data)
        deadline = 0.0
        while view:
            try:
                n = os.write(self.master_fd, view)
            except BlockingIOError:
                now = time.perf_counter()
                if deadline == 0.0:
                    deadline = now + 0.05
                elif now > deadline:
                    self.overflowed += len(view)
                    return
                select.select((), (self.master_fd,), (), 0.01)
                continue
            view = view[n:]

    def close(self) -> None:
        for fd in (self.master_fd, self.slave_fd):
            try:
                os.close(fd)
            except OSError:
                pass


class TcpStream:
    """A byte stream on 127.0.0.1 with the interface of :class:`PtyPair`: what a network
    serial adapter (ser2net, an ESP32 bridge) offers, opened by pyserial as
    ``socket://HOST:PORT``. One client at a time: while it is connected a second one is
    accepted and closed at once (counted in ``refused``, said on stderr), never given the
    link; once the first has gone the next one is served."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((host, port))
        self.listener.listen(2)
        self.listener.setblocking(False)
        self.host, self.port = self.listener.getsockname()[:2]
        self.path = f"socket://{self.host}:{self.port}"
        self.client: socket.socket | None = None
        self.overflowed = 0
        self.refused = 0

    @property
    def master_fd(self) -> int:
        return (self.client or self.listener).fileno()

    def fds(self) -> list[int]:
        """Descriptors to wait on: the client, and the listener (a new or second client)."""
        return [self.listener.fileno()] + ([self.client.fileno()] if self.client else [])

    def read(self) -> bytes:
        try:
            conn, peer = self.listener.accept()
        except BlockingIOError:
            pass
        else:
            if self.client is not None:
                # the link belongs to the first client: a second one is turned away
                self.refused += 1
                conn.close()
                print(f"sim-amp: refused a second client from {peer[0]}:{peer[1]} (the link "
                      "is in use)", file=sys.stderr, flush=True)
            else:
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                conn.setblocking(False)
                self.client = conn
        if self.client is None:
            return b""
        try:
            data = self.client.recv(65536)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:
            self.client.close()
            self.client = None
        return data

    def write(self, data: bytes) -> None:
        if self.client is None:
            self.overflowed += len(data)
            return
        try:
            self.client.sendall(data)
        except BlockingIOError:
            self.overflowed += len(data)
        except OSError:
            self.client.close()
            self.client = None

    def close(self) -> None:
        for s in (self.client, self.listener):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass


# Spin (do not sleep) this long before the watchdog deadline.
WATCHDOG_SPIN_S = 1e-3


def run_queue_wait_s() -> float:
    """Time this thread has spent runnable but not running (Linux schedstat), or 0."""
    try:
        with open("/proc/thread-self/schedstat", "rb") as fh:
            return int(fh.read().split()[1]) * 1e-9
    except (OSError, IndexError, ValueError):
        return 0.0


def voluntary_switches() -> int:
    """How often this thread gave up the CPU by itself (slept or blocked), or 0."""
    try:
        with open("/proc/thread-self/status", "rb") as fh:
            for line in fh:
                if line.startswith(b"voluntary_ctxt_switches:"):
                    return int(line.split()[1])
    except (OSError, IndexError, ValueError):
        pass
    return 0


def steal_s() -> float:
    """Time the hypervisor ran something else on this machine's vCPUs, summed over them
    (/proc/stat ``steal``, in clock ticks: 10 ms resolution), or 0."""
    try:
        with open("/proc/stat", "rb") as fh:
            return int(fh.readline().split()[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


@dataclass
class WatchdogTrip:
    """One watchdog trip as the serving process saw it, with what tells whether the
    process was running when the trip was due (the link-loss test's classification)."""

    elapsed_s: float      # last command -> torque removed
    limit_s: float        # the watchdog timeout
    run_queue_s: float    # run-queue wait over the final spin (schedstat)
    check_gap_s: float    # the tripping check came this long after the check before it
    off_cpu_s: float      # ... of which the thread was not executing (wall - thread CPU)
    wake_late_s: float    # the spin began this much later than planned (its wait woke late)
    steal_s: float        # hypervisor steal over the final spin (10 ms ticks, all vCPUs)


class AmpServer:
    """Serve one simulated amplifier on one port."""

    def __init__(self, amp: SimulatedAmplifier, port: DevicePort) -> None:
        self.amp = amp
        self.port = port
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.watchdog_reports: list[WatchdogTrip] = []  # one per watchdog trip

    def pump(self, max_frames: int = 0) -> int:
        """One non-blocking pass: deliver input, run time-driven work, send output.
        Returns the number of frames delivered."""
        amp = self.amp
        now = amp.clock()
        # time-driven work first: in real time the plant is brought up to now before
        # a command arriving now is sampled; a command later than the watchdog is late
        amp.poll(now)
        frames = self.port.read_frames(max_frames)
        for t, payload in frames:
            amp.handle(t, payload, now)
        out = amp.outbox
        if out:
            write = self.port.write_frame
            while out:
                t, payload, corrupt = out.popleft()
                if corrupt:
                    self.port.write_corrupt(t, payload)
                else:
                    write(t, payload)
        return len(frames)

    def serve_forever(
        self, stop: Callable[[], bool] | None = None, spin_s: float = 0.0
    ) -> None:
        """Pump until ``stop()`` is true or :meth:`stop` is called; torque off on exit.

        ``spin_s``: after answering frames, keep polling this long before sleeping in
        the OS (a lockstep host sends its next command within microseconds).
        """
        should_stop = stop or self._stop.is_set
        amp = self.amp
        clock = time.perf_counter
        pump = self._checked_pump
        try:
            while not should_stop():
                if pump() and spin_s:
                    end = clock() + spin_s
                    while clock() < end:
                        if pump():
                            end = clock() + spin_s
                now = amp.clock()
                wd = amp.watchdog_deadline()
                if wd - now < WATCHDOG_SPIN_S:
                    self._watch_the_watchdog(wd)
                    continue
                # wake for input, or for the next watchdog / heartbeat / step deadline (the
                # watchdog's a little early: the last stretch is spun, see below)
                self._wait_start = (amp.clock(), run_queue_wait_s(), steal_s())
                self.port.wait(min(amp.next_deadline(now) - now, wd - WATCHDOG_SPIN_S - now,
                                   0.05))
        finally:
            amp.shutdown()

    # the watchdog check that begins every pump: (wall, thread CPU time) of the last two,
    # and the run-queue / steal figures at the start of the current spin
    _checks: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (0.0, 0.0))
    _spin_start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # wall, run queue, steal
    _wait_start: tuple[float, float, float] = (0.0, math.nan, math.nan)  # the last OS wait's

    def _checked_pump(self) -> int:
        """:meth:`pump`, noting when its watchdog check ran; a trip is reported wherever it
        happens (in the final spin, or at the first check after a stall)."""
        amp = self.amp
        deadline = amp.watchdog_deadline()
        trips = amp.watchdog_trips
        self._checks = (self._checks[1], (amp.clock(), time.thread_time()))
        n = self.pump()
        if amp.watchdog_trips != trips:
            self._report_trip(deadline)
        return n

    def _watch_the_watchdog(self, deadline: float) -> None:
        """Spin up to the watchdog deadline, so it trips on time (an OS sleep wakes 0.1-1 ms
        late), unless a command comes first. A trip is said on stderr with what shows
        whether the process was running when it was due (:class:`WatchdogTrip`)."""
        amp = self.amp
        self._spin_start = (amp.clock(), run_queue_wait_s(), steal_s())
        trips = amp.watchdog_trips
        # no cyclic garbage collection in the last millisecond (a pass costs 10 us to ms):
        # it runs after the spin, when no deadline is near
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            while amp.watchdog_deadline() == deadline and amp.watchdog_trips == trips:
                self._checked_pump()
                if amp.clock() > deadline + 0.1:
                    break  # a clock that does not move with the wall (tests)
        finally:
            if gc_was_enabled:
                gc.enable()

    def _report_trip(self, deadline: float) -> None:
        amp = self.amp
        (t0, c0), (t1, c1) = self._checks
        spin_wall, rq0, st0 = self._spin_start
        planned = deadline - WATCHDOG_SPIN_S  # when the final spin should have begun
        if not planned <= spin_wall <= deadline + 1.0:
            # tripped outside a spin begun for this deadline: the process did not run when
            # the spin was due (its OS wait woke late, or it stalled before the spin); the
            # figures cover the time since the check before, and its wait if there was one
            spin_wall = t1
            w, rq0, st0 = self._wait_start
            if not t0 <= w <= t1:
                rq0 = st0 = math.nan
        gap = t1 - t0
        trip = WatchdogTrip(amp.last_watchdog_s, amp.watchdog_s, run_queue_wait_s() - rq0, gap,
                            max(gap - (c1 - c0), 0.0), max(min(spin_wall, t1) - planned, 0.0),
                            steal_s() - st0)
        self.watchdog_reports.append(trip)
        rq = "?" if math.isnan(trip.run_queue_s) else f"{trip.run_queue_s * 1e6:.0f}"
        st = "?" if math.isnan(trip.steal_s) else f"{trip.steal_s * 1e6:.0f}"
        print(f"sim-amp: watchdog trip {trip.elapsed_s * 1e6:.0f} us after the last "
              f"command (seq {amp.last_seq}; limit {trip.limit_s * 1e6:.0f} us); "
              f"{rq} us on the run queue in the last {WATCHDOG_SPIN_S * 1e3:g} ms; check gap "
              f"{gap * 1e6:.0f} us, {trip.off_cpu_s * 1e6:.0f} us off the CPU; spin began "
              f"{trip.wake_late_s * 1e6:.0f} us late; steal {st} us", file=sys.stderr, flush=True)

    # thread mode (in-process realtime runs)
    def start(self) -> AmpServer:
        def run() -> None:
            try:
                self.serve_forever()
            except BaseException as exc:  # surfaced by stop(), never swallowed
                self.error = exc

        self._thread = threading.Thread(target=run, name="sim-amp", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.amp.shutdown()
        if self.error is not None:
            err, self.error = self.error, None
            raise err

    def close(self) -> None:
        try:
            self.stop()
        finally:
            self.port.close()

    def __enter__(self) -> AmpServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

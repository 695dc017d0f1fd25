"""Host-side transports: CAN through python-can, serial through pyserial.

Both carry the same protocol frames, ``(MessageType, payload)`` for one amplifier
node; the transport owns addressing (CAN identifier or serial frame header) so
the driver above it is link-agnostic.

::

    Transport
     +-- CanTransport      python-can, any interface (socketcan, pcan, kvaser, slcan,
     |                     socketcand, virtual, ...), python-can's config conventions
     +-- SerialTransport   pyserial device path or URL (/dev/ttyUSB0, socket://,
                           loop://, rfc2217://), COBS+CRC framing of firmware_protocol

Hot path: ``send`` builds one frame (one ``can.Message`` or one bytes object) and
``recv`` returns a ``(MessageType, payload)`` tuple; identifiers are looked up in
tables built once at open time.
"""

from __future__ import annotations

import contextlib
import errno
import inspect
import os
import select
import socket
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import can
import serial

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import MessageType
from firmware_protocol.serial_framing import Deframer, frame
from hil.drivers.canmsg import FrameMessage
from hil.drivers.link_config import CanLinkConfig, LinkConfig, SerialLinkConfig
from hil.errors import DriverError, UsageError

# Options every python-can bus accepts through BusABC, whatever the backend.
_BUSABC_OPTIONS = frozenset({"can_filters", "receive_own_messages", "state", "config_context"})

Received = tuple[MessageType, bytes]


class Transport:
    """One link to one amplifier node. Subclasses implement ``send``/``recv``/``close``."""

    kind: str = ""
    description: str = ""

    def __init__(self, node_id: int, spin_s: float = 0.0) -> None:
        self.node_id = node_id
        # receive: poll without blocking for up to this long before sleeping in the OS; a
        # reply expected within tens of microseconds then skips a scheduler wake-up
        self.spin_s = float(spin_s)
        self.rx_foreign = 0  # frames for other nodes or other protocols, ignored
        self._closed = False

    def send(self, msg_type: MessageType, payload: bytes) -> None:
        raise NotImplementedError

    def recv(self, timeout_s: float) -> Received | None:
        """Next frame for this node, waiting up to ``timeout_s`` (0 = poll)."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def rx_rejected(self) -> int:
        """Frames received but unusable (bad CRC, bad framing, error frames)."""
        return 0

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.description} node {self.node_id}>"


# --------------------------------------------------------------------------- CAN


def _check_can_options(interface: str, options: dict[str, Any]) -> None:
    """Reject options the chosen python-can backend does not take (python-can would
    silently ignore a misspelled one)."""
    if not options:
        return
    from can.interfaces import BACKENDS

    module_name, class_name = BACKENDS[interface]
    try:
        module = __import__(module_name, fromlist=[class_name])
        cls = getattr(module, class_name)
    except Exception as exc:  # vendor library missing: python-can reports it at open
        raise DriverError(
            f"python-can interface '{interface}' cannot be loaded here: {exc}"
        ) from None
    params = {
        name
        for name, p in inspect.signature(cls.__init__).parameters.items()
        if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL) and name != "self"
    }
    params |= _BUSABC_OPTIONS
    unknown = sorted(set(options) - params)
    if unknown:
        known = ", ".join(sorted(params - {"channel", "interface"}))
        raise UsageError(
            f"option {', '.join(repr(u) for u in unknown)} is not a parameter of python-can's "
            f"'{interface}' interface (it takes: {known})"
        )


def _precheck_socketcand(host: str, port: int) -> None:
    """python-can's socketcand client retries a refused connection for 10 s; fail fast."""
    try:
        with socket.create_connection((host, port), timeout=2.0):
            pass
    except OSError as exc:
        raise DriverError(
            f"socketcand server {host}:{port} is unreachable: {exc.strerror or exc}"
        ) from None


class CanTransport(Transport):
    """A python-can bus carrying the protocol for one node.

    ``interface``/``channel``/``bitrate`` left as None are taken from python-can's
    own configuration (environment, ``~/.canrc``, ``can.ini``) via
    :func:`can.util.load_config`; ``options`` are further keyword arguments of the
    chosen interface, checked against its signature.
    """

    kind = "can"

    def __init__(
        self,
        node_id: int = 1,
        *,
        interface: str | None = None,
        channel: str | None = None,
        bitrate: int | None = None,
        fd: bool = False,
        data_bitrate: int | None = None,
        config_context: str | None = None,
        options: dict[str, Any] | None = None,
        bus: can.BusABC | None = None,
        spin_s: float = 0.0,
        accept_extended: bool = False,
        accept_remote: bool = False,
    ) -> None:
        super().__init__(node_id, spin_s)
        self.fd = fd
        self.rx_error_frames = 0
        # the protocol uses 11-bit data frames: a 29-bit id 0x81 or an RTR frame with a
        # protocol id is not ours (counted, dropped) unless the link asks for them
        self.accept_extended = accept_extended
        self.accept_remote = accept_remote
        self.rx_wrong_kind = 0
        self._peer: Callable[[], object] | None = None
        if bus is not None:
            self.bus = bus
            self.interface = type(bus).__name__
            self.channel = str(getattr(bus, "channel_info", ""))
        else:
            self.bus = self._open_bus(
                interface, channel, bitrate, fd, data_bitrate, config_context, dict(options or {})
            )
        self.description = f"CAN {self.interface} {self.channel}"
        # python-can's slcan blocks up to its port timeout in every read, recv(0) too: a
        # spin's last read could end that long after its deadline (0.1 period at 1 kHz).
        # Near the deadline the spin asks the port whether a byte is waiting instead.
        self._idle: Callable[[], bool] | None = None
        self._read_block_s = 0.0
        port = getattr(self.bus, "serialPortOrig", None)
        if port is not None and getattr(port, "timeout", None):
            self._idle = lambda: not port.in_waiting
            self._read_block_s = float(port.timeout)
        self._tx_ids = {t: can_id(t, node_id) for t in MessageType}
        self._rx_types: dict[int, MessageType] = {}
        for t in MessageType:
            self._rx_types[can_id(t, node_id)] = t
        self._Message = FrameMessage

    def _open_bus(
        self,
        interface: str | None,
        channel: str | None,
        bitrate: int | None,
        fd: bool,
        data_bitrate: int | None,
        config_context: str | None,
        options: dict[str, Any],
    ) -> can.BusABC:
        given: dict[str, Any] = {}
        if interface is not None:
            given["interface"] = interface
        if channel is not None:
            given["channel"] = channel
        if bitrate is not None:
            given["bitrate"] = bitrate
        if fd:
            given["fd"] = True
            if data_bitrate is not None:
                given["data_bitrate"] = data_bitrate
        try:
            cfg = can.util.load_config(config=given, context=config_context)
        except can.CanInterfaceNotImplementedError:
            if interface is None:
                raise UsageError(
                    "no CAN interface given: set [can] interface in the link file, pass "
                    "--interface, or configure python-can (CAN_INTERFACE, ~/.canrc)"
                ) from None
            valid = ", ".join(sorted(can.VALID_INTERFACES))
            raise UsageError(
                f"unknown CAN interface '{interface}' (python-can knows: {valid})"
            ) from None
        self.interface = str(cfg.get("interface"))
        self.channel = str(cfg.get("channel"))
        if cfg.get("channel") is None:
            raise UsageError(
                f"no CAN channel given for interface '{self.interface}': set [can] channel, "
                "pass --channel, or configure python-can (CAN_CHANNEL, ~/.canrc)"
            )
        _check_can_options(self.interface, options)
        cfg.update(options)
        if self.interface == "socketcand":
            host = cfg.get("host")
            port = cfg.get("port")
            if host is None or port is None:
                raise UsageError("the socketcand interface needs options host and port")
            _precheck_socketcand(str(host), int(port))
            self.channel = f"{cfg['channel']}@{host}:{port}"
        if self.interface == "slcan":
            path = str(cfg["channel"]).split("@")[0]
            if "://" not in path and not os.path.exists(path):
                raise DriverError(f"slcan adapter {path} does not exist (unplugged?)")
        try:
            return can.Bus(**cfg)
        except ValueError as exc:  # python-can's bitrate / argument checks
            raise DriverError(f"CAN {self.interface} {self.channel}: {exc}") from None
        except (can.CanError, OSError, TimeoutError, NotImplementedError) as exc:
            raise DriverError(
                f"cannot open CAN {self.interface} channel {self.channel}: {exc}"
            ) from None

    def attach_peer(self, pump: Callable[[], object] | None) -> None:
        """Run ``pump()`` before each receive: an in-process simulated amplifier on the
        same ``virtual`` channel then runs in this thread (no GIL hand-off, deterministic)."""
        self._peer = pump

    def send(self, msg_type: MessageType, payload: bytes) -> None:
        arb = self._tx_ids[msg_type]
        msg = self._Message(
            arbitration_id=arb, data=payload, is_extended_id=arb > 0x7FF, is_fd=self.fd
        )
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            raise DriverError(f"{self.description}: send failed: {exc}") from None

    def recv(self, timeout_s: float) -> Received | None:
        if self._peer is not None:
            return self._recv_cooperative(timeout_s)
        bus = self.bus
        if timeout_s <= 0.0 and self._idle is not None and self._idle():
            return None  # a poll: nothing waiting (a read would block up to its timeout)
        clock = time.perf_counter
        deadline = clock() + timeout_s
        # spin the first spin_s of the wait, never past its deadline
        spin_end = min(deadline - timeout_s + self.spin_s, deadline) \
            if self.spin_s and timeout_s > 0 else 0.0
        wait = timeout_s
        while True:
            try:
                if spin_end:
                    idle = self._idle
                    if idle is not None and deadline - clock() < self._read_block_s and idle():
                        msg = None  # nothing waiting, and a read would block past the deadline
                    else:
                        msg = bus.recv(0.0)
                    if msg is None:
                        if clock() < spin_end:
                            continue
                        spin_end = 0.0
                        wait = deadline - clock()
                        msg = bus.recv(wait) if wait > 0.0 else None
                else:
                    msg = bus.recv(wait)
            except (can.CanError, OSError, ValueError, IndexError) as exc:
                # python-can's ASCII backends raise ValueError on line noise
                raise DriverError(
                    f"{self.description}: receive failed ({type(exc).__name__}: {exc}): "
                    "the adapter sends what is not CAN frames"
                ) from None
            if msg is None:
                return None
            if msg.is_error_frame:
                self.rx_error_frames += 1
            elif not self._right_kind(msg):
                self.rx_wrong_kind += 1
            else:
                t = self._rx_types.get(msg.arbitration_id)
                if t is not None:
                    return t, bytes(msg.data)
                self.rx_foreign += 1
            wait = deadline - clock()  # not ours: wait only what is left
            if wait < 0.0:
                wait = 0.0

    def _right_kind(self, msg: can.Message) -> bool:
        return ((not msg.is_extended_id or self.accept_extended)
                and (not msg.is_remote_frame or self.accept_remote))

    def _recv_cooperative(self, timeout_s: float) -> Received | None:
        """The in-process amplifier runs in this thread: pump it, then look."""
        bus = self.bus
        peer = self._peer
        deadline = 0.0
        while True:
            peer()  # type: ignore[misc]
            msg = bus.recv(0.0)
            if msg is not None:
                if msg.is_error_frame:
                    self.rx_error_frames += 1
                elif not self._right_kind(msg):
                    self.rx_wrong_kind += 1
                else:
                    t = self._rx_types.get(msg.arbitration_id)
                    if t is not None:
                        return t, bytes(msg.data)
                    self.rx_foreign += 1
                continue
            if timeout_s <= 0.0:
                return None
            now = time.perf_counter()
            if deadline == 0.0:
                deadline = now + timeout_s
            elif now >= deadline:
                return None

    @property
    def rx_rejected(self) -> int:
        return self.rx_error_frames + self.rx_wrong_kind

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            _half_close_socketcand(self.bus)
        with contextlib.suppress(Exception):
            self.bus.shutdown()


# how long closing a socketcand link waits for the daemon to close its side
SOCKETCAND_CLOSE_WAIT_S = 1.0


def _half_close_socketcand(bus: can.BusABC) -> None:
    """python-can's socketcand client closes its TCP socket with the daemon's frames
    unread: the kernel then resets the connection and throws away what it has not sent
    yet (the closing DISABLE among it, when the daemon's window was full). A half-close
    (FIN behind the queued bytes), then reading until the daemon closes its side, delivers
    all of it; bounded by SOCKETCAND_CLOSE_WAIT_S if the daemon never closes."""
    sock = getattr(bus, "_SocketCanDaemonBus__socket", None)  # python-can keeps it private
    if not isinstance(sock, socket.socket):
        return
    sock.shutdown(socket.SHUT_WR)
    deadline = time.monotonic() + SOCKETCAND_CLOSE_WAIT_S
    while (left := deadline - time.monotonic()) > 0:
        if not select.select([sock], [], [], left)[0] or not sock.recv(65536):
            return


# ------------------------------------------------------------------------ serial


class SerialTransport(Transport):
    """The protocol's serial framing over pyserial (device path or URL)."""

    kind = "serial"

    def __init__(
        self,
        node_id: int = 1,
        *,
        url: str,
        baudrate: int = 3_000_000,
        low_latency: bool = True,
        port: serial.SerialBase | None = None,
        spin_s: float = 0.0,
    ) -> None:
        super().__init__(node_id, spin_s)
        self.url = url
        self.description = f"serial {url}"
        if port is None:
            if "://" not in url and not os.path.exists(url):
                raise DriverError(f"serial device {url} does not exist (unplugged?)")
            try:
                port = serial.serial_for_url(url, baudrate=baudrate, timeout=0, write_timeout=1.0)
            except (serial.SerialException, ValueError, OSError) as exc:
                raise DriverError(f"cannot open serial link {url}: {exc}") from None
        self.port = port
        self.low_latency = False
        if low_latency and hasattr(port, "set_low_latency_mode"):
            # FTDI adapters buffer up to 16 ms otherwise; a pty or CDC-ACM port refuses the
            # ioctl, which is fine: they have no latency timer.
            with contextlib.suppress(Exception):
                port.set_low_latency_mode(True)
                self.low_latency = True
        try:
            self._fd: int | None = port.fileno()
        except Exception:
            self._fd = None  # URL handlers (socket://, loop://) go through pyserial
        self._deframer = Deframer()
        self._pending: deque[tuple[MessageType, int, bytes]] = deque()
        self._frame = frame

    def send(self, msg_type: MessageType, payload: bytes) -> None:
        data = self._frame(msg_type, self.node_id, payload)
        try:
            if self._fd is not None:
                os.write(self._fd, data)
            else:
                self.port.write(data)
        except (OSError, serial.SerialException) as exc:
            raise self._io_error("write", exc) from None

    def _read_some(self, timeout_s: float) -> bytes:
        try:
            if self._fd is not None:
                r, _, _ = select.select((self._fd,), (), (), max(timeout_s, 0.0))
                return os.read(self._fd, 4096) if r else b""
            self.port.timeout = max(timeout_s, 0.0)
            first = self.port.read(1)
            if not first:
                return b""
            n = self.port.in_waiting
            return first + self.port.read(n) if n else first
        except (OSError, serial.SerialException) as exc:
            raise self._io_error("read", exc) from None

    def recv(self, timeout_s: float) -> Received | None:
        pending = self._pending
        clock = time.perf_counter
        start = clock()
        deadline = start + timeout_s
        spin_end = start + min(self.spin_s, timeout_s) if self.spin_s else 0.0
        while True:
            while pending:
                t, node, payload = pending.popleft()
                if node == self.node_id:
                    return t, payload
                self.rx_foreign += 1
            now = clock()
            wait = deadline - now
            if now < spin_end:
                wait = 0.0  # spinning: poll
            elif wait <= 0.0:
                # time is up: take what has already arrived, then give up
                data = self._read_some(0.0)
                if not data:
                    return None
                pending.extend(self._deframer.feed(data))
                continue
            data = self._read_some(wait)
            if data:
                pending.extend(self._deframer.feed(data))

    def _io_error(self, what: str, exc: Exception) -> DriverError:
        if getattr(exc, "errno", None) == errno.EIO:
            # a USB adapter unplugged, or the far end of a pty (the sim-amp process) gone
            return DriverError(f"{self.description}: the device is gone ({what}: I/O error): "
                               "unplugged, or the process serving it ended")
        return DriverError(f"{self.description}: {what} failed: {exc}")

    @property
    def rx_rejected(self) -> int:
        return sum(self._deframer.rejected.values())

    @property
    def rejected_reasons(self) -> dict[str, int]:
        return dict(self._deframer.rejected)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self.port.close()


# ----------------------------------------------------------------------- factory


def open_transport(link: LinkConfig) -> Transport:
    """Open the transport a validated link config describes."""
    spin_s = link.spin_us * 1e-6
    if link.kind == "can":
        c: CanLinkConfig = link.can  # type: ignore[assignment]
        return CanTransport(
            link.node_id,
            interface=c.interface,
            channel=c.channel,
            bitrate=c.bitrate,
            fd=c.fd,
            data_bitrate=c.data_bitrate,
            config_context=c.config_context,
            options=dict(c.options),
            spin_s=spin_s,
        )
    s: SerialLinkConfig = link.serial  # type: ignore[assignment]
    return SerialTransport(link.node_id, url=s.url, baudrate=s.baudrate, low_latency=s.low_latency,
                           spin_s=spin_s)


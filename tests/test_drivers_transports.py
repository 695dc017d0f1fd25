"""Transports and link configs: python-can's conventions, pyserial URLs, bad input."""

from __future__ import annotations

import os
import socket
import time

import can
import pytest

from firmware_protocol.enums import MessageType
from firmware_protocol.fastcodec import encode_command
from hil.drivers.amplifier import AmplifierDriver
from hil.drivers.link_config import LINKS_DIR, load_link
from hil.drivers.transports import CanTransport, SerialTransport, open_transport
from hil.errors import ConfigError, DriverError, UsageError

pytestmark = pytest.mark.timeout(20)


def test_every_shipped_link_config_loads():
    names = sorted(p.stem for p in LINKS_DIR.glob("*.toml"))
    assert {"virtual", "slcan-pty", "socketcand", "serial-pty", "can0", "vcan0"} <= set(names)
    for name in names:
        cfg = load_link(name)
        assert getattr(cfg, cfg.kind) is not None
    assert load_link("can0").can.bitrate == 1_000_000
    assert load_link("socketcand").can.options == {"host": "127.0.0.1", "port": 29536,
                                                    "tcp_tune": True}


def test_link_config_errors_name_file_key_and_range(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('kind = "can"\n[can]\ninterface = "pcan"\nbitrate = 2000000\n')
    with pytest.raises(ConfigError) as e:
        load_link(p)
    assert str(e.value) == (
        f"{p}: key 'can.bitrate': must be > 0 and <= 1e+06, got 2000000")
    p.write_text('kind = "serial"\n')
    with pytest.raises(ConfigError) as e:
        load_link(p)
    assert str(e.value) == f"{p}: key 'serial': kind = 'serial' needs a [serial] section"
    p.write_text('kind = "can"\nnode_id = 40\n[can]\n')
    with pytest.raises(ConfigError, match=r"key 'node_id': must be >= 1 and <= 31, got 40"):
        load_link(p)
    with pytest.raises(ConfigError, match=r"^no link config named 'nope' \(known: can0, "):
        load_link("nope")


def test_unknown_interface_lists_python_cans():
    with pytest.raises(UsageError) as e:
        CanTransport(1, interface="pcan-usb", channel="x")
    msg = str(e.value)
    assert msg.startswith("unknown CAN interface 'pcan-usb' (python-can knows: ")
    assert "socketcand" in msg and "slcan" in msg and "virtual" in msg


def test_misspelled_interface_option_is_refused():
    with pytest.raises(UsageError) as e:
        CanTransport(1, interface="slcan", channel="/dev/null", options={"sleep_afer_open": 0})
    assert str(e.value).startswith(
        "option 'sleep_afer_open' is not a parameter of python-can's 'slcan' interface "
        "(it takes: ")
    assert "sleep_after_open" in str(e.value)


def test_missing_channel_and_interface_say_where_to_set_them(monkeypatch):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    with pytest.raises(UsageError, match=r"^no CAN channel given for interface 'virtual': set "):
        CanTransport(1, interface="virtual")
    with pytest.raises(UsageError, match=r"^no CAN interface given: set \[can\] interface"):
        CanTransport(1)


def test_python_can_environment_configuration_is_honoured(monkeypatch):
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    t = CanTransport(1)
    peer = can.Bus(interface="virtual", channel="from-env")
    try:
        assert t.interface == "virtual" and t.channel == "from-env"
        t.send(MessageType.COMMAND, encode_command(1, 0.1))
        msg = peer.recv(1.0)
        assert msg.arbitration_id == (MessageType.COMMAND << 5) | 1
        assert bytes(msg.data) == encode_command(1, 0.1)
    finally:
        t.close()
        peer.shutdown()


def test_python_can_config_file_is_honoured(monkeypatch, tmp_path):
    monkeypatch.setattr(can, "rc", {})
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    rc = tmp_path / "canrc"
    rc.write_text("[default]\ninterface = virtual\nchannel = from-file\n[bench]\n"
                  "interface = virtual\nchannel = bench-file\n")
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(rc)])
    t = CanTransport(1)
    assert t.channel == "from-file"
    t.close()
    t = CanTransport(1, config_context="bench")
    assert t.channel == "bench-file"
    t.close()


def test_unreachable_channels_fail_fast_with_one_message():
    with pytest.raises(DriverError) as e:
        CanTransport(1, interface="slcan", channel="/dev/ttyACM77", bitrate=1_000_000)
    assert str(e.value) == "slcan adapter /dev/ttyACM77 does not exist (unplugged?)"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        free_port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(DriverError) as e:
        CanTransport(1, interface="socketcand", channel="can0",
                     options={"host": "127.0.0.1", "port": free_port})
    assert time.monotonic() - t0 < 3  # python-can alone would retry for 10 s
    assert str(e.value) == (f"socketcand server 127.0.0.1:{free_port} is unreachable: "
                            "Connection refused")
    with pytest.raises(DriverError) as e:
        SerialTransport(1, url="/dev/ttyUSB77")
    assert str(e.value) == "serial device /dev/ttyUSB77 does not exist (unplugged?)"
    with pytest.raises(DriverError, match=r"^cannot open serial link socket://127.0.0.1:"):
        SerialTransport(1, url=f"socket://127.0.0.1:{free_port}")


def test_wrong_bitrate_for_the_adapter_is_one_message():
    master, slave = os.openpty()
    try:
        with pytest.raises(DriverError) as e:
            CanTransport(1, interface="slcan", channel=os.ttyname(slave), bitrate=800_000,
                         options={"sleep_after_open": 0})
        assert str(e.value) == (
            f"cannot open CAN slcan channel {os.ttyname(slave)}: Invalid bitrate, choose one of "
            "10000, 20000, 50000, 100000, 125000, 250000, 500000, 750000, 1000000, 83300.")
    finally:
        os.close(master)
        os.close(slave)


def test_serial_loop_url_round_trips_frames_and_counts_bad_bytes():
    t = SerialTransport(1, url="loop://", baudrate=3_000_000)
    try:
        payload = encode_command(5, -0.5)
        t.send(MessageType.COMMAND, payload)
        assert t.recv(0.5) == (MessageType.COMMAND, payload)
        t.port.write(b"\x07\x01\x02\x03\x00")  # not a valid frame
        assert t.recv(0.05) is None and t.rx_rejected == 1
        assert t.low_latency is False  # loop:// has no latency timer
    finally:
        t.close()
    assert t.closed
    t.close()  # idempotent


def test_serial_socket_url_reaches_a_tcp_amplifier():
    # pyserial's socket:// handler against a TCP peer speaking the serial framing
    from firmware_protocol.serial_framing import Deframer, frame

    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        t = SerialTransport(1, url=f"socket://127.0.0.1:{srv.getsockname()[1]}")
        conn, _ = srv.accept()
        with conn:
            t.send(MessageType.IDENTITY_REQUEST, b"")
            assert Deframer().feed(conn.recv(64)) == [(MessageType.IDENTITY_REQUEST, 1, b"")]
            conn.sendall(frame(MessageType.TELEMETRY, 1, bytes(8)))
            assert t.recv(1.0) == (MessageType.TELEMETRY, bytes(8))
        t.close()


def test_open_transport_and_driver_from_link_config():
    drv = AmplifierDriver.from_link("virtual")
    try:
        assert drv.transport.description == "CAN virtual hil-sim"
        assert drv.period_s == pytest.approx(1e-3) and drv.telemetry_timeout_s == pytest.approx(3e-3)
    finally:
        drv.close()
    t = open_transport(load_link("virtual"))
    assert isinstance(t, CanTransport)
    t.close()


def _flags(*argv: str):
    import argparse

    from hil.drivers.link_config import add_link_arguments, link_from_args

    p = argparse.ArgumentParser()
    add_link_arguments(p)
    return link_from_args(p.parse_args(list(argv)))


def test_link_from_command_line_flags():
    link = _flags("--link", "slcan-pty", "--channel", "/dev/pts/9", "--rate-hz", "2000")
    assert (link.can.interface, link.can.channel, link.rate_hz) == ("slcan", "/dev/pts/9", 2000)
    assert link.can.options["sleep_after_open"] == 0.0  # kept from the file
    link = _flags("--interface", "socketcand", "--channel", "can0", "--can-option", "host=10.1.2.3",
                  "--can-option", "port=29536", "--can-option", "tcp_tune=true")
    assert link.kind == "can" and link.can.options == {"host": "10.1.2.3", "port": 29536,
                                                       "tcp_tune": True}
    link = _flags("--serial", "socket://127.0.0.1:5000", "--baudrate", "1000000", "--node-id", "3")
    assert (link.kind, link.serial.url, link.serial.baudrate, link.node_id) == (
        "serial", "socket://127.0.0.1:5000", 1_000_000, 3)
    with pytest.raises(UsageError, match=r"^--bitrate: CAN flags do not apply to a serial link$"):
        _flags("--link", "serial-pty", "--bitrate", "500000")
    with pytest.raises(ConfigError, match=r"^command line: key 'can.bitrate': must be > 0 and <= 1e\+06"):
        _flags("--interface", "pcan", "--channel", "PCAN_USBBUS1", "--bitrate", "5000000")
    with pytest.raises(UsageError, match=r"^--can-option 'host' is not KEY=VALUE$"):
        _flags("--interface", "virtual", "--channel", "x", "--can-option", "host")


def test_spinning_receive_still_honours_the_timeout():
    t = SerialTransport(1, url="loop://", spin_s=0.002)
    try:
        payload = encode_command(6, 0.25)
        t.send(MessageType.COMMAND, payload)
        assert t.recv(0.5) == (MessageType.COMMAND, payload)
        t0 = time.perf_counter()
        assert t.recv(0.02) is None
        assert time.perf_counter() - t0 >= 0.02  # spun 2 ms, then slept the rest
        assert t.recv(0.0) is None
    finally:
        t.close()
    assert load_link("socketcand").spin_us == 300.0
    peer = can.Bus(interface="virtual", channel="spin-test")
    c = CanTransport(1, interface="virtual", channel="spin-test", spin_s=0.001)
    try:
        peer.send(can.Message(arbitration_id=(MessageType.TELEMETRY << 5) | 1, data=bytes(8),
                              is_extended_id=False))
        assert c.recv(0.5) == (MessageType.TELEMETRY, bytes(8))
        t0 = time.perf_counter()
        assert c.recv(0.01) is None and time.perf_counter() - t0 >= 0.01
    finally:
        c.close()
        peer.shutdown()


def test_a_socketcand_link_delivers_its_closing_frames_though_the_daemon_reads_late():
    """Closing with the daemon's frames unread resets the connection, and the kernel
    throws away what it has not sent yet: a daemon that reads slowly (here: a 1 KiB
    receive buffer, nothing read until the client closes) lost the closing DISABLE.
    Closing half-closes and waits for the daemon's EOF instead."""
    import threading

    from firmware_protocol.can_ids import can_id

    lsock = socket.socket()
    lsock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)  # a small window
    lsock.bind(("127.0.0.1", 0))
    lsock.listen(1)
    closing = threading.Event()
    got: dict = {}

    def daemon():
        while True:  # the transport's reachability check connects first, then the bus
            conn, _ = lsock.accept()
            conn.sendall(b"< hi >")
            try:
                if conn.recv(64):  # < open can0 >
                    break
            except ConnectionResetError:  # the check closed with < hi > unread
                pass
            conn.close()
        conn.sendall(b"< ok >")
        conn.recv(64)  # < rawmode >
        conn.sendall(b"< ok >")
        for _ in range(10):  # frames the client never reads
            conn.sendall(b"< frame 081 1765000000.000000 0011223344556677 >")
        closing.wait(10)
        time.sleep(0.1)  # the client is closing now
        data = b""
        try:
            while chunk := conn.recv(65536):
                data += chunk
        except OSError as exc:
            got["error"] = exc.errno
        got["data"] = data
        conn.close()

    th = threading.Thread(target=daemon)
    th.start()
    try:
        t = CanTransport(1, interface="socketcand", channel="can0",
                         options={"host": "127.0.0.1", "port": lsock.getsockname()[1]})
        for i in range(60):  # ~2 kB: more than the daemon's window, less than our buffer
            t.send(MessageType.COMMAND, encode_command(i, 0.001 * i))
        t.send(MessageType.STATE_CONTROL, b"\x00")
        closing.set()
        t0 = time.monotonic()
        t.close()
        # the half-close waited for the daemon's EOF: 0.1 s, bounded by 1 s
        assert time.monotonic() - t0 < 1.5
        th.join(10)
    finally:
        closing.set()
        lsock.close()
    sends = got["data"].count(b"< send %03X " % can_id(MessageType.COMMAND, 1))
    assert "error" not in got and sends == 60, (got.get("error"), sends)
    # python-can writes the data bytes unpadded; without the half-close: reset after 20
    assert got["data"].endswith(b"< send %03X 1 0 >" % can_id(MessageType.STATE_CONTROL, 1))

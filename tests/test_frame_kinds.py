"""Frames that are not ours are not taken for ours (issue 11): 29-bit and RTR frames on
both sides, broadcast QUICK_STOP honoured on CAN and serial (docs/protocol.md)."""

from __future__ import annotations

import can

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import DeviceState, MessageType, StateCommand
from firmware_protocol.fastcodec import encode_telemetry
from firmware_protocol.serial_framing import frame
from hil.drivers.transports import CanTransport
from hil.sim.amp_config import AmplifierConfig
from hil.sim.inprocess import InProcessAmplifier
from hil.sim.ports import CanIdMap
from hil.sim.serial_server import SerialServer


def test_host_transport_drops_extended_and_remote_frames():
    host = CanTransport(1, interface="virtual", channel="kinds-host")
    peer = can.Bus(interface="virtual", channel="kinds-host")
    tel_id = can_id(MessageType.TELEMETRY, 1)
    payload = encode_telemetry(100, 0.0, 0, 1, 1000)
    try:
        peer.send(can.Message(arbitration_id=tel_id, data=payload, is_extended_id=True))
        peer.send(can.Message(arbitration_id=tel_id, is_remote_frame=True, dlc=8,
                              is_extended_id=False))
        assert host.recv(0.05) is None
        assert host.rx_wrong_kind == 2 and host.rx_rejected == 2
        peer.send(can.Message(arbitration_id=tel_id, data=payload, is_extended_id=False))
        assert host.recv(0.5) == (MessageType.TELEMETRY, payload)
        # a link that asks for them gets them
        host.accept_extended = True
        peer.send(can.Message(arbitration_id=tel_id, data=payload, is_extended_id=True))
        assert host.recv(0.5) == (MessageType.TELEMETRY, payload)
    finally:
        host.close()
        peer.shutdown()


def test_id_map_lookup():
    ids = CanIdMap(3)
    qs = bytes([int(StateCommand.QUICK_STOP)])
    en = bytes([int(StateCommand.ENABLE)])
    sc = can_id(MessageType.STATE_CONTROL, 0)
    assert ids.lookup(sc, qs) is MessageType.STATE_CONTROL
    assert ids.lookup(sc, en) is None                    # only QUICK_STOP may be broadcast
    assert ids.lookup(can_id(MessageType.STATE_CONTROL, 3), en) is MessageType.STATE_CONTROL
    assert ids.lookup(can_id(MessageType.STATE_CONTROL, 3), en, extended=True) is None
    assert ids.lookup(can_id(MessageType.STATE_CONTROL, 3), en, remote=True) is None
    assert ids.lookup(can_id(MessageType.STATE_CONTROL, 2), qs) is None   # another node


def test_broadcast_quick_stop_stops_the_amplifier_on_can():
    with InProcessAmplifier(config=AmplifierConfig(watchdog_timeout_s=1.0)) as sim:
        with sim.driver() as drv:
            drv.connect()
            drv.enable()
            drv.exchange(0.05)
            assert sim.amp.state == DeviceState.ENABLED
            bus = can.Bus(interface="virtual", channel=sim.channel)
            try:
                bus.send(can.Message(arbitration_id=can_id(MessageType.STATE_CONTROL, 0),
                                     data=bytes([int(StateCommand.QUICK_STOP)]),
                                     is_extended_id=False))
                import time

                deadline = time.monotonic() + 2   # the virtual bus hands it over at once,
                while sim.amp.state == DeviceState.ENABLED and time.monotonic() < deadline:
                    sim.server.pump()              # but poll: never a fixed sleep
            finally:
                bus.shutdown()
            assert sim.amp.state == DeviceState.DISABLED and sim.amp.torque_free
            assert sim.amp.quick_stopped


def test_broadcast_quick_stop_on_serial_and_other_nodes_ignored():
    srv = SerialServer(node_id=1)
    try:
        import os

        fd = os.open(srv.path, os.O_RDWR | os.O_NOCTTY)
        try:
            qs = bytes([int(StateCommand.QUICK_STOP)])
            os.write(fd, frame(MessageType.STATE_CONTROL, 0, qs)
                     + frame(MessageType.STATE_CONTROL, 2, qs)
                     + frame(MessageType.STATE_CONTROL, 0, bytes([int(StateCommand.ENABLE)])))
            got = []
            import time

            deadline = time.monotonic() + 2
            while time.monotonic() < deadline and srv.foreign < 2:
                got += srv.read_frames()
                time.sleep(0.005)
            assert got == [(MessageType.STATE_CONTROL, qs)] and srv.foreign == 2
        finally:
            os.close(fd)
    finally:
        srv.close()

"""Raw bus logs: frames read back by can.LogReader, replayed with MessageSync and can.player."""

from __future__ import annotations

import subprocess
import sys

import can
import pytest

from hil.errors import RecordingError, UsageError
from hil.recording.buslog import BusLogger, convert_spool


def _traffic(n: int) -> list[can.Message]:
    """Command/telemetry-like frames: standard and extended ids, every DLC, one FD frame."""
    out = []
    for i in range(n):
        if i % 7 == 3:
            out.append(can.Message(arbitration_id=0x18FF0000 + i, is_extended_id=True,
                                   data=bytes([i & 0xFF] * (i % 9))))
        elif i == n - 1:
            out.append(can.Message(arbitration_id=0x101, is_fd=True, bitrate_switch=True,
                                   data=bytes(range(64))))
        else:
            out.append(can.Message(arbitration_id=0x100 + (i % 2), is_extended_id=False,
                                   data=(i * 1234567).to_bytes(8, "little")))
    return out


def _log_traffic(path, n=300, buffer_frames=64):
    """Send frames over a python-can virtual bus; log the sent and the received copies."""
    sent = []
    with can.Bus(interface="virtual", channel="buslog-test", receive_own_messages=False) as tx, \
         can.Bus(interface="virtual", channel="buslog-test") as rx, \
         BusLogger(path, buffer_frames=buffer_frames) as logger:
        for m in _traffic(n):
            m.timestamp = 0.0     # as a driver's own frame: the logger stamps it
            logger.log(m, rx=False)
            tx.send(m)
            got = rx.recv(timeout=1.0)
            assert got is not None
            logger.log(got, rx=True)
            sent.append(got)
    return sent


@pytest.mark.timeout(30)
@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_log_reader_reads_back_every_frame(tmp_path, suffix):
    path = tmp_path / f"bus{suffix}"
    sent = _log_traffic(path)
    assert not (tmp_path / f"bus{suffix}.spool").exists()
    frames = list(can.LogReader(path))
    assert len(frames) == 2 * len(sent)
    for k, orig in enumerate(sent):
        tx_copy, rx_copy = frames[2 * k], frames[2 * k + 1]
        assert (tx_copy.is_rx, rx_copy.is_rx) == (False, True)
        for got in (tx_copy, rx_copy):
            assert got.arbitration_id == orig.arbitration_id
            assert got.is_extended_id == orig.is_extended_id
            assert got.is_fd == orig.is_fd
            assert bytes(got.data) == bytes(orig.data)
            assert got.dlc == orig.dlc
        # one host time base: the received copy is stamped when the host logged it, just
        # after its sent copy (python-can's writers keep 1 us / 10 us)
        assert 0.0 <= rx_copy.timestamp - tx_copy.timestamp < 0.05
    times = [f.timestamp for f in frames]
    assert times == sorted(times)


@pytest.mark.timeout(30)
def test_replay_onto_a_virtual_bus(tmp_path):
    path = tmp_path / "bus.blf"
    sent = _log_traffic(path, n=120)
    received = [f for f in can.LogReader(path) if f.is_rx]
    with can.Bus(interface="virtual", channel="replay") as player, \
         can.Bus(interface="virtual", channel="replay") as listener:
        for m in can.MessageSync(received, timestamps=False):
            player.send(m)
        got = [listener.recv(timeout=1.0) for _ in received]
    assert [(g.arbitration_id, bytes(g.data)) for g in got] == \
        [(s.arbitration_id, bytes(s.data)) for s in sent]


@pytest.mark.timeout(60)
def test_can_player_tool_accepts_the_log(tmp_path):
    path = tmp_path / "bus.asc"
    sent = _log_traffic(path, n=40)
    out = subprocess.run(
        [sys.executable, "-m", "can.player", "-i", "virtual", "-c", "x", "-v",
         "--ignore-timestamps", str(path)],
        capture_output=True, text=True, timeout=50, check=True,
    ).stdout
    ids = [line.split("ID:")[1].split()[0] for line in out.splitlines() if "ID:" in line]
    assert [int(i, 16) for i in ids] == [s.arbitration_id for s in sent for _ in (0, 1)]


@pytest.mark.timeout(30)
@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_interface_stamps_of_another_time_base_are_not_mixed_in(tmp_path, suffix):
    # a socketcand server's seconds since its start, an adapter's own clock, epoch time:
    # the log keeps the host's clock for every frame, in the order the host saw them
    import time

    t0 = time.time()
    with BusLogger(tmp_path / f"bus{suffix}") as logger:
        for ts, can_id in ((12.5, 1), (t0, 2), (3.0, 3), (0.0, 4)):
            logger.log(can.Message(timestamp=ts, arbitration_id=can_id, data=b"x"), rx=True)
    back = list(can.LogReader(tmp_path / f"bus{suffix}"))
    assert [b.arbitration_id for b in back] == [1, 2, 3, 4]
    times = [b.timestamp for b in back]
    assert times == sorted(times) and times[-1] - times[0] < 1.0


def test_bad_names_and_overwrite(tmp_path):
    with pytest.raises(UsageError, match=r"name the file \*.asc or \*.blf"):
        BusLogger(tmp_path / "bus.log")
    (tmp_path / "bus.asc").write_text("keep")
    with pytest.raises(RecordingError, match="bus.asc already exists; pass --force"):
        BusLogger(tmp_path / "bus.asc")
    assert (tmp_path / "bus.asc").read_text() == "keep"


@pytest.mark.timeout(30)
def test_spool_of_a_killed_process_converts(tmp_path):
    path = tmp_path / "bus.asc"
    logger = BusLogger(path, buffer_frames=10)
    msgs = _traffic(25)
    for m in msgs:
        m.timestamp = 100.0
        logger.log(m, rx=True)
    # the process dies here: no close(); two full buffers (20 frames) reached the spool
    assert convert_spool(logger.spool_path, tmp_path / "recovered.blf") == 20
    back = list(can.LogReader(tmp_path / "recovered.blf"))
    assert [b.arbitration_id for b in back] == [m.arbitration_id for m in msgs[:20]]

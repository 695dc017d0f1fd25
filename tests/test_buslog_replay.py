"""``hil buslog replay``: a recorded bus log played onto a virtual bus, onto a simulated
amplifier over socketcand, refused onto anything else without --tx-ids."""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

import can
import pytest
from _socketcand_pump import SocketcandPump

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import MessageType
from hil.recording.buslog_replay import parse_tx_ids, play, schedule_s
from hil.runtime.simamp import SimAmpProcess
from hil.sim.socketcand_server import SocketcandServer
from tools.main import main

ROOT = Path(__file__).resolve().parent.parent
SCHED = ROOT / "tests" / "data" / "scheduler-lenient.toml"
CMD = can_id(MessageType.COMMAND, 1)
IDREQ = can_id(MessageType.IDENTITY_REQUEST, 1)
STATE = can_id(MessageType.STATE_CONTROL, 1)


def hil(*argv) -> int:
    return main([str(a) for a in argv])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """A real bus log: 0.3 s of position capture over the virtual link at 1 kHz."""
    d = tmp_path_factory.mktemp("buslog")
    assert hil("capture", "position", "--sample", "sponges", "--link", "virtual",
               "--rate-hz", 1000, "--scheduler", SCHED, "--watchdog-ms", 500,
               "--duration-s", 0.3, "-o", d / "a.mcap", "--bus-log", d / "a.blf") == 0
    return d / "a.blf"


def _one_line_error(capsys, rc, *needles):
    out = capsys.readouterr()
    assert rc == 2, out
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), out.err
    assert "Traceback" not in out.err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


class _Clock:
    """A clock that moves only when slept on, plus 1 us per reading (a spin costs time)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 1e-6
        return self.now

    def sleep(self, s: float) -> None:
        self.now += s


def test_play_keeps_the_recorded_offsets_or_the_given_rate():
    frames = [can.Message(timestamp=100.0 + t, arbitration_id=0x61, data=bytes([i]))
              for i, t in enumerate((0.0, 0.001, 0.0035, 0.0035, 0.010))]
    for rate, want in ((None, [0.0, 0.001, 0.0035, 0.0035, 0.010]),
                       (500.0, [0.0, 0.002, 0.004, 0.006, 0.008])):
        clock = _Clock()
        sent: list[tuple[float, can.Message]] = []
        start = clock.now
        n = play(frames, lambda m, c=clock, out=sent: out.append((c.now, m)), rate_hz=rate,
                 clock=clock, sleep=clock.sleep)
        assert n == 5 and schedule_s(frames, rate) == pytest.approx(want, abs=1e-9)
        offs = [t - start for t, _ in sent]
        # never early, and late only by the clock's own readings (1 us each, < 20 here)
        assert all(w - 1e-9 <= o <= w + 20e-6 for o, w in zip(offs, want, strict=True)), offs
        assert [m.data[0] for _, m in sent] == [0, 1, 2, 3, 4]


def test_tx_ids_parse_hex_and_names_and_refuse_the_rest():
    assert parse_tx_ids("0x121, 61,COMMAND") == {0x121, 0x61}
    assert parse_tx_ids("identity_request", node_id=2) == {can_id(MessageType.IDENTITY_REQUEST, 2)}
    from hil.errors import UsageError

    for bad, msg in (("zz", "neither a hex CAN id"), ("", "names no id"),
                     ("40000000", "not a CAN id")):
        with pytest.raises(UsageError, match=msg):
            parse_tx_ids(bad)


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, recorded):
    _one_line_error(capsys, hil("buslog", "replay", tmp_path / "none.blf", "--interface",
                                "virtual"), "no such bus log")
    _one_line_error(capsys, hil("buslog", "replay", tmp_path / "a.mcap", "--interface",
                                "virtual"), ".asc or .blf")
    junk = tmp_path / "junk.blf"
    junk.write_bytes(b"not a BLF file at all" * 10)
    _one_line_error(capsys, hil("buslog", "replay", junk, "--interface", "virtual"),
                    "junk.blf")
    _one_line_error(capsys, hil("buslog", "replay", recorded), "name the bus")
    _one_line_error(capsys, hil("buslog", "replay", recorded, "--interface", "virtual",
                                "--tx-ids", "nope"), "--tx-ids")
    _one_line_error(capsys, hil("buslog", "replay", recorded, "--interface", "virtual",
                                "--tx-ids", "0x7F0"), "no frame of the log")
    _one_line_error(capsys, hil("buslog", "replay", recorded, "--interface", "virtual",
                                "--rate-hz", "0"), "--rate-hz")
    _one_line_error(capsys, hil("buslog", "replay", recorded, "--link", "serial-pty"),
                    "CAN link")


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(0.0)) is not None:
        out.append(m)
    return out


def _sent_frames(path: Path, ids=None) -> list[can.Message]:
    return [m for m in can.LogReader(str(path)) if not m.is_error_frame
            and (ids is None or m.arbitration_id in ids)]


@pytest.mark.timeout(180)
def test_replay_onto_a_virtual_bus_as_recorded_and_filtered(recorded, capsys):
    log = _sent_frames(recorded)
    assert sum(m.arbitration_id == CMD for m in log) >= 300   # 0.3 s at 1 kHz
    with can.Bus(interface="virtual", channel="replay-rx") as rx:
        t0 = time.time()
        assert hil("buslog", "replay", recorded, "--interface", "virtual",
                   "--channel", "replay-rx") == 0
        got = _drain(rx)
    out = capsys.readouterr().out
    assert f"replayed {len(log)} of {len(log)} frames" in out and "a virtual bus" in out
    assert out.rstrip().endswith("DISABLE sent to node 1")
    # every frame, both directions, in the log's order, ids and data intact; then the
    # replay's own DISABLE (the log enabled node 1)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
        [(m.arbitration_id, bytes(m.data)) for m in log] + [(STATE, b"\x00")]
    got = got[:-1]
    # timing: the virtual bus stamps each frame when sent. Counted: frames sent earlier
    # than their recorded offset (by more than the 1 ms the two clocks' readings differ)
    rec = [m.timestamp - log[0].timestamp for m in log]
    sent = [m.timestamp - t0 for m in got]
    first = sent[0]
    early = sum(1 for s, r in zip(sent, rec, strict=True) if s - first < r - 1e-3)
    assert early == 0
    assert sent[-1] - first >= rec[-1] - 1e-3   # the replay took at least the recorded span

    # --tx-ids: only the named frames, in order; --rate-hz: at that rate (not early)
    want = [m for m in log if m.arbitration_id in (CMD, STATE)]
    with can.Bus(interface="virtual", channel="replay-rx2") as rx:
        assert hil("buslog", "replay", recorded, "--interface", "virtual", "--channel",
                   "replay-rx2", "--tx-ids", f"{CMD:x},STATE_CONTROL", "--rate-hz",
                   2000) == 0
        got = _drain(rx)[:-1]   # less the closing DISABLE
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
        [(m.arbitration_id, bytes(m.data)) for m in want]
    early = sum(1 for i, m in enumerate(got) if m.timestamp - got[0].timestamp < i / 2000 - 1e-3)
    assert early == 0
    assert f"replayed {len(want)} of {len(log)} frames" in capsys.readouterr().out


class _Pump(SocketcandPump):
    """A socketcand server with no amplifier behind it (like a real bus's daemon, as far
    as the replay can tell), served from its own thread."""

    def __init__(self) -> None:
        super().__init__(SocketcandServer(node_id=1, port=0, channel="can0"))

    def args(self) -> list[str]:
        return ["--interface", "socketcand", "--channel", "can0", "--can-option",
                f"host={self.server.host}", "--can-option", f"port={self.server.port}"]

    def close(self) -> None:
        self.stop()
        self.server.close()


@pytest.mark.timeout(120)
def test_a_real_looking_bus_is_refused_without_tx_ids(recorded, capsys):
    pump = _Pump()
    try:
        line = _one_line_error(capsys, hil("buslog", "replay", recorded, *pump.args()),
                               "no simulated amplifier answers", "--tx-ids")
        assert "socketcand" in line
        # the replay's connection is closed: once the server has seen it go, it has read
        # everything that connection sent
        deadline = time.monotonic() + 5
        while pump.server.sessions and time.monotonic() < deadline:
            time.sleep(0.01)
        assert pump.server.sessions == []
        # nothing but the read-only probe (identity requests) and the DISABLE any program
        # leaving an amplifier sends reached the bus
        assert {t for t, _ in pump.frames} == {MessageType.IDENTITY_REQUEST,
                                               MessageType.STATE_CONTROL}
        assert [d for t, d in pump.frames if t is MessageType.STATE_CONTROL] == [b"\x00"] * 2
        n_probe = len(pump.frames)
        # with --tx-ids: exactly the named frames of the log, nothing else
        want = [bytes(m.data) for m in _sent_frames(recorded, {IDREQ})]
        assert want
        assert hil("buslog", "replay", recorded, *pump.args(), "--tx-ids",
                   "IDENTITY_REQUEST") == 0
        deadline = time.monotonic() + 5
        while len(pump.frames) < n_probe + len(want) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert pump.frames[n_probe:] == [(MessageType.IDENTITY_REQUEST, d) for d in want]
        assert "only the ids of --tx-ids" in capsys.readouterr().out
    finally:
        pump.close()


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_replay_onto_a_simulated_amplifier_over_socketcand_with_a_monitor(recorded, capsys):
    """The whole log onto a separate sim-amp process: allowed (it answers as simulated);
    a second socketcand client, listening, sees the replayed commands and the amplifier's
    answers; the replay ends with a DISABLE."""
    log = _sent_frames(recorded)
    last_in_log = max(i for i, m in enumerate(log) if m.arbitration_id == CMD)
    in_log_after = [bytes(m.data) for m in log[last_in_log:] if m.arbitration_id == STATE]
    with SimAmpProcess("socketcand", rate_hz=1000.0, watchdog_ms=500) as amp:
        port = amp.endpoint.rsplit(":", 1)[1]
        seen: queue.Queue = queue.Queue()
        mon = can.Bus(interface="socketcand", host="127.0.0.1", port=int(port), channel="can0")
        stop = threading.Event()

        def listen():
            while not stop.is_set():
                m = mon.recv(0.05)
                if m is not None:
                    seen.put(m)

        t = threading.Thread(target=listen, daemon=True)
        t.start()
        try:
            assert hil("buslog", "replay", recorded, "--link", "socketcand", "--can-option",
                       f"port={port}") == 0
            # the monitor has everything once the log's closing frames and the replay's
            # DISABLEs (1 for the log's STATE_CONTROL, 2 from the probe's driver) are in
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                got = list(seen.queue)
                ids = [m.arbitration_id for m in got]
                if CMD in ids and ids[len(ids) - ids[::-1].index(CMD):].count(STATE) >= len(in_log_after) + 3:
                    break
                time.sleep(0.01)
        finally:
            stop.set()
            t.join(5)
            mon.shutdown()
    out = capsys.readouterr().out
    assert "a simulated amplifier answers on it" in out and "DISABLE sent to node 1" in out
    frames = []
    while not seen.empty():
        frames.append(seen.get())
    cmds = [bytes(m.data) for m in frames if m.arbitration_id == CMD]
    # the monitor saw every replayed command (after the probe's own frames)
    assert cmds == [bytes(m.data) for m in log if m.arbitration_id == CMD]
    tel = [m for m in frames if m.arbitration_id == can_id(MessageType.TELEMETRY, 1)]
    assert len(tel) >= len(cmds) // 2, (len(tel), len(cmds))  # the amplifier answered
    # after the last replayed command: the replay's own DISABLE (the log's DISABLE too)
    last_cmd = max(i for i, m in enumerate(frames) if m.arbitration_id == CMD)
    after = [bytes(m.data) for m in frames[last_cmd:] if m.arbitration_id == STATE]
    assert after[: len(in_log_after)] == in_log_after
    assert after[len(in_log_after):] == [b"\x00"] * 3

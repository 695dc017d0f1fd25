"""End to end over every transport, with the simulated amplifier as its own process.

* python-can's real ``slcan`` interface on the pty ``hil sim-amp --serve slcan`` prints,
* python-can's real ``socketcand`` client against ``--serve socketcand`` on 127.0.0.1,
* pyserial on the pty of ``--serve serial``,
* and in-process on python-can's ``virtual`` bus (the reference).

Lockstep makes every run deterministic, so the same commands must give the very same
encoder counts over every link. Timing-sensitive properties (watchdog, lost host) are
asserted as outcomes with generous waits; their exact timing is tested on a fake clock
in test_sim_amplifier.py.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from firmware_protocol.enums import DeviceState, FaultCode
from firmware_protocol.fastcodec import DEVICE_TIME_MODULUS_US
from hil.drivers.amplifier import AmplifierDriver
from hil.drivers.errors import WatchdogFaultError
from hil.drivers.transports import CanTransport, SerialTransport
from hil.errors import DriverError, IncompatibleDeviceError, LinkTimeoutError
from hil.sim.amp_config import AmplifierConfig
from hil.sim.amplifier import WATCHDOG_LEAD_S
from hil.sim.inprocess import InProcessAmplifier

ROOT = Path(__file__).resolve().parent.parent
pytestmark = [pytest.mark.slow, pytest.mark.timeout(60)]


FIRMWARES = ("python", "c")


@pytest.fixture(params=FIRMWARES)
def firmware(request) -> str:
    """The amplifier implementation behind the link: Python, or the C core (--firmware c)."""
    return request.param


class SimAmp:
    """``hil sim-amp`` as a child process; the first stdout line is its address."""

    def __init__(self, *args: str, firmware: str = "python") -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools.main", "sim-amp", *args, "--firmware", firmware],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        self.address = self.proc.stdout.readline().strip()
        if not self.address:
            raise AssertionError(f"sim-amp did not start: {self.proc.stderr.read()}")
        self.stderr = ""

    def transport(self, serve: str, **kw) -> CanTransport | SerialTransport:
        if serve in ("slcan", "slcan-tcp"):
            return CanTransport(1, interface="slcan", channel=self.address, bitrate=1_000_000,
                                options={"sleep_after_open": 0.0})
        if serve == "socketcand":
            host, port = self.address.split(":")
            return CanTransport(1, interface="socketcand", channel="can0",
                                options={"host": host, "port": int(port), "tcp_tune": True})
        return SerialTransport(1, url=self.address)

    def stop(self) -> tuple[int, str]:
        if self.proc.stdout.closed:
            return self.proc.returncode, self.stderr
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:  # (a loaded VM took > 10 s to let it finish its exit)
            rc = self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait(timeout=5)
        self.stderr = self.proc.stderr.read()
        self.proc.stdout.close()
        self.proc.stderr.close()
        return rc, self.stderr

    def __enter__(self) -> SimAmp:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def torque_profile(n: int) -> list[float]:
    """A joint torque sequence that presses the finger into the sample and lets it back."""
    return [0.05 + 0.04 * math.sin(2 * math.pi * k / 150.0) for k in range(n)]


def run_counts(drv: AmplifierDriver, torques: list[float]) -> list[int]:
    drv.connect()
    drv.enable()
    counts = []
    for tau in torques:
        tel = drv.exchange(tau)
        assert tel.fresh
        counts.append(tel.encoder_count)
    drv.disable()
    return counts


@pytest.fixture(scope="module")
def reference_counts() -> list[int]:
    cfg = AmplifierConfig(watchdog_timeout_s=1.0)
    with InProcessAmplifier(config=cfg, seed=4) as sim, sim.driver() as drv:
        counts = run_counts(drv, torque_profile(400))
    assert max(counts) - min(counts) > 50  # the finger really moved
    return counts


@pytest.mark.parametrize("serve", ["slcan", "slcan-tcp", "socketcand", "serial"])
def test_same_commands_same_counts_over_every_transport(serve, reference_counts, firmware):
    args = ["--serve", "slcan", "--slcan-tcp"] if serve == "slcan-tcp" else ["--serve", serve]
    with SimAmp(*args, "--watchdog-ms", "1000", "--seed", "4", firmware=firmware) as amp:
        if serve == "slcan-tcp":  # python-can's slcan on a pyserial URL, as for ser2net
            assert amp.address.startswith("socket://127.0.0.1:")
        with AmplifierDriver(amp.transport(serve), rate_hz=1000.0, telemetry_timeout_s=2.0,
                             exchange_timeout_s=1.0) as drv:
            counts = run_counts(drv, torque_profile(400))
            assert drv.stats.missing == 0 and drv.stats.late == 0 and drv.stats.bad_frames == 0
        rc, err = amp.stop()
    assert counts == reference_counts
    assert rc == 0 and "torque free: True" in err


@pytest.mark.parametrize("serve", ["socketcand", "serial"])
def test_host_that_stops_sending_leaves_the_amplifier_torque_free(serve, firmware):
    with SimAmp("--serve", serve, firmware=firmware) as amp:  # default watchdog: max(3 periods, 5 ms) = 5 ms
        with AmplifierDriver(amp.transport(serve), rate_hz=1000.0, telemetry_timeout_s=2.0,
                             exchange_timeout_s=1.0) as drv:
            drv.connect()
            with pytest.raises(WatchdogFaultError) as e:
                # (a VM stall of the host > 5 ms during these, or between the ENABLE and the
                # first command, is the same event, earlier: seen at 8.9 ms under load)
                drv.enable()
                for _ in range(50):
                    drv.exchange(0.01)
                time.sleep(0.2)  # the host stops sending
                drv.service(0.5)
            assert e.value.code == FaultCode.WATCHDOG_TIMEOUT
            # microseconds since the last command when it tripped: on time or late (starved),
            # never more than WATCHDOG_LEAD_S early
            assert e.value.detail >= 5000 - round(WATCHDOG_LEAD_S * 1e6)
            assert drv.state == DeviceState.FAULT
        rc, err = amp.stop()
    assert "1 watchdog trips" in err and "torque free: True" in err


HOST_SCRIPT = textwrap.dedent("""
    import sys
    from hil.drivers.amplifier import AmplifierDriver
    from hil.drivers.transports import CanTransport
    host, port = sys.argv[1].split(":")
    t = CanTransport(1, interface="socketcand", channel="can0",
                     options={"host": host, "port": int(port), "tcp_tune": True})
    drv = AmplifierDriver(t, rate_hz=1000.0, telemetry_timeout_s=2.0, exchange_timeout_s=1.0)
    drv.connect()
    drv.enable()
    for _ in range(20):
        drv.exchange(0.02)
    print("running", flush=True)
    while True:
        drv.exchange(0.02)
""")


def test_killed_host_process_leaves_the_amplifier_torque_free(firmware):
    # 100 ms: long enough that a VM stall of the host before the kill does not trip it
    with SimAmp("--serve", "socketcand", "--watchdog-ms", "100", firmware=firmware) as amp:
        host = subprocess.Popen([sys.executable, "-c", HOST_SCRIPT, amp.address], cwd=ROOT,
                                stdout=subprocess.PIPE, text=True)
        try:
            assert host.stdout.readline().strip() == "running"
            host.send_signal(signal.SIGKILL)  # no cleanup code runs: only the watchdog helps
            host.wait(timeout=10)
        finally:
            if host.poll() is None:
                host.kill()
            host.stdout.close()
        time.sleep(0.3)
        # a new host finds the amplifier faulted by its watchdog, torque off
        with AmplifierDriver(amp.transport("socketcand"), rate_hz=1000.0) as drv:
            drv.ping()
            drv.service(0.3)  # heartbeats: state and active fault
            assert drv.state == DeviceState.FAULT
            assert drv.fault_code == FaultCode.WATCHDOG_TIMEOUT
        rc, err = amp.stop()
    assert "1 watchdog trips" in err and "torque free: True" in err


STOPPED_HOST = textwrap.dedent("""
    import signal, sys, time
    from hil.drivers.amplifier import AmplifierDriver, sigterm_as_interrupt
    from hil.drivers.transports import SerialTransport
    # Ctrl-C as in a terminal, whatever the test runner inherited (a shell's background job
    # starts with SIGINT ignored, and Python then installs no KeyboardInterrupt handler)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    with sigterm_as_interrupt():
        with AmplifierDriver(SerialTransport(1, url=sys.argv[1]), rate_hz=1000.0,
                             telemetry_timeout_s=2.0, exchange_timeout_s=1.0) as drv:
            drv.connect()
            drv.enable()
            drv.exchange(0.02)
            print("running", flush=True)
            while True:
                drv.exchange(0.02)
                time.sleep(0.0005)
""")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_host_sends_disable(sig, firmware):
    # a 1 s watchdog: if the amplifier is DISABLED (not faulted) soon after, DISABLE did it
    with SimAmp("--serve", "serial", "--watchdog-ms", "1000", firmware=firmware) as amp:
        host = subprocess.Popen([sys.executable, "-c", STOPPED_HOST, amp.address], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert host.stdout.readline().strip() == "running"
            host.send_signal(sig)
            host.wait(timeout=10)
        finally:
            if host.poll() is None:
                host.kill()
            host.stdout.close()
            err = host.stderr.read()
            host.stderr.close()
        assert "KeyboardInterrupt" in err  # it unwound through the with-blocks
        with AmplifierDriver(amp.transport("serial"), rate_hz=1000.0) as drv:
            drv.ping()
            drv.service(0.25)
            assert drv.state == DeviceState.DISABLED and drv.fault_code == FaultCode.NONE
        rc, err = amp.stop()
    assert "0 watchdog trips" in err and "torque free: True" in err


def test_realtime_amplifier_runs_on_the_wall_clock(firmware):
    with SimAmp("--serve", "serial", "--time-mode", "realtime", "--watchdog-ms", "1000", firmware=firmware) as amp:
        with AmplifierDriver(amp.transport("serial"), rate_hz=1000.0, telemetry_timeout_s=2.0,
                             exchange_timeout_s=1.0) as drv:
            drv.connect()
            drv.enable()
            h0 = time.monotonic()
            t0 = drv.exchange(0.0).device_time_s
            t1 = drv.exchange(0.0).device_time_s
            h1 = time.monotonic()
            # sampled on arrival: the device clock advanced no more than the wall time the
            # two exchanges took (plus one plant step, its resolution), whatever a stall did;
            # the wire's device time wraps every 65.536 ms
            assert (t1 - t0) % (DEVICE_TIME_MODULUS_US * 1e-6) <= (h1 - h0) + 1e-3
            for _ in range(30):  # a slow loop: one command every 10 ms
                time.sleep(0.01)
                drv.exchange(0.0)
        rc, err = amp.stop()
    # the plant stepped on the wall clock (>= 0.3 s of it), not once per command (32)
    steps = int(err.split(" plant steps")[0].rsplit(" ", 1)[1])
    assert steps >= 280


def test_injected_faults_over_a_real_link_are_survived_and_counted(firmware):
    inject = "drop=0.05,corrupt=0.05,duplicate=0.05,seed=3"
    with SimAmp("--serve", "serial", "--watchdog-ms", "1000", "--inject", inject, firmware=firmware) as amp:
        t = amp.transport("serial")
        with AmplifierDriver(t, rate_hz=1000.0, telemetry_timeout_s=2.0,
                             exchange_timeout_s=0.005, reply_timeout_s=0.05) as drv:
            drv.connect()
            drv.enable()
            fresh = sum(drv.exchange(0.01).fresh for _ in range(600))
            stats = drv.stats
            assert stats.missing == 600 - fresh > 0  # dropped or corrupted replies
            assert t.rx_rejected > 0 and t.rejected_reasons.get("crc", 0) > 0
            assert stats.duplicates > 0
        amp.stop()


def test_injected_delay_shows_in_the_round_trip(firmware):
    with SimAmp("--serve", "socketcand", "--watchdog-ms", "1000", "--inject", "delay_ms=3", firmware=firmware) as amp:
        with AmplifierDriver(amp.transport("socketcand"), rate_hz=1000.0,
                             telemetry_timeout_s=2.0, exchange_timeout_s=1.0) as drv:
            drv.connect()
            drv.enable()
            rtt = []
            for _ in range(20):
                t0 = time.perf_counter()
                assert drv.exchange(0.0).fresh
                rtt.append(time.perf_counter() - t0)
        amp.stop()
    assert min(rtt) >= 3e-3  # every reply held 3 ms


def test_amplifier_that_stops_answering_is_detected_and_left_torque_free(firmware):
    # the host's default timeout (3 periods, 3 ms); the amplifier's watchdog 1 s, so that a
    # host stall before the mute (seen here: 8 ms on the loaded VM) does not fault it first
    with SimAmp("--serve", "serial", "--inject", "mute_after_s=0.05", "--watchdog-ms", "1000",
                firmware=firmware) as amp:
        with AmplifierDriver(amp.transport("serial"), rate_hz=1000.0) as drv:
            drv.connect()
            drv.enable()
            # a host stall > 5 ms before the mute (this VM under load) trips the watchdog
            # first: the same loss seen from the amplifier, torque-free the same way
            with pytest.raises((LinkTimeoutError, WatchdogFaultError)) as e:
                for _ in range(5000):  # lockstep: device time 50 ms after 50 commands
                    drv.exchange(0.01)
            if isinstance(e.value, LinkTimeoutError):
                assert str(e.value).endswith("(limit 3.0 ms = 3 periods); DISABLE sent")
            assert drv.stats.commands < 1000
        time.sleep(1.2)  # past the amplifier's 1 s watchdog
        rc, err = amp.stop()
    # muted, it cannot hear the DISABLE: its watchdog removed the torque (had a VM stall
    # made the host give up before the mute, the DISABLE did it; torque-free either way)
    assert "torque free: True" in err
    assert "1 watchdog trips" in err or drv.stats.commands < 50


def test_sim_amp_stops_cleanly_on_sigterm_while_enabled(firmware):
    with SimAmp("--serve", "serial", "--watchdog-ms", "1000", firmware=firmware) as amp:
        with AmplifierDriver(amp.transport("serial"), rate_hz=1000.0, telemetry_timeout_s=2.0,
                             exchange_timeout_s=1.0) as drv:
            drv.connect()
            drv.enable()
            drv.exchange(0.05)
            rc, err = amp.stop()  # the amplifier process goes away under torque
            assert rc == 0 and "sim-amp: stopped, torque free: True" in err
            with pytest.raises(DriverError) as e:
                for _ in range(5):
                    drv.exchange(0.05)
            assert str(e.value) == (
                f"serial {amp.address}: the device is gone (write: I/O error): unplugged, or "
                "the process serving it ended")


def test_old_protocol_device_is_refused_nothing_enabled(firmware):
    with SimAmp("--serve", "serial", "--protocol-major", "0", firmware=firmware) as amp:
        drv = AmplifierDriver(amp.transport("serial"), rate_hz=1000.0)
        with pytest.raises(IncompatibleDeviceError) as e:
            drv.connect()
        drv.close()
        rc, err = amp.stop()
    assert str(e.value) == (
        f"amplifier node 1 on serial {amp.address} refused: device speaks protocol 0.0, this "
        "host speaks 1.0: major versions differ, so message layouts differ; update the device "
        "firmware")
    assert "torque free: True" in err and " 0 plant steps" in err


def test_device_answering_garbage_is_one_clear_message():
    with SimAmp("--serve", "serial", "--garbage") as amp:
        drv = AmplifierDriver(amp.transport("serial"), rate_hz=1000.0, reply_timeout_s=0.1)
        with pytest.raises(LinkTimeoutError) as e:
            drv.connect()
        drv.close()
        amp.stop()
    msg = str(e.value)
    assert msg.startswith(f"amplifier node 1 on serial {amp.address}: no IDENTITY within 0.1 s "
                          "(3 requests); ")
    assert msg.endswith("frames arrived but did not decode: wrong baud rate, or not an amplifier "
                        "speaking this protocol?")


def test_slcan_adapter_on_a_bus_of_another_bitrate_is_one_clear_message():
    with SimAmp("--serve", "slcan", "--bitrate", "500000") as amp:
        drv = AmplifierDriver(amp.transport("slcan"), rate_hz=1000.0, reply_timeout_s=0.1)
        with pytest.raises(LinkTimeoutError) as e:
            drv.connect()
        drv.close()
        rc, err = amp.stop()
    assert str(e.value) == (
        f"amplifier node 1 on CAN slcan {amp.address}: no IDENTITY within 0.1 s (3 requests); "
        "is it powered and connected, is node_id right, does the bitrate match the bus?")
    assert "torque free: True" in err and " 0 frames in" in err


def test_sim_amp_cli_errors_and_self_test():
    r = subprocess.run([sys.executable, "-m", "tools.main", "sim-amp", "--serve", "serial",
                        "--inject", "bogus=1"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert (r.returncode, r.stdout) == (2, ""), r.stderr
    assert r.stderr.startswith("error: --inject: unknown key 'bogus' (known: corrupt, "), r.stderr
    r = subprocess.run([sys.executable, "-m", "tools.main", "sim-amp", "--serve", "serial",
                        "--watchdog-ms", "0.05"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert (r.returncode, r.stderr) == (2, (
        "error: --watchdog-ms: must be 0 (default: max(3 periods, 5 ms)) or within the "
        "protocol's 0.1 .. 1000 ms, got 0.05\n"))
    # (a 1 s watchdog: the self-test measures the exchange, and a loaded VM stalls for 20 ms)
    r = subprocess.run([sys.executable, "-m", "tools.main", "sim-amp", "--serve", "virtual",
                        "--self-test-cycles", "500", "--watchdog-ms", "1000"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert (r.returncode, r.stdout) == (0, "virtual:hil-sim-self-test\n"), r.stderr
    assert "500 lockstep exchanges" in r.stderr and "torque free: True" in r.stderr, r.stderr


def _vcan0_missing() -> str:
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN (no SocketCAN)"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return f"the kernel has no SocketCAN ({exc.strerror})"
    if not os.path.exists("/sys/class/net/vcan0"):
        return "no vcan0 interface (ip link add dev vcan0 type vcan)"
    return ""


@pytest.mark.skipif(bool(_vcan0_missing()), reason=_vcan0_missing() or "vcan0 present")
def test_vcan0_end_to_end(reference_counts):
    with SimAmp("--serve", "can", "--interface", "socketcan", "--channel", "vcan0",
                "--watchdog-ms", "1000", "--seed", "4") as amp:
        t = CanTransport(1, interface="socketcan", channel="vcan0")
        with AmplifierDriver(t, rate_hz=1000.0, telemetry_timeout_s=2.0) as drv:
            assert run_counts(drv, torque_profile(400)) == reference_counts
        amp.stop()


def test_unreachable_socketcand_link_names_the_address():
    from hil.drivers.link_config import LinkConfig

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    link = LinkConfig.model_validate(
        {"kind": "can", "can": {"interface": "socketcand", "channel": "can0",
                                "options": {"host": "127.0.0.1", "port": port}}})
    with pytest.raises(DriverError) as e:
        AmplifierDriver.from_link(link)
    assert str(e.value) == f"socketcand server 127.0.0.1:{port} is unreachable: Connection refused"

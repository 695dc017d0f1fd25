"""``hil info``, ``hil params`` and ``hil fault-reset`` end to end: against ``hil sim-amp``
in its own process over slcan (pty) and socketcand (TCP), and against the simulated
amplifier in this process (python-can virtual bus)."""

from __future__ import annotations

import json
import time
import tomllib
from pathlib import Path

import pytest
import tomli_w

from firmware_protocol.enums import DeviceState, FaultCode, ParamId
from hil.drivers.amplifier import AmplifierDriver
from hil.errors import AmplifierFaultError, UsageError
from hil.jobs import device as D
from hil.jobs import params as P
from hil.runtime.simamp import SimAmpProcess
from tools.main import main

ROOT = Path(__file__).resolve().parent.parent
SCHED = ROOT / "tests" / "data" / "scheduler-lenient.toml"
SAFETY = ROOT / "tests" / "data" / "safety-lenient-link.toml"
RATE = 1000.0


def hil(*argv) -> int:
    return main([str(a) for a in argv])


def write_link(amp: SimAmpProcess, path: Path) -> Path:
    """The sim-amp's link as a configs/links-style TOML file the tools read. Host timeouts
    of 0.5 s: a shared 2-core CI machine stalls a process for tens of ms, and a strict
    3-period timeout is the real bench's, not this test's subject."""
    data = amp.link.model_dump(exclude_none=True)
    data["telemetry_timeout_periods"] = 500.0
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


@pytest.fixture(scope="module", params=["slcan", "socketcand"])
def sim_link(request, tmp_path_factory):
    # lockstep: the plant moves one period per command, so a loaded machine changes only
    # the timing, not the physics (the watchdog and the heartbeat run on the wall clock)
    with SimAmpProcess(request.param, rate_hz=RATE, time_mode="lockstep",
                       sample="sponges") as amp:
        yield write_link(amp, tmp_path_factory.mktemp(request.param) / "link.toml")


@pytest.fixture(params=["slcan", "socketcand"])
def fresh_link(request, tmp_path):
    """A sim-amp of its own (lockstep, as above): a test that runs a capture starts from
    the finger at rest, wherever an earlier test's run left it."""
    with SimAmpProcess(request.param, rate_hz=RATE, time_mode="lockstep",
                       sample="sponges") as amp:
        yield write_link(amp, tmp_path / "link.toml")


def info_json(link, capsys) -> dict:
    capsys.readouterr()
    assert hil("info", "--link", link, "--json") == 0
    return json.loads(capsys.readouterr().out)


def params_of(path: Path) -> dict:
    return tomllib.loads(path.read_text())["params"]


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_info_over_a_separate_process(sim_link, capsys):
    info = info_json(sim_link, capsys)
    assert info["identity"]["vendor_id"] == 0x4D54 and info["identity"]["product_id"] == 0x4018
    assert info["identity"]["protocol"] == "1.0" and info["identity"]["firmware"] == "1.0"
    assert info["node_id"] == 1 and info["state"] == "DISABLED" and info["fault"] is None
    assert info["heartbeat"] is True
    h = info["link_health"]
    # 50 IDENTITY round trips, none lost (a loopback link to a process of this machine)
    assert h["requests"] == 50 and h["answered"] == 50 and h["lost"] == 0, h
    assert 0 < h["rtt_median_ms"] <= h["rtt_max_ms"] < 500, h
    # every device parameter; the simulation-only SIM_* ones (ids >= 0x20) are not listed
    assert set(info["params"]) == {p.name for p in P.PARAMS.values() if int(p.id) < 0x20}
    assert hil("info", "--link", sim_link) == 0
    out = capsys.readouterr().out
    assert "state: DISABLED" in out and "latched fault: none" in out and "50/50" in out


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_params_round_trip_over_a_separate_process(sim_link, tmp_path, capsys):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    assert hil("params", "dump", "--link", sim_link, "-o", a) == 0
    before = params_of(a)
    assert before["watchdog_timeout_us"] == 5000 and before["heartbeat_period_ms"] == 100
    assert hil("params", "set", "torque_limit_nm=0.8", "watchdog_timeout_us=2000",
               "heartbeat_period_ms=50", "--link", sim_link) == 0
    capsys.readouterr()
    assert hil("params", "get", "torque_limit_nm", "watchdog_timeout_us", "heartbeat_period_ms",
               "--link", sim_link, "--json") == 0
    assert json.loads(capsys.readouterr().out) == {
        "torque_limit_nm": 0.8, "watchdog_timeout_us": 2000, "heartbeat_period_ms": 50}
    # out of range: refused before anything is sent, one line, exit 2
    assert hil("params", "set", "torque_limit_nm=7", "--link", sim_link) == 2
    err = capsys.readouterr().err
    assert err.strip() == "error: torque_limit_nm = 7.0 is out of range 0..6.5535 Nm"
    assert hil("params", "set", "vendor_id=1", "--link", sim_link) == 2
    assert "read-only" in capsys.readouterr().err
    assert hil("params", "restore", a, "--link", sim_link) == 0
    out = capsys.readouterr().out
    # control_period_us is the fourth writable parameter that already equals the file
    assert "3 written, 4 already equal" in out and "equals the file" in out
    assert hil("params", "dump", "--link", sim_link, "-o", b) == 0
    assert params_of(b) == before
    assert tomllib.loads(b.read_text())["identity"] == tomllib.loads(a.read_text())["identity"]
    # a dump of another kind of device is refused, nothing written
    other = tomllib.loads(a.read_text())
    other["identity"]["product_id"] = 0x1234
    other["params"]["torque_limit_nm"] = 0.5
    (tmp_path / "other.toml").write_text(tomli_w.dumps(other))
    assert hil("params", "restore", tmp_path / "other.toml", "--link", sim_link) == 2
    assert "another device: product_id 4660 in the file, 16408" in capsys.readouterr().err


def _fault_by_watchdog(link_path: Path) -> None:
    """Enable, then send nothing: the amplifier's watchdog latches WATCHDOG_TIMEOUT."""
    drv = AmplifierDriver.from_link(link_path, rate_hz=RATE)
    try:
        drv.connect()
        # wherever an earlier run left the finger, no POSITION_LIMIT before the watchdog
        drv.write_param(ParamId.POSITION_LIMIT_MIN_COUNTS, -10**9)
        drv.write_param(ParamId.POSITION_LIMIT_MAX_COUNTS, 10**9)
        try:
            drv.enable()
        except AmplifierFaultError:
            pass  # a stall of this process past the 5 ms watchdog inside enable: the same
        deadline = time.monotonic() + 10.0
        while drv.state != DeviceState.FAULT and time.monotonic() < deadline:
            drv.read_heartbeat(0.2)
        assert drv.state == DeviceState.FAULT and drv.fault_code == FaultCode.WATCHDOG_TIMEOUT
    finally:
        drv.close()


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_fault_reset_after_a_watchdog_fault_then_capture_succeeds(fresh_link, tmp_path, capsys):
    sim_link = fresh_link
    _fault_by_watchdog(sim_link)
    info = info_json(sim_link, capsys)
    assert info["state"] == "FAULT" and info["fault"]["name"] == "WATCHDOG_TIMEOUT"
    assert info["fault"]["latched"] is True
    cap = ["capture", "position", "--link", sim_link, "--rate-hz", RATE, "--duration-s", 1,
           "--scheduler", SCHED, "--safety", SAFETY, "--watchdog-ms", 500]
    # the latched fault stops every run until it is cleared (issue 11's finding)
    assert hil(*cap, "-o", tmp_path / "refused.mcap") == 1
    out = capsys.readouterr().out
    assert "(stop: amplifier_fault)" in out and "faulted: watchdog timeout" in out
    assert "clear the latched fault with 'hil fault-reset --link" in out
    assert hil("fault-reset", "--link", sim_link) == 0
    out = capsys.readouterr().out
    assert "latched fault WATCHDOG_TIMEOUT: watchdog timeout" in out
    assert "cleared: state DISABLED" in out
    assert info_json(sim_link, capsys)["state"] == "DISABLED"
    assert hil(*cap, "-o", tmp_path / "a.mcap") == 0
    out = capsys.readouterr().out
    assert "captured 1000 samples" in out and "(stop: completed)" in out
    # the link-health line after a link run
    assert "\nlink: fresh " in out and " of 1000 ticks, missing " in out
    # and a second reset finds nothing to clear
    assert hil("fault-reset", "--link", sim_link) == 0
    assert "no latched fault (state DISABLED); nothing sent" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_clear_faults_flag_clears_a_watchdog_fault_before_the_run(fresh_link, tmp_path, capsys):
    _fault_by_watchdog(fresh_link)
    cap = ["capture", "position", "--link", fresh_link, "--rate-hz", RATE, "--duration-s", 1,
           "--scheduler", SCHED, "--safety", SAFETY, "--watchdog-ms", 500]
    capsys.readouterr()
    assert hil(*cap, "--clear-faults", "-o", tmp_path / "b.mcap") == 0
    out = capsys.readouterr()
    assert "captured 1000 samples" in out.out and "(stop: completed)" in out.out
    assert "cleared the amplifier's latched fault WATCHDOG_TIMEOUT before the run" in out.err
    # the in-process simulated bench has no amplifier to clear
    assert hil("capture", "position", "--sample", "balloons", "--clear-faults",
               "-o", tmp_path / "c.mcap") == 2
    assert "--clear-faults: the in-process simulated bench has no amplifier" in \
        capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_fault_reset_refused_while_the_cause_persists(sim_link, capsys):
    """A position limit above the finger: POSITION_LIMIT at once on ENABLE; FAULT_RESET is
    refused while the finger is outside the limit, accepted once the limit is restored."""
    drv = AmplifierDriver.from_link(sim_link, rate_hz=RATE)
    try:
        drv.connect()
        count = drv.telemetry.encoder_count  # where the finger rests now
    finally:
        drv.close()
    # a 1 s watchdog: a stall of this process must not trip WATCHDOG_TIMEOUT first
    assert hil("params", "set", f"position_limit_min_counts={count + 2000}",
               "watchdog_timeout_us=1000000", "--link", sim_link) == 0
    drv = AmplifierDriver.from_link(sim_link, rate_hz=RATE)
    try:
        drv.connect()
        with pytest.raises(AmplifierFaultError, match="position limit"):
            drv.enable()
            for _ in range(1000):
                drv.exchange(0.0)
    finally:
        drv.close()
    capsys.readouterr()
    assert hil("fault-reset", "--link", sim_link) == 1
    cap = capsys.readouterr()
    assert "latched fault POSITION_LIMIT" in cap.out
    assert cap.err.startswith("error: fault not cleared, its cause persists: ")
    assert info_json(sim_link, capsys)["state"] == "FAULT"
    # parameters are writable in FAULT (only ENABLED refuses): put the limit back
    assert hil("params", "set", f"position_limit_min_counts={count - 2000}",
               "--link", sim_link) == 0
    assert hil("fault-reset", "--link", sim_link) == 0
    assert "cleared: state DISABLED" in capsys.readouterr().out


# ------------------------------------------------------------- in this process

@pytest.fixture
def inproc():
    from hil.drivers.link_config import load_link
    from hil.sim.inprocess import InProcessAmplifier

    with InProcessAmplifier(sample="sponges", rate_hz=RATE) as sim:
        # a generous exchange timeout: a loaded CI machine may stall this process for ms
        drv = sim.driver(rate_hz=RATE, exchange_timeout_s=0.5, telemetry_timeout_s=1.0)
        try:
            yield D.Device(drv, load_link("virtual"), "in-process", sim)
        finally:
            drv.close()


def test_params_round_trip_in_process(inproc):
    dump = P.dump_params(inproc)
    assert dump["params"]["watchdog_timeout_us"] == 5000
    text = P.dump_toml(dump)
    assert tomllib.loads(text) == dump  # the TOML holds exactly the values read
    got = P.set_params(inproc, {"torque_limit_nm": "0.25", "telemetry_divider": 2})
    assert got == {"torque_limit_nm": 0.25, "telemetry_divider": 2}
    assert inproc.sim.amp.params[ParamId.TORQUE_LIMIT_NM] == 0.25  # the amplifier holds it
    out = P.restore_params(inproc, tomllib.loads(text))
    assert out.written == {"torque_limit_nm": dump["params"]["torque_limit_nm"],
                           "telemetry_divider": 1}
    assert P.dump_params(inproc)["params"] == dump["params"]


def test_params_refused_while_enabled_in_process(inproc):
    drv = inproc.driver
    drv.configure_watchdog(1.0)
    drv.connect()
    drv.enable()
    with pytest.raises(UsageError, match="is ENABLED .* parameters are written only while"):
        P.set_params(inproc, {"torque_limit_nm": 0.5})
    assert inproc.sim.amp.params[ParamId.TORQUE_LIMIT_NM] != 0.5
    drv.disable()
    assert P.set_params(inproc, {"torque_limit_nm": 0.5}) == {"torque_limit_nm": 0.5}


def test_fault_reset_after_a_watchdog_fault_in_process(inproc):
    drv = inproc.driver
    drv.configure_watchdog(0.002)
    drv.connect()
    drv.enable()
    time.sleep(0.01)  # no command for 5 watchdog periods
    out0 = D.clear_faults(inproc)
    assert out0.before["state"] == "FAULT" and out0.before["fault"]["name"] == "WATCHDOG_TIMEOUT"
    assert out0.cleared and out0.after["state"] == "DISABLED"
    assert inproc.sim.amp.state == DeviceState.DISABLED
    # the next run enables and exchanges
    drv.configure_watchdog(1.0)
    drv.enable()
    for _ in range(10):
        assert drv.exchange(0.0).fresh
    drv.disable()


def test_info_and_verbose_logging_in_process(capsys):
    assert hil("info", "--link", "virtual", "--json") == 0
    cap = capsys.readouterr()
    info = json.loads(cap.out)
    assert info["state"] == "DISABLED" and info["link_health"]["lost"] == 0
    assert cap.err == ""  # quiet by default
    for argv in (("-v", "info", "--link", "virtual"), ("info", "--link", "virtual", "-v")):
        assert hil(*argv) == 0
        err = capsys.readouterr().err
        assert "INFO hil.drivers.amplifier: amplifier node 1 on CAN virtual" in err, err
        assert "DEBUG" not in err
    assert hil("info", "-vv", "--link", "virtual") == 0
    assert "INFO hil.drivers.amplifier" in capsys.readouterr().err

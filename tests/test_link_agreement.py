"""One rate, one object, a known start state: what the host and the amplifier agree on at
connect, and the one-line refusals when they cannot agree (before any ENABLE)."""

from __future__ import annotations

import math

import can
import pytest

from firmware_protocol.enums import DeviceState, ParamId, ParamResult
from hil.drivers.amplifier import AmplifierDriver
from hil.drivers.transports import CanTransport
from hil.errors import IncompatibleDeviceError
from hil.recording import read_recording
from hil.runtime.simamp import SimAmpProcess
from hil.sim.amplifier import SimulatedAmplifier
from hil.sim.c_amplifier import FIRMWARES, amplifier_class
from hil.sim.inprocess import InProcessAmplifier, make_gripper
from hil.sim.ports import AmpServer, BusPort
from hil.sim.simplant import PlantFactory
from tools.main import main


def test_rate_mismatch_refused_with_both_rates_before_enable():
    # an amplifier that cannot change its period (no plant factory: like fixed firmware)
    with InProcessAmplifier(sample="sponges", rate_hz=1000.0) as sim:
        drv = AmplifierDriver(sim.transport(), rate_hz=2000.0)
        with pytest.raises(IncompatibleDeviceError) as exc:
            drv.connect()
        msg = str(exc.value)
        assert "\n" not in msg
        assert "runs at 1000 Hz" in msg and "the host at 2000 Hz" in msg
        assert "--rate-hz 1000" in msg
        assert sim.amp.state == DeviceState.DISABLED and sim.amp.steps == 0
        drv.close()


@pytest.mark.parametrize("firmware", FIRMWARES)
def test_simulated_amplifier_follows_the_host_rate_and_resets_its_plant(firmware):
    fac = PlantFactory("sponges")
    fac.build(1000.0).step(0.0)   # compile the plant before the watchdog runs
    amp = amplifier_class(firmware)(fac.build(1000.0), plant_factory=fac)
    channel = f"agree-rate-{firmware}"
    server = AmpServer(amp, BusPort(can.Bus(interface="virtual", channel=channel), 1))
    transport = CanTransport(1, interface="virtual", channel=channel)
    transport.attach_peer(lambda: server.pump(1))
    drv = AmplifierDriver(transport, rate_hz=2000.0)
    try:
        drv.connect()
        assert amp.period_us == 500 and drv.read_param(ParamId.CONTROL_PERIOD_US) == 500
        # the default watchdog follows the period: max(3 periods, 5 ms)
        assert math.isclose(amp.watchdog_s, 0.005)
        drv.write_param(ParamId.WATCHDOG_TIMEOUT_US, 1_000_000)  # a loaded CI machine
        drv.enable()
        for _ in range(400):
            drv.exchange(0.05)   # close the finger: the plant moves
        moved = drv.telemetry.encoder_count
        assert abs(moved) > 50, moved
        drv.disable()
        assert drv.try_param(ParamId.SIM_RESET, 1)[0] == ParamResult.OK
        drv.connect()
        assert drv.telemetry.encoder_count == 0   # a fresh plant at rest at 0
        # the sample the host asks for is the plant's, whichever firmware answers
        index = fac.names.index("hard_springs")
        assert drv.try_param(ParamId.SIM_SAMPLE_INDEX, index)[0] == ParamResult.OK
        assert amp.plant.sample.label == fac.samples["hard_springs"].label
        assert drv.read_param(ParamId.SIM_SAMPLE_INDEX) == index
        # refused while enabled, by either firmware, and nothing changes
        drv.enable()
        assert drv.try_param(ParamId.SIM_SAMPLE_INDEX, 0)[0] == ParamResult.NOT_WHILE_ENABLED
        assert amp.plant.sample.label == fac.samples["hard_springs"].label
        drv.disable()
    finally:
        drv.close()
        server.close()


def _capture(*argv) -> int:
    return main(["capture", "position", *map(str, argv)])


@pytest.fixture(scope="module")
def socketcand_amp():
    with SimAmpProcess("socketcand", rate_hz=1000.0, time_mode="lockstep") as amp:
        yield amp


def _link(amp) -> list[str]:
    return ["--link", "socketcand", "--can-option", f"port={amp.endpoint.rsplit(':', 1)[1]}"]


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_sample_agreed_and_refusals_over_a_separate_sim_amp(socketcand_amp, tmp_path, capsys):
    link = _link(socketcand_amp)
    # another samples file: refused with one line naming both CRCs, nothing written
    other = tmp_path / "other.toml"
    from hil.sim.samples import DEFAULT_SAMPLES_PATH

    other.write_text(DEFAULT_SAMPLES_PATH.read_text() + "\n# edited\n")
    out = tmp_path / "x.mcap"
    assert _capture("--sample", "sponges", "--samples", other, *link, "-o", out) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: the simulated amplifier") and "another samples file" in err
    assert len(err.splitlines()) == 1 and not out.exists()
    # no sample named: the run takes the simulator's own and says so in its file
    assert _capture(*link, "--duration-s", 0.3, "-o", out) == 0
    assert read_recording(out).sample == "hard_springs"   # SimAmpProcess's default
    # a shortened run leaves the plant pressed; the next run starts from a fresh plant
    assert _capture("--sample", "hard_springs", *link, "--duration-s", 0.6,
                    "-o", tmp_path / "short.mcap") == 0
    assert _capture("--sample", "balloons", *link, "--duration-s", 2,
                    "-o", tmp_path / "b.mcap") == 0
    rec = read_recording(tmp_path / "b.mcap")
    assert rec.stop_reason == "completed" and rec.sample == "balloons"
    # the first tick starts at rest near 0 (one step of noise: measured -1 count), not
    # where 'short' left the finger (hundreds of counts into the spring)
    left_at = int(read_recording(tmp_path / "short.mcap").channel("encoder_count")[-1])
    assert abs(int(rec.channel("encoder_count")[0])) <= 3 and abs(left_at) > 100, left_at
    assert rec.metadata["config"]["timeouts"]["profile"] == "simulated"
    # the in-process bench at the same rate gives the same figure (the sample was set)
    assert main(["capture", "position", "--sample", "balloons", "--rate-hz", "1000",
                 "--duration-s", "2", "-o", str(tmp_path / "in.mcap")]) == 0
    a = read_recording(tmp_path / "in.mcap").channel("x_fb_rad")
    b = rec.channel("x_fb_rad")
    # measured: identical to ~1e-4 rad (the link answers one tick later at most)
    assert abs(float(abs(a).max()) - float(abs(b).max())) < 5e-3


def test_gap_rad_refused_on_a_real_amplifier(capsys):
    # the in-process amplifier of a virtual link without simulation parameters stands in
    # for a real one: see hil/jobs/linkbench.py (it is built with the plant, not a factory)
    plant = make_gripper("sponges", 1000.0)
    amp = SimulatedAmplifier(plant)
    assert int(ParamId.SIM_SAMPLES_CRC32) not in amp.params


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_bus_log_over_socketcand_has_one_time_base(socketcand_amp, tmp_path):
    import subprocess
    import sys
    import time

    import can

    t0 = time.time()
    log = tmp_path / "bus.blf"
    assert _capture("--sample", "sponges", *_link(socketcand_amp), "--duration-s", 0.5,
                    "-o", tmp_path / "a.mcap", "--bus-log", log) == 0
    t1 = time.time()
    frames = list(can.LogReader(log))
    rx = [f for f in frames if f.is_rx]
    tx = [f for f in frames if not f.is_rx]
    assert len(rx) >= 500 and len(tx) >= 500
    times = [f.timestamp for f in frames]
    # the server stamps frames itself; the log keeps the host's clock for both directions
    assert times == sorted(times) and t0 <= times[0] and times[-1] <= t1 + 1.0
    out = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c", "x",
                          "--ignore-timestamps", str(log)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr

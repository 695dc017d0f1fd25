"""End to end on the in-process simulated bench: capture A and B, replay on C, report.

The tools are run through the real ``hil`` entry point (tools.main.main). Figures they
report are checked against the lead's independent direct-simulation runner
(hil.experiments.trial.run_direct), against a recomputation from the file, and the
file is opened with the mcap library alone.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from hil.control.commands import paper_position_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.experiments.trial import run_direct
from hil.recording import read_recording
from hil.recording.analysis import rmse_summary
from hil.runtime.config import load_safety_config
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples
from tools.main import main

RATE = 1000.0
A, B, C = "balloons", "vinyl_balls", "sponges"


def hil(*argv: str) -> int:
    return main([str(a) for a in argv])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("e2e")
    common = ["--rate-hz", RATE, "--duration-s", 10]
    assert hil("capture", "position", "--sample", A, "--seed", 1, *common, "-o", d / "a.mcap") == 0
    assert hil("capture", "position", "--sample", B, "--seed", 2, *common, "-o", d / "b.mcap") == 0
    assert hil("replay", d / "a.mcap", "--sample", C, "--seed", 3, "-o", d / "mrs.mcap") == 0
    assert hil("replay", d / "a.mcap", d / "b.mcap", "--sample", C, "--seed", 3,
               "-o", d / "adaptive.mcap") == 0
    return d


def _direct(sample: str, seed: int, mode: ControlMode, **kw):
    """The same trial through the compiled direct runner, independently of the tools."""
    gains = load_gains()
    ctrl = Controller(gains, RATE, mode, **kw)
    grip = SimulatedGripper(load_plant_config(), load_samples()[sample], 1.0 / RATE, seed)
    return run_direct(ctrl, grip, reference_position_rad=paper_position_command(RATE, 10.0))


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_rmse_in_files_equals_the_runtime_figure(runs):
    cmd = paper_position_command(RATE, 10.0)
    ta = _direct(A, 1, ControlMode.POSITION, position_cmd_rad=cmd)
    tb = _direct(B, 2, ControlMode.POSITION, position_cmd_rad=cmd)
    tm = _direct(C, 3, ControlMode.MRS, demo_a=ta.demonstration("position"))
    tp = _direct(C, 3, ControlMode.ADAPTIVE, demo_a=ta.demonstration("position"),
                 demo_b=tb.demonstration("position"))
    for name, trial in (("a", ta), ("b", tb), ("mrs", tm), ("adaptive", tp)):
        rec = read_recording(runs / f"{name}.mcap")
        stored = rec.summary
        from_file = rmse_summary(rec.samples, "position")
        # bit for bit: the tools, the file and the direct runner agree
        assert stored["rmse_measured"] == from_file["rmse_measured"] \
            == trial.rmse_position_measured_rad, name
        assert stored["rmse_true"] == from_file["rmse_true"] == trial.rmse_position_true_rad
        assert rec.stop_reason == "completed" and rec.n_samples == 10_000
    # the paper's result, in the simulator: adaptation beats MRS on a third object
    mrs = read_recording(runs / "mrs.mcap").summary["rmse_measured"]
    adaptive = read_recording(runs / "adaptive.mcap").summary["rmse_measured"]
    assert adaptive < 0.25 * mrs, (mrs, adaptive)
    alpha = read_recording(runs / "adaptive.mcap").channel("alpha_a")
    assert 0.2 < float(np.mean(alpha)) < 0.9   # C lies between A and B


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_files_are_self_describing_and_open_with_the_mcap_reader(runs):
    with (runs / "adaptive.mcap").open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/hil/meta", "/hil/samples", "/hil/plot", "/hil/stop"}
        meta = next(json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/hil/meta"]))
        stop = next(json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/hil/stop"]))
    assert meta["kind"] == "run" and meta["mode"] == "adaptive" and meta["rate_hz"] == RATE
    assert meta["sample"] == C and meta["link"] == "sim-direct" and meta["simulated"] is True
    assert [d["sample"] for d in meta["demonstrations"]] == [A, B]
    assert meta["gains"]["position"]["k_pos_per_s2"] == load_gains().position.k_pos_per_s2
    assert meta["filters_hz"]["feedback_lowpass"] == load_gains().feedback.lowpass_hz
    assert meta["config"]["sample"]["name"] == C
    assert meta["config"]["safety"]["limits"]["force_limit_nm"] == \
        load_safety_config().limits.force_limit_nm
    assert meta["config"]["plant"]["contact_gap_rad"] == load_plant_config().plant.contact_gap_rad
    units = {c["name"]: c["unit"] for c in meta["channels"]}
    assert units["x_fb_rad"] == "rad" and units["est_k"] == "N m/rad"
    assert units["true_force_nm"] == "N m" and units["ref_position_rad"] == "rad"
    assert stop["stop_reason"] == "completed" and stop["summary"]["quantity"] == "position"


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_report_prints_summary_and_writes_figures(runs, capsys, tmp_path):
    assert hil("report", runs / "mrs.mcap", runs / "adaptive.mcap", "--figures", tmp_path) == 0
    out = capsys.readouterr().out
    mrs = read_recording(runs / "mrs.mcap").summary
    assert f"RMSE position vs the original command: {mrs['rmse_measured']:.5f} rad" in out
    assert out.count("(identical)") == 2
    for stem in ("mrs", "adaptive"):
        for kind in ("response", "alpha", "estimates"):
            png = (tmp_path / f"{stem}-{kind}.png").read_bytes()
            assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    # its own figures of the same recording are rewritten; anything else needs --force
    assert hil("report", runs / "mrs.mcap", "--figures", tmp_path) == 0
    (tmp_path / "mrs-response.png").write_bytes(b"someone else's")
    capsys.readouterr()
    assert hil("report", runs / "mrs.mcap", "--figures", tmp_path) == 2
    assert "mrs-response.png already exists; pass --force" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_force_demonstrations_end_to_end(tmp_path, capsys):
    from hil.control.commands import paper_force_command

    d = tmp_path
    common = ["--rate-hz", RATE, "--duration-s", 10]
    assert hil("capture", "force", "--sample", "balloons", "--seed", 1, *common,
               "-o", d / "a.mcap") == 0
    assert hil("capture", "force", "--sample", "hard_springs", "--seed", 2, *common,
               "-o", d / "b.mcap") == 0
    assert hil("replay", d / "a.mcap", "--sample", "vinyl_balls", "--seed", 3,
               "-o", d / "mrs.mcap") == 0
    assert hil("replay", d / "a.mcap", d / "b.mcap", "--sample", "vinyl_balls", "--seed", 3,
               "-o", d / "adaptive.mcap") == 0
    cmd = paper_force_command(RATE, 10.0)
    gains = load_gains()

    def direct(sample, seed, mode, **kw):
        grip = SimulatedGripper(load_plant_config(), load_samples()[sample], 1.0 / RATE, seed)
        return run_direct(Controller(gains, RATE, mode, **kw), grip, reference_force_nm=cmd)

    ta = direct("balloons", 1, ControlMode.FORCE, force_cmd_nm=cmd)
    tb = direct("hard_springs", 2, ControlMode.FORCE, force_cmd_nm=cmd)
    tp = direct("vinyl_balls", 3, ControlMode.ADAPTIVE, demo_a=ta.demonstration("force"),
                demo_b=tb.demonstration("force"))
    ad = read_recording(d / "adaptive.mcap")
    assert ad.summary["quantity"] == "force" and ad.summary["unit"] == "N m"
    assert ad.summary["rmse_measured"] == rmse_summary(ad.samples, "force")["rmse_measured"] \
        == tp.rmse_force_measured_nm
    assert ad.summary["rmse_true"] == tp.rmse_force_true_nm
    mrs = read_recording(d / "mrs.mcap").summary["rmse_measured"]
    assert ad.summary["rmse_measured"] < 0.25 * mrs
    capsys.readouterr()
    assert hil("report", d / "adaptive.mcap", "--no-figures") == 0
    assert "RMSE force vs the original command" in capsys.readouterr().out

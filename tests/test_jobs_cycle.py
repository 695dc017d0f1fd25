"""``hil demo --cycle`` / ``hil capture --cycle``: grasp-cycle demonstrations through the
same files as the continuous ones, MRS and adaptive replays (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest

from hil.control.commands import GraspCycle
from hil.errors import UsageError
from hil.jobs.demo import run_demo
from hil.jobs.jobs import BenchSpec, capture, demo_cycle, replay
from hil.jobs.simbench import ZeroSettings
from hil.recording import read_recording
from tools.main import main


def _grasps(samples, rate_hz):
    d = np.diff(np.r_[0, samples["true_in_contact"] > 0.5, 0].astype(int))
    on, off = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [(a, b) for a, b in zip(on, off, strict=True) if (b - a) / rate_hz >= 0.1]


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_demo_cycle_records_and_replays_cycles_through_the_files(tmp_path):
    res = run_demo(tmp_path, a="balloons", b="vinyl_balls", c="sponges", rate_hz=2000.0,
                   duration_s=10.0, progress=False, cycle=True, figures=False, estimator="contact")
    assert set(res.outcomes) == {"A", "B", "mrs-a", "mrs-b", "adaptive"}
    demo = read_recording(tmp_path / "demo-a.mcap")
    assert demo_cycle(demo) == GraspCycle()
    assert demo.metadata["command"].startswith("grasp cycle")
    for name in ("demo-a", "demo-b", "mrs-a", "mrs-b", "adaptive"):
        rec = read_recording(tmp_path / f"{name}.mcap")
        assert rec.stop_reason == "completed"
        assert rec.metadata["config"]["plant"]["start_position_rad"] == -0.15
        s = rec.samples
        assert len(_grasps(s, 2000.0)) == 5, name                # five grasps in 10 s, from the file
        free = s["true_in_contact"] < 0.5
        assert np.all(s["true_force_nm"][free] == 0.0)
        # the free-space phases of the replay follow the demonstration's own free-space motion
        assert s["true_position_rad"][free].min() < -0.14
    # MRS on a stiffer C than A presses less: the cycle replay shows the familiar MRS error
    # (measured 0.181 / 0.213 rad at 2 kHz, seed 1; eq. (19) in continuous contact: about 0.17)
    assert 0.12 < res.rmse["mrs-a"]["rmse_true"] < 0.3
    assert 0.12 < res.rmse["mrs-b"]["rmse_true"] < 0.3
    # the adaptive replay of the same cycles: measured 0.018 rad with the contact estimator
    # (0.028 rad with the paper's window), 91% below the mean MRS
    assert res.rmse["adaptive"]["rmse_true"] < 0.05
    assert read_recording(tmp_path / "adaptive.mcap").metadata["mode"] == "adaptive"


def test_cycle_refusals(tmp_path):
    spec = BenchSpec(sample="balloons")
    with pytest.raises(UsageError, match="--zero and --cycle"):
        capture(tmp_path / "a.mcap", mode="position", spec=spec, cycle=GraspCycle(),
                zero_settings=ZeroSettings())
    with pytest.raises(UsageError, match="grasp cycles at 1000 Hz: below 1500 Hz"):
        capture(tmp_path / "a.mcap", mode="position", spec=spec, rate_hz=1000.0, cycle=GraspCycle())
    with pytest.raises(UsageError, match="--cycle runs on the in-process simulated bench only"):
        capture(tmp_path / "a.mcap", mode="position", spec=BenchSpec(link="virtual", sample="balloons"),
                cycle=GraspCycle())
    with pytest.raises(UsageError, match="--gap-rad and --cycle"):
        capture(tmp_path / "a.mcap", mode="position", spec=BenchSpec(sample="balloons", gap_rad=0.1),
                cycle=GraspCycle())


@pytest.mark.timeout(120)
def test_adaptive_replay_of_cycles_runs_and_mixed_pairs_are_refused(tmp_path, capsys):
    a = capture(tmp_path / "a.mcap", mode="force", spec=BenchSpec(sample="balloons", seed=1),
                rate_hz=2000.0, duration_s=1.0, cycle=GraspCycle(open_at_s=(0.0,)), progress=False)
    assert a.stop_reason == "completed"
    rec = read_recording(a.path)
    # the first grasp: approach under position control, hand-over at the touch, force control
    assert rec.samples["w_for"][0] == 0.0 and rec.samples["w_for"][-1] == 1.0
    b = capture(tmp_path / "b.mcap", mode="force", spec=BenchSpec(sample="wood_blocks", seed=2),
                rate_hz=2000.0, duration_s=1.0, cycle=GraspCycle(open_at_s=(0.0,)), progress=False)
    r = replay(tmp_path / "r.mcap", [a.path, b.path], spec=BenchSpec(sample="sponges", estimator="contact"))
    assert r.stop_reason == "completed"
    run = read_recording(r.path)
    assert run.metadata["cycle"]["open_at_s"] == [0.0]
    assert run.samples["true_position_rad"][0] == pytest.approx(-0.15, abs=1e-6)   # starts open
    # a cycle and a continuous demonstration do not make a pair: one line, exit 2
    c = capture(tmp_path / "c.mcap", mode="force", spec=BenchSpec(sample="wood_blocks", seed=3),
                rate_hz=2000.0, duration_s=1.0, progress=False)
    code = main(["replay", str(a.path), str(c.path), "--sample", "sponges", "-o", str(tmp_path / "r2.mcap")])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "were captured with different grasp cycles" in err and "Traceback" not in err

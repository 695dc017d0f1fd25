"""The force promise: the TRUE contact force (the simulator's ground truth) never passes
``force_limit_nm`` by more than 5%, whatever the command asks, including 0.3 s after a trip.

Every sample of Table 2, limits of 2 and 12 N m, on the in-process simulated bench and over
the python-can virtual link with the simulated amplifier (BenchRun: the host trips, sends
zero torque and DISABLE; the amplifier is then torque-free and the plant is stepped on
with no torque for 0.3 s, which is what a disabled amplifier gives a real finger).

Measured (2 kHz): worst true peak over all steps 0.995 x the limit (MRS step on wood blocks
at 12 N m); every ramp to 0.9 x the limit completes, peaking at 0.898-0.904 x the limit
(bench/bench_force_promise.py, figures at 1-4 kHz in docs/runtime.md).
"""

from __future__ import annotations

import pytest
from _safety_helpers import (
    AFTER_TRIP_S,
    LIMITS_NM,
    PROMISE,
    RATE,
    SAMPLES,
    over_link,
    ramp_reachable,
    safety,
    sim_direct,
)

from hil.control.config import load_gains
from hil.errors import SafetyTripError
from hil.jobs.simbench import SimDirectBench, ZeroSettings
from hil.runtime.supervisor import Trip
from hil.sim.plant import load_plant_config
from hil.sim.samples import load_samples


@pytest.mark.parametrize("limit_nm", LIMITS_NM)
@pytest.mark.parametrize("kind", ["force_step", "position_step", "mrs_step"])
def test_steps_never_press_past_the_limit_on_the_simulated_bench(kind, limit_nm):
    worst = []
    for sample in SAMPLES:
        reason, peak, detail = sim_direct(kind, sample, limit_nm)
        worst.append((peak / limit_nm, sample, reason))
        assert peak <= PROMISE * limit_nm, (sample, reason, detail, peak)
        assert reason in ("completed", "force_limit", "position_limit"), (sample, detail)
        # a run that pressed up to the limit does not report "completed"
        assert reason != "completed" or peak < 0.9 * limit_nm, (sample, peak)
    # measured: the worst sample reaches 0.97-1.00 x the limit (it did press to it)
    assert max(worst)[0] > 0.9, worst


@pytest.mark.parametrize("limit_nm", LIMITS_NM)
@pytest.mark.parametrize("kind", ["force_ramp", "position_ramp"])
def test_ramps_complete_without_a_trip(kind, limit_nm):
    for sample in SAMPLES:
        if not ramp_reachable(sample, limit_nm):
            continue
        reason, peak, detail = sim_direct(kind, sample, limit_nm)
        assert reason == "completed", (sample, detail)
        # measured 0.89-0.91 x the limit at the end of the ramp
        assert 0.85 * limit_nm < peak <= 0.95 * limit_nm, (sample, peak)


def test_a_position_step_on_erasers_past_2_nm_is_not_completed():
    """The issue's case: a position-step demonstration on erasers with a 2 N m limit
    pressed 2.94 N m and reported 'completed'."""
    reason, peak, detail = sim_direct("position_step", "erasers", 2.0)
    assert reason == "force_limit"
    assert "predicted peak force" in detail or "|f_rfob|" in detail
    assert peak <= PROMISE * 2.0   # measured 1.939 N m


@pytest.mark.slow
@pytest.mark.parametrize("limit_nm", LIMITS_NM)
@pytest.mark.parametrize("kind", ["force_step", "position_step", "mrs_step"])
def test_steps_never_press_past_the_limit_over_a_virtual_link(kind, limit_nm):
    for sample in SAMPLES:
        reason, peak, detail = over_link(kind, sample, limit_nm)
        assert peak <= PROMISE * limit_nm, (sample, reason, detail, peak)
        assert reason in ("completed", "force_limit", "position_limit"), (sample, detail)
        assert reason != "completed" or peak < 0.9 * limit_nm, (sample, peak)


@pytest.mark.slow
def test_the_c_firmware_core_ends_a_trip_torque_free_too():
    """The same host-side trip against the C reference core of the amplifier
    (hil.sim.c_amplifier): position steps at 2 N m on every sample."""
    for sample in SAMPLES:
        reason, peak, detail = over_link("position_step", sample, 2.0, firmware="c")
        assert reason == "force_limit", (sample, detail)
        assert peak <= PROMISE * 2.0, (sample, peak)


@pytest.mark.slow
def test_ramps_complete_over_a_virtual_link():
    for sample in ("balloons", "erasers", "wood_blocks"):
        for kind in ("force_ramp", "position_ramp"):
            reason, peak, detail = over_link(kind, sample, 2.0)
            assert reason == "completed", (sample, kind, detail)
            assert peak <= 0.95 * 2.0


def test_the_prediction_trips_before_the_rfob_reads_the_limit():
    """On a position step into wood blocks the RFOB lags the true force: the trip comes
    from the predicted peak, while the RFOB still reads less than the limit."""
    reason, peak, detail = sim_direct("position_step", "wood_blocks", 2.0)
    assert reason == "force_limit" and "predicted peak force" in detail, detail
    f_rfob = float(detail.split("|f_rfob| = ")[1].split(" ")[0])
    assert f_rfob < 2.0   # measured 1.79 N m


def test_zeroing_runs_under_the_supervisor():
    """A contact threshold above the force limit (possible through the API; the CLI caps
    it at 1 N m) ends in a force-limit trip, torque-free, not a 30 N m press."""
    cfg = load_plant_config()
    cfg = cfg.model_copy(update={"plant": cfg.plant.model_copy(update={"contact_gap_rad": 0.1})})
    bench = SimDirectBench(cfg, load_samples()["wood_blocks"], RATE)
    with pytest.raises(SafetyTripError) as ei:
        bench.zero(ZeroSettings(force_threshold_nm=30.0), load_gains(), safety(2.0))
    assert ei.value.reason == Trip.FORCE_LIMIT.reason
    assert "zeroing stopped by the supervisor: force_limit" in str(ei.value)
    g = bench.gripper
    peak = g.truth.contact_force_nm
    for _ in range(int(AFTER_TRIP_S * RATE)):
        g.step_joint(0.0)
        peak = max(peak, g.truth.contact_force_nm)
    assert peak <= PROMISE * 2.0


@pytest.mark.slow
def test_zeroing_over_a_virtual_link_runs_under_the_supervisor(tmp_path):
    """The same over the link (LinkBench.zero, scheduler-paced): a threshold of 0.9 N m
    (inside the CLI's bound) with a 0.5 N m force limit trips force_limit, and the
    amplifier is left torque-free."""
    from hil.jobs.jobs import BenchSpec
    from hil.jobs.linkbench import LinkBench

    cfg = tmp_path / "safety.toml"
    cfg.write_text("[limits]\nforce_limit_nm = 0.5\n")
    spec = BenchSpec(link="virtual", sample="wood_blocks", gap_rad=0.1, watchdog_ms=1000.0,
                     safety_path=cfg)
    bench = LinkBench(spec, RATE)
    try:
        with pytest.raises(SafetyTripError) as ei:
            bench.zero(ZeroSettings(force_threshold_nm=0.9), load_gains(), safety(0.5))
        assert ei.value.reason == "force_limit", str(ei.value)
        amp = bench.sim.amp
        assert amp.torque_free and amp.state.name != "ENABLED"
        plant = bench.sim.plant
        peak = plant.truth.contact_force_nm
        for _ in range(int(AFTER_TRIP_S * RATE)):
            plant.step(0.0)
            peak = max(peak, plant.truth.contact_force_nm)
        assert peak <= PROMISE * 0.5   # the force when it tripped, falling after
    finally:
        bench.close()

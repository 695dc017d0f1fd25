"""Fuzzing through both ends of the link, in CI-sized chunks (bench/bench_fuzz.py runs the
full 1,000,000 frames): random, valid and mutated CAN frames and serial byte streams into
the host's transports and driver, and into the simulated amplifier's ports.

Nothing but the protocol's own answers comes out (a rejected frame is counted, a fault
report raises AmplifierFaultError); the decoders are not wedged afterwards (a known
telemetry frame decodes exactly); and whatever came before, a DISABLE leaves the
amplifier torque free.
"""

from __future__ import annotations

import pytest
from _fuzz_frames import (
    KNOWN_TORQUE_NM,
    fuzz_amp_can,
    fuzz_amp_serial,
    fuzz_host_can,
    fuzz_host_serial,
)

from firmware_protocol.errors import FRAME_ERROR_REASONS

CHUNK = 15_000   # per path and seed: 4 paths x 2 seeds = 120,000 frames here
SEEDS = (11, 12)
# the fraction of frames the host takes as telemetry, measured over 20,000 frames of seed 1
# on CAN (795) and serial (567): about 3-4 %


@pytest.mark.timeout(300)
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("fuzz", [fuzz_host_can, fuzz_host_serial], ids=["can", "serial"])
def test_host_decoders(fuzz, seed):
    res = fuzz(CHUNK, seed)
    o = res.outcomes
    assert res.frames == CHUNK
    assert 0.01 * CHUNK < o["telemetry"] < 0.10 * CHUNK, o
    assert o["host bad frames"] > 0.1 * CHUNK, o   # rejected and counted, not raised
    assert o["fault raised"] > 0 and o["host heartbeats"] > 0, o
    assert not any(k.startswith("driver error") for k in o), o
    assert res.final_torque_nm == pytest.approx(KNOWN_TORQUE_NM, abs=1e-3)
    deframer = {k.removeprefix("deframer ") for k in o if k.startswith("deframer ")}
    assert deframer <= set(FRAME_ERROR_REASONS)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("fuzz", [fuzz_amp_can, fuzz_amp_serial], ids=["can", "serial"])
def test_amplifier_decoders(fuzz, seed):
    res, amp = fuzz(CHUNK, seed)
    o = res.outcomes
    assert res.frames == CHUNK
    assert o["amp frames ok"] > 0.05 * CHUNK and o["amp frames rejected"] > 0.05 * CHUNK, o
    assert o["amp watchdog trips"] == 0, o
    assert amp.torque_free, amp.state
    deframer = {k.removeprefix("deframer ") for k in o if k.startswith("deframer ")}
    assert deframer <= set(FRAME_ERROR_REASONS)

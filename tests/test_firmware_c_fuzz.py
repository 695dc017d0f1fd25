"""Differential fuzzing of the C decoders under ASan + UBSan (CI-sized chunk).

firmware_protocol.cfuzz feeds random and mutated CAN frames and serial streams to the C
harness (compiled with -fsanitize=address,undefined, no recovery) and to the Python
decoders: the same accept / reject-with-reason for every CAN frame, the same frames and
rejection counts for every stream, and no sanitizer report. The full run of >= 1e6 frames
is bench/bench_firmware.py (figure in docs/firmware.md).
"""

from __future__ import annotations

import pytest

from firmware_protocol import cbuild, cfuzz

N_FRAMES = 30_000  # about 4 s here; the bench runs 1e6


@pytest.fixture(scope="module")
def sanitized_harness(tmp_path_factory):
    out = tmp_path_factory.mktemp("fuzz") / "hgp_fuzz"
    try:
        return cbuild.compile_program([cbuild.C_DIR / "test" / "hgp_fuzz.c"], out,
                                      ("-O1", *cbuild.SANITIZE))
    except cbuild.FirmwareBuildError as exc:  # pragma: no cover - no libasan here
        pytest.skip(f"no sanitizer runtime: {exc}")


def test_c_and_python_decoders_agree_on_random_and_mutated_frames(sanitized_harness):
    res = cfuzz.run(sanitized_harness, N_FRAMES, seed=16)
    assert res.disagreements == []
    assert res.frames >= N_FRAMES
    # the inputs exercise both outcomes and every CAN rejection reason
    assert 0.2 < res.accepted / res.can_frames < 0.6
    assert set(res.rejected_by_reason) == {"length", "unknown_id", "reserved", "range"}
    assert res.serial_streams > 3000
    # the harness's one summary line, nothing from a sanitizer
    lines = res.harness_stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("records ")

"""Fuzz 1,000,000 frames through both ends of the link and report the outcome.

The generator and the four paths are those of tests/_fuzz_frames.py (the tests run
them in 15,000-frame chunks): random, valid and mutated CAN frames and serial byte
streams into the host (python-can virtual bus -> CanTransport -> AmplifierDriver;
pyserial loop:// -> SerialTransport -> AmplifierDriver) and into the simulated
amplifier (virtual bus -> BusPort; a pty -> SerialServer; both -> SimulatedAmplifier).
Fails (exit 1) if anything but the protocol's own answers came out, a decoder is wedged
afterwards, or the amplifier is not torque free after a final DISABLE.

    python bench/bench_fuzz.py                      # 1,000,000 frames, seed 1
    python bench/bench_fuzz.py --frames 200000 --seed 7
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from _fuzz_frames import (  # noqa: E402  (the generator lives with the tests)
    KNOWN_TORQUE_NM,
    fuzz_amp_can,
    fuzz_amp_serial,
    fuzz_host_can,
    fuzz_host_serial,
)

from hil.argtypes import OneLineParser, int_range  # noqa: E402
from hil.experiments.study_cli import run_study  # noqa: E402

PATHS = (("host CAN", fuzz_host_can), ("host serial", fuzz_host_serial),
         ("amplifier CAN", fuzz_amp_can), ("amplifier serial", fuzz_amp_serial))
CHUNK = 50_000


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/bench_fuzz.py", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int_range(4, 100_000_000), default=1_000_000,
                    help="total frames, split over the four paths (default 1000000)")
    ap.add_argument("--seed", type=int_range(0, 2**32 - 1), default=1)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    per_path = args.frames // len(PATHS)
    total = 0
    ok = True
    t_all = time.perf_counter()
    print(f"{'path':<18}{'frames':>10}{'us/frame':>10}  outcome")
    for name, fuzz in PATHS:
        t0 = time.perf_counter()
        frames = 0
        summary: dict[str, int] = {}
        verdicts = []
        k = 0
        while frames < per_path:
            n = min(CHUNK, per_path - frames)
            got = fuzz(n, args.seed * 1000 + k)
            res, amp = got if isinstance(got, tuple) else (got, None)
            k += 1
            frames += res.frames
            for key, v in res.outcomes.items():
                summary[key] = summary.get(key, 0) + v
            if amp is not None and not amp.torque_free:
                verdicts.append("NOT torque free after DISABLE")
            if amp is None and (res.final_torque_nm is None
                                or abs(res.final_torque_nm - KNOWN_TORQUE_NM) > 1e-3):
                verdicts.append(f"known telemetry decoded as {res.final_torque_nm}")
            if any(key.startswith("driver error") for key in res.outcomes):
                verdicts.append("driver errors")
        dt = time.perf_counter() - t0
        total += frames
        ok = ok and not verdicts
        shown = ", ".join(f"{key} {v}" for key, v in sorted(summary.items()))
        print(f"{name:<18}{frames:>10}{dt / frames * 1e6:>10.1f}  "
              f"{'; '.join(verdicts) or 'ok'}: {shown}")
    dt_all = time.perf_counter() - t_all
    print(f"total {total} frames in {dt_all:.1f} s ({total / dt_all:,.0f} frames/s); "
          f"{'all paths ok' if ok else 'FAILED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(run_study(main))

"""The force promise, measured: peak TRUE contact force / force_limit_nm on every sample
of Table 2, for force steps to 0.99 x the limit, position steps to 1.5 rad, an MRS
replay of a demonstration stepping both, and ramps to 0.9 x the limit, at 2 and 12 N m,
on the in-process simulated bench and over the python-can virtual link (BenchRun + the
simulated amplifier), 0.3 s after any trip included.

    .venv/bin/python bench/bench_force_promise.py [--rates 1000 2000 4000] [--no-link]

Prints one line per (bench, rate, limit, kind) with the worst sample, its stop reason,
the stop reasons seen and the largest rise of the true force after a stop.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from _safety_helpers import (  # noqa: E402
    LIMITS_NM,
    SAMPLES,
    over_link,
    ramp_reachable,
    sim_direct,
)

from hil.argtypes import OneLineParser, finite_float  # noqa: E402
from hil.experiments.study_cli import run_study  # noqa: E402

KINDS = ("force_step", "position_step", "mrs_step", "force_ramp", "position_ramp")


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/bench_force_promise.py", description=__doc__.splitlines()[0])
    ap.add_argument("--rates", type=finite_float(100, 100_000), nargs="+", default=[2000.0])
    ap.add_argument("--no-link", action="store_true", help="the simulated bench only")
    return ap


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    benches = [("sim-direct", sim_direct)] + ([] if args.no_link else [("virtual", over_link)])
    print("| bench | rate | limit | command | worst peak / limit (sample, stop) | stops | "
          "max rise after the stop |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for bench, run in benches:
        for rate in args.rates:
            for limit in LIMITS_NM:
                for kind in KINDS:
                    rows = []
                    for sample in SAMPLES:
                        if kind.endswith("ramp") and not ramp_reachable(sample, limit):
                            continue
                        o = run(kind, sample, limit, rate)
                        rows.append((o.peak_nm / limit, sample, o.reason,
                                     o.after_stop_peak_nm - o.at_stop_nm))
                    worst = max(rows)
                    stops = Counter(r[2] for r in rows)
                    rise = max(r[3] for r in rows)
                    print(f"| {bench} | {rate:g} Hz | {limit:g} N m | {kind} | {worst[0]:.3f} "
                          f"({worst[1]}, {worst[2]}) | "
                          + ", ".join(f"{k} {v}" for k, v in sorted(stops.items()))
                          + f" | {rise:.4f} N m |", flush=True)


if __name__ == "__main__":
    sys.exit(run_study(main))

"""Per-step cost of the control core.

1. controller + estimator + adaptation, ADAPTIVE mode, through ``Controller.step``:
   the per-tick call the HIL runtime makes (one compiled tick, ~20 preallocated records);
2. the whole simulated closed-loop step from Python (measure, tick, plant step);
3. the compiled trial loop of the experiment harness (same tick, called from compiled code).

Run: .venv/bin/python bench/bench_control.py [--rate-hz 10000] [--ticks 50000]
"""

from __future__ import annotations

import argparse
import gc
import sys
import time

import numpy as np

from hil.argtypes import OneLineParser, finite_float, int_range
from hil.control.commands import paper_position_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.experiments.study_cli import run_study
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples


def _percentiles_us(ns: np.ndarray) -> tuple[float, float, float]:
    return float(np.percentile(ns, 50)) / 1e3, float(np.percentile(ns, 99)) / 1e3, float(ns.max()) / 1e3


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/bench_control.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate-hz", type=finite_float(100, 100_000), default=10000.0)
    ap.add_argument("--ticks", type=int_range(1000, 100_000_000), default=50000)
    return ap


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    rate = args.rate_hz
    gains, plant, samples = load_gains(), load_plant_config(), load_samples()
    seconds = args.ticks / rate
    xc = paper_position_command(rate, seconds)

    def demo(name):
        ctrl = Controller(gains, rate, ControlMode.POSITION, position_cmd_rad=xc)
        return run_direct(ctrl, SimulatedGripper(plant, samples[name], 1 / rate, seed=1)).demonstration("position")

    da, db = demo("balloons"), demo("hard_springs")
    perf = time.perf_counter_ns

    # 1. controller + estimator + adaptation only (positions replayed from a recorded run)
    ctrl = Controller(gains, rate, ControlMode.ADAPTIVE, demo_a=da, demo_b=db)
    positions = [float(x) for x in da.position_rad]
    step = ctrl.step
    ns = np.empty(len(positions), dtype=np.int64)
    gc.disable()
    for i, x in enumerate(positions):
        t0 = perf()
        step(x)
        ns[i] = perf() - t0
    gc.enable()
    c50, c99, cmax = _percentiles_us(ns[100:])

    # 2. whole closed-loop step from Python: measure + tick + plant
    ctrl = Controller(gains, rate, ControlMode.ADAPTIVE, demo_a=da, demo_b=db)
    grip = SimulatedGripper(plant, samples["sponges"], 1 / rate, seed=2)
    step = ctrl.step
    ns2 = np.empty(ctrl.n_ticks, dtype=np.int64)
    gc.disable()
    for i in range(ctrl.n_ticks):
        t0 = perf()
        grip.step_joint(step(grip.measured_position_rad))
        ns2[i] = perf() - t0
    gc.enable()
    w50, w99, wmax = _percentiles_us(ns2[100:])

    # 3. the compiled harness loop (same tick, same plant step)
    ctrl = Controller(gains, rate, ControlMode.ADAPTIVE, demo_a=da, demo_b=db)
    grip = SimulatedGripper(plant, samples["sponges"], 1 / rate, seed=2)
    t0 = perf()
    run_direct(ctrl, grip)
    compiled_ns = (perf() - t0) / ctrl.n_ticks

    print(f"rate {rate:g} Hz, {len(positions)} ticks, ADAPTIVE mode (DOB+RFOB+filters+estimator+alpha+excitation)")
    print(f"  controller+estimator+adaptation via Controller.step: p50 {c50:.2f} us  p99 {c99:.2f} us"
          f"  max {cmax:.1f} us")
    print(f"  whole simulated closed-loop step from Python:        p50 {w50:.2f} us  p99 {w99:.2f} us"
          f"  max {wmax:.1f} us")
    print(f"  compiled trial loop (experiment harness):            {compiled_ns / 1e3:.3f} us per closed-loop step")
    print("  reference (FACTS.md): compiled C -O2 0.13 us; straightforward pure Python 14 us")


if __name__ == "__main__":
    sys.exit(run_study(main))

"""Wall time of the whole ``hil reproduce`` and its per-step cost.

Runs the real command in a fresh process (interpreter start, imports, numba cache load,
both experiments, all 96 replays + 12 demonstrations, 10 kHz, 10 s each, results file,
figures), ``--runs`` times, and reports:

- wall time of the whole command (target: <= 30 s on a 2-core machine);
- per closed-loop step (controller tick + plant step + logging), two ways:
  trial CPU time / steps (the workers' process time inside trials, from results.json)
  and the whole command's CPU time (parent + workers) / steps;
- beside FACTS.md: compiled C -O2 about 0.13 us a step, straightforward pure Python 14 us.

Run: .venv/bin/python bench/bench_reproduce.py [--runs 3] [--jobs 0] [-- extra hil reproduce args]
Figures are recorded in docs/reproduction.md.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
C_STEP_US = 0.13        # FACTS.md: one closed-loop step, compiled C -O2
PY_STEP_US = 14.0       # FACTS.md: the same step in pure Python
TARGET_WALL_S = 30.0


def one_run(out: Path, jobs: int, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "tools.main", "reproduce", "--out", str(out), "--jobs", str(jobs), *extra]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL, timeout=600)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    doc = json.loads((out / "results.json").read_text())
    t = doc["timing"]
    return {"wall_s": wall, "command_cpu_s": cpu, "harness_wall_s": t["wall_s"], "trial_cpu_s": t["trial_cpu_s"],
            "steps": t["steps"], "jobs": t["jobs"], "n_trials": len(doc["trials"]),
            "n_demos": len(doc["demonstrations"]), "rate_hz": doc["meta"]["rate_hz"],
            "duration_s": doc["meta"]["duration_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=0, help="worker processes (0: one per CPU)")
    ap.add_argument("extra", nargs="*", help="extra hil reproduce arguments (after --)")
    args = ap.parse_args()
    runs = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(args.runs):
            r = one_run(Path(d) / f"run{i}", args.jobs, args.extra)
            runs.append(r)
            print(f"run {i + 1}: {r['wall_s']:.2f} s wall (harness {r['harness_wall_s']:.2f} s), "
                  f"{r['command_cpu_s']:.2f} core-s, {r['jobs']} jobs")
    r0 = runs[0]
    walls = [r["wall_s"] for r in runs]
    steps = r0["steps"]
    trial_ns = statistics.median(1e9 * r["trial_cpu_s"] / r["steps"] for r in runs)
    cmd_ns = statistics.median(1e9 * r["command_cpu_s"] / r["steps"] for r in runs)
    print()
    print(f"hil reproduce: {r0['n_trials']} replays + {r0['n_demos']} demonstrations, "
          f"{r0['rate_hz']:g} Hz, {r0['duration_s']:g} s each = {steps} closed-loop steps; "
          f"{os.cpu_count()} CPUs, {r0['jobs']} jobs")
    print(f"  wall, whole command     median {statistics.median(walls):6.2f} s  "
          f"(min {min(walls):.2f}, max {max(walls):.2f}; target <= {TARGET_WALL_S:g} s: "
          f"{'met' if max(walls) <= TARGET_WALL_S else 'MISSED'})")
    print(f"  per step, trial CPU     {trial_ns:6.0f} ns  = {trial_ns / 1e3 / C_STEP_US:5.1f} x compiled C "
          f"({C_STEP_US} us), 1/{PY_STEP_US * 1e3 / trial_ns:.0f} of pure Python ({PY_STEP_US:g} us)")
    print(f"  per step, command CPU   {cmd_ns:6.0f} ns  = {cmd_ns / 1e3 / C_STEP_US:5.1f} x compiled C "
          f"(incl. start-up, imports, process pool, figures)")


if __name__ == "__main__":
    main()

"""Wall time of the whole ``hil reproduce`` and its per-step cost.

Runs the real command in a fresh process (interpreter start, imports, numba cache load,
both experiments, all 96 replays + 12 demonstrations, 10 kHz, 10 s each, results file,
figures), ``--runs`` times, and reports:

- wall time of the whole command (target: <= 10 s on a 2-core machine, issue 10);
- per closed-loop step (controller tick + plant step + logging), two ways:
  trial CPU time / steps (the workers' process time inside trials, from results.json)
  and the whole command's CPU time (parent + workers) / steps;
- beside FACTS.md: compiled C -O2 about 0.13 us a step, straightforward pure Python 14 us;
- how quiet the machine was: the 1-minute load average before each run, and the CPU time
  that other processes used during it (all CPUs' busy time from /proc/stat minus the
  command's own), so a run slowed by someone else's job shows as such.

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

from hil.argtypes import OneLineParser, int_range
from hil.experiments.study_cli import run_study

ROOT = Path(__file__).resolve().parent.parent
C_STEP_US = 0.13        # FACTS.md: one closed-loop step, compiled C -O2
PY_STEP_US = 14.0       # FACTS.md: the same step in pure Python
TARGET_WALL_S = 10.0


def _busy_s() -> float | None:
    """CPU time all CPUs have been busy since boot (Linux /proc/stat; None elsewhere)."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError, IndexError):
        return None
    user, nice, system, _idle, _iowait, irq, softirq = fields[:7]
    return (user + nice + system + irq + softirq) / os.sysconf("SC_CLK_TCK")


def one_run(out: Path, jobs: int, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "tools.main", "reproduce", "--out", str(out), "--jobs", str(jobs), *extra]
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    busy0 = _busy_s()
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL, timeout=600)
    wall = time.perf_counter() - t0
    busy1 = _busy_s()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    others = None if busy0 is None or busy1 is None else max(0.0, busy1 - busy0 - cpu)
    doc = json.loads((out / "results.json").read_text())
    t = doc["timing"]
    return {"wall_s": wall, "command_cpu_s": cpu, "load_1min": load, "others_cpu_s": others,
            "harness_wall_s": t["wall_s"], "trial_cpu_s": t["trial_cpu_s"],
            "steps": t["steps"], "jobs": t["jobs"], "n_trials": len(doc["trials"]),
            "n_demos": len(doc["demonstrations"]), "rate_hz": doc["meta"]["rate_hz"],
            "duration_s": doc["meta"]["duration_s"]}


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/bench_reproduce.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int_range(1, 100), default=3)
    ap.add_argument("--jobs", type=int_range(0, 64), default=0, help="worker processes (0: one per CPU)")
    ap.add_argument("extra", nargs="*", help="extra hil reproduce arguments (after --)")
    return ap


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    runs = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(args.runs):
            r = one_run(Path(d) / f"run{i}", args.jobs, args.extra)
            runs.append(r)
            others = "?" if r["others_cpu_s"] is None else f"{r['others_cpu_s']:.2f}"
            print(f"run {i + 1}: {r['wall_s']:.2f} s wall (harness {r['harness_wall_s']:.2f} s), "
                  f"{r['command_cpu_s']:.2f} core-s, {r['jobs']} jobs; load {r['load_1min']:.2f} before, "
                  f"other processes {others} core-s during", flush=True)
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
          f"{'met' if statistics.median(walls) <= TARGET_WALL_S else 'MISSED'} by the median)")
    print(f"  load average before     {min(r['load_1min'] for r in runs):.2f}-{max(r['load_1min'] for r in runs):.2f}")
    print(f"  per step, trial CPU     {trial_ns:6.0f} ns  = {trial_ns / 1e3 / C_STEP_US:5.1f} x compiled C "
          f"({C_STEP_US} us), 1/{PY_STEP_US * 1e3 / trial_ns:.0f} of pure Python ({PY_STEP_US:g} us)")
    print(f"  per step, command CPU   {cmd_ns:6.0f} ns  = {cmd_ns / 1e3 / C_STEP_US:5.1f} x compiled C "
          f"(incl. start-up, imports, process pool, figures)")


if __name__ == "__main__":
    sys.exit(run_study(main))

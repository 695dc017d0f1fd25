"""The grasp-cycle experiments (position-cycle, force-cycle, object-swap) with the paper's
estimator and with the contact estimator, side by side: the figures of docs/transitions.md.

For each estimator: one run of the three experiments together (four patterns, 10 kHz,
10 s trials, --jobs 2), its wall time (the issue's target: <= 30 s on two cores), the
per-pattern ground-truth table, the contact/release table, the object-swap table, and a
full-cycle figure of one proposed trial per experiment (docs/figures/cycles_<experiment>_<estimator>.png)
and the Figs. 6/7-form pattern figure per experiment (docs/figures/cycles_fig_*.png).
Writes the results JSON of each run to --out.

Run: .venv/bin/python bench/bench_cycles.py [--out out/bench-cycles] [--jobs 2] [--release-ramp-s 0.3] [--no-figures]
(the same as `hil reproduce --out DIR --experiment position-cycle,force-cycle,object-swap
--estimator paper|contact --jobs 2`, plus the figures and the Markdown below)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.argtypes import OneLineParser, finite_float, int_range, output_dir
from hil.control.commands import GraspCycle
from hil.experiments import reproduce as rp
from hil.experiments.cycles import EXPERIMENT_CYCLE, commands, quantity
from hil.experiments.figures import cycle_figure, pattern_figure
from hil.experiments.patterns import PATTERNS
from hil.experiments.results import write_results
from hil.experiments.study_cli import run_study
from hil.experiments.tables import markdown_table, pattern_rows, swap_rows, transition_rows

FIG_DIR = Path(__file__).resolve().parent.parent / "docs" / "figures"
EXPERIMENTS = ("position-cycle", "force-cycle", "object-swap")
# one proposed trial per experiment drawn as a full cycle: pattern 1 (interpolation), sample 2 of the row
# (position: puffs, force: sponges); object-swap: the first swap order of pattern 3
PLOTS = (("position-cycle", 1, 2, "proposed"), ("force-cycle", 1, 2, "proposed"), ("object-swap", 3, 11, "proposed"))


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/bench_cycles.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=output_dir, default=Path("out/bench-cycles"))
    ap.add_argument("--jobs", type=int_range(1, 64), default=2)
    ap.add_argument("--rate-hz", type=finite_float(100, 100_000), default=10_000.0)
    ap.add_argument("--release-ramp-s", type=finite_float(0, 1, lo_open=True), default=None,
                    help="cycle open/close ramp (default: hil.experiments.cycles.EXPERIMENT_CYCLE's 0.15 s)")
    ap.add_argument("--no-figures", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> None:
    a = build_parser().parse_args(argv)
    cycle = EXPERIMENT_CYCLE if a.release_ramp_s is None else GraspCycle(ramp_s=a.release_ramp_s)
    a.out.mkdir(parents=True, exist_ok=True)
    # compile (or load numba's cache) first: a stale cache would put a compile into the timed runs
    rp.run(rp.ReproduceConfig(experiments=EXPERIMENTS, patterns=(PATTERNS[3],), rate_hz=a.rate_hz,
                              duration_s=0.5, jobs=1))
    for est in ("paper", "contact"):
        cfg = rp.ReproduceConfig(experiments=EXPERIMENTS, rate_hz=a.rate_hz, duration_s=10.0, jobs=a.jobs,
                                 estimator=est, keep_logs=PLOTS, cycle=cycle)
        res = rp.run(cfg)
        write_results(a.out / f"results-{est}.json", res)
        t = res.timing
        print(f"## estimator {est}: {len(res.trials)} replays + {len(res.demos)} demonstrations in "
              f"{t['wall_s']:.1f} s on {t['jobs']} jobs ({t['ns_per_step']:.0f} ns per step)\n")
        print(markdown_table(pattern_rows(res, "truth")) + "\n")
        print(markdown_table(transition_rows(res)) + "\n")
        print(markdown_table(swap_rows(res)) + "\n")
        for e in EXPERIMENTS:
            s = res.summary[e]
            worst = max(c["p"] for c in s["truth"]["patterns"].values())
            sp = s["success"]["all"]["proposed"]
            print(f"- {e}: reduction {100 * s['truth']['all']['reduction']:.1f}%, worst pattern p = {worst:.2g}, "
                  f"proposed success {sp['n'] - sp['n_failed']}/{sp['n']}, MRS success "
                  f"{s['success']['all']['mrs']['n'] - s['success']['all']['mrs']['n_failed']}/"
                  f"{s['success']['all']['mrs']['n']}")
        print()
        if a.no_figures:
            continue
        suffix = "" if a.release_ramp_s is None else f"_ramp{a.release_ramp_s:g}"
        for e in EXPERIMENTS:   # the form of the paper's Figs. 6/7, ground truth
            pattern_figure(res, e, FIG_DIR / f"cycles_fig_{e}_{est}{suffix}.png", "truth")
        for key in PLOTS:
            e, pn, sn, m = key
            log = res.logs[key]
            rec = next(x for x in res.trials if (x.experiment, x.pattern, x.sample_number, x.method) == key)
            ref = commands(e, a.rate_hz, 10.0, cycle)["reference"]
            unit = "rad" if quantity(e) == "position" else "Nm"
            cycle_figure(log, FIG_DIR / f"cycles_{e}_{est}{suffix}.png", experiment=quantity(e),
                         title=f"{e}, pattern {pn}, {rec.sample}, {m}\nestimator {est}: RMSE "
                               f"{rec.rmse_true:.4f} {unit} (truth); 0-4.4 s of 10 s",
                         reference=ref, span_s=(0.0, 4.4))


if __name__ == "__main__":
    sys.exit(run_study(main))

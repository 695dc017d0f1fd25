"""``hil reproduce``: repeat the paper's Section III experiments on the simulated bench.

Records pure position (force) control of samples A and B with eq. (19) (eq. (20)),
replays the recordings on the four other samples of each pattern with MRS (A's data,
B's data) and with the proposed method (both), and compares the RMSE against the
original command: per pattern and over all patterns, Welch's t-test, the paper's
figures beside ours. Writes to OUT: results.json (every trial and the summary),
summary.md, fig6_position_{truth,measured}.png, fig7_force_{truth,measured}.png,
rate_sweep.png (with --rates), trial_*.png and trial_*.npz (the --trial time series).

Examples::

    hil reproduce --out out/repro                         # both experiments, 10 kHz, 10 s
    hil reproduce --out out/repro --rates 1000,2000,4000,10000
    hil reproduce --out out/pos --experiment position --repeats 5 --seed 7
    hil reproduce --out out/mine --samples my_samples.toml --trial 2:5:mrs-b
    hil reproduce --out out/quick --rate-hz 2000 --duration-s 2 --jobs 1
    hil reproduce --out out/rand --random-samples 20 --sample-seed 1   # rows nobody tuned for
    hil reproduce --out out/cyc --experiment position-cycle,force-cycle,object-swap --estimator contact

The grasp-cycle experiments (position-cycle, force-cycle, object-swap; issue 14,
docs/transitions.md) let go of the object between grasps; they add per trial the
re-convergence time of the estimated K after every contact and the peak force
error in its first 50 ms. --estimator paper|contact picks the estimator
(estimator.method of the gains file) for every trial of the run.

With --random-samples N, N rows of six samples per experiment are drawn from
--sample-seed (ranges in docs/reproduction.md), written to OUT/rows/row_NNN.toml
(each repeatable with --samples) and run with all four patterns; the output is the
distribution of the reductions over the rows (median, 10th percentile, worst), the
worst pattern of each row and the success rates (results.json, summary.md,
randomized.png).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from hil.argtypes import finite_float, int_range, output_dir, output_file
from hil.errors import UsageError

DEFAULT_RATES = "1000,2000,4000,10000"
FIGURE_MODULES = ("hil.experiments.figures", "hil.experiments.tables")


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="repeat the paper's experiments (Figs. 6, 7) on the simulated bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=output_dir, required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--experiment", default="all", metavar="NAME",
                   help="position, force or all (default all: the paper's two), or a comma list of position, "
                        "force, position-cycle, force-cycle, object-swap")
    p.add_argument("--release-ramp-s", type=finite_float(0, 1, lo_open=True), default=None, metavar="S",
                   help="grasp-cycle experiments: open/close ramp of the cycle (default 0.15, "
                        "hil demo --cycle's; docs/transitions.md)")
    p.add_argument("--estimator", default=None, metavar="METHOD",
                   help="estimator of every trial: paper (eq. 7's 0.1 s window) or contact "
                        "(default: configs/gains.toml's estimator.method)")
    p.add_argument("--patterns", default="all", metavar="LIST", help="comma-separated 1-4, or all (default)")
    p.add_argument("--samples", type=Path, default=None, metavar="FILE",
                   help="samples TOML (default configs/samples/table2.toml)")
    p.add_argument("--gains", type=Path, default=None, metavar="FILE", help="gains TOML (default configs/gains.toml)")
    p.add_argument("--motor", type=Path, default=None, metavar="FILE",
                   help="motor and simulated-plant TOML (default configs/motor.toml)")
    p.add_argument("--safety", type=Path, default=None, metavar="FILE",
                   help="safety limits TOML every trial runs under (default configs/safety.toml)")
    p.add_argument("--seed", type=int_range(0, 2**32 - 1), default=0, metavar="N", help="base noise seed (default 0)")
    p.add_argument("--rate-hz", type=finite_float(100, 100_000),
                   default=10_000.0, metavar="R", help="loop rate (default 10000)")
    p.add_argument("--rates", default=None, metavar="LIST",
                   help=f"also run a loop-rate sweep, e.g. {DEFAULT_RATES} (Hz)")
    p.add_argument("--duration-s", type=finite_float(0, 3600, lo_open=True), default=10.0, metavar="S",
                   help="length of each trial, one period of eqs. (19)-(20) is 10 s (default 10)")
    p.add_argument("--repeats", type=int_range(1, 1000), default=1, metavar="N",
                   help="independent repeats of every trial with other noise seeds (default 1)")
    p.add_argument("--jobs", type=int_range(0, 1024), default=0, metavar="N",
                   help="worker processes (default: one per CPU)")
    p.add_argument("--json", type=output_file, default=None, metavar="FILE",
                   help="results file (default OUT/results.json)")
    p.add_argument("--trial", action="append", default=None, metavar="[EXPERIMENT:]PATTERN:SAMPLE:METHOD",
                   help="trial to plot as a time series; SAMPLE is a number in the row or a name, METHOD "
                        "mrs-a, mrs-b or proposed (default: the first pattern's first sample C, proposed); "
                        "may be repeated")
    p.add_argument("--random-samples", type=int_range(1, 1000), default=None, metavar="N",
                   help="draw N random rows of samples per experiment instead of a samples file")
    p.add_argument("--sample-seed", type=int_range(0, 2**32 - 1), default=0, metavar="S",
                   help="seed of the --random-samples draw (default 0)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=run)


def parse_rates(text: str) -> list[float]:
    out = []
    for s in text.split(","):
        s = s.strip()
        if not s:
            continue
        try:
            out.append(finite_float()(s))   # finite here; the experiment checks the range
        except argparse.ArgumentTypeError:
            raise UsageError(f"--rates: {s!r} is not a rate in Hz (e.g. {DEFAULT_RATES})") from None
    if not out:
        raise UsageError(f"--rates: no rate given (e.g. {DEFAULT_RATES})")
    return sorted(set(out))


def _cycle(args: argparse.Namespace):
    from hil.control.commands import GraspCycle
    from hil.experiments.cycles import EXPERIMENT_CYCLE

    ramp = getattr(args, "release_ramp_s", None)
    return EXPERIMENT_CYCLE if ramp is None else GraspCycle(ramp_s=ramp)


def parse_trials(specs: list[str] | None, experiments, patterns, samples, samples_path) -> tuple:
    """--trial values -> (experiment, pattern, sample number, method) tuples for ReproduceConfig.keep_logs."""
    from hil.experiments.cycles import EXPERIMENT_CYCLE, swap_trials
    from hil.experiments.patterns import (
        ALL_EXPERIMENTS,
        ROW_OF,
        parse_method,
        parse_pattern,
        resolve_pattern,
        resolve_sample,
    )

    out = []
    if not specs:
        pat = patterns[0]
        for e in experiments:
            rp = resolve_pattern(pat, samples, ROW_OF[e], samples_path)
            num = swap_trials(rp, EXPERIMENT_CYCLE)[0][0] if e == "object-swap" else next(iter(rp.c))
            out.append((e, pat.number, num, "proposed"))
        return tuple(out)
    for spec in specs:
        parts = spec.split(":")
        if len(parts) == 4:
            if parts[0] not in ALL_EXPERIMENTS:
                raise UsageError(f"--trial {spec!r}: unknown experiment {parts[0]!r}: choose from "
                                 f"{', '.join(ALL_EXPERIMENTS)}")
            if parts[0] not in experiments:
                raise UsageError(f"--trial {spec!r}: the {parts[0]} experiment is not selected")
            exps = [parts[0]]
            parts = parts[1:]
        elif len(parts) == 3:
            exps = list(experiments)
        else:
            raise UsageError(f"--trial {spec!r}: expected [EXPERIMENT:]PATTERN:SAMPLE:METHOD, e.g. 1:3:proposed")
        pat = parse_pattern(parts[0])
        method = parse_method(parts[2])
        for e in exps:
            if e == "object-swap":   # its targets are sequences, numbered 11-14 and 20 (layered)
                if not parts[1].strip().isdigit():
                    raise UsageError(f"--trial {spec!r}: object-swap trials go by number (11-14 the swap "
                                     f"sequences, 20 the layered object)")
                out.append((e, pat.number, int(parts[1]), method))
                continue
            out.append((e, pat.number, resolve_sample(parts[1], samples, ROW_OF[e], samples_path), method))
    return tuple(dict.fromkeys(out))


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from hil.experiments import reproduce as rp
    from hil.experiments.patterns import parse_experiments, parse_patterns
    from hil.experiments.results import write_results
    from hil.sim.samples import DEFAULT_SAMPLES_PATH, load_samples

    experiments = parse_experiments(args.experiment)
    patterns = parse_patterns(args.patterns)
    if args.release_ramp_s is not None and all(e in ("position", "force") for e in experiments):
        raise UsageError("--release-ramp-s shapes the grasp-cycle experiments: select position-cycle, "
                         "force-cycle or object-swap with --experiment")
    if args.random_samples is not None:
        if any(e not in ("position", "force") for e in experiments):
            raise UsageError("--random-samples runs the paper's position and force experiments only")
        return run_random(args, experiments, patterns)
    rates = parse_rates(args.rates) if args.rates else []
    if args.rate_hz not in rates and rates:
        rates = sorted({*rates, args.rate_hz})
    samples_path = args.samples or DEFAULT_SAMPLES_PATH
    samples = load_samples(samples_path)
    keep = parse_trials(args.trial, experiments, patterns, samples, samples_path)
    base = rp.ReproduceConfig(
        experiments=experiments, patterns=patterns, samples_path=samples_path, gains_path=args.gains,
        motor_path=args.motor, safety_path=args.safety,
        rate_hz=args.rate_hz, duration_s=args.duration_s, repeats=args.repeats, seed=args.seed,
        jobs=args.jobs, estimator=args.estimator, cycle=_cycle(args),
    )
    # Plan every run first: any bad input fails here, before a trial runs.
    main_plan = rp.plan(replace(base, keep_logs=keep))
    sweep_plans = [rp.plan(replace(base, rate_hz=r)) for r in rates if r != args.rate_hz]
    for n in main_plan.notes:
        print(f"note: {n}", file=sys.stderr)

    err = Console(stderr=True)
    out_dir: Path = args.out
    out_dir.mkdir(parents=True, exist_ok=True)
    total = main_plan.n_tasks + sum(p.n_tasks for p in sweep_plans)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=err, disable=not err.is_terminal, transient=True) as bar:
        task = bar.add_task("trials", total=total)
        offset = 0

        def cb(done: int, _total: int) -> None:
            bar.update(task, completed=offset + done)

        bar.update(task, description=f"{args.rate_hz / 1000:g} kHz")
        # the figures' modules are imported while the trials run (hil.experiments.reproduce.pool)
        main = rp.run(main_plan, cb, prefetch=() if args.no_figures else FIGURE_MODULES)
        offset += main_plan.n_tasks
        swept = {main.rate_hz: main}
        for pl in sweep_plans:
            bar.update(task, description=f"{pl.config.rate_hz / 1000:g} kHz")
            swept[pl.config.rate_hz] = rp.run(pl, cb)
            offset += pl.n_tasks
    sweep = [swept[r] for r in sorted(swept)] if rates else []

    json_path = args.json or out_dir / "results.json"
    write_results(json_path, main, sweep)
    _write_outputs(main, sweep, out_dir, figures=not args.no_figures, jobs=main.timing["jobs"])
    _print(main, sweep, json_path, out_dir)
    return 0


MAX_RANDOM_ROWS = 1000


def run_random(args: argparse.Namespace, experiments, patterns) -> int:
    import json

    from rich.console import Console

    from hil.experiments import reproduce as rp
    from hil.experiments.randomized import draw_rows, run_randomized, summarize_rows
    from hil.experiments.results import FORMAT_VERSION

    if args.samples is not None:
        raise UsageError("--random-samples draws its own rows: leave out --samples (rerun a drawn row with "
                         "--samples OUT/rows/row_NNN.toml)")
    if args.rates or args.trial:
        raise UsageError("--random-samples runs at one rate without time-series figures: leave out --rates, --trial")
    if not 1 <= args.random_samples <= MAX_RANDOM_ROWS:
        raise UsageError(f"--random-samples {args.random_samples}: must be >= 1 and <= {MAX_RANDOM_ROWS}")
    if args.sample_seed < 0:
        raise UsageError(f"--sample-seed {args.sample_seed}: must be >= 0")
    base = rp.ReproduceConfig(
        experiments=experiments, patterns=patterns, gains_path=args.gains, motor_path=args.motor,
        safety_path=args.safety, rate_hz=args.rate_hz, duration_s=args.duration_s, repeats=args.repeats,
        seed=args.seed, jobs=args.jobs, estimator=args.estimator,
    )
    rp.plan(base)  # bad gains/motor/safety files or settings fail before anything is drawn or run
    out_dir: Path = args.out
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = draw_rows(args.random_samples, args.sample_seed)
    err = Console(stderr=True)
    with err.status(f"{len(rows)} randomized rows", spinner="dots") if err.is_terminal else _null():
        results = run_randomized(base, rows, out_dir, args.sample_seed)
    summary = {basis: summarize_rows(results, basis) for basis in ("truth", "measured")}
    doc = {
        "format": "hil-reproduce-randomized", "version": FORMAT_VERSION, "sample_seed": args.sample_seed,
        "summary": summary,
        "rows": [{"row": r.index, "samples_file": str(r.samples_file), "results": r.results.to_dict()}
                 for r in results],
    }
    json_path = args.json or out_dir / "results.json"
    json_path.write_text(json.dumps(_finite(doc), indent=1, allow_nan=False) + "\n")
    (out_dir / "summary.md").write_text(_random_markdown(summary, args, len(results)))
    if not args.no_figures:
        from hil.experiments.figures import randomized_figure

        randomized_figure(summary["truth"], out_dir / "randomized.png")
    con = Console(highlight=False, width=140)
    con.print(_random_markdown(summary, args, len(results)))
    con.print(f"results {json_path}, drawn rows in {out_dir / 'rows'}")
    return 0


def _null():
    import contextlib

    return contextlib.nullcontext()


def _finite(x):
    import math

    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


def _random_markdown(summary: dict, args: argparse.Namespace, n_rows: int) -> str:
    from hil.experiments.tables import markdown_table, randomized_row_detail, randomized_rows

    lines = [f"# Randomized validation: {n_rows} rows per experiment, --sample-seed {args.sample_seed}, "
             f"{args.rate_hz:g} Hz, {args.duration_s:g} s trials, noise seed {args.seed}", ""]
    for basis in ("truth", "measured"):
        lines += [f"## {'Ground truth' if basis == 'truth' else 'Measured'}", "",
                  markdown_table(randomized_rows(summary[basis])), ""]
    lines += ["## Rows (ground truth)", "", markdown_table(randomized_row_detail(summary["truth"])), ""]
    return "\n".join(lines)


def _trial_name(key: tuple) -> str:
    e, pn, sn, m = key
    return f"trial_{e}_p{pn}_s{sn}_{m}"


def _write_outputs(main, sweep, out_dir: Path, figures: bool, jobs: int = 1) -> None:
    from functools import partial

    from hil.control.commands import paper_force_command, paper_position_command
    from hil.experiments.results import save_log
    from hil.experiments.tables import markdown_summary

    (out_dir / "summary.md").write_text(markdown_summary(main, sweep))
    for key, log in main.logs.items():
        e, pn, sn, m = key
        name = next(t.sample for t in main.trials if (t.experiment, t.pattern, t.sample_number) == (e, pn, sn))
        save_log(out_dir / f"{_trial_name(key)}.npz", log, experiment=e, pattern=pn, sample_number=sn,
                 sample=name, method=m, rate_hz=main.rate_hz)
    if not figures:
        return
    from hil.experiments.cycles import commands as cycle_commands
    from hil.experiments.cycles import cycle_from_meta, quantity
    from hil.experiments.figures import cycle_figure, pattern_figure, rate_figure, trial_figure
    from hil.experiments.parallel import run_calls
    from hil.experiments.patterns import CYCLE_EXPERIMENTS

    calls = []   # independent figures, drawn side by side on the run's jobs
    for e in main.meta["experiments"]:
        fig_no = {"position": "fig6_", "force": "fig7_"}.get(e, "fig_")
        for basis in ("truth", "measured"):
            calls.append(partial(pattern_figure, main, e, out_dir / f"{fig_no}{e}_{basis}.png", basis))
    if sweep:
        calls.append(partial(rate_figure, sweep, out_dir / "rate_sweep.png"))
    for key, log in main.logs.items():
        e, pn, sn, m = key
        rec = next(t for t in main.trials if (t.experiment, t.pattern, t.sample_number, t.method) == key)
        unit = "rad" if quantity(e) == "position" else "Nm"
        title = (f"{e} experiment, pattern {pn}, sample {sn} ({rec.sample}), {m}: "
                 f"RMSE {rec.rmse_true:.4f} {unit} true, {rec.rmse_measured:.4f} {unit} measured")
        if e in CYCLE_EXPERIMENTS:
            cyc = cycle_from_meta(main.meta.get("cycle"))
            ref = cycle_commands(e, main.rate_hz, len(log) / main.rate_hz, cyc)["reference"]
            calls.append(partial(cycle_figure, log, out_dir / f"{_trial_name(key)}.png", experiment=quantity(e),
                                 title=title, reference=ref))
            continue
        command = paper_position_command if e == "position" else paper_force_command
        ref = command(main.rate_hz, len(log) / main.rate_hz)
        calls.append(partial(trial_figure, log, out_dir / f"{_trial_name(key)}.png", experiment=e, title=title,
                             reference=ref))
    run_calls(calls, jobs)


def _print(main, sweep, json_path: Path, out_dir: Path) -> None:
    from rich.console import Console

    from hil.experiments.stats import TEST_NAME
    from hil.experiments.tables import alpha_rows, comparison_rows, failure_rows, pattern_rows, rate_rows, rich_table

    con = Console(highlight=False)
    if not con.is_terminal:
        con = Console(width=170, highlight=False)  # piped to a file or CI log: do not squeeze the tables to 80 columns
    m, t = main.meta, main.timing
    con.print(rich_table(f"Per pattern, ground truth ({m['rate_hz'] / 1000:g} kHz, {TEST_NAME})",
                         pattern_rows(main, "truth")))
    con.print(rich_table("Per pattern, measured (filtered encoder position / RFOB force)",
                         pattern_rows(main, "measured")))
    if comparison_rows(main)[1]:
        con.print(rich_table("Paper vs ours: mean RMSE over all patterns", comparison_rows(main)))
    if sweep:
        con.print(rich_table("Loop rate", rate_rows(sweep)))
    con.print(rich_table("Proposed trials: alpha and limits", alpha_rows(main)))
    fr = failure_rows(main)
    if fr[1]:
        con.print(rich_table(f"Failed trials (safety trips): {len(fr[1])}", fr))
    from hil.experiments.tables import transition_rows

    if any("transitions" in main.summary[e] for e in m["experiments"]):
        con.print(rich_table(f"Contact and release (estimator {m.get('estimator_method', '?')})",
                             transition_rows(main)))
    for e in m["experiments"]:
        a = main.overall(e, "truth")
        worst = max(c["p"] for c in main.summary[e]["truth"]["patterns"].values())
        sp = main.summary[e]["success"]["all"]["proposed"]
        target = 0.80 if e in ("position-cycle", "force-cycle") else 0.75
        if e == "object-swap":
            vs = (main.summary[e].get("vs_unchanged") or {}).get("all") or {}
            d = vs.get("swap_vs_unchanged")
            con.print(f"object-swap: proposed {100 * d:+.1f}% against its RMSE on the same samples unchanged "
                      f"(target within 25%)" if d is not None else
                      "object-swap: run it with position-cycle to compare with the unchanged objects")
            continue
        ok = a["reduction"] >= target and worst < 0.05 and sp["n_failed"] == 0
        con.print(f"{e}: reduction {100 * a['reduction']:.1f}% on ground truth, worst pattern p = {worst:.2g}, "
                  f"proposed success {sp['n'] - sp['n_failed']}/{sp['n']}: "
                  f"{'meets' if ok else 'MISSES'} the target (>= {100 * target:.0f}%, p < 0.05 in every "
                  f"pattern, no proposed trip)")
    con.print(f"{len(main.trials)} replays + {len(main.demos)} demonstrations in {t['wall_s']:.2f} s on "
              f"{t['jobs']} jobs ({t['ns_per_step']:.0f} ns per closed-loop step); results {json_path}, "
              f"figures and summary.md in {out_dir}")

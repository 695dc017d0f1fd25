"""The results of a run: every trial's record in plan order, the summary, the metadata."""

from __future__ import annotations

from hil.experiments import cycles
from hil.experiments.patterns import CYCLE_EXPERIMENTS
from hil.experiments.reproduce.planning import Plan, estimator_name
from hil.experiments.results import STAT_FIELDS, TRANSITION_FIELDS, Results, TrialRecord, summarize


def collect(p: Plan, jobs: int, wall_s: float, demo_info: dict, replay_out: list, logs: dict) -> Results:
    """``demo_info``: DemoTask.key -> info; ``replay_out``: (ReplayTask, info) in any order."""
    cfg = p.config
    order = {t: i for i, t in enumerate(p.replays)}
    replay_out = sorted(replay_out, key=lambda ti: order[ti[0]])
    demo_sample = {d.key: d.sample for d in p.demos}
    trials = [
        TrialRecord(
            experiment=t.experiment, pattern=t.pattern, sample_number=t.sample_number, sample=t.sample,
            method=t.method, repeat=t.repeat, seed=t.seed, rmse_true=i["rmse_true"],
            rmse_measured=i["rmse_measured"], alpha_a_mean=i["alpha_a_mean"],
            est_ok_fraction=i["est_ok_fraction"],
            demo_a=demo_sample[t.demo_a], demo_b=demo_sample[t.demo_b] if t.demo_b else None,
            **{f: i[f] for f in STAT_FIELDS},
            **{f: i[f] for f in TRANSITION_FIELDS if f in i},
        )
        for t, i in replay_out
    ]
    demos = [
        {"experiment": d.experiment, "repeat": d.repeat, "sample_number": d.sample_number, "sample": d.sample,
         "seed": d.seed, "rmse_true": demo_info[d.key]["rmse_true"],
         "rmse_measured": demo_info[d.key]["rmse_measured"],
         **{f: demo_info[d.key][f] for f in STAT_FIELDS if f in demo_info[d.key]
            and f != "min_force_command_nm"}}
        for d in p.demos
    ]
    steps = sum(i["steps"] for i in demo_info.values()) + sum(i["steps"] for _, i in replay_out)
    cpu_s = sum(i["cpu_s"] for i in demo_info.values()) + sum(i["cpu_s"] for _, i in replay_out)
    summary = summarize(trials, cfg.experiments, [pt.number for pt in cfg.patterns])
    for e in cfg.experiments:
        if e in CYCLE_EXPERIMENTS:
            summary[e]["transitions"] = cycles.transition_summary(trials, e)
    if "object-swap" in cfg.experiments:
        summary["object-swap"]["vs_unchanged"] = cycles.swap_vs_unchanged(trials)
    return Results(
        meta={
            "rate_hz": cfg.rate_hz,
            "duration_s": cfg.duration_s,
            "repeats": cfg.repeats,
            "seed": cfg.seed,
            "samples_file": str(p.samples_path),
            "safety_limits": p.limits.model_dump(),
            "adaptation_method": p.gains.adaptation.method,
            "estimator_method": estimator_name(p.gains),
            **({"cycle": cycles.cycle_meta(p.cycle)} if any(e in CYCLE_EXPERIMENTS for e in cfg.experiments)
               else {}),
            "experiments": list(cfg.experiments),
            "patterns": [pt.number for pt in cfg.patterns],
            "pattern_samples": {
                f"{rp.experiment}:{rp.pattern.number}": {"a": rp.a, "b": rp.b, "c": list(rp.c.values())}
                for rp in p.resolved
            },
            "notes": list(p.notes),
        },
        trials=trials,
        demos=demos,
        summary=summary,
        timing={"wall_s": wall_s, "jobs": jobs, "trial_cpu_s": cpu_s, "steps": steps,
                "ns_per_step": 1e9 * cpu_s / steps if steps else float("nan")},
        logs=logs,
    )

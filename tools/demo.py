"""``hil demo``: the paper's method on the simulated bench, end to end.

Records position-control demonstrations on samples A and B, replays them on
sample C with MRS (A's data, B's data) and with the proposed alpha blending,
prints the RMSE table and writes the figure (command vs response, alpha, K).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from hil.control.commands import paper_force_command, paper_position_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.errors import UsageError
from hil.experiments.trial import run_direct
from hil.plots import plot_runs
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples

EPILOG = """examples:
  hil demo --out out/demo
  hil demo --experiment force --a balloons --b wood_blocks --c erasers --rate-hz 4000
  hil demo --samples my_samples.toml --a foam --b rubber --c felt
"""


def add_subparser(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="capture on A and B, replay on C with MRS and the proposed method (simulated bench)",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    p.add_argument("--experiment", choices=["position", "force"], default="position")
    p.add_argument("--a", default="balloons", help="sample A (default balloons)")
    p.add_argument("--b", default="hard_springs", help="sample B (default hard_springs)")
    p.add_argument("--c", default="sponges", help="sample C, the new object (default sponges)")
    p.add_argument("--samples", type=Path, default=None, help="samples TOML (default configs/samples/table2.toml)")
    p.add_argument("--gains", type=Path, default=None, help="gains TOML (default configs/gains.toml)")
    p.add_argument("--rate-hz", type=float, default=10000.0)
    p.add_argument("--duration-s", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=1)
    p.set_defaults(func=run)


def run(args) -> int:
    t_start = time.perf_counter()
    gains = load_gains(args.gains)
    plant = load_plant_config()
    samples = load_samples(args.samples)
    for role in ("a", "b", "c"):
        name = getattr(args, role)
        if name not in samples:
            raise UsageError(f"unknown sample {name!r} for {role.upper()}; known: {', '.join(samples)}")
    gains.check_rate(args.rate_hz)
    rate = args.rate_hz
    if args.experiment == "position":
        ref = paper_position_command(rate, args.duration_s)
        demo_ctrl = {"mode": ControlMode.POSITION, "position_cmd_rad": ref}
        ref_kw = {"reference_position_rad": ref}
    else:
        ref = paper_force_command(rate, args.duration_s)
        demo_ctrl = {"mode": ControlMode.FORCE, "force_cmd_nm": ref}
        ref_kw = {"reference_force_nm": ref}

    def grip(name, seed):
        return SimulatedGripper(plant, samples[name], 1 / rate, seed=seed)

    demos = {}
    for i, role in enumerate(("a", "b")):
        mode = demo_ctrl["mode"]
        kw = {k: v for k, v in demo_ctrl.items() if k != "mode"}
        res = run_direct(Controller(gains, rate, mode, **kw), grip(getattr(args, role), args.seed + i))
        demos[role] = res.demonstration(args.experiment)
    runs = {}
    plan = {
        f"MRS with A ({args.a})": (ControlMode.MRS, {"demo_a": demos["a"]}),
        f"MRS with B ({args.b})": (ControlMode.MRS, {"demo_a": demos["b"]}),
        "proposed (A+B)": (ControlMode.ADAPTIVE, {"demo_a": demos["a"], "demo_b": demos["b"]}),
    }
    for label, (mode, kw) in plan.items():
        runs[label] = run_direct(Controller(gains, rate, mode, **kw), grip(args.c, args.seed + 10), **ref_kw)

    unit = "rad" if args.experiment == "position" else "N m"
    rows = []
    for label, r in runs.items():
        if args.experiment == "position":
            true, meas = r.rmse_position_true_rad, r.rmse_position_measured_rad
        else:
            true, meas = r.rmse_force_true_nm, r.rmse_force_measured_nm
        rows.append((label, true, meas))
    mrs_mean = (rows[0][1] + rows[1][1]) / 2
    reduction = 100 * (1 - rows[2][1] / mrs_mean)
    args.out.mkdir(parents=True, exist_ok=True)
    fig = plot_runs(
        {label: r.log for label, r in runs.items()},
        args.out / f"demo_{args.experiment}.png",
        **ref_kw,
        title=f"{args.experiment} demonstrations on {args.a} (A) and {args.b} (B), replayed on {args.c} (C)",
    )
    summary = {
        "experiment": args.experiment, "rate_hz": rate, "duration_s": args.duration_s,
        "samples": {"A": args.a, "B": args.b, "C": args.c},
        "rmse": {label: {"ground_truth": t, "measured": m, "unit": unit} for label, t, m in rows},
        "reduction_vs_mean_mrs_percent": reduction,
        "final_estimate": {k: float(runs["proposed (A+B)"].log[k][-1]) for k in ("est_m", "est_d", "est_k", "est_h")},
    }
    (args.out / f"demo_{args.experiment}.json").write_text(json.dumps(summary, indent=2))
    print(f"{args.experiment} experiment at {rate:g} Hz: A = {args.a}, B = {args.b}, C = {args.c}")
    print(f"{'method':<32} {'RMSE truth':>12} {'RMSE measured':>14}  ({unit})")
    for label, true, meas in rows:
        print(f"{label:<32} {true:>12.4f} {meas:>14.4f}")
    print(f"proposed vs mean MRS: {reduction:.0f}% lower RMSE (ground truth)")
    print(f"figure: {fig}")
    print(f"summary: {args.out / f'demo_{args.experiment}.json'}  ({time.perf_counter() - t_start:.1f} s)")
    return 0

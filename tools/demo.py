"""``hil demo``: the lab's daily job on the simulated bench, end to end.

Captures demonstrations on samples A and B, replays them on sample C with MRS
(A's data, B's data) and with the proposed alpha blending, then reads the five
MCAP files back, prints the comparison and writes the figures. The same commands
run at the real bench with ``--link`` (see README, "At the bench").
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from hil.argtypes import finite_float, int_range, output_dir
from hil.errors import UsageError
from hil.jobs.demo import run_demo
from hil.sim.samples import load_samples

EPILOG = """examples:
  hil demo --out out/demo
  hil demo --out out/demo-force --experiment force --a balloons --b wood_blocks --c erasers --force
  hil demo --out out/demo --rate-hz 2000 --link virtual      # through the runtime and a bus
  hil demo --out out/demo-cycle --cycle --estimator contact   # grasp cycles that let go
"""


def add_subparser(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="capture on A and B, replay on C with MRS and the proposed method (simulated bench)",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=output_dir, default=Path("out/demo"), help="output folder (default out/demo)")
    p.add_argument("--experiment", choices=["position", "force"], default="position")
    p.add_argument("--a", default="balloons", help="sample A (default balloons)")
    p.add_argument("--b", default="vinyl_balls", help="sample B (default vinyl_balls)")
    p.add_argument("--c", default="sponges", help="sample C, the new object (default sponges)")
    p.add_argument("--samples", type=Path, default=None, help="samples TOML (default configs/samples/table2.toml)")
    p.add_argument("--rate-hz", type=finite_float(100, 20_000),
                   default=10000.0, help="loop rate (default 10000, the paper's)")
    p.add_argument("--duration-s", type=finite_float(0, 3600, lo_open=True), default=10.0)
    p.add_argument("--seed", type=int_range(0, 2**32 - 1), default=1)
    p.add_argument("--link", default=None,
                   help="link config (configs/links/NAME.toml); default: the in-process simulated bench")
    p.add_argument("--force", action="store_true", help="overwrite files of an earlier demo in --out")
    p.add_argument("--cycle", action="store_true",
                   help="grasp cycles: open, close, eq. (19)/(20) in contact, open again (5 grasps in 10 s); "
                        "(docs/transitions.md)")
    p.add_argument("--estimator", default=None, metavar="METHOD",
                   help="estimator of the replays: paper (eq. 7's 0.1 s window) or contact "
                        "(default: configs/gains.toml's estimator.method)")
    p.add_argument("--pace", action="store_true",
                   help="simulated bench: run at wall-clock speed (e.g. to watch it with --live)")
    from tools.runargs import add_live_args

    add_live_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    t0 = time.perf_counter()
    from tools.runargs import live_config

    kw = {"live": live_config(args), "pace": bool(args.pace), "estimator": args.estimator}
    if args.samples is not None:
        kw["samples_path"] = args.samples
    samples = load_samples(args.samples)
    for role in ("a", "b", "c"):
        name = getattr(args, role)
        if name not in samples:
            raise UsageError(f"unknown sample {name!r} for {role.upper()}; known: {', '.join(samples)}")
    res = run_demo(
        args.out, a=args.a, b=args.b, c=args.c, experiment=args.experiment, rate_hz=args.rate_hz,
        duration_s=args.duration_s, seed=args.seed, link=args.link, force=args.force, cycle=args.cycle, **kw,
    )
    kind = "grasp-cycle " if args.cycle else ""
    print(f"{kind}{args.experiment} demonstrations on {args.a} (A) and {args.b} (B), replayed on {args.c} (C), "
          f"{args.rate_hz:g} Hz")
    print(res.table())
    reduction = None
    if "adaptive" in res.rmse:
        basis = "rmse_true" if "rmse_true" in res.rmse["adaptive"] else "rmse_measured"
        mrs = (res.rmse["mrs-a"][basis] + res.rmse["mrs-b"][basis]) / 2
        reduction = 100.0 * (1.0 - res.rmse["adaptive"][basis] / mrs)
        basis_text = "ground truth" if basis == "rmse_true" else "measured"
        print(f"proposed vs mean MRS: {reduction:.0f}% lower RMSE ({basis_text})")
    summary = {
        "experiment": args.experiment, "rate_hz": args.rate_hz, "samples": {"A": args.a, "B": args.b, "C": args.c},
        "cycle": args.cycle, "estimator": args.estimator, "rmse": res.rmse, "reduction_vs_mean_mrs_percent": reduction,
        "files": {name: str(o.path) for name, o in res.outcomes.items()},
        "figures": [str(p) for p in res.figures],
    }
    summary_path = args.out / "demo-summary.json"
    summary_path.write_text(json.dumps(summary, indent=2))
    print("files: " + ", ".join(str(o.path) for o in res.outcomes.values()))
    print("figures: " + ", ".join(str(p) for p in res.figures))
    print(f"summary: {summary_path}  ({time.perf_counter() - t0:.1f} s)")
    return 0

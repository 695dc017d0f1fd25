"""Excitation amplitude trade-off (docs/excitation.md).

For each excitation scale (times the paper's eq. (8) amplitude, 1.0 = the
paper's literal amplitude), runs pattern 1 of both experiments on two new
samples C and reports the tracking RMSE (ground truth), the relative stiffness
estimation error (median over the settled run) and the excitation amplitude.

Run: .venv/bin/python -m hil.experiments.excitation_study --out docs/figures
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from hil.control.commands import paper_force_command, paper_position_command
from hil.control.config import GainsConfig, load_gains
from hil.control.method import Controller, ControlMode
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples

SCALES = [0.0, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0]
CASES = {
    "position": ("balloons", "hard_springs", ["sponges", "soft_springs"]),
    "force": ("balloons", "wood_blocks", ["vinyl_balls", "erasers"]),
}


def _with_scale(gains: GainsConfig, scale: float) -> GainsConfig:
    return gains.model_copy(update={"excitation": gains.excitation.model_copy(update={"scale": scale})})


def study(rate_hz: float = 10000.0, duration_s: float = 10.0) -> list[dict]:
    base, plant, samples = load_gains(), load_plant_config(), load_samples()
    rows = []
    for experiment, (a, b, cs) in CASES.items():
        if experiment == "position":
            ref = paper_position_command(rate_hz, duration_s)
            demo_kw, ref_kw = {"position_cmd_rad": ref}, {"reference_position_rad": ref}
            mode = ControlMode.POSITION
        else:
            ref = paper_force_command(rate_hz, duration_s)
            demo_kw, ref_kw = {"force_cmd_nm": ref}, {"reference_force_nm": ref}
            mode = ControlMode.FORCE
        demos = [
            run_direct(Controller(base, rate_hz, mode, **demo_kw),
                       SimulatedGripper(plant, samples[n], 1 / rate_hz, seed=i + 1)).demonstration(experiment)
            for i, n in enumerate((a, b))
        ]
        for scale in SCALES:
            gains = _with_scale(base, scale)
            for c in cs:
                out = {}
                for method, m, kw in (
                    ("mrs_a", ControlMode.MRS, {"demo_a": demos[0]}),
                    ("proposed", ControlMode.ADAPTIVE, {"demo_a": demos[0], "demo_b": demos[1]}),
                ):
                    r = run_direct(Controller(gains, rate_hz, m, **kw),
                                   SimulatedGripper(plant, samples[c], 1 / rate_hz, seed=7), **ref_kw)
                    log = r.log
                    settled = (log["t_s"] > 0.5) & (log["t_s"] < duration_s - 0.5) & (log["est_ok"] > 0)
                    kt = log["true_stiffness_nm_per_rad"][settled]
                    k_err = np.median(np.abs(log["est_k"][settled] - kt) / np.maximum(kt, 1e-9))
                    # true damping seen by the RFOB: the sample's plus the unmodelled viscous friction
                    d_true = (samples[c].damping_nms_per_rad + plant.plant.viscous_friction_nms_per_rad
                              - gains.observer.rfob_viscous_friction_nms_per_rad)
                    d_err = np.median(np.abs(log["est_d"][settled] - d_true)) / d_true
                    rmse = r.rmse_position_true_rad if experiment == "position" else r.rmse_force_true_nm
                    out[method] = {"rmse": rmse, "k_rel_error": float(k_err), "d_rel_error": float(d_err),
                                   "noise_rms_nm": float(np.sqrt(np.mean(log["noise_nm"] ** 2)))}
                rows.append({"experiment": experiment, "scale": scale, "sample_c": c, **out})
    return rows


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for col, experiment in enumerate(("position", "force")):
        unit = "rad" if experiment == "position" else "N m"
        for c in CASES[experiment][2]:
            sel = [r for r in rows if r["experiment"] == experiment and r["sample_c"] == c]
            x = [max(r["scale"], 3e-4) for r in sel]
            axes[0, col].plot(x, [r["proposed"]["rmse"] for r in sel], "o-", label=f"proposed on {c}")
            axes[0, col].plot(x, [r["mrs_a"]["rmse"] for r in sel], "s--", label=f"MRS (A) on {c}")
            axes[1, col].plot(x, [100 * r["proposed"]["k_rel_error"] for r in sel], "o-", label=f"K error on {c}")
            axes[1, col].plot(x, [100 * r["proposed"]["d_rel_error"] for r in sel], "^:", label=f"D error on {c}")
        axes[0, col].set_title(f"{experiment} experiment, pattern 1")
        axes[0, col].set_ylabel(f"tracking RMSE ({unit})")
        axes[1, col].set_ylabel("median relative estimation error (%)")
        axes[1, col].set_xlabel("excitation scale (1 = paper's eq. (8); 0 plotted at 3e-4)")
        for ax in axes[:, col]:
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.axvline(0.001, color="k", lw=0.8, ls=":")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def build_parser() -> argparse.ArgumentParser:
    from hil.argtypes import OneLineParser, finite_float, output_dir

    ap = OneLineParser(prog="python -m hil.experiments.excitation_study", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=output_dir, default=Path("docs/figures"))
    ap.add_argument("--rate-hz", type=finite_float(100, 20_000), default=10000.0)
    return ap


def main(argv: list[str] | None = None) -> int:
    from hil.experiments.study_cli import run_study

    args = build_parser().parse_args(argv)
    return run_study(lambda: _run(args))


def _run(args: argparse.Namespace) -> None:
    rows = study(args.rate_hz)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "excitation_tradeoff.json").write_text(json.dumps(rows, indent=1))
    plot(rows, args.out / "excitation_tradeoff.png")
    print(f"{'exp':<9}{'scale':>7} {'C':<13}{'proposed RMSE':>14}{'MRS-A RMSE':>12}{'K err %':>9}{'D err %':>9}"
          f"{'noise rms':>11}")
    for r in rows:
        print(f"{r['experiment']:<9}{r['scale']:>7g} {r['sample_c']:<13}{r['proposed']['rmse']:>14.4f}"
              f"{r['mrs_a']['rmse']:>12.4g}{100 * r['proposed']['k_rel_error']:>9.3g}"
              f"{100 * r['proposed']['d_rel_error']:>9.3g}"
              f"{r['proposed']['noise_rms_nm']:>11.4g}")
    print(f"wrote {args.out / 'excitation_tradeoff.png'} and .json")


if __name__ == "__main__":
    sys.exit(main())

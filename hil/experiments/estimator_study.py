"""Why damping leaks into K (docs/excitation.md): the estimator's K and D errors 0.2 s after
contact on randomized samples, with and without encoder quantization, at several excitation
scales, and with the sample's damping set to zero.

Each case is an MRS replay (excitation on, as in every replay) of a demonstration recorded on
Table 2's sponges, run for 1 s; the compiled loop below is the harness's (controller_tick, then
plant_step) except that it can feed the controller the true finger angle instead of the encoder's
quantized one, which is the point of the study.

Run: .venv/bin/python -m hil.experiments.estimator_study [--rows 3 --sample-seed 7] [--estimator paper] [--gains FILE]
     [--separate-md] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from numba import njit

from hil.argtypes import OneLineParser, int_range, output_file
from hil.control.commands import paper_force_command, paper_position_command
from hil.control.config import GainsConfig, load_gains, with_estimator
from hil.control.method import Controller, ControlMode, controller_tick
from hil.experiments.randomized import draw_rows
from hil.experiments.study_cli import SEED_MAX, estimator_setting, run_study
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper, load_plant_config, plant_measured_position, plant_step
from hil.sim.samples import Sample, load_samples

CASES = ((0.001, True), (0.001, False), (0.01, True), (0.03, True))   # (excitation scale, quantized encoder)
CHECK_S = 0.2


@njit(cache=True)
def _loop(n, plant, quantized, k_est, k_true, d_est, c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc,
          exc_ring, omega, est, est_ring, est_normal, est_rhs, est_work, al, out):
    for k in range(n):
        x = plant_measured_position(plant) if quantized else plant[0].position_rad
        k_true[k] = plant[0].tangent_nm_per_rad
        tau = controller_tick(c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc, exc_ring, omega,
                              est, est_ring, est_normal, est_rhs, est_work, al, out, x)
        k_est[k] = est[0].k
        d_est[k] = est[0].d
        plant_step(plant, tau)


ESTIMATOR_SETTINGS: dict = {}   # extra estimator settings for the whole study (--separate-md)
GAINS_PATH: Path | None = None  # --gains: another gains file for the whole study


def _scaled(g: GainsConfig, scale: float, method: str | None = None) -> GainsConfig:
    g = g.model_copy(update={"excitation": g.excitation.model_copy(update={"scale": scale})})
    return with_estimator(g, method, **ESTIMATOR_SETTINGS)


def study_samples(rows: int = 3, sample_seed: int = 7) -> list[tuple[str, Sample]]:
    """The study's samples: (experiment, sample), the first six per experiment of ``draw_rows``."""
    drawn = [s for r in draw_rows(rows, sample_seed) for s in r.values()]
    return [(e, s) for e in ("position", "force") for s in [s for s in drawn if getattr(s, f"{e}_number")][:6]]


def mrs_replay(g: GainsConfig, sample: Sample, experiment: str, rate_hz: float = 10_000.0
               ) -> tuple[Controller, SimulatedGripper]:
    """The study's case: a controller replaying by MRS a demonstration recorded on Table 2's
    sponges (seed 1), and the gripper holding ``sample`` (seed 3) it replays on."""
    plant = load_plant_config()
    demo_sample = load_samples()["sponges"]
    if experiment == "position":
        cmd = paper_position_command(rate_hz, 10.0)
        ctrl = Controller(g, rate_hz, ControlMode.POSITION, position_cmd_rad=cmd)
    else:
        cmd = paper_force_command(rate_hz, 10.0)
        ctrl = Controller(g, rate_hz, ControlMode.FORCE, force_cmd_nm=cmd)
    demo = run_direct(ctrl, SimulatedGripper(plant, demo_sample, 1 / rate_hz, seed=1)).demonstration(experiment)
    return Controller(g, rate_hz, ControlMode.MRS, demo_a=demo), SimulatedGripper(plant, sample, 1 / rate_hz, seed=3)


def errors(sample: Sample, experiment: str, scale: float, quantized: bool, rate_hz: float = 10_000.0,
           method: str | None = None) -> tuple:
    """(K error, D error) 0.2 s into an MRS replay; ``method`` the estimator (default: configs/gains.toml's)."""
    replay, grip = mrs_replay(_scaled(load_gains(GAINS_PATH), scale, method), sample, experiment, rate_hz)
    n = int(round(1.0 * rate_hz))
    k_est, k_true, d_est = np.zeros(n), np.zeros(n), np.zeros(n)
    _loop(n, grip.rec, quantized, k_est, k_true, d_est, *replay.args)
    i = int(round(CHECK_S * rate_hz))
    d = sample.damping_nms_per_rad
    return float(k_est[i] / k_true[i] - 1.0), (float(d_est[i] / d - 1.0) if d > 0 else None)


def study(rows: int = 3, sample_seed: int = 7, method: str | None = None) -> list[dict]:
    out = []
    for e, s in study_samples(rows, sample_seed):
        rec = {"experiment": e, "k": s.stiffness_at_ref_nm_per_rad, "b": s.hardening_per_rad,
               "d": s.damping_nms_per_rad, "cases": []}
        for scale, q in CASES:
            ke, de = errors(s, e, scale, q, method=method)
            rec["cases"].append({"scale": scale, "quantized": q, "k_error": ke, "d_error": de})
        ke, _ = errors(s.model_copy(update={"damping_nms_per_rad": 0.0}), e, 0.001, True, method=method)
        rec["k_error_no_damping"] = ke
        out.append(rec)
        print(markdown_row(rec), flush=True)
    return out


def markdown_head() -> str:
    cols = [f"scale {s:g}{'' if q else ', exact x'}: K / D err %" for s, q in CASES]
    return ("| experiment | k, b, d | " + " | ".join(cols) + " | d = 0: K err % |\n"
            + "| --- " * (len(cols) + 3) + "|")


def markdown_row(r: dict) -> str:
    cells = [f"{100 * c['k_error']:+.1f} / {100 * c['d_error']:+.0f}" for c in r["cases"]]
    return (f"| {r['experiment']} | {r['k']:.2f}, {r['b']:.2f}, {r['d']:.4f} | " + " | ".join(cells)
            + f" | {100 * r['k_error_no_damping']:+.1f} |")


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="python -m hil.experiments.estimator_study", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", type=int_range(1, 1000), default=3,
                    help="randomized rows to draw (six samples each); the first six samples per experiment are studied")
    ap.add_argument("--sample-seed", type=int_range(0, SEED_MAX), default=7)
    ap.add_argument("--json", type=output_file, default=None)
    ap.add_argument("--gains", type=Path, default=None,
                    help="gains file (default: configs/gains.toml), e.g. with the plant's friction in [observer]")
    ap.add_argument("--estimator", choices=("paper", "contact"), default=None,
                    help="estimator.method (default: configs/gains.toml's)")
    ap.add_argument("--separate-md", action="store_true",
                    help="contact estimator with M and D from the excitation band (estimator.separate_md)")
    ap.add_argument("--set", type=estimator_setting, action="append", default=[], metavar="KEY=VALUE",
                    help="an [estimator] setting for the whole study, e.g. md_skip_s=0.1 (repeatable)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_study(lambda: _run(args))


def _run(args: argparse.Namespace) -> None:
    global GAINS_PATH
    settings = dict(args.set)
    if args.separate_md:
        settings["separate_md"] = True
    # the whole study's gains, validated once here: the file, then the settings on it
    with_estimator(load_gains(args.gains), args.estimator, **settings)
    GAINS_PATH = args.gains
    ESTIMATOR_SETTINGS.clear()
    ESTIMATOR_SETTINGS.update(settings)
    print(markdown_head(), flush=True)
    res = study(args.rows, args.sample_seed, args.estimator)
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    sys.exit(main())

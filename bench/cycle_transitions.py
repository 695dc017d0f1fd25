"""Grasp cycles on the simulated bench: the figures of docs/transitions.md.

Runs the position cycle (eq. 19 in contact) and the force cycle (FORCE_HANDOVER,
eq. 20 in contact) on samples of Table 2 and the layered sample, prints per run
the grasps (contacts >= 0.1 s), the smallest free-space excursion, the largest
true force in free space, the hand-over overshoot and the in-contact RMSE, and
draws one full cycle per kind to docs/figures/transitions_*.png.

Run: .venv/bin/python bench/cycle_transitions.py [--rate-hz 10000] [--blend-s 0.05] [--no-figures]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from hil.argtypes import OneLineParser, finite_float
from hil.control.commands import GraspCycle, force_cycle_commands, position_cycle_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.experiments.study_cli import run_study
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import CHANGING_SAMPLES_PATH, load_sample_file, load_samples

FIG_DIR = Path(__file__).resolve().parent.parent / "docs" / "figures"


def _grasps(log, rate_hz):
    d = np.diff(np.r_[0, log["true_in_contact"] > 0.5, 0].astype(int))
    return [(a, b) for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True)
            if (b - a) / rate_hz >= 0.1]


def _summary(log, rate_hz, cycle, f_cmd=None, blend_s=0.0):
    g = _grasps(log, rate_hz)
    exc = [cycle.contact_rad - log["true_position_rad"][b1:a2].min() for (_, b1), (a2, _) in zip(g, g[1:],
                                                                                                    strict=False)]
    free = log["true_in_contact"] < 0.5
    out = {"grasps": len(g), "min_excursion_rad": min(exc) if exc else float("nan"),
           "max_free_force_nm": float(log["true_force_nm"][free].max())}
    if f_cmd is not None:
        w = log["w_for"]
        span = int((blend_s + 0.1) * rate_hz)
        starts = np.flatnonzero(np.diff((w > 0).astype(int)) == 1)
        out["overshoot_nm"] = max(log["true_force_nm"][i:i + span].max() - f_cmd[i:i + span].max() for i in starts)
        full = w == 1.0
        out["rmse_in_force_nm"] = float(np.sqrt(np.mean((log["true_force_nm"] - f_cmd)[full] ** 2)))
    return out


def _plot(log, rate_hz, title, path, cmd_key, true_key, unit):
    t = np.arange(len(log)) / rate_hz
    fig = Figure(figsize=(9, 7))
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t, log[cmd_key], lw=0.8, label="command")
    axes[0].plot(t, log[true_key], lw=0.8, label="truth")
    axes[0].set_ylabel(unit)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[1].plot(t, log["true_position_rad"], lw=0.8, label="true position")
    axes[1].set_ylabel("rad")
    axes[1].legend(loc="upper right", fontsize=7)
    axes[2].plot(t, log["true_in_contact"], lw=0.8, label="in contact (truth)")
    axes[2].plot(t, log["w_for"], lw=0.8, label="w_for")
    axes[2].legend(loc="upper right", fontsize=7)
    axes[3].plot(t, log["true_stiffness_nm_per_rad"], lw=0.8, label="true tangent stiffness")
    axes[3].set_ylabel("N m/rad")
    axes[3].set_xlabel("t (s)")
    axes[3].legend(loc="upper right", fontsize=7)
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/cycle_transitions.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate-hz", type=finite_float(100, 100_000), default=10_000.0)
    ap.add_argument("--blend-s", type=finite_float(0, 1, lo_open=True), default=None,
                    help="hand-over blend (default: configs/gains.toml)")
    ap.add_argument("--no-figures", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> None:
    a = build_parser().parse_args(argv)
    rate = a.rate_hz
    gains = load_gains()
    if a.blend_s is not None:
        gains = gains.model_copy(update={"handover": gains.handover.model_copy(update={"blend_s": a.blend_s})})
    cycle = GraspCycle()
    pc = load_plant_config()
    pc = pc.model_copy(update={"plant": pc.plant.model_copy(update=cycle.simulated_plant())})
    samples = {**load_samples(), **load_sample_file(CHANGING_SAMPLES_PATH).samples}
    x = position_cycle_command(rate, 10.0, cycle)
    xf, f, intent = force_cycle_commands(rate, 10.0, cycle)
    print(f"rate {rate:g} Hz, hand-over blend {gains.handover.blend_s:g} s")
    for name in ("balloons", "sponges", "hard_springs", "skinned_spring"):
        log = run_direct(Controller(gains, rate, ControlMode.POSITION, position_cmd_rad=x),
                         SimulatedGripper(pc, samples[name], 1 / rate, seed=1)).log
        s = _summary(log, rate, cycle)
        rm = float(np.sqrt(np.mean((log["true_position_rad"] - x) ** 2)))
        print(f"position {name:15s} grasps {s['grasps']}  min excursion {s['min_excursion_rad']:.3f} rad  "
              f"max free force {s['max_free_force_nm']:.1e} Nm  RMSE {rm:.4f} rad")
        if name == "skinned_spring" and not a.no_figures:
            _plot(log, rate, "position cycle, layered sample (balloon skin over hard-spring core)",
                  FIG_DIR / "transitions_position_cycle_layered.png", "x_cmd_rad", "true_position_rad", "rad")
    for name in ("balloons", "vinyl_balls", "hard_springs", "wood_blocks", "skinned_spring"):
        ctrl = Controller(gains, rate, ControlMode.FORCE_HANDOVER, position_cmd_rad=xf, force_cmd_nm=f,
                          grasp_intent=intent)
        log = run_direct(ctrl, SimulatedGripper(pc, samples[name], 1 / rate, seed=1)).log
        s = _summary(log, rate, cycle, f, gains.handover.blend_s)
        print(f"force    {name:15s} grasps {s['grasps']}  min excursion {s['min_excursion_rad']:.3f} rad  "
              f"max free force {s['max_free_force_nm']:.1e} Nm  overshoot {s['overshoot_nm']:.4f} Nm  "
              f"RMSE (w_for = 1) {s['rmse_in_force_nm']:.4f} Nm")
        if name == "vinyl_balls" and not a.no_figures:
            _plot(log, rate, f"force cycle with hand-over, vinyl balls (blend {gains.handover.blend_s:g} s)",
                  FIG_DIR / "transitions_force_cycle.png", "f_cmd_nm", "true_force_nm", "N m")


if __name__ == "__main__":
    sys.exit(run_study(main))

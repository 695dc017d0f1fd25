"""Re-convergence of the impedance estimate after contact (issue 14), from a trial's log,
and the study of docs/transitions.md: MRS replays of grasp-cycle demonstrations on every
Table 2 sample, paper and contact estimator side by side.

Run: .venv/bin/python -m hil.experiments.reconvergence [--estimators paper,contact]
     [--cycles position,force] [--samples balloons,...] [--rate-hz 10000] [--duration-s 10]
     [--seeds 1:3,2:4] [--set separate_md=true ...]

Re-convergence is defined once, in :mod:`hil.experiments.cycles` (events and
``reconvergence_s``): from the true contact onset until the estimated K stays within 10%
of the true tangent up to the horizon (0.3 s, the end of the contact less 50 ms, or the
next event). This study reports contact onsets only; one that never settles counts its
whole span (a lower bound, flagged ``settled`` False).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from hil.argtypes import OneLineParser, finite_float
from hil.control.commands import GraspCycle, force_cycle_commands, position_cycle_command
from hil.control.config import GainsConfig, load_gains, with_estimator
from hil.control.method import Controller, ControlMode
from hil.errors import UsageError
from hil.estimation.contact import METHODS
from hil.experiments import cycles
from hil.experiments.study_cli import comma_choices, estimator_setting, run_study, seed_pairs
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples


def reconvergence_s(log: np.ndarray, rate_hz: float) -> list[tuple[float, bool]]:
    """Per true contact onset: (re-convergence time in s, settled). The definition is
    hil.experiments.cycles.reconvergence_s (one definition for the experiments and this
    study); a contact that never settles counts its whole span, flagged False."""
    ev = [e for e in cycles.events(log, rate_hz) if e[2] == "contact"]
    out = []
    for (i0, end, _), t in zip(ev, cycles.reconvergence_s(log, rate_hz, ev), strict=True):
        span_s = (min(end - int(round(cycles.RELEASE_MARGIN_S * rate_hz)),
                      i0 + int(round(cycles.HORIZON_S * rate_hz))) - i0) / rate_hz
        out.append((span_s, False) if t is None else (t, True))
    return out


def cycle_replay_log(gains: GainsConfig, sample_name: str, cycle_kind: str, rate_hz: float = 10_000.0,
                     duration_s: float = 10.0, demo_seed: int = 1, replay_seed: int = 3) -> np.ndarray:
    """Record a grasp-cycle demonstration on the sample (position: POSITION control of the
    cycle; force: FORCE_HANDOVER), replay it by MRS (excitation on) on the same sample; the
    replay's log. Demonstration and replay run the estimator of ``gains``."""
    cycle = GraspCycle()
    pc = load_plant_config()
    pc = pc.model_copy(update={"plant": pc.plant.model_copy(update=cycle.simulated_plant())})
    s = load_samples()[sample_name]
    if cycle_kind == "position":
        ctrl = Controller(gains, rate_hz, ControlMode.POSITION,
                          position_cmd_rad=position_cycle_command(rate_hz, duration_s, cycle))
    else:
        xf, f, intent = force_cycle_commands(rate_hz, duration_s, cycle)
        ctrl = Controller(gains, rate_hz, ControlMode.FORCE_HANDOVER, position_cmd_rad=xf, force_cmd_nm=f,
                          grasp_intent=intent)
    demo = run_direct(ctrl, SimulatedGripper(pc, s, 1 / rate_hz, seed=demo_seed)).demonstration(cycle_kind)
    return run_direct(Controller(gains, rate_hz, ControlMode.MRS, demo_a=demo),
                      SimulatedGripper(pc, s, 1 / rate_hz, seed=replay_seed)).log


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="python -m hil.experiments.reconvergence", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--estimators", type=comma_choices(METHODS, "estimators"), default=list(METHODS))
    ap.add_argument("--cycles", type=comma_choices(("position", "force"), "cycles"), default=["position", "force"])
    names = list(load_samples())
    ap.add_argument("--samples", type=comma_choices(names, "samples"), default=names)
    ap.add_argument("--rate-hz", type=finite_float(100, 100_000), default=10_000.0)
    ap.add_argument("--duration-s", type=finite_float(0, 600, lo_open=True), default=10.0)
    ap.add_argument("--seeds", type=seed_pairs, default=[(1, 3)], metavar="DEMO:REPLAY,...",
                    help="plant noise seeds of the demonstration and the replay; several pairs pool their contacts "
                         "(e.g. 1:3,2:4,5:6,7:8)")
    ap.add_argument("--set", type=estimator_setting, action="append", default=[], metavar="KEY=VALUE",
                    help="an [estimator] setting for this run, e.g. separate_md=true (repeatable)")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    return run_study(lambda: _table(a))


def _table(a: argparse.Namespace) -> None:
    settings = dict(a.set)
    print("| estimator | cycle | sample | contacts | median (ms) | worst (ms) | all settled |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for method in a.estimators:
        g = with_estimator(load_gains(), method, **settings)
        for kind in a.cycles:
            for name in a.samples:
                rc = [r for sd, sr in a.seeds for r in
                      reconvergence_s(cycle_replay_log(g, name, kind, a.rate_hz, a.duration_s, sd, sr), a.rate_hz)]
                if not rc:
                    raise UsageError(f"{kind} cycle on {name}: no contact of at least "
                                     f"{1e3 * cycles.MIN_CONTACT_S:g} ms in {a.duration_s:g} s")
                t_ms = np.array([r[0] for r in rc]) * 1e3
                print(f"| {method} | {kind} | {name} | {len(rc)} | {np.median(t_ms):.1f} | {t_ms.max():.1f} | "
                      f"{'yes' if all(r[1] for r in rc) else 'no'} |", flush=True)


if __name__ == "__main__":
    sys.exit(main())

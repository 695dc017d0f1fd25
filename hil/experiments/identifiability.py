"""Where the contact estimator's D (and K) error 0.2 s after contact comes from, on the
estimator study's samples (docs/excitation.md, "How far D and M are identifiable").

Each case is the estimator study's (hil.experiments.estimator_study: an MRS replay of a
demonstration recorded on Table 2's sponges, default excitation). The replay runs to the study's
instant; there the estimator's own window (its ring: the weighted regressors and force it
fits, the samples since its last restart) is refitted offline, with each source of error
taken out in turn:

- ``estimator``: the window as it is, with the priors of configs/gains.toml (the curvature
  prior's weight as faded in that tick). Equals the online estimate (tests/test_identifiability.py:
  a refit that did not would measure something else);
- ``true force``: the plant's contact force through the same Q(s)^2 in place of the RFOB's;
- ``true position``: the regressors x'_f, x_f from the plant's true angle in place of the
  edge-timed encoder position;
- ``true velocity``: only x'_f from the plant's true angle, x_f and the force as the estimator
  has them (where the soft force samples' K is lost, docs/excitation.md "Other draws");
- ``true both``: both.

Each source is fitted with the curvature prior (``quad_ridge_rad``) as configured and with
none. The same weights, transient term and D prior in all. Printed: K error against the true
tangent and D error against the sample's damping, in %.

Run: .venv/bin/python -m hil.experiments.identifiability [--rows 3 --sample-seed 7] [--scale S]
     [--set KEY=VALUE ...] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np
from numba import njit

from hil.argtypes import OneLineParser, finite_float, int_range, output_file
from hil.control.config import load_gains, with_estimator
from hil.control.method import controller_tick
from hil.estimation.contact import curvature_prior4
from hil.experiments.error_budget import _cascade, lowpass
from hil.experiments.estimator_study import CHECK_S, mrs_replay, study_samples
from hil.experiments.study_cli import SEED_MAX, estimator_setting, run_study
from hil.sim.plant import plant_measured_position, plant_step
from hil.sim.samples import Sample

RATE_HZ = 10_000.0
SOURCES = ("estimator", "true force", "true position", "true velocity", "true both")


@njit(cache=True)
def _run_to(n, plant, x_true, f_true, k_true, c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc, exc_ring,
            omega, est, est_ring, est_normal, est_rhs, est_work, al, out):
    """n ticks of the study's loop (controller on the encoder reading, then the plant), logging
    the plant's true angle, contact force and tangent stiffness as the controller sees each tick."""
    for k in range(n):
        x_true[k] = plant[0].position_rad
        f_true[k] = plant[0].contact_force_nm
        k_true[k] = plant[0].tangent_nm_per_rad
        tau = controller_tick(c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc, exc_ring, omega,
                              est, est_ring, est_normal, est_rhs, est_work, al, out, plant_measured_position(plant))
        plant_step(plant, tau)


def _fit(v, x, sw, y, x0, tr_col, d_ridge2, quad_ridge4):
    """The contact method's weighted fit of f = D x'_f + K u + C u^2 + H (+ c a^k), u = x_f - x0,
    with its priors D = 0 and C = 0 as extra rows; returns (D, K)."""
    u = x - x0
    cols = [sw * v, sw * u, sw * u * u, sw]
    if tr_col is not None:
        cols.append(sw * tr_col)
    a = np.column_stack(cols)
    b = sw * y
    s0 = float(np.sum(sw * sw))
    prior = np.zeros((2, a.shape[1]))
    prior[0, 0] = math.sqrt(s0 * d_ridge2)
    prior[1, 2] = math.sqrt(s0 * quad_ridge4)
    theta = np.linalg.lstsq(np.vstack([a, prior]), np.concatenate([b, [0.0, 0.0]]), rcond=None)[0]
    return float(theta[0]), float(theta[1])


def decompose(sample: Sample, experiment: str, scale: float = 0.001, settings: dict | None = None) -> dict:
    """The case's online K, D at the study's instant and the refits of :data:`SOURCES`, each
    with the curvature prior as configured (``prior``) and none (``no prior``); ``settings``:
    [estimator] settings over configs/gains.toml's."""
    g = with_estimator(load_gains(), "contact", **(settings or {}))
    g = g.model_copy(update={"excitation": g.excitation.model_copy(update={"scale": scale})})
    replay, grip = mrs_replay(g, sample, experiment, RATE_HZ)
    n = int(round(CHECK_S * RATE_HZ)) + 1
    x_true, f_true, tangent = np.zeros(n), np.zeros(n), np.zeros(n)
    _run_to(n, grip.rec, x_true, f_true, tangent, *replay.args)
    r = replay.estimator.rec[0]
    ring = replay.estimator.ring
    count, n_window = int(r["count"]), int(r["n_window"])
    rows = (int(r["idx"]) - count + np.arange(count)) % n_window   # oldest .. newest
    ticks = n - count + np.arange(count)                             # their ticks
    w = ring[rows]
    sw = w[:, 3]
    est_v, est_x, est_y = w[:, 1] / sw, w[:, 2] / sw, w[:, 4] / sw
    a = float(r["a"])
    _, true_v, true_x = _cascade(x_true, float(r["g"]), a)
    true_y = lowpass(lowpass(f_true, a), a)
    true_x_tangent = float(true_x[-1])           # K is the tangent at x_f before the further stages
    for _ in range(int(r["xq_stages"])):         # estimator.regressor_stages: the same Q stages on all
        true_v, true_x, true_y = lowpass(true_v, a), lowpass(true_x, a), lowpass(true_y, a)
    k_idx = int(r["tr_next"]) - count + np.arange(count)
    tr_col = np.where(k_idx < int(r["tr_len"]), a ** np.maximum(k_idx, 0), 0.0) if r["tr_active"] == 1 else None
    k_true = float(tangent[-1])   # at the estimate's tick, as estimator_study reads it
    d_true = sample.damping_nms_per_rad
    out = {"experiment": experiment, "k": sample.stiffness_at_ref_nm_per_rad, "b": sample.hardening_per_rad,
           "d": d_true, "window_s": count / RATE_HZ, "span_rad": float(np.ptp(x_true[ticks])),
           "online": {"k_error": float(r["k"]) / k_true - 1.0, "d_error": float(r["d"]) / d_true - 1.0}}
    # x_f with the position K is the tangent at: the estimator's own, or the plant's, before the stages
    est_xt, true_xt = (est_x, float(r["x_tangent"])), (true_x[ticks], true_x_tangent)
    signals = {"estimator": (est_v, est_xt, est_y), "true force": (est_v, est_xt, true_y[ticks]),
               "true position": (true_v[ticks], true_xt, est_y),
               "true velocity": (true_v[ticks], est_xt, est_y),
               "true both": (true_v[ticks], true_xt, true_y[ticks])}
    quad4 = float(curvature_prior4(r))   # the prior's weight as the estimator had it in this tick's solve
    for name in SOURCES:
        v, (x, x0), y = signals[name]
        for prior, q4 in (("prior", quad4), ("no prior", 0.0)):
            d, k = _fit(v, x, sw, y, x0, tr_col, float(r["d_ridge2"]), q4)
            out[f"{name}, {prior}"] = {"k_error": k / k_true - 1.0, "d_error": d / d_true - 1.0}
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="python -m hil.experiments.identifiability", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", type=int_range(1, 1000), default=3,
                    help="randomized rows to draw (six samples each); the first six samples per experiment are studied")
    ap.add_argument("--sample-seed", type=int_range(0, SEED_MAX), default=7)
    ap.add_argument("--scale", type=finite_float(0.0, 1.0), default=0.001, help="excitation.scale (default 0.001)")
    ap.add_argument("--json", type=output_file, default=None)
    ap.add_argument("--set", type=estimator_setting, action="append", default=[], metavar="KEY=VALUE",
                    help="an [estimator] setting for the whole study, e.g. quad_ridge_rad=0.02 (repeatable)")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    return run_study(lambda: _table(a))


def _table(a: argparse.Namespace) -> None:
    cols = [f"{s}, {p}" for s in SOURCES for p in ("prior", "no prior")]
    print("| experiment | k, b, d | window, span | online | " + " | ".join(cols) + " |")
    print("| --- " * (len(cols) + 4) + "|")
    res = []
    for e, s in study_samples(a.rows, a.sample_seed):
        r = decompose(s, e, a.scale, dict(a.set))
        res.append(r)
        cells = [f"{100 * r[c]['k_error']:+.1f} / {100 * r[c]['d_error']:+.0f}" for c in ["online", *cols]]
        print(f"| {e} | {r['k']:.2f}, {r['b']:.2f}, {r['d']:.4f} | {1000 * r['window_s']:.0f} ms, "
              f"{1000 * r['span_rad']:.1f} mrad | " + " | ".join(cells) + " |", flush=True)
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    sys.exit(main())

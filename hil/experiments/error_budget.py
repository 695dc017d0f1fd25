"""Where the contact estimator's K error in a force cycle comes from (docs/control.md,
"Force cycles: K follows D").

Replays a force-cycle demonstration by MRS on one sample (the trial of
``python -m hil.experiments.reconvergence --cycles force``), then refits the contact
method's model offline, f = D x' + K u + C u^2 + H with u = x_f - x_f(now), over each
contact from its true onset to a few instants after it, with three forces:

- ``rfob``: what the estimator fits, Q f_rfob less the RFOB's J (1 - Q) x''_f term;
- ``aligned``: the same with the torque the amplifier applied (one period later than
  the RFOB assumes: the observer is linear in the torque, so this is exact);
- ``coulomb-true-v``: ``aligned`` with the RFOB's Coulomb term evaluated on the finger's true
  velocity instead of the pseudo-differentiated one (a simulation-only diagnostic);
- ``estimator``: what the contact estimator fitted before item 8 (docs/control.md, items 6 and 7;
  not the actuation alignment or the transient term of item 8):
  ``rfob`` with the RFOB's Coulomb term re-evaluated on x'_f, weighted near standstill, on
  the regressors of the edge-timed position;
- ``true``: the plant's contact force through the same Q(s)^2.

Each is fitted with D free and with D fixed at the sample's true damping. Printed: the K
error against the true tangent and the fitted D.

Run: .venv/bin/python -m hil.experiments.error_budget [--sample balloons] [--contact 2]
     [--at-ms 25,35,45,55]
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
from numba import njit

from hil.argtypes import OneLineParser, float_list, int_range
from hil.control.config import load_gains, with_estimator
from hil.errors import UsageError
from hil.estimation.contact import edge_timed_series
from hil.estimation.impedance import EstimatorBuffers
from hil.estimation.window import cascade_step
from hil.experiments import cycles
from hil.experiments.reconvergence import cycle_replay_log
from hil.experiments.study_cli import run_study
from hil.sim.samples import load_samples

RATE_HZ = 10_000.0


def lowpass(u: np.ndarray, a: float) -> np.ndarray:
    """Q(s) as the estimator discretizes it: y_k = a y_(k-1) + (1 - a) u_k, from y = u_0."""
    y = np.empty_like(u)
    s = u[0]
    for i, v in enumerate(u):
        s = a * s + (1.0 - a) * v
        y[i] = s
    return y


@njit(cache=True)
def _cascade_into(x, g, a, p0, p1, p2):
    y1 = x[0]
    y2 = x[0]
    for i in range(x.shape[0]):
        y1, y2, p0[i], p1[i], p2[i] = cascade_step(a, g, x[i], y1, y2)


def _cascade(x: np.ndarray, g: float, a: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x''_f, x'_f, x_f) of a whole signal: the estimator's own cascade step, started at x[0]."""
    p0, p1, p2 = np.empty_like(x), np.empty_like(x), np.empty_like(x)
    _cascade_into(x, g, a, p0, p1, p2)
    return p0, p1, p2


def budget(sample: str, contact: int, at_ms: list[float]) -> list[dict]:
    gains = with_estimator(load_gains(), "contact")
    obs = gains.observer
    g = obs.dob_cutoff_rad_s
    a = math.exp(-g / RATE_HZ)
    j_rfob = obs.nominal_inertia_kgm2 + obs.rfob_inertia_error_kgm2
    es = gains.estimator
    log = cycle_replay_log(gains, sample, "force", RATE_HZ)
    x = log["x_meas_rad"]
    p0, p1, p2 = _cascade(x, g, a)
    rfob_term = j_rfob * (p0 - lowpass(p0, a))
    buf = EstimatorBuffers(g, es.fit_window_s, 1.0 / RATE_HZ, es.min_relative_pivot, "contact", **es.contact_settings())
    x_edge = np.zeros_like(x)
    edge_timed_series(buf.rec, x, x_edge)
    regressors = {"reading": (p1, p2), "edge-timed": _cascade(x_edge, g, a)[1:]}
    fc, w = obs.rfob_coulomb_friction_nm, obs.friction_smoothing_rad_s
    coulomb_rfob = lowpass(lowpass(fc * np.tanh(log["v_rad_s"] / w), a), a)
    v_edge = regressors["edge-timed"][0]   # the weights are the estimator's: on the edge-timed x'_f
    u_doubt = fc * (1.0 - np.tanh(np.abs(v_edge) / es.friction_doubt_rad_s)) if es.friction_doubt_rad_s > 0 else 0 * p1
    weight = es.force_noise_nm ** 2 / (es.force_noise_nm ** 2 + u_doubt ** 2)
    tau = log["tau_ref_nm"]
    # the RFOB used tau_prev; the plant moved under the one before it: less Q (tau_prev - tau_prev2)
    dtau = np.concatenate([[0.0], np.diff(np.concatenate([[0.0], tau]))[:-1]])
    forces = {
        "rfob": lowpass(log["f_rfob_nm"], a) - rfob_term,
        "aligned": lowpass(log["f_rfob_nm"] - lowpass(dtau, a), a) - rfob_term,
        "coulomb-true-v": lowpass(log["f_rfob_nm"] - lowpass(dtau, a), a) - rfob_term + coulomb_rfob
        - lowpass(lowpass(fc * np.tanh(log["true_velocity_rad_s"] / w), a), a),
        "estimator": lowpass(log["f_rfob_nm"], a) - rfob_term + coulomb_rfob - fc * np.tanh(p1 / w),
        "true": lowpass(lowpass(log["true_force_nm"], a), a),
    }
    d_true = load_samples()[sample].damping_nms_per_rad
    ev = [e for e in cycles.events(log, RATE_HZ) if e[2] == "contact"]
    if not 0 <= contact < len(ev):
        raise UsageError(f"--contact {contact}: sample {sample!r} has {len(ev)} contacts in the replay "
                         f"(0..{len(ev) - 1})")
    i0 = ev[contact][0]
    out = []
    for t_ms in at_ms:
        i = i0 + int(round(t_ms * RATE_HZ / 1000.0))
        k_true = float(log["true_stiffness_nm_per_rad"][i])
        sl = slice(i0 + 20, i + 1)  # from 2 ms after the onset, as the detector's window roughly is
        row = {"t_ms": t_ms, "k_true": k_true, "v_rad_s": float(log["true_velocity_rad_s"][i]),
               "k_online": float(log["est_k"][i]), "fits": {}}
        for name, f in forces.items():
            v, xf = regressors["edge-timed" if name == "estimator" else "reading"]
            sw = np.sqrt(weight[sl]) if name == "estimator" else np.ones(i + 1 - (i0 + 20))
            u = xf[sl] - xf[i]
            free, *_ = np.linalg.lstsq(np.column_stack([v[sl], u, u * u, np.ones_like(u)]) * sw[:, None], f[sl] * sw,
                                       rcond=None)
            fixed, *_ = np.linalg.lstsq(np.column_stack([u, u * u, np.ones_like(u)]) * sw[:, None],
                                        (f[sl] - d_true * v[sl]) * sw, rcond=None)
            row["fits"][name] = {"d": float(free[0]), "k_err": float(free[1] / k_true - 1.0),
                                 "k_err_d_true": float(fixed[0] / k_true - 1.0)}
        out.append(row)
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="python -m hil.experiments.error_budget", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sample", default="balloons", choices=sorted(load_samples()))
    ap.add_argument("--contact", type=int_range(0, 1000), default=2, help="which contact of the replay (0 = the first)")
    ap.add_argument("--at-ms", type=float_list(3, 250), default=[10.0, 25.0, 35.0, 45.0, 55.0],
                    help="instants after the onset (ms), comma-separated, each 3..250 (the fits start at 2 ms)")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    return run_study(lambda: _table(a))


def _table(a: argparse.Namespace) -> None:
    d_true = load_samples()[a.sample].damping_nms_per_rad
    rows = budget(a.sample, a.contact, a.at_ms)
    print(f"{a.sample}, contact {a.contact}: true D {d_true:.4f} N m s/rad")
    print("| after onset | x' (rad/s) | K online | force | D free: K err, D | D fixed at truth: K err |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        for name, f in r["fits"].items():
            k_online = 100 * (r["k_online"] / r["k_true"] - 1)
            print(f"| {r['t_ms']:g} ms | {r['v_rad_s']:.2f} | {k_online:+.1f}% | {name} | "
                  f"{100 * f['k_err']:+.1f}%, {f['d']:.4f} | {100 * f['k_err_d_true']:+.1f}% |")


if __name__ == "__main__":
    sys.exit(main())

"""Figures of the reproduction (PNG), drawn with matplotlib's object API (no pyplot,
no display needed):

- :func:`pattern_figure`: the form of the paper's Figs. 6 and 7: per pattern and over
  all patterns, mean RMSE of MRS and of the proposed method, with the standard
  deviation as error bar, every trial as a dot, and the t-test's stars;
- :func:`rate_figure`: the overall reduction and mean RMSEs against the loop rate;
- :func:`trial_figure`: one trial's time series (command, response, alpha, estimate);
- :func:`randomized_figure`: the randomized validation, one dot per row: overall and
  worst-pattern reduction, and the success rates.

Failed trials (safety trips) are drawn as red crosses and every panel names its
success rate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from hil.experiments.results import UNITS, Results

DPI = 100
_COLORS = {"mrs": "#8c8c8c", "proposed": "#1f77b4"}


def _bracket(ax, x0: float, x1: float, y: float, text: str) -> None:
    h = 0.03 * ax.get_ylim()[1]
    ax.plot([x0, x0, x1, x1], [y, y + h, y + h, y], color="black", lw=1)
    ax.text((x0 + x1) / 2, y + 1.3 * h, text, ha="center", va="bottom", fontsize=10)


def pattern_figure(res: Results, experiment: str, path: str | Path, basis: str = "truth") -> Path:
    """Figs. 6/7 form: panels (a)-(d) patterns 1-4, (e) all patterns."""
    s = res.summary[experiment][basis]
    panels = [(f"Pattern {k}", int(k), c) for k, c in s["patterns"].items()] + [("All patterns", None, s["all"])]
    fig = Figure(figsize=(2.3 * len(panels), 3.2), dpi=DPI, layout="constrained")
    axes = fig.subplots(1, len(panels), sharey=True)
    axes = np.atleast_1d(axes)
    rng = np.random.default_rng(0)  # dot jitter only
    ymax = 0.0
    succ = res.summary[experiment].get("success", {})
    for ax, (title, pn, c) in zip(axes, panels, strict=True):
        sel = [t for t in res.trials if t.experiment == experiment and (pn is None or t.pattern == pn)]
        g = succ.get("all" if pn is None else str(pn))
        if g:
            title += (f"\nsuccess MRS {g['mrs']['n'] - g['mrs']['n_failed']}/{g['mrs']['n']}, "
                      f"prop. {g['proposed']['n'] - g['proposed']['n_failed']}/{g['proposed']['n']}")
        vals = {
            "mrs": [t.rmse_true if basis == "truth" else t.rmse_measured for t in sel if t.method != "proposed"],
            "proposed": [t.rmse_true if basis == "truth" else t.rmse_measured for t in sel if t.method == "proposed"],
        }
        means = [c["mean_mrs"], c["mean_proposed"]]
        sds = [np.nan_to_num(c["std_mrs"]), np.nan_to_num(c["std_proposed"])]
        ax.bar([0, 1], means, yerr=sds, capsize=4, width=0.6,
               color=[_COLORS["mrs"], _COLORS["proposed"]], edgecolor="black", linewidth=0.6)
        failed = {
            "mrs": [t.failed for t in sel if t.method != "proposed"],
            "proposed": [t.failed for t in sel if t.method == "proposed"],
        }
        for x, key in ((0, "mrs"), (1, "proposed")):
            v = np.asarray(vals[key])
            f = np.asarray(failed[key], dtype=bool)
            jit = x + rng.uniform(-0.15, 0.15, len(v))
            ax.scatter(jit[~f], v[~f], s=8, color="black", zorder=3)
            if f.any():
                ax.scatter(jit[f], v[f], s=24, marker="x", color="#d62728", zorder=4, label="tripped")
            ymax = max(ymax, float(v.max(initial=0.0)), means[x] + sds[x])
        ax.set_xticks([0, 1], ["MRS", "Proposed"])
        ax.set_title(title, fontsize=8)
    for ax in axes:
        ax.set_ylim(0, ymax * 1.25)
    for ax, (_, _, c) in zip(axes, panels, strict=True):
        _bracket(ax, 0, 1, ymax * 1.05, c["stars"])
    what = "force" if UNITS[experiment] == "Nm" else "position"
    axes[0].set_ylabel(f"RMSE of {what} [{UNITS[experiment]}]")
    src = "ground truth" if basis == "truth" else "measured (filtered encoder / RFOB)"
    fig.suptitle(
        f"{experiment.capitalize() + '-control recordings' if experiment in ('position', 'force') else experiment}, "
        f"{res.rate_hz / 1000:g} kHz, {src}  "
        f"(* p<0.05, ** p<0.01, *** p<0.001, n.s. p>=0.05; Welch's t-test)",
        fontsize=9,
    )
    out = Path(path)
    fig.savefig(out)
    return out


def rate_figure(sweep: list[Results], path: str | Path) -> Path:
    """Overall reduction vs loop rate (left) and mean RMSE vs loop rate (right), per experiment."""
    runs = sorted(sweep, key=lambda r: r.rate_hz)
    rates = np.array([r.rate_hz / 1000 for r in runs])
    fig = Figure(figsize=(9, 3.4), dpi=DPI, layout="constrained")
    ax1, ax2, ax3 = fig.subplots(1, 3)
    for e, color in (("position", "#1f77b4"), ("force", "#d62728")):
        if not all(e in r.meta["experiments"] for r in runs):
            continue
        for basis, style in (("truth", "-o"), ("measured", "--s")):
            red = [100 * r.overall(e, basis)["reduction"] for r in runs]
            ax1.plot(rates, red, style, color=color, label=f"{e}, {basis}")
        ax = ax2 if e == "position" else ax3
        ax.plot(rates, [r.overall(e)["mean_mrs"] for r in runs], "-o", color="#8c8c8c", label="MRS")
        ax.plot(rates, [r.overall(e)["mean_proposed"] for r in runs], "-o", color=color, label="proposed")
        ax.set_ylabel(f"mean RMSE, ground truth [{UNITS[e]}]")
        ax.set_title(f"{e} experiment", fontsize=10)
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    ax1.axhline(75, color="black", lw=0.8, ls=":")
    ax1.set_ylabel("RMSE reduction vs MRS [%]")
    ax1.set_title("all patterns", fontsize=10)
    ax1.legend(fontsize=7)
    for ax in (ax1, ax2, ax3):
        ax.set_xscale("log")
        ax.set_xticks(rates, [f"{x:g}" for x in rates])
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xlabel("loop rate [kHz]")
    out = Path(path)
    fig.savefig(out)
    return out


def trial_figure(log: np.ndarray, path: str | Path, *, experiment: str, title: str,
                 reference: np.ndarray) -> Path:
    """One trial: commanded, true and measured response against the original command; alpha_A;
    estimated stiffness against the sample's true tangent stiffness."""
    # Draw at most ~20k points a line (2 kHz over 10 s still resolves the 50-100 Hz multisine);
    # the RMSE in the title is computed on every sample.
    step = max(1, len(log) // 20_000)
    log, reference = log[::step], np.asarray(reference)[::step]
    t = log["t_s"]
    fig = Figure(figsize=(8, 7), dpi=DPI, layout="constrained")
    a1, a2, a3, a4 = fig.subplots(4, 1, sharex=True)
    if experiment == "position":
        a1.plot(t, reference, color="black", lw=1.2, label="original command")
    a1.plot(t, log["x_cmd_rad"], color="#ff7f0e", lw=0.8, label="replayed x command")
    a1.plot(t, log["true_position_rad"], color="#1f77b4", lw=0.8, label="x true")
    a1.plot(t, log["x_fb_rad"], color="#1f77b4", lw=0.8, ls="--", label="x measured (filtered)")
    a1.set_ylabel("position [rad]")
    a2.plot(t, log["f_cmd_nm"], color="#ff7f0e", lw=0.8, label="replayed f command")
    a2.plot(t, log["true_force_nm"], color="#d62728", lw=0.8, label="f true")
    a2.plot(t, log["f_fb_nm"], color="#d62728", lw=0.8, ls="--", label="f measured (RFOB, filtered)")
    if experiment == "force":
        a2.plot(t, reference, color="black", lw=1.2, label="original command")
    a2.set_ylabel("force [Nm]")
    a3.plot(t, log["alpha_a"], color="#2ca02c", lw=0.8)
    clamped = log["alpha_state"] >= 3
    if clamped.any():
        a3.plot(t[clamped], log["alpha_a"][clamped], ".", ms=1, color="#d62728", label="clamped / rate limited")
        a3.legend(fontsize=7, loc="upper left")
    a3.set_ylabel("alpha_A")
    a4.plot(t, log["true_stiffness_nm_per_rad"], color="black", lw=1.0, label="true tangent stiffness")
    ok = log["est_ok"] > 0.5
    a4.plot(t[ok], log["est_k"][ok], ".", ms=0.5, color="#9467bd", label="estimated k")
    kt = log["true_stiffness_nm_per_rad"]
    a4.set_ylim(0, max(1.0, 2.0 * float(np.max(kt))))
    a4.set_ylabel("k [Nm/rad]")
    a4.set_xlabel("time [s]")
    for ax in (a1, a2, a4):
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title, fontsize=10)
    out = Path(path)
    fig.savefig(out)
    return out


def randomized_figure(summary: dict, path: str | Path) -> Path:
    """One dot per randomized row: overall and worst-pattern reduction (truth), per experiment."""
    exps = list(summary)
    fig = Figure(figsize=(4.2 * len(exps), 3.6), dpi=DPI, layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(exps), sharey=True))
    rng = np.random.default_rng(0)
    for ax, e in zip(axes, exps, strict=True):
        s = summary[e]
        rows = s["per_row"]
        for x, key in ((0, "reduction"), (1, "worst_pattern_reduction")):
            v = 100 * np.asarray([r[key] for r in rows])
            bad = np.asarray([r["failed_proposed"] > 0 for r in rows], dtype=bool)
            jit = x + rng.uniform(-0.15, 0.15, len(v))
            ax.scatter(jit[~bad], v[~bad], s=12, color="#1f77b4")
            if bad.any():
                ax.scatter(jit[bad], v[bad], s=30, marker="x", color="#d62728", label="a proposed trial tripped")
            ax.hlines(np.median(v), x - 0.3, x + 0.3, color="black", lw=1.5)
            ax.hlines(np.percentile(v, 10), x - 0.3, x + 0.3, color="black", lw=1, ls="--")
        ax.axhline(0, color="#8c8c8c", lw=0.8)
        ax.set_xticks([0, 1], ["all patterns", "worst pattern"])
        ax.set_title(f"{e}: {s['rows']} rows; success MRS {100 * s['success_mrs']:.0f}%, "
                     f"proposed {100 * s['success_proposed']:.0f}%", fontsize=9)
    axes[0].set_ylabel("RMSE reduction vs MRS, ground truth [%]")
    fig.suptitle("Randomized rows (solid: median, dashed: 10th percentile)", fontsize=9)
    out = Path(path)
    fig.savefig(out)
    return out


def cycle_figure(log: np.ndarray, path: str | Path, *, experiment: str, title: str, reference: np.ndarray,
                 span_s: tuple[float, float] | None = None) -> Path:
    """One grasp-cycle trial: command and response, the plant's contact state, estimated K against
    the true tangent stiffness, alpha_A. ``experiment`` is the quantity ('position' or 'force');
    ``span_s`` limits the time axis (default: the whole trial)."""
    t = log["t_s"]
    sel = slice(None) if span_s is None else (t >= span_s[0]) & (t <= span_s[1])
    lg, ref, t = log[sel], np.asarray(reference)[sel], t[sel]
    fig = Figure(figsize=(8, 8), dpi=DPI, layout="constrained")
    a1, a2, a3, a4, a5 = fig.subplots(5, 1, sharex=True)
    if experiment == "position":
        a1.plot(t, ref, color="black", lw=1.2, label="original command")
    a1.plot(t, lg["x_cmd_rad"], color="#ff7f0e", lw=0.8, label="x command")
    a1.plot(t, lg["true_position_rad"], color="#1f77b4", lw=0.8, label="x true")
    a1.set_ylabel("position [rad]")
    a2.plot(t, lg["f_cmd_nm"], color="#ff7f0e", lw=0.8, label="f command")
    a2.plot(t, lg["true_force_nm"], color="#d62728", lw=0.8, label="f true")
    if experiment == "force":
        a2.plot(t, ref, color="black", lw=1.0, label="reference (eq. 20 x grasp intent)")
    a2.set_ylabel("force [Nm]")
    a3.fill_between(t, 0, lg["true_in_contact"], step="pre", color="#bbbbbb", label="in contact (truth)")
    if "est_in_contact" in (lg.dtype.names or ()):
        a3.plot(t, 0.5 * lg["est_in_contact"], color="#9467bd", lw=0.8, label="contact detected (x 0.5)")
    a3.set_ylim(-0.05, 1.1)
    a3.set_ylabel("contact")
    kt = lg["true_stiffness_nm_per_rad"]
    a4.plot(t, kt, color="black", lw=1.0, label="true tangent stiffness")
    ok = lg["est_ok"] > 0.5
    a4.plot(t[ok], lg["est_k"][ok], ".", ms=0.6, color="#9467bd", label="estimated K")
    a4.fill_between(t, 0.9 * kt, 1.1 * kt, color="#2ca02c", alpha=0.2, label="+-10%")
    a4.set_ylim(-0.5, max(1.0, 1.6 * float(np.max(kt, initial=1.0))))
    a4.set_ylabel("K [Nm/rad]")
    a5.plot(t, lg["alpha_a"], color="#2ca02c", lw=0.8)
    a5.set_ylabel("alpha_A")
    a5.set_xlabel("time [s]")
    for ax in (a1, a2, a3, a4):
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title, fontsize=9)
    out = Path(path)
    fig.savefig(out)
    return out

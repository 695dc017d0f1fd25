"""The reproduction's tables, as rows of strings: rendered in the terminal (rich)
and as Markdown (docs/ and the output directory's summary.md)."""

from __future__ import annotations

from rich.table import Table

from hil.experiments.results import PAPER, UNITS, Results
from hil.experiments.stats import TEST_NAME

Rows = tuple[list[str], list[list[str]]]


def _pct(x: float) -> str:
    return f"{-100.0 * x:+.0f}%" if x == x else "n/a"


def _p(p: float) -> str:
    return f"{p:.2g}" if p == p else "n/a"


def comparison_rows(res: Results) -> Rows:
    """Paper vs ours, overall mean RMSE per experiment (ground truth and measured)."""
    head = ["experiment", "source", "MRS mean RMSE", "proposed mean RMSE", "change", "p (all patterns)"]
    rows = []
    for e in res.meta["experiments"]:
        if e not in PAPER:   # the grasp-cycle experiments: no figure of the paper's to compare with
            continue
        u, pa = UNITS[e], PAPER[e]
        rows.append([e, "paper (Fig. %s(e))" % ("6" if e == "position" else "7"),
                     f"{pa['mrs']:.3g} {u}", f"{pa['proposed']:.3g} {u}", f"{-100 * pa['reduction']:+.0f}%", "-"])
        for basis, label in (("truth", "ours, ground truth"), ("measured", "ours, measured")):
            a = res.overall(e, basis)
            rows.append([e, label, f"{a['mean_mrs']:.3g} {u}", f"{a['mean_proposed']:.3g} {u}",
                         _pct(a["reduction"]), f"{_p(a['p'])} {a['stars']}"])
    return head, rows


def _success(g: dict | None) -> str:
    if not g:
        return "n/a"
    return f"{g['n'] - g['n_failed']}/{g['n']}"


def pattern_rows(res: Results, basis: str = "truth") -> Rows:
    head = ["experiment", "pattern", "n MRS/prop.", "MRS mean ± sd", "proposed mean ± sd", "unit", "change", "t",
            "p", "", "success MRS", "success prop."]
    rows = []
    for e in res.meta["experiments"]:
        u = UNITS[e]
        s = res.summary[e][basis]
        succ = res.summary[e].get("success", {})
        items = [(k, v) for k, v in s["patterns"].items()] + [("all", s["all"])]
        for k, c in items:
            g = succ.get(k, {})
            rows.append([
                e, k, f"{c['n_mrs']}/{c['n_proposed']}",
                f"{c['mean_mrs']:.4f} ± {c['std_mrs']:.4f}",
                f"{c['mean_proposed']:.4f} ± {c['std_proposed']:.4f}", u,
                _pct(c["reduction"]), f"{c['t']:.2f}" if c["t"] == c["t"] else "n/a", _p(c["p"]), c["stars"],
                _success(g.get("mrs")), _success(g.get("proposed")),
            ])
    return head, rows


def failure_rows(res: Results) -> Rows:
    """Every failed trial (safety trip), and the proposed trials' worst failure figures per experiment."""
    head = ["experiment", "pattern", "sample", "method", "trip", "at", "max torque", "max true force"]
    rows = []
    for t in res.trials:
        if t.failed:
            rows.append([t.experiment, str(t.pattern), f"{t.sample_number} ({t.sample})", t.method,
                         ", ".join(t.safety_trips), f"{t.trip_time_s:.3f} s", f"{t.max_abs_tau_nm:.2f} Nm",
                         f"{t.max_true_force_nm:.2f} Nm"])
    return head, rows


def alpha_rows(res: Results) -> Rows:
    """Per experiment, the proposed trials' alpha figures: worst clamp/fallback fraction, den sign changes,
    largest alpha step, smallest blended force command, largest torque and true force."""
    head = ["experiment", "method", "max clamped", "max fallback", "trials with den sign changes",
            "max step of alpha_A per ms", "min force command", "max torque", "max true force"]
    rows = []
    for e in res.meta["experiments"]:
        pr = [t for t in res.trials if t.experiment == e and t.method == "proposed"]
        if not pr:
            continue
        fmin = [t.min_force_command_nm for t in pr if t.min_force_command_nm is not None]
        rows.append([
            e, res.meta.get("adaptation_method", "?"),
            f"{100 * max(t.alpha_clamped_fraction for t in pr):.1f}%",
            f"{100 * max(t.alpha_fallback_fraction for t in pr):.1f}%",
            f"{sum(t.den_sign_changes > 0 for t in pr)}/{len(pr)}",
            f"{max(t.max_alpha_step_per_ms for t in pr):.3g}",
            f"{min(fmin):.4f} Nm" if fmin else "n/a",
            f"{max(t.max_abs_tau_nm for t in pr):.2f} Nm", f"{max(t.max_true_force_nm for t in pr):.2f} Nm",
        ])
    return head, rows


def _ms(x) -> str:
    return "n/a" if x is None else f"{1000 * x:.1f} ms"


def transition_rows(res: Results) -> Rows:
    """Grasp-cycle experiments: re-convergence of the estimated K after each contact (or stiffness
    step) and peak force error in the first 50 ms of each contact (hil.experiments.cycles)."""
    head = ["experiment", "method", "estimator", "events", "K settled", "re-convergence median", "p90", "worst",
            "peak force error 50 ms median", "max"]
    rows = []
    for e in res.meta["experiments"]:
        tr = res.summary[e].get("transitions")
        if not tr:
            continue
        for g, s in tr.items():
            pf, pm = s["peak_force_error_50ms_median_nm"], s["peak_force_error_50ms_max_nm"]
            rows.append([e, g, res.meta.get("estimator_method", "?"), str(s["events"]), str(s["reconverged"]),
                         _ms(s["reconvergence_median_s"]), _ms(s["reconvergence_p90_s"]),
                         _ms(s["reconvergence_max_s"]) if s["reconvergence_max_s"] is not None else "not all settle",
                         "n/a" if pf is None else f"{pf:.4f} Nm", "n/a" if pm is None else f"{pm:.4f} Nm"])
    return head, rows


def swap_rows(res: Results) -> Rows:
    """object-swap: mean RMSE of the proposed method on swapped and layered objects against its RMSE on
    the same samples unchanged (position-cycle), MRS beside it."""
    head = ["pattern", "unchanged proposed", "swap proposed", "swap vs unchanged", "swap MRS",
            "layered proposed", "layered vs unchanged", "layered MRS"]
    vs = res.summary.get("object-swap", {}).get("vs_unchanged")
    if not vs:
        return head, []

    def f(x, pct=False):
        return "n/a" if x is None else (f"{100 * x:+.1f}%" if pct else f"{x:.4f} rad")

    rows = []
    for k, r in [*vs["patterns"].items(), ("all", vs["all"])]:
        rows.append([k, f(r["unchanged_proposed_mean"]), f(r["swap_proposed_mean"]), f(r["swap_vs_unchanged"], True),
                     f(r["swap_mrs_mean"]), f(r["layered_proposed_mean"]), f(r["layered_vs_unchanged"], True),
                     f(r["layered_mrs_mean"])])
    return head, rows


def rate_rows(sweep: list[Results]) -> Rows:
    """Overall reduction (and mean RMSEs) per loop rate and experiment."""
    head = ["rate", "experiment", "MRS (truth)", "proposed (truth)", "change (truth)", "change (measured)",
            "worst pattern p (truth)"]
    rows = []
    for r in sorted(sweep, key=lambda x: x.rate_hz):
        for e in r.meta["experiments"]:
            u = UNITS[e]
            t, m = r.overall(e, "truth"), r.overall(e, "measured")
            worst = max(c["p"] for c in r.summary[e]["truth"]["patterns"].values())
            rows.append([f"{r.rate_hz / 1000:g} kHz", e, f"{t['mean_mrs']:.4f} {u}", f"{t['mean_proposed']:.4f} {u}",
                         _pct(t["reduction"]), _pct(m["reduction"]), _p(worst)])
    return head, rows


def randomized_rows(summary: dict) -> Rows:
    """The randomized validation per experiment (hil.experiments.randomized.summarize_rows)."""
    head = ["experiment", "rows", "reduction median", "10th percentile", "worst row", "worst pattern (median row)",
            "worst pattern (worst row)", "patterns worse than MRS", "success MRS", "success proposed",
            "K within 5% at 0.2 s", "D within 25%"]
    rows = []
    for e, s in summary.items():
        rows.append([e, str(s["rows"]), _pct(s["reduction_median"]), _pct(s["reduction_p10"]),
                     _pct(s["reduction_worst"]), _pct(s["worst_pattern_reduction_median"]),
                     _pct(s["worst_pattern_reduction_worst"]), str(s["patterns_worse_than_mrs"]),
                     f"{100 * s['success_mrs']:.1f}% ({s['failed_mrs']} failed)",
                     f"{100 * s['success_proposed']:.1f}% ({s['failed_proposed']} failed)",
                     _share(s.get("k_within_5pct"), s.get("estimate_trials")),
                     _share(s.get("d_within_25pct"), s.get("estimate_trials"))])
    return head, rows


def _share(frac: float | None, n: int | None) -> str:
    """A fraction of the proposed trials (results files written before it was recorded: n/a)."""
    if frac is None or n is None or frac != frac:
        return "n/a"
    return f"{100 * frac:.1f}% of {n}"


def randomized_row_detail(summary: dict) -> Rows:
    """One line per randomized row and experiment."""
    head = ["experiment", "row", "reduction", "worst pattern", "its reduction", "failed MRS", "failed proposed",
            "largest pattern p"]
    rows = []
    for e, s in summary.items():
        for r in s["per_row"]:
            ps = [p for p in r["pattern_p"].values() if p == p]
            rows.append([e, str(r["row"]), f"{-100 * r['reduction']:+.0f}%", str(r["worst_pattern"]),
                         f"{-100 * r['worst_pattern_reduction']:+.0f}%", str(r["failed_mrs"]),
                         str(r["failed_proposed"]), f"{max(ps):.2g}" if ps else "n/a"])
    return head, rows


def rich_table(title: str, rows: Rows) -> Table:
    head, body = rows
    tbl = Table(title=title, title_justify="left")
    for h in head:
        tbl.add_column(h, justify="left" if h in ("experiment", "source", "unit") else "right", no_wrap=True)
    for r in body:
        tbl.add_row(*r)
    return tbl


def markdown_table(rows: Rows) -> str:
    head, body = rows
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in body]
    return "\n".join(lines)


def markdown_summary(res: Results, sweep: list[Results] | None = None) -> str:
    """The whole summary as Markdown (written to OUT/summary.md)."""
    m = res.meta
    t = res.timing
    parts = [
        "# Reproduction summary",
        "",
        f"Rate {m['rate_hz']:g} Hz, {m['duration_s']:g} s per trial, {m['repeats']} repeat(s), base seed "
        f"{m['seed']}, samples {m['samples_file']}. Test: {TEST_NAME}.",
        f"Wall time {t['wall_s']:.2f} s on {t['jobs']} jobs; {t['steps']} closed-loop steps, "
        f"{t['ns_per_step']:.0f} ns per step (trial CPU time / steps).",
        "",
        "## Paper vs ours (mean RMSE over all patterns)",
        "",
        markdown_table(comparison_rows(res)),
    ]
    if m.get("estimator_method"):
        parts[4:4] = [f"Estimator: {m['estimator_method']}; alpha: {m.get('adaptation_method', '?')}."]
    for basis in ("truth", "measured"):
        parts += ["", f"## Per pattern ({'ground truth' if basis == 'truth' else 'measured'})", "",
                  markdown_table(pattern_rows(res, basis))]
    if any("transitions" in res.summary[e] for e in m["experiments"]):
        parts += ["", "## Contact and release", "", markdown_table(transition_rows(res))]
    if res.summary.get("object-swap", {}).get("vs_unchanged"):
        parts += ["", "## Object swap against unchanged objects (ground truth)", "", markdown_table(swap_rows(res))]
    parts += ["", "## Proposed trials: alpha and limits", "", markdown_table(alpha_rows(res))]
    fr = failure_rows(res)
    parts += ["", f"## Failed trials (safety trips): {len(fr[1])}", ""]
    if fr[1]:
        parts += [markdown_table(fr), "",
                  "A failed MRS trial counts the RMSE of its ticks before the trip; a failed proposed trial at "
                  "least the RMS of the reference (docs/reproduction.md)."]
    if sweep:
        parts += ["", "## Loop rate", "", markdown_table(rate_rows(sweep))]
    if m.get("notes"):
        parts += ["", "## Notes", ""] + [f"- {n}" for n in m["notes"]]
    return "\n".join(parts) + "\n"

"""RMSE, figures and a text summary of a recording.

One function computes the RMSE the tools store in a file's summary at the end of a
run and the RMSE ``hil report`` computes from the file again, on the same channels:

- position demonstrations/replays: ``x_fb_rad`` (the filtered encoder position the
  controller feeds back) against ``ref_position_rad`` (the original command, eq. 19);
- force: ``f_fb_nm`` (filtered RFOB force) against ``ref_force_nm`` (eq. 20);
- ground truth when the run was simulated: ``true_position_rad`` / ``true_force_nm``.

These are the definitions of hil.experiments.trial.TrialResult.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hil.errors import RecordingError
from hil.experiments.trial import rmse
from hil.recording.reader import Recording

PRIMARY = {"position": ("x_fb_rad", "ref_position_rad", "true_position_rad", "rad"),
           "force": ("f_fb_nm", "ref_force_nm", "true_force_nm", "N m")}


def quantity_of(mode: str) -> str:
    """"position" or "force": what a run of ``mode`` (or its demonstrations) is judged on."""
    if mode in PRIMARY:
        return mode
    raise RecordingError(f"unknown demonstration mode {mode!r} (expected position or force)")


def rmse_summary(log: np.ndarray, quantity: str) -> dict[str, float | str | int]:
    """RMSE of the response against the reference command, measured and (if present) true."""
    meas, ref, true, unit = PRIMARY[quantity_of(quantity)]
    names = log.dtype.names or ()
    for needed in (meas, ref):
        if needed not in names:
            raise RecordingError(f"recording has no {needed!r} channel: cannot compute the RMSE")
    out: dict[str, float | str | int] = {"quantity": quantity, "unit": unit,
                                         "n_samples": int(len(log))}
    if len(log) == 0:
        raise RecordingError("recording holds no samples: cannot compute the RMSE")
    out["rmse_measured"] = rmse(log[meas], log[ref])
    if true in names:
        out["rmse_true"] = rmse(log[true], log[ref])
    if "alpha_a" in names:
        out["alpha_a_mean"] = float(np.mean(log["alpha_a"]))
    return out


def storedrmse(stored: dict | None, quantity: str) -> float | None:
    """The measured RMSE a run stored at its end: the tools' key, or the runtime's."""
    if not stored:
        return None
    if "rmse_measured" in stored:
        return float(stored["rmse_measured"])
    key = {"position": "rmse_position_rad", "force": "rmse_force_nm"}[quantity]
    return float(stored[key]) if stored.get(key) is not None else None


def recording_quantity(rec: Recording) -> str:
    """The quantity a recording is judged on: its own mode, or its demonstrations' mode."""
    return quantity_of(rec.metadata.get("demo_mode") or rec.mode)


def report_text(rec: Recording, stats: dict, stored: dict | None) -> str:
    """A short plain-text summary of a recording and its RMSE."""
    md = rec.metadata
    q, unit = stats["quantity"], stats["unit"]
    lines = [
        f"{rec.path.name}: {rec.kind}, mode {md.get('mode')}, sample {md.get('sample')!r}, "
        f"link {md.get('link')}",
        f"  {rec.n_samples} samples at {rec.rate_hz:g} Hz ({rec.duration_s:.3f} s), "
        f"stop reason: {rec.stop_reason or 'none (truncated: the writer was killed)'}",
    ]
    if md.get("demonstrations"):
        lines.append("  demonstrations: " + ", ".join(
            f"{d.get('role')}={d.get('sample')!r} ({d.get('path')})" for d in md["demonstrations"]))
    if md.get("zero"):
        z = md["zero"]
        lines.append(f"  zeroed at contact: offset {z['offset_rad']:.5f} rad, "
                     f"force {z['force_nm']:.4f} N m")
    lines.append(f"  RMSE {q} vs the original command: {stats['rmse_measured']:.5f} {unit} "
                 "(measured)" + (f", {stats['rmse_true']:.5f} {unit} (ground truth)"
                                 if "rmse_true" in stats else ""))
    if "alpha_a_mean" in stats and md.get("mode") == "adaptive":
        lines.append(f"  alpha_A mean {stats['alpha_a_mean']:.4f}")
    fig = storedrmse(stored, q)
    if fig is not None:
        # the runtime sums squares tick by tick, numpy pairwise: equal to rounding
        same = math.isclose(fig, stats["rmse_measured"], rel_tol=1e-12, abs_tol=1e-15)
        lines.append(f"  RMSE stored by the run: {fig:.5f} {unit}"
                     + (" (identical)" if same else " (DIFFERS from the file's samples)"))
    return "\n".join(lines)


FIGURE_SOFTWARE = "hil report"


def figure_source(path: Path) -> str | None:
    """The recording a PNG of ``hil report`` was drawn from (its text chunk), else None."""
    try:
        from PIL import Image

        with Image.open(path) as im:
            text = getattr(im, "text", {}) or {}
    except Exception:  # not a PNG, unreadable: not ours
        return None
    return text.get("Source") if text.get("Software") == FIGURE_SOFTWARE else None


def write_figures(rec: Recording, out_dir: Path, *, force: bool = False,
                  compare: list[Recording] | None = None) -> list[Path]:
    """PNG figures: command vs response, alpha, M/D/K/H estimates. Returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    stem = rec.path.stem
    paths = {"response": out_dir / f"{stem}-response.png",
             "alpha": out_dir / f"{stem}-alpha.png",
             "estimates": out_dir / f"{stem}-estimates.png"}
    source = str(rec.path.resolve())
    if not force:
        for p in paths.values():
            # a figure this command drew from this same recording is rewritten; anything
            # else (another recording's, or not ours) needs --force
            if p.exists() and figure_source(p) != source:
                raise RecordingError(f"{p} already exists; pass --force to overwrite it")
    meta = {"Software": FIGURE_SOFTWARE, "Source": source}
    s, t = rec.samples, rec.t_s
    names = s.dtype.names
    q = recording_quantity(rec)
    meas, ref, true, unit = PRIMARY[q]
    title = f"{rec.kind} {rec.metadata.get('mode')} on {rec.metadata.get('sample')!r}"

    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(t, s[ref], "k--", lw=1.2, label="original command")
    ax.plot(t, s[meas], lw=1.0, label=f"response ({meas}, measured)")
    if true in names:
        ax.plot(t, s[true], lw=0.8, alpha=0.7, label="ground truth")
    for other in compare or []:
        ax.plot(other.t_s, other.samples[meas], lw=0.9,
                label=f"{other.metadata.get('mode')} ({other.path.name})")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"{q} ({unit})")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(paths["response"], dpi=110, metadata=meta)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 3.5))
    if "alpha_a" in names:
        ax.plot(t, s["alpha_a"], lw=1.0, label="alpha_A")
        ax.plot(t, 1.0 - s["alpha_a"], lw=1.0, label="alpha_B = 1 - alpha_A")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("weight (1)")
    ax.set_title(f"blend weights, {title}")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(paths["alpha"], dpi=110, metadata=meta)
    plt.close(fig)

    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    est = [("est_m", "M (kg m^2)"), ("est_d", "D (N m s/rad)"), ("est_k", "K (N m/rad)"),
           ("est_h", "H (N m)")]
    ok = s["est_ok"] > 0.5 if "est_ok" in names else np.ones(len(s), bool)
    for ax, (name, label) in zip(axes, est, strict=True):
        if name in names:
            y = np.where(ok, s[name], np.nan)
            ax.plot(t, y, lw=0.8, label="estimate")
        if name == "est_k" and "true_stiffness_nm_per_rad" in names:
            ax.plot(t, s["true_stiffness_nm_per_rad"], "k--", lw=0.8, label="true tangent")
            ax.legend(loc="best", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"impedance estimates (while valid), {title}")
    fig.tight_layout()
    fig.savefig(paths["estimates"], dpi=110, metadata=meta)
    plt.close(fig)
    return list(paths.values())


def link_health(summary: dict | None) -> dict[str, float | int] | None:
    """The link's health over a run, from the summary a link run stores (RunResult.summary):
    the share of ticks whose telemetry answered that tick's command (fresh), commands whose
    telemetry never came (missing), telemetry answering an older command (late), duplicates,
    frames that did not decode, scheduler overruns and recorder drops. None for a run with
    no link (the in-process simulated bench)."""
    if not summary or not isinstance(summary.get("link"), dict) or "n_ticks" not in summary:
        return None
    link = summary["link"]
    ticks = int(summary.get("n_ticks") or 0)
    not_fresh = int(summary.get("not_fresh") or 0)
    return {
        "ticks": ticks,
        "fresh_pct": 100.0 * (ticks - not_fresh) / ticks if ticks else float("nan"),
        "not_fresh": not_fresh,
        "missing": int(link.get("missing", 0)),
        "late": int(link.get("late", 0)),
        "duplicates": int(link.get("duplicates", 0)),
        "bad_frames": int(link.get("bad_frames", 0)),
        "overruns": int(summary.get("overruns") or 0),
        "recorder_drops": int(summary.get("dropped") or 0),
    }


def link_health_text(h: dict | None) -> str:
    """One line: ``link: fresh 96.90% of 2000 ticks, missing 62, late 3, ...``."""
    if h is None:
        return "link: none (in-process simulated bench)"
    return (f"link: fresh {h['fresh_pct']:.2f}% of {h['ticks']} ticks, missing {h['missing']}, "
            f"late {h['late']}, duplicates {h['duplicates']}, bad frames {h['bad_frames']}, "
            f"overruns {h['overruns']}, recorder drops {h['recorder_drops']}")

"""Time-series figures of runs: command vs response, alpha, M/D/K/H estimates.

One place for the run figure, used by ``hil demo`` and ``hil report``. Takes
logs as numpy structured arrays with the fields of hil.control.method.OUT_DTYPE
(plus the simulator's ``true_*`` fields when present).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_runs(
    logs: Mapping[str, np.ndarray],
    path: str | Path,
    *,
    reference_position_rad: np.ndarray | None = None,
    reference_force_nm: np.ndarray | None = None,
    title: str = "",
    dpi: int = 100,
) -> Path:
    """Plot several runs of the same command into one PNG; returns the path."""
    plt = _mpl()
    fig, axes = plt.subplots(5, 1, figsize=(10, 13), sharex=True)
    ax_x, ax_f, ax_a, ax_k, ax_mdh = axes
    any_log = next(iter(logs.values()))
    t = any_log["t_s"]
    if reference_position_rad is not None:
        ax_x.plot(t, reference_position_rad[: len(t)], "k--", lw=1.2, label="original command")
    if reference_force_nm is not None:
        ax_f.plot(t, reference_force_nm[: len(t)], "k--", lw=1.2, label="original command")
    for label, log in logs.items():
        pos = log["true_position_rad"] if "true_position_rad" in log.dtype.names else log["x_fb_rad"]
        frc = log["true_force_nm"] if "true_force_nm" in log.dtype.names else log["f_fb_nm"]
        (line,) = ax_x.plot(log["t_s"], pos, lw=1, label=f"{label} response")
        ax_x.plot(log["t_s"], log["x_cmd_rad"], lw=0.8, ls=":", color=line.get_color(), label=f"{label} command")
        ax_f.plot(log["t_s"], frc, lw=1, color=line.get_color(), label=f"{label} response")
        ax_f.plot(log["t_s"], log["f_cmd_nm"], lw=0.8, ls=":", color=line.get_color())
        ax_a.plot(log["t_s"], log["alpha_a"], lw=1, color=line.get_color(), label=label)
        ok = log["est_ok"] > 0
        k_est = np.where(ok, log["est_k"], np.nan)
        ax_k.plot(log["t_s"], k_est, lw=1, color=line.get_color(), label=f"{label} K estimate")
        if "true_stiffness_nm_per_rad" in log.dtype.names:
            ax_k.plot(log["t_s"], log["true_stiffness_nm_per_rad"], lw=0.8, ls="--", color=line.get_color(),
                      label=f"{label} true tangent K")
        ax_mdh.plot(log["t_s"], np.where(ok, log["est_d"] * 100, np.nan), lw=0.8, color=line.get_color(),
                    label=f"{label} D x100")
        ax_mdh.plot(log["t_s"], np.where(ok, log["est_h"], np.nan), lw=0.8, ls="--", color=line.get_color(),
                    label=f"{label} H")
        ax_mdh.plot(log["t_s"], np.where(ok, log["est_m"] * 1e5, np.nan), lw=0.8, ls=":", color=line.get_color(),
                    label=f"{label} M x1e5")
    ax_x.set_ylabel("position (rad)")
    ax_f.set_ylabel("force (N m)")
    ax_a.set_ylabel("alpha_A (1)")
    ax_k.set_ylabel("K (N m/rad)")
    ax_mdh.set_ylabel("D (N m s/rad) x100,\nH (N m), M (kg m^2) x1e5")
    ax_mdh.set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=2)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out

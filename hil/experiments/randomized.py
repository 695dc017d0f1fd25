"""Randomized validation: the four patterns on rows of samples nobody tuned for.

:func:`draw_rows` draws ``n`` reproducible rows from ``sample_seed``; each row is
a samples file of its own (six position samples and six force samples, numbered
1-6 in ascending stiffness, so the patterns keep their meaning) that
``hil reproduce --samples FILE`` runs again. The ranges (docs/reproduction.md):

=====================  ==============================================================
tangent stiffness      log-uniform; adjacent samples of a row 1.3-2.0x apart (so the
                       pairs of patterns 3 and 4 can be as close as 1.3x); the row
                       inside 0.5-15 N m/rad (both experiments; the position
                       experiment presses a stiff row less deep, hil.experiments.press)
hardening              uniform 0 .. 6 /rad (3x Table 2's largest, 2.0), capped where the
                       model needs it (b < k / f_ref)
damping                log-uniform 0.002-0.05 N m s/rad
=====================  ==============================================================

:func:`run_randomized` runs the reproduction on every row and
:func:`summarize_rows` reports the distribution of the reductions (median, 10th
percentile, worst), the success rates and the worst pattern of every row.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import tomli_w

from hil.experiments.patterns import EXPERIMENTS
from hil.experiments.reproduce import ReproduceConfig, plan, run
from hil.experiments.results import Results
from hil.sim.samples import Sample

REFERENCE_FORCE_NM = 0.2
STIFFNESS_RANGE = {"position": (0.5, 15.0), "force": (0.5, 15.0)}
RATIO_RANGE = (1.3, 2.0)
HARDENING_MAX_PER_RAD = 6.0
DAMPING_RANGE = (0.002, 0.05)


def _hardening_cap(k: float) -> float:
    return min(HARDENING_MAX_PER_RAD, 0.9 * k / REFERENCE_FORCE_NM)


def _draw_row(rng: np.random.Generator, experiment: str) -> list[dict]:
    k_lo, k_hi = STIFFNESS_RANGE[experiment]
    while True:  # rejection: adjacent ratios in RATIO_RANGE and the row inside the stiffness range
        ratios = rng.uniform(*RATIO_RANGE, size=5)
        span = float(np.prod(ratios))
        if span < k_hi / k_lo:
            break
    k1 = math.exp(rng.uniform(math.log(k_lo), math.log(k_hi / span)))
    ks = k1 * np.concatenate([[1.0], np.cumprod(ratios)])
    row = []
    for k in ks:
        b = float(rng.uniform(0.0, _hardening_cap(float(k))))
        d = math.exp(rng.uniform(math.log(DAMPING_RANGE[0]), math.log(DAMPING_RANGE[1])))
        row.append({"stiffness_at_ref_nm_per_rad": round(float(k), 4), "hardening_per_rad": round(b, 4),
                    "damping_nms_per_rad": round(d, 5)})
    return row


def draw_rows(n: int, sample_seed: int) -> list[dict[str, Sample]]:
    """``n`` samples files (as dicts name -> Sample), each one position row and one force row."""
    rng = np.random.default_rng(sample_seed)
    rows = []
    for i in range(n):
        samples: dict[str, Sample] = {}
        for e in EXPERIMENTS:
            for num, s in enumerate(_draw_row(rng, e), start=1):
                name = f"{e[0]}{num}"
                samples[name] = Sample(label=f"row {i} {e} sample {num}", reference_force_nm=REFERENCE_FORCE_NM,
                                       **{f"{e}_number": num}, **s)
        rows.append(samples)
    return rows


def write_row(path: Path, samples: dict[str, Sample], header: str) -> Path:
    """A samples file ``hil reproduce --samples`` reads back."""
    doc = {"samples": {name: s.model_dump(exclude_none=True) for name, s in samples.items()}}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"# {line}\n" for line in header.splitlines()) + tomli_w.dumps(doc))
    return path


@dataclass
class RowResult:
    index: int
    samples_file: Path
    results: Results


def run_randomized(config: ReproduceConfig, rows: list[dict[str, Sample]], out_dir: Path, sample_seed: int,
                   progress: Callable[[int, int], None] | None = None) -> list[RowResult]:
    """Write every row's samples file under ``out_dir/rows`` and run the reproduction on it."""
    plans = []
    for i, samples in enumerate(rows):
        target = out_dir / "rows" / f"row_{i:03d}.toml"
        path = write_row(target, samples,
                         f"randomized row {i} of {len(rows)}, --sample-seed {sample_seed} "
                         f"(hil.experiments.randomized)\nrepeat with: hil reproduce --samples {target}")
        plans.append((i, path, plan(replace(config, samples_path=path, keep_logs=()))))
    total = sum(p.n_tasks for _, _, p in plans)
    out, base = [], 0
    for i, path, pl in plans:
        cb = (lambda d, _t, b=base: progress(b + d, total)) if progress else None
        out.append(RowResult(i, path, run(pl, cb)))
        base += pl.n_tasks
    return out


def _q(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def summarize_rows(rows: list[RowResult], basis: str = "truth") -> dict:
    """Per experiment: reductions over rows (median, 10th percentile, worst), worst pattern per row,
    patterns worse than MRS, success rates of MRS and proposed trials, and how often the proposed
    trials' estimate 0.2 s after contact has K within 5% and D within 25% of the truth."""
    out: dict = {}
    experiments = rows[0].results.meta["experiments"] if rows else []
    for e in experiments:
        overall, worst_pattern, per_row = [], [], []
        n_worse = 0
        succ = {"mrs": [0, 0], "proposed": [0, 0]}
        k_err, d_err = [], []   # the estimate 0.2 s after contact, proposed trials
        for rr in rows:
            for t in rr.results.trials:
                if t.experiment == e and t.method == "proposed":
                    if t.k_error_at_0_2s is not None:
                        k_err.append(abs(t.k_error_at_0_2s))
                    if t.d_error_at_0_2s is not None:
                        d_err.append(abs(t.d_error_at_0_2s))
            s = rr.results.summary[e]
            red = s[basis]["all"]["reduction"]
            pats = {k: c["reduction"] for k, c in s[basis]["patterns"].items()}
            wk = min(pats, key=lambda k: pats[k])
            overall.append(red)
            worst_pattern.append(pats[wk])
            n_worse += sum(1 for v in pats.values() if v < 0)
            for m in ("mrs", "proposed"):
                a = s["success"]["all"][m]
                succ[m][0] += a["n"] - a["n_failed"]
                succ[m][1] += a["n"]
            per_row.append({"row": rr.index, "samples_file": str(rr.samples_file), "reduction": red,
                            "worst_pattern": int(wk), "worst_pattern_reduction": pats[wk],
                            "pattern_p": {k: c["p"] for k, c in s[basis]["patterns"].items()},
                            "failed_mrs": s["success"]["all"]["mrs"]["n_failed"],
                            "failed_proposed": s["success"]["all"]["proposed"]["n_failed"]})
        out[e] = {
            "rows": len(rows),
            "reduction_median": _q(overall, 50), "reduction_p10": _q(overall, 10),
            "reduction_worst": min(overall) if overall else float("nan"),
            "worst_pattern_reduction_median": _q(worst_pattern, 50),
            "worst_pattern_reduction_worst": min(worst_pattern) if worst_pattern else float("nan"),
            "patterns_worse_than_mrs": n_worse,
            "success_mrs": succ["mrs"][0] / succ["mrs"][1] if succ["mrs"][1] else float("nan"),
            "success_proposed": succ["proposed"][0] / succ["proposed"][1] if succ["proposed"][1] else float("nan"),
            "failed_mrs": succ["mrs"][1] - succ["mrs"][0],
            "failed_proposed": succ["proposed"][1] - succ["proposed"][0],
            "estimate_trials": len(k_err),
            "k_within_5pct": float(np.mean(np.array(k_err) < 0.05)) if k_err else float("nan"),
            "k_error_median": _q(k_err, 50),
            "d_within_25pct": float(np.mean(np.array(d_err) < 0.25)) if d_err else float("nan"),
            "per_row": per_row,
        }
    return out

"""Results of a reproduction: every trial's RMSE, the per-pattern summary, JSON I/O,
and the paper's own figures to compare with."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hil.errors import UsageError
from hil.experiments.stats import TEST_NAME, compare

FORMAT = "hil-reproduce-results"
FORMAT_VERSION = 2
BASES = ("truth", "measured")
UNITS = {"position": "rad", "force": "Nm", "position-cycle": "rad", "force-cycle": "Nm", "object-swap": "rad"}

# Section IV of the paper, Figs. 6(e) and 7(e): mean RMSE over all patterns.
PAPER = {
    "position": {"mrs": 0.170, "proposed": 0.0446, "reduction": 0.74, "unit": "rad"},
    "force": {"mrs": 0.0591, "proposed": 0.0180, "reduction": 0.70, "unit": "Nm"},
}


@dataclass(frozen=True)
class TrialRecord:
    """One replay on sample C: RMSE against the original command (eq. 19 or 20).

    rmse_true: the simulator's ground truth (finger angle / contact force).
    rmse_measured: what the bench measures (50 Hz-filtered encoder position / RFOB force).
    """

    experiment: str
    pattern: int
    sample_number: int
    sample: str
    method: str            # "mrs-a", "mrs-b", "proposed"
    repeat: int
    seed: int
    rmse_true: float
    rmse_measured: float
    alpha_a_mean: float    # mean blending weight of A (1.0 for MRS)
    est_ok_fraction: float
    demo_a: str
    demo_b: str | None
    # failures (hil.experiments.trial.TrialStats): a failed trial tripped a safety limit
    failed: bool = False
    safety_trips: list[str] = field(default_factory=list)
    trip_time_s: float | None = None
    max_abs_tau_nm: float = 0.0
    max_true_force_nm: float = 0.0
    alpha_clamped_fraction: float = 0.0    # clamped, rate limited or held admissible
    alpha_fallback_fraction: float = 0.0   # small-den fallback (paper) / prior-dominated (robust)
    den_sign_changes: int = 0
    max_alpha_step_per_ms: float = 0.0     # largest one-tick change of alpha_A, per millisecond
    min_force_command_nm: float | None = None  # smallest blended force command (proposed only)
    k_error_at_0_2s: float | None = None   # estimated K / true tangent - 1, 0.2 s after contact
    d_error_at_0_2s: float | None = None   # estimated D / true damping - 1, 0.2 s after contact
    estimator: str = "paper"               # estimator.method of the trial (hil.estimation)
    # grasp-cycle experiments (hil.experiments.cycles): per contact onset / stiffness step
    contacts: int | None = None            # true contacts of >= 0.1 s
    events: list[str] | None = None        # "contact" or "step" (stiffness step inside a contact)
    reconvergence_s: list[float | None] | None = None   # per event; None: K never settled within 10%
    reconvergence_median_s: float | None = None
    reconvergence_max_s: float | None = None            # None if any event never settled
    reconverged: int | None = None                      # events whose K settled
    peak_force_error_50ms_nm: list[float] | None = None  # per contact, |true force - force command|
    peak_force_error_50ms_max_nm: float | None = None


STAT_FIELDS = ("failed", "safety_trips", "trip_time_s", "max_abs_tau_nm", "max_true_force_nm",
               "alpha_clamped_fraction", "alpha_fallback_fraction", "den_sign_changes", "max_alpha_step_per_ms",
               "min_force_command_nm", "k_error_at_0_2s", "d_error_at_0_2s")


TRANSITION_FIELDS = ("estimator", "contacts", "events", "reconvergence_s", "reconvergence_median_s",
                     "reconvergence_max_s", "reconverged", "peak_force_error_50ms_nm",
                     "peak_force_error_50ms_max_nm")


def success_of(trials: list[TrialRecord]) -> dict:
    """Success rate (no safety trip) of a group of trials, and what tripped."""
    n = len(trials)
    failed = [t for t in trials if t.failed]
    reasons: dict[str, int] = {}
    for t in failed:
        for r in t.safety_trips:
            reasons[r] = reasons.get(r, 0) + 1
    return {"n": n, "n_failed": len(failed), "success_rate": (n - len(failed)) / n if n else float("nan"),
            "reasons": reasons}


def _rmse_of(trials: list[TrialRecord], basis: str) -> list[float]:
    return [t.rmse_true if basis == "truth" else t.rmse_measured for t in trials]


def summarize(trials: list[TrialRecord], experiments, patterns) -> dict:
    """summary[experiment][basis] = {"patterns": {"1": Comparison, ...}, "all": Comparison}."""
    out: dict = {}
    for e in experiments:
        out[e] = {}
        for basis in BASES:
            per = {}
            for pn in patterns:
                sel = [t for t in trials if t.experiment == e and t.pattern == pn]
                mrs = _rmse_of([t for t in sel if t.method != "proposed"], basis)
                prop = _rmse_of([t for t in sel if t.method == "proposed"], basis)
                if mrs and prop:
                    per[str(pn)] = compare(mrs, prop).to_dict()
            sel = [t for t in trials if t.experiment == e]
            mrs = _rmse_of([t for t in sel if t.method != "proposed"], basis)
            prop = _rmse_of([t for t in sel if t.method == "proposed"], basis)
            out[e][basis] = {"patterns": per, "all": compare(mrs, prop).to_dict() if mrs and prop else None}
        succ = {}
        for key, sel in [(str(pn), [t for t in trials if t.experiment == e and t.pattern == pn]) for pn in patterns] + [
                ("all", [t for t in trials if t.experiment == e])]:
            if sel:
                succ[key] = {"mrs": success_of([t for t in sel if t.method != "proposed"]),
                             "proposed": success_of([t for t in sel if t.method == "proposed"])}
        out[e]["success"] = succ
    return out


def _finite_or_none(x):
    """JSON has no NaN: write null (read back as NaN)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite_or_none(v) for v in x]
    return x


def _nan_from_none(x, keys=("t", "dof", "p", "std_mrs", "std_proposed", "reduction")):
    if isinstance(x, dict):
        return {k: (float("nan") if (v is None and k in keys) else _nan_from_none(v)) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan_from_none(v) for v in x]
    return x


@dataclass
class Results:
    meta: dict
    trials: list[TrialRecord]
    demos: list[dict]
    summary: dict
    timing: dict
    logs: dict = field(default_factory=dict)   # (experiment, pattern, sample number, method) -> LOG_DTYPE array

    @property
    def rate_hz(self) -> float:
        return float(self.meta["rate_hz"])

    def overall(self, experiment: str, basis: str = "truth") -> dict:
        return self.summary[experiment][basis]["all"]

    def to_dict(self) -> dict:
        return _finite_or_none({
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "test": TEST_NAME,
            "paper": PAPER,
            "meta": self.meta,
            "summary": self.summary,
            "timing": self.timing,
            "demonstrations": self.demos,
            "trials": [asdict(t) for t in self.trials],
        })

    @classmethod
    def from_dict(cls, d: dict, source: str = "<dict>") -> Results:
        if d.get("format") != FORMAT or d.get("version") != FORMAT_VERSION:
            raise UsageError(f"{source}: not a {FORMAT} v{FORMAT_VERSION} file")
        trials = [TrialRecord(**_nan_from_none(t, ("alpha_a_mean", "est_ok_fraction"))) for t in d["trials"]]
        summary = {e: {k: (v if k == "success" else _nan_from_none(v)) for k, v in s.items()}
                   for e, s in d["summary"].items()}
        return cls(meta=d["meta"], trials=trials, demos=d["demonstrations"], summary=summary, timing=d["timing"])


def write_results(path: str | Path, main: Results, sweep: list[Results] | None = None) -> None:
    """One JSON file: the main run (every trial and the summary) and, if run, the rate sweep."""
    doc = main.to_dict()
    if sweep:
        doc["rate_sweep"] = [r.to_dict() for r in sweep]
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")


def read_results(path: str | Path) -> tuple[Results, list[Results]]:
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise UsageError(f"{p}: cannot read results: {exc}") from exc
    main = Results.from_dict(doc, str(p))
    sweep = [Results.from_dict(r, str(p)) for r in doc.get("rate_sweep", [])]
    return main, sweep


def save_log(path: str | Path, log: np.ndarray, **meta) -> None:
    """A trial's full time series as .npz (one array per channel, plus metadata).

    Uncompressed: zlib on 10 kHz float channels costs about a second a trial and saves little.
    """
    arrays = {name: log[name] for name in log.dtype.names}
    np.savez(path, **arrays, meta=np.array(json.dumps(meta)))

"""The grasp-cycle experiments of issue 14: demonstrations and replays that let go.

Three experiments beside the paper's two (hil.experiments.patterns.CYCLE_EXPERIMENTS),
each with the four patterns of Section III-D on the same samples rows, MRS (A's
data, B's data) against the proposed method, the same statistics:

    position-cycle  the position row; demonstrations under POSITION with
                    hil.control.commands.position_cycle_command (eq. (19) in
                    contact, open 0.15 rad in between, five grasps in 10 s);
                    judged against that command (rad)
    force-cycle     the force row; demonstrations under FORCE_HANDOVER with
                    force_cycle_commands (position control to approach and
                    release, eq. (20) in contact); judged against eq. (20) over
                    the holds (:func:`force_hold_mask`: from HOLD_SETTLE_S after
                    the cycle's nominal touch to the start of its release), in N m.
                    Why not over the whole run: while the cycle approaches, eq.
                    (20) asks 0.14 N m of a finger in free space, an error every
                    method makes alike (0.08 N m RMSE, the demonstrations' own),
                    which would swamp the comparison
    object-swap     the position-cycle demonstrations replayed on objects that
                    change: for each pattern, its four samples C one per grasp
                    (swapped at 2, 4, 6, 8 s, in the middle of each open hold;
                    four rotations of the order, the fifth grasp repeats the
                    first sample), and the layered object of
                    configs/samples/changing.toml (balloon skin over a hard-spring
                    core: the tangent steps 1.40 -> 4.88 N m/rad inside every
                    grasp). Judged against the position-cycle command (rad).

Every trial starts open (the simulated plant's surface at x = 0, the finger at
-0.15 rad: GraspCycle.simulated_plant) and runs under the bench's safety limits.

Per trial, beside the RMSE (:func:`transition_metrics`):

- events: every true contact onset (the plant's ``true_in_contact`` rising;
  touches less than ``MERGE_S`` apart are one contact, contacts shorter than
  ``MIN_CONTACT_S`` are bounces and not counted) and every step of the true
  tangent stiffness inside a contact (more than ``STEP_RATIO`` in one tick, the
  finger touching on both: the layered object's core), unless it comes so late in its
  contact that less than ``MIN_EVAL_S`` is left before the release margin: nothing can
  be measured there (the finger leaving the core just before it lets go);
- re-convergence time of each event: from the event until the estimated K
  stays within ``K_TOLERANCE`` (10%) of the true tangent, where "stays" is checked
  up to the next event, the end of the contact less ``RELEASE_MARGIN_S``, or
  ``HORIZON_S`` after the event, whichever is first; ticks without a valid
  estimate count as outside. None if it never settles in that span;
- peak force error in the first ``FIRST_S`` (50 ms) of each contact: the largest
  |true contact force - the trial's force command| (MRS: the recorded force; the
  proposed method: the blend; the force the controller asks the object for).
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from hil.control.commands import GraspCycle, force_cycle_commands, position_cycle_command
from hil.control.config import GainsConfig
from hil.control.method import Controller, ControlMode
from hil.errors import UsageError
from hil.experiments.patterns import PatternSamples
from hil.safety.config import LimitsConfig
from hil.sim.plant import MotorFile
from hil.sim.samples import CHANGING_SAMPLES_PATH, Sample, load_sample_file

LAYERED_SAMPLE = "skinned_spring"   # configs/samples/changing.toml
# The experiments' cycle is hil demo --cycle's: GraspCycle's defaults (five grasps in 10 s, open
# 0.15 rad, 0.15 s ramps). Until the robust alpha's release rule (hil.adaptation.alpha, 2b. and 5.)
# the 0.15 s release threw the proposed replays on hard springs past position_min, and the
# experiments ran 0.3 s ramps (docs/transitions.md, "The release ramp"). ReproduceConfig.cycle
# (hil reproduce --release-ramp-s) runs any other ramp.
EXPERIMENT_CYCLE = GraspCycle()
MERGE_S = 0.02
MIN_CONTACT_S = 0.1
STEP_RATIO = 0.2
K_TOLERANCE = 0.10
HORIZON_S = 0.3
RELEASE_MARGIN_S = 0.05
MIN_EVAL_S = 0.01
FIRST_S = 0.05
# sample numbers of the object-swap trials (not row numbers): 11-14 the rotations of the
# pattern's samples C (11 starts with the first C), 20 the layered object
SWAP_NUMBER_BASE = 10
LAYERED_NUMBER = 20


def quantity(experiment: str) -> str:
    """'position' or 'force': what an experiment is judged on."""
    return "force" if experiment in ("force", "force-cycle") else "position"


def demo_experiment(experiment: str) -> str:
    """The experiment whose demonstrations a replay uses (object-swap replays position-cycle's)."""
    return "position-cycle" if experiment == "object-swap" else experiment


def cycle_plant(plant: MotorFile, cycle: GraspCycle) -> MotorFile:
    """The simulated plant with its surface and start where the cycle expects them."""
    return plant.model_copy(update={"plant": plant.plant.model_copy(update=cycle.simulated_plant())})


HOLD_SETTLE_S = 0.1   # after the nominal touch: the 50 ms hand-over blend and as much again


def force_hold_mask(rate_hz: float, duration_s: float, cycle: GraspCycle) -> np.ndarray:
    """True where a force cycle holds the object under force control: from HOLD_SETTLE_S after
    the nominal touch (the closing ramp's start + open_rad / approach_speed) to the release."""
    t = np.arange(int(round(duration_s * rate_hz))) / rate_hz
    mask = np.zeros(len(t), dtype=bool)
    starts = [tc + cycle.open_hold_s / 2 + cycle.open_rad / cycle.approach_speed_rad_s + HOLD_SETTLE_S
              for tc in cycle.open_at_s]
    ends = [tc - cycle.open_hold_s / 2 - cycle.ramp_s for tc in cycle.open_at_s[1:]] + [np.inf]
    for a, b in zip(starts, ends, strict=True):
        mask |= (t >= a) & (t < b)
    return mask


def commands(experiment: str, rate_hz: float, duration_s: float, cycle: GraspCycle) -> dict[str, np.ndarray]:
    """The demonstration commands, the reference and (force) the ticks it is judged on."""
    if quantity(experiment) == "position":
        x = position_cycle_command(rate_hz, duration_s, cycle)
        return {"position": x, "reference": x}
    x, f, intent = force_cycle_commands(rate_hz, duration_s, cycle)
    return {"position": x, "force": f, "intent": intent, "reference": f * intent,
            "mask": force_hold_mask(rate_hz, duration_s, cycle)}


def reference_kwargs(experiment: str, cmds: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    key = "reference_position_rad" if quantity(experiment) == "position" else "reference_force_nm"
    return {key: cmds["reference"]}


def demo_controller(experiment: str, gains: GainsConfig, rate_hz: float, cmds: dict[str, np.ndarray],
                    limits: LimitsConfig) -> Controller:
    """Pure position control of the cycle (position) or the hand-over force cycle (force)."""
    if quantity(experiment) == "position":
        return Controller(gains, rate_hz, ControlMode.POSITION, position_cmd_rad=cmds["position"], limits=limits)
    return Controller(gains, rate_hz, ControlMode.FORCE_HANDOVER, position_cmd_rad=cmds["position"],
                      force_cmd_nm=cmds["force"], grasp_intent=cmds["intent"], limits=limits)


def layered_samples() -> dict[str, Sample]:
    """The layered object (changing.toml), to add to a row's samples for object-swap."""
    return {LAYERED_SAMPLE: load_sample_file(CHANGING_SAMPLES_PATH).samples[LAYERED_SAMPLE]}


def swap_trials(rp: PatternSamples, cycle: GraspCycle) -> list[tuple[int, str, tuple[tuple[float, str], ...]]]:
    """object-swap's trials of one pattern: (number, name, swaps) with swaps = ((time, sample), ...).

    The first sample is the one in the gripper at t = 0; ``name`` is the sequence (a>b>c...).
    """
    cs = list(rp.c.values())
    times = list(cycle.open_at_s[1:])  # the middle of each open hold after the first
    n_grasps = len(cycle.open_at_s)
    out = []
    for i in range(len(cs)):
        seq = [cs[(i + g) % len(cs)] for g in range(n_grasps)]
        swaps = tuple((t, s) for t, s in zip(times, seq[1:], strict=True))
        out.append((SWAP_NUMBER_BASE + 1 + i, ">".join(seq), ((0.0, seq[0]),) + swaps))
    out.append((LAYERED_NUMBER, LAYERED_SAMPLE, ((0.0, LAYERED_SAMPLE),)))
    return out


def cycle_meta(cycle: GraspCycle) -> dict:
    """The cycle as JSON (results meta["cycle"])."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cycle).items()}


def cycle_from_meta(meta: dict | None) -> GraspCycle:
    """The cycle a results file was run with (EXPERIMENT_CYCLE if it does not say)."""
    if not meta:
        return EXPERIMENT_CYCLE
    return GraspCycle(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in meta.items()})


def check_cycle_rate(rate_hz: float, cycle: GraspCycle) -> None:
    try:
        cycle.check_rate(rate_hz)
    except UsageError as exc:
        raise UsageError(f"the grasp-cycle experiments: {exc}") from None


# --- per-trial figures of contact and change ---

def contact_spans(in_contact: np.ndarray, rate_hz: float) -> list[tuple[int, int]]:
    """(first, end) ticks of each contact of at least MIN_CONTACT_S; touches closer than MERGE_S merge."""
    d = np.diff(np.r_[0, np.asarray(in_contact) > 0.5, 0].astype(np.int8))
    starts, ends = list(np.flatnonzero(d == 1)), list(np.flatnonzero(d == -1))
    merged: list[list[int]] = []
    gap = int(round(MERGE_S * rate_hz))
    for a, b in zip(starts, ends, strict=True):
        if merged and a - merged[-1][1] <= gap:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged if (b - a) >= MIN_CONTACT_S * rate_hz]


def events(log: np.ndarray, rate_hz: float) -> list[tuple[int, int, str]]:
    """(tick, end of its contact, kind) of every contact onset and stiffness step inside a contact."""
    kt = log["true_stiffness_nm_per_rad"]
    out = []
    for a, b in contact_spans(log["true_in_contact"], rate_hz):
        out.append((a, b, "contact"))
        seg = kt[a:b]
        with np.errstate(divide="ignore", invalid="ignore"):
            # both ticks touching: a lift-off shorter than MERGE_S inside the contact is no step
            jump = (seg[:-1] > 0) & (seg[1:] > 0) & (np.abs(seg[1:] / seg[:-1] - 1.0) > STEP_RATIO)
        last = -10**9
        latest = b - int(round((RELEASE_MARGIN_S + MIN_EVAL_S) * rate_hz))
        for j in np.flatnonzero(jump):
            if j - last > MERGE_S * rate_hz and a + 1 + int(j) <= latest:  # one step, however many ticks it takes
                out.append((a + 1 + int(j), b, "step"))
            last = j
    return sorted(out)


def reconvergence_s(log: np.ndarray, rate_hz: float, ev: list[tuple[int, int, str]]) -> list[float | None]:
    """Per event: time until the estimated K stays within K_TOLERANCE of the true tangent (module docstring)."""
    kt = log["true_stiffness_nm_per_rad"]
    kh = log["est_k"]
    ok = log["est_ok"] > 0.5
    out: list[float | None] = []
    for n, (i0, end, _) in enumerate(ev):
        h = min(i0 + int(round(HORIZON_S * rate_hz)), end - int(round(RELEASE_MARGIN_S * rate_hz)))
        if n + 1 < len(ev):
            h = min(h, ev[n + 1][0])
        if h <= i0:
            out.append(None)
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            bad = ~ok[i0:h] | ~(np.abs(kh[i0:h] / kt[i0:h] - 1.0) <= K_TOLERANCE)
        idx = np.flatnonzero(bad)
        if len(idx) == 0:
            out.append(0.0)
        elif idx[-1] == h - i0 - 1:
            out.append(None)
        else:
            out.append(float(idx[-1] + 1) / rate_hz)
    return out


def peak_force_error_nm(log: np.ndarray, rate_hz: float, spans: list[tuple[int, int]]) -> list[float]:
    """Per contact: max |true force - force command| over its first FIRST_S."""
    n = int(round(FIRST_S * rate_hz))
    err = np.abs(log["true_force_nm"] - log["f_cmd_nm"])
    return [float(err[a:min(a + n, b)].max()) for a, b in spans]


def transition_metrics(log: np.ndarray, rate_hz: float) -> dict:
    """The per-trial transition figures (results JSON fields of TrialRecord)."""
    ev = events(log, rate_hz)
    rc = reconvergence_s(log, rate_hz, ev)
    spans = contact_spans(log["true_in_contact"], rate_hz)
    pf = peak_force_error_nm(log, rate_hz, spans)
    done = [r for r in rc if r is not None]
    return {
        "contacts": len(spans),
        "events": [kind for _, _, kind in ev],
        "reconvergence_s": rc,
        "reconvergence_median_s": float(np.median(done)) if done else None,
        "reconvergence_max_s": (max(done) if done and len(done) == len(rc) else None),
        "reconverged": sum(r is not None for r in rc),
        "peak_force_error_50ms_nm": pf,
        "peak_force_error_50ms_max_nm": max(pf) if pf else None,
    }


def transition_summary(trials: list, experiment: str) -> dict:
    """Per method group (mrs, proposed): re-convergence over every event of every trial and peak force errors."""
    out = {}
    for group in ("mrs", "proposed"):
        sel = [t for t in trials if t.experiment == experiment and (t.method == "proposed") == (group == "proposed")]
        rc = [r for t in sel for r in (t.reconvergence_s or [])]
        done = [r for r in rc if r is not None]
        pf = [p for t in sel for p in (t.peak_force_error_50ms_nm or [])]
        out[group] = {
            "events": len(rc),
            "reconverged": len(done),
            "reconvergence_median_s": float(np.median(done)) if done else None,
            "reconvergence_p90_s": float(np.percentile(done, 90)) if done else None,
            "reconvergence_max_s": max(done) if done and len(done) == len(rc) else None,
            "peak_force_error_50ms_median_nm": float(np.median(pf)) if pf else None,
            "peak_force_error_50ms_max_nm": max(pf) if pf else None,
        }
    return out


def swap_vs_unchanged(trials: list) -> dict | None:
    """object-swap's proposed RMSE against the proposed method's on the same samples unchanged
    (position-cycle's trials of the same pattern), per pattern and over all; None without position-cycle."""
    unchanged = [t for t in trials if t.experiment == "position-cycle" and t.method == "proposed"]
    swapped = [t for t in trials if t.experiment == "object-swap"]
    if not unchanged or not swapped:
        return None
    out: dict = {"patterns": {}}

    def group(pats):
        u = [t.rmse_true for t in unchanged if t.pattern in pats]
        row = {"unchanged_proposed_mean": float(np.mean(u)) if u else None}
        for kind, pred in (("swap", lambda t: t.sample_number != LAYERED_NUMBER),
                           ("layered", lambda t: t.sample_number == LAYERED_NUMBER)):
            for m, mp in (("proposed", lambda t: t.method == "proposed"), ("mrs", lambda t: t.method != "proposed")):
                v = [t.rmse_true for t in swapped if t.pattern in pats and pred(t) and mp(t)]
                row[f"{kind}_{m}_mean"] = float(np.mean(v)) if v else None
            p, un = row[f"{kind}_proposed_mean"], row["unchanged_proposed_mean"]
            row[f"{kind}_vs_unchanged"] = p / un - 1.0 if p is not None and un else None
        return row

    pats = sorted({t.pattern for t in swapped})
    for pn in pats:
        out["patterns"][str(pn)] = group({pn})
    out["all"] = group(set(pats))
    return out

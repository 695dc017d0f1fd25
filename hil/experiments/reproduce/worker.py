"""One trial of the reproduction, as a worker process runs it.

State is set once per process (:func:`init`); tasks carry only names and seeds. A
demonstration's table (x, x', x'', f: one row each) travels with the replay task, or,
on a forked pool, is written once into memory shared by all processes (:func:`init`'s
``shared``) and read from there. Every trial calls the one compiled implementation of
the method (``hil.experiments.trial.run_direct``); nothing here re-implements it. Every
trial (demonstrations included) runs under the bench's safety limits: a trial that
trips stops there and is recorded as failed, with its reason and time.
"""

from __future__ import annotations

import math
import signal
import time

import numpy as np

from hil.adaptation.demonstration import Demonstration
from hil.control.commands import GraspCycle, paper_force_command, paper_position_command
from hil.control.config import GainsConfig
from hil.control.method import Controller, ControlMode
from hil.experiments import cycles
from hil.experiments.patterns import CYCLE_EXPERIMENTS
from hil.experiments.press import position_scale
from hil.experiments.reproduce.planning import DemoTask, ReplayTask, estimator_name
from hil.experiments.trial import TrialResult, make_log_buffer, rmse, run_direct
from hil.safety.config import LimitsConfig
from hil.sim.plant import MotorFile, SimulatedGripper
from hil.sim.samples import Sample

ESTIMATE_CHECK_S = 0.2  # "0.2 s after contact": the finger starts at the contact point

_CTX: dict = {}


def init(gains: GainsConfig, plant_cfg: MotorFile, samples: dict[str, Sample], rate_hz: float,
         duration_s: float, limits: LimitsConfig, cycle: GraspCycle = cycles.EXPERIMENT_CYCLE,
         shared: dict[tuple[str, int, int], np.ndarray] | None = None) -> None:
    """Set this process's trial context (every task of a run shares it).

    ``shared``: demonstration tables (DemoTask.key -> (4, ticks) array) in memory that this
    process and the processes forked from it all see: :func:`run_demo` fills its own in
    place and returns no table, :func:`run_replay` reads them when given none.
    """
    _CTX.update(
        gains=gains, plant=plant_cfg, samples=samples, rate_hz=rate_hz, limits=limits,
        plant_cycle=cycles.cycle_plant(plant_cfg, cycle),
        commands={
            # scaled for rows too stiff for eq. (19)'s full depth (hil.experiments.press)
            "position": position_scale(samples) * paper_position_command(rate_hz, duration_s),
            "force": paper_force_command(rate_hz, duration_s),
        },
        # computed on first use: a worker of the paper's experiments never builds them
        cycle=cycle, duration_s=duration_s, cycle_commands={},
        log_buffer=None,   # one per process, reused by every trial (hil.experiments.trial.run_direct)
        shared=shared if shared is not None else {},
    )


def demo_ticks(experiment: str) -> int:
    """Ticks of a demonstration of ``experiment`` (the length of its command)."""
    if experiment in CYCLE_EXPERIMENTS:
        return len(_cycle_cmds(experiment)["position"])
    return len(_CTX["commands"][experiment])


def _log_buffer(ticks: int) -> np.ndarray:
    buf = _CTX.get("log_buffer")
    if buf is None or buf.shape[0] < ticks:
        buf = _CTX["log_buffer"] = make_log_buffer(ticks)
    return buf


def _table(res: TrialResult, mode: str, out: np.ndarray | None) -> np.ndarray:
    """The demonstration MRS replays (TrialResult.demonstration), as one row per channel."""
    d = res.demonstration(mode)
    table = out if out is not None else np.empty((4, d.n_samples))
    table[0], table[1], table[2], table[3] = d.position_rad, d.velocity_rad_s, d.acceleration_rad_s2, d.force_nm
    return table


def pool_init(*args) -> None:
    """:func:`init` in a pool worker."""
    # Ctrl-C goes to the whole process group: let the parent handle it and shut the pool down,
    # instead of every worker printing its own KeyboardInterrupt traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    init(*args)


def _cycle_cmds(experiment: str) -> dict[str, np.ndarray]:
    key = cycles.quantity(experiment)
    cc = _CTX["cycle_commands"]
    if key not in cc:
        cc[key] = cycles.commands(experiment, _CTX["rate_hz"], _CTX["duration_s"], _CTX["cycle"])
    return cc[key]


def _gripper(sample: str, seed: int, experiment: str = "position",
             swaps: tuple[tuple[float, str], ...] = ()) -> SimulatedGripper:
    if experiment not in CYCLE_EXPERIMENTS:
        return SimulatedGripper(_CTX["plant"], _CTX["samples"][sample], 1.0 / _CTX["rate_hz"], seed=seed)
    first = swaps[0][1] if swaps else sample
    g = SimulatedGripper(_CTX["plant_cycle"], _CTX["samples"][first], 1.0 / _CTX["rate_hz"], seed=seed)
    if len(swaps) > 1:
        g.schedule_swaps([(t, _CTX["samples"][s]) for t, s in swaps[1:]])
    return g


def trial_rmse(result: TrialResult, experiment: str, method: str = "demo") -> tuple[float, float]:
    """(truth, measured) RMSE of a trial; a failed trial never helps the proposed method.

    A failed proposed trial counts at least the error of not grasping at all (the
    reference's own RMS, the RMSE of a zero response), however late it tripped; a failed
    MRS trial counts only the error of the ticks before its trip (what it achieved while
    it ran), not the released finger's. Both choices are the ones least favourable to
    the proposed method (docs/reproduction.md).
    """
    if cycles.quantity(experiment) == "position":
        true_x, meas_x, ref = result.log["true_position_rad"], result.log["x_fb_rad"], result.reference_position_rad
    else:
        true_x, meas_x, ref = result.log["true_force_nm"], result.log["f_fb_nm"], result.reference_force_nm
    # force-cycle: the holds only (hil.experiments.cycles); else every tick (a slice, no copies)
    mask = _cycle_cmds(experiment).get("mask") if experiment in CYCLE_EXPERIMENTS else None
    if mask is None:
        mask = slice(None)
    if not result.failed:
        return rmse(true_x[mask], ref[mask]), rmse(meas_x[mask], ref[mask])
    n = max(result.stats.ticks_run - 1, 1)  # the tripping tick's command was never applied
    if method == "proposed":
        floor = float(np.sqrt(np.mean(np.asarray(ref)[mask] ** 2)))
        return max(rmse(true_x[mask], ref[mask]), floor), max(rmse(meas_x[mask], ref[mask]), floor)
    m = mask[:n] if isinstance(mask, np.ndarray) else mask
    return rmse(true_x[:n][m], ref[:n][m]), rmse(meas_x[:n][m], ref[:n][m])


def _stats_info(result: TrialResult) -> dict:
    st = result.stats
    return {
        "failed": st.failed,
        "safety_trips": st.safety_trips,
        "trip_time_s": st.trip_time_s,
        "max_abs_tau_nm": st.max_abs_tau_nm,
        "max_true_force_nm": st.max_true_force_nm,
        "alpha_clamped_fraction": st.alpha_clamped_fraction,
        "alpha_fallback_fraction": st.alpha_fallback_fraction,
        "den_sign_changes": st.den_sign_changes,
        "max_alpha_step_per_ms": st.max_alpha_step * result.rate_hz / 1000.0,
        "min_force_command_nm": st.min_force_command_nm if math.isfinite(st.min_force_command_nm) else None,
    }


def run_demo(task: DemoTask) -> tuple[DemoTask, np.ndarray | None, dict]:
    """Pure position (or force) control of the sample with eq. (19) (or (20)); the table is
    None when it went into the shared tables (:func:`init`)."""
    t0 = time.process_time()
    rate, lim = _CTX["rate_hz"], _CTX["limits"]
    if task.experiment in CYCLE_EXPERIMENTS:   # a grasp-cycle demonstration (hil.experiments.cycles)
        cmds = _cycle_cmds(task.experiment)
        ctrl = cycles.demo_controller(task.experiment, _CTX["gains"], rate, cmds, lim)
        ref = cycles.reference_kwargs(task.experiment, cmds)
    elif task.experiment == "position":
        cmd = _CTX["commands"]["position"]
        ctrl = Controller(_CTX["gains"], rate, ControlMode.POSITION, position_cmd_rad=cmd, limits=lim)
        ref = {"reference_position_rad": cmd}
    else:
        cmd = _CTX["commands"]["force"]
        ctrl = Controller(_CTX["gains"], rate, ControlMode.FORCE, force_cmd_nm=cmd, limits=lim)
        ref = {"reference_force_nm": cmd}
    res = run_direct(ctrl, _gripper(task.sample, task.seed, task.experiment), limits=lim,
                     log_buffer=_log_buffer(ctrl.n_ticks), **ref)
    shared = _CTX["shared"].get(task.key)
    table = _table(res, cycles.quantity(task.experiment), shared)
    truth, measured = trial_rmse(res, task.experiment)
    info = {"rmse_true": truth, "rmse_measured": measured, "steps": len(res.log),
            "cpu_s": time.process_time() - t0, **_stats_info(res)}
    return task, (None if shared is not None else table), info


def _demo_from_table(table: np.ndarray | None, key: tuple[str, int, int], experiment: str) -> Demonstration:
    t = table if table is not None else _CTX["shared"][key]
    return Demonstration(_CTX["rate_hz"], t[0], t[1], t[2], t[3], cycles.quantity(experiment), key[2])


def run_replay(task: ReplayTask, table_a: np.ndarray | None = None, table_b: np.ndarray | None = None
               ) -> tuple[ReplayTask, dict, np.ndarray | None]:
    """MRS (one demonstration) or the proposed method (two) on sample C; RMSE against the original
    command. Tables not given are read from the shared tables (:func:`init`)."""
    t0 = time.process_time()
    rate = _CTX["rate_hz"]
    cyc = task.experiment in CYCLE_EXPERIMENTS
    demo_a = _demo_from_table(table_a, task.demo_a, task.experiment)
    if task.demo_b is None:
        ctrl = Controller(_CTX["gains"], rate, ControlMode.MRS, demo_a=demo_a, limits=_CTX["limits"])
    else:
        demo_b = _demo_from_table(table_b, task.demo_b, task.experiment)
        ctrl = Controller(_CTX["gains"], rate, ControlMode.ADAPTIVE, demo_a=demo_a, demo_b=demo_b,
                          limits=_CTX["limits"])
    if cyc:
        ref = cycles.reference_kwargs(task.experiment, _cycle_cmds(task.experiment))
    else:
        cmd = _CTX["commands"][task.experiment]
        ref = {"reference_position_rad" if task.experiment == "position" else "reference_force_nm": cmd}
    res = run_direct(ctrl, _gripper(task.sample, task.seed, task.experiment, task.swaps), limits=_CTX["limits"],
                     log_buffer=_log_buffer(ctrl.n_ticks), **ref)
    truth, measured = trial_rmse(res, task.experiment, task.method)
    log = res.log
    if cyc:   # "0.2 s after contact" is in free space here; the transition figures replace it
        k_err, d_err = None, None
    else:
        k_err, d_err = _estimate_errors(log, rate, _CTX["samples"][task.sample].damping_nms_per_rad)
    info = {
        "estimator": estimator_name(_CTX["gains"]),
        **(cycles.transition_metrics(log, rate) if cyc else {}),
        "k_error_at_0_2s": k_err,
        "d_error_at_0_2s": d_err,
        "rmse_true": truth,
        "rmse_measured": measured,
        "alpha_a_mean": float(np.mean(log["alpha_a"])),
        "est_ok_fraction": float(np.mean(log["est_ok"])),
        "steps": len(log),
        "cpu_s": time.process_time() - t0,
        **_stats_info(res),
    }
    return task, info, (log.copy() if task.keep_log else None)   # the buffer is reused by the next trial


def _estimate_errors(log: np.ndarray, rate_hz: float, damping_nms_per_rad: float) -> tuple[float | None, float | None]:
    """Relative errors of the estimated K (against the true tangent) and D, 0.2 s after contact."""
    i = int(round(ESTIMATE_CHECK_S * rate_hz))
    if i >= len(log) or log["est_ok"][i] < 0.5:
        return None, None
    kt = float(log["true_stiffness_nm_per_rad"][i])
    k_err = float(log["est_k"][i]) / kt - 1.0 if kt > 0 else None
    d_err = float(log["est_d"][i]) / damping_nms_per_rad - 1.0 if damping_nms_per_rad > 0 else None
    return k_err, d_err


def warm_up(gains: GainsConfig, plant_cfg: MotorFile, samples: dict[str, Sample], rate_hz: float,
            limits: LimitsConfig) -> None:
    """Compile (or load from numba's disk cache) every compiled function once, in this process,
    so forked workers inherit them and never compile concurrently."""
    init(gains, plant_cfg, samples, rate_hz, 64.0 / rate_hz, limits)
    name = next(iter(samples))
    d = run_demo(DemoTask("position", 0, 1, name, 1))[1]
    f = run_demo(DemoTask("force", 0, 1, name, 2))[1]
    run_replay(ReplayTask("position", 0, 1, 1, name, "mrs-a", ("position", 0, 1), None, 3), d)
    run_replay(ReplayTask("force", 0, 1, 1, name, "proposed", ("force", 0, 1), ("force", 0, 1), 4), f, f)

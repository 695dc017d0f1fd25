"""One closed-loop trial run directly against the simulated plant (no bus).

The loop is compiled, but it calls the very same ``controller_tick`` the HIL
runtime calls per tick, the same ``plant_step`` the simulated amplifier calls
and the same ``physical_check`` the bench's supervisor calls: one
implementation of the method and of its limits, two ways to drive them.

A trial that trips a limit stops there, as at the bench: the tripping tick's
torque is not applied and from then on the motor is torque-free (0 N m) while
the plant runs on to the end of the command. The response after the trip is
the released finger's (the bench's sensors see it; the log takes the measured
position and the true contact force for it), so the trial's RMSE covers the
whole command and counts the failure. :class:`TrialStats` holds the trip
(code, reason, time) and the per-trial failure figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from hil.adaptation.alpha import (
    FALLBACK_ADMISSIBLE,
    FALLBACK_CLAMPED,
    FALLBACK_RATE_LIMITED,
    FALLBACK_REACH,
    FALLBACK_SMALL_DEN,
)
from hil.adaptation.demonstration import Demonstration
from hil.control.method import OUT_DTYPE, Controller, ControlMode, controller_tick
from hil.safety.config import LimitsConfig, load_safety_config
from hil.safety.limits import make_safety, physical_check
from hil.safety.trips import Trip
from hil.sim.plant import SimulatedGripper, plant_measured_position, plant_step

TRUTH_FIELDS = [
    ("true_position_rad", "f8"),
    ("true_velocity_rad_s", "f8"),
    ("true_force_nm", "f8"),
    ("true_stiffness_nm_per_rad", "f8"),
    ("true_in_contact", "f8"),  # 1.0 while the finger is past the contact point (issue 14)
]
LOG_DTYPE = np.dtype(OUT_DTYPE.descr + TRUTH_FIELDS)
N_OUT = len(OUT_DTYPE.names)


# stats vector of one trial (float64), filled by the compiled loop
S_TRIP, S_TRIP_TICK, S_MAX_TAU, S_MAX_FORCE, S_N_CLAMPED, S_N_FALLBACK, S_DEN_SIGN, S_MAX_DALPHA, \
    S_MIN_FCMD, S_N_RUN = range(10)
N_STATS = 10
_I_X_MEAS = OUT_DTYPE.names.index("x_meas_rad")
_I_X_FB = OUT_DTYPE.names.index("x_fb_rad")
_I_F_FB = OUT_DTYPE.names.index("f_fb_nm")
_I_F_RFOB = OUT_DTYPE.names.index("f_rfob_nm")
_I_TAU = OUT_DTYPE.names.index("tau_ref_nm")
_I_NOISE = OUT_DTYPE.names.index("noise_nm")
_I_T = OUT_DTYPE.names.index("t_s")


@njit(cache=True)
def _run_loop(
    n, plant, log, out_flat, safety, stats,
    c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc, exc_ring, omega,
    est, est_ring, est_normal, est_rhs, est_work, al, out,
):
    trip = 0
    max_tau = 0.0
    max_force = 0.0
    n_clamped = 0
    n_fallback = 0
    n_sign = 0
    last_sign = 0.0
    max_dalpha = 0.0
    min_fcmd = np.inf
    prev_alpha = 1.0
    n_run = 0
    adaptive = c[0].mode == 3
    period = c[0].period_s
    for k in range(n):
        pr = plant[0]
        log[k, N_OUT] = pr.position_rad
        log[k, N_OUT + 1] = pr.velocity_rad_s
        log[k, N_OUT + 2] = pr.contact_force_nm
        log[k, N_OUT + 3] = pr.tangent_nm_per_rad
        log[k, N_OUT + 4] = pr.in_contact
        if pr.contact_force_nm > max_force:
            max_force = pr.contact_force_nm
        x = plant_measured_position(plant)
        if trip == 0:
            tau = controller_tick(
                c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc, exc_ring, omega,
                est, est_ring, est_normal, est_rhs, est_work, al, out, x,
            )
            n_run += 1
            if abs(tau) > max_tau or not np.isfinite(tau):
                max_tau = abs(tau)
            code = physical_check(safety, out, x, tau)
            for i in range(N_OUT):
                log[k, i] = out_flat[i]
            if adaptive:
                st = al[0].fallback
                if (st == FALLBACK_CLAMPED or st == FALLBACK_RATE_LIMITED or st == FALLBACK_ADMISSIBLE
                        or st == FALLBACK_REACH):
                    n_clamped += 1
                elif st == FALLBACK_SMALL_DEN:
                    n_fallback += 1
                a = al[0].alpha_a
                if abs(a - prev_alpha) > max_dalpha:
                    max_dalpha = abs(a - prev_alpha)
                prev_alpha = a
                if est[0].have_estimate == 1:
                    dn = al[0].den
                    sg = 1.0 if dn > 0.0 else (-1.0 if dn < 0.0 else 0.0)
                    if sg != 0.0:
                        if last_sign != 0.0 and sg != last_sign:
                            n_sign += 1
                        last_sign = sg
                if out[0].f_cmd_nm < min_fcmd:
                    min_fcmd = out[0].f_cmd_nm
            if code != 0:
                trip = code
                stats[S_TRIP_TICK] = k
                tau = 0.0  # the tripping command is never sent
        else:
            tau = 0.0
            # torque-free after the trip: the released finger as the sensors see it
            for i in range(N_OUT):
                log[k, i] = log[k - 1, i]
            log[k, _I_T] = k * period
            log[k, _I_X_MEAS] = x
            log[k, _I_X_FB] = x
            log[k, _I_F_FB] = pr.contact_force_nm
            log[k, _I_F_RFOB] = pr.contact_force_nm
            log[k, _I_TAU] = 0.0
            log[k, _I_NOISE] = 0.0
        plant_step(plant, tau)
    stats[S_TRIP] = trip
    if trip == 0:
        stats[S_TRIP_TICK] = -1
    stats[S_MAX_TAU] = max_tau
    stats[S_MAX_FORCE] = max_force
    stats[S_N_CLAMPED] = n_clamped
    stats[S_N_FALLBACK] = n_fallback
    stats[S_DEN_SIGN] = n_sign
    stats[S_MAX_DALPHA] = max_dalpha
    stats[S_MIN_FCMD] = min_fcmd
    stats[S_N_RUN] = n_run


@dataclass(frozen=True)
class TrialStats:
    """What went wrong (or nearly) in one trial, beside its RMSE."""

    trip: Trip                    # Trip.NONE: ran to the end
    trip_time_s: float | None     # time of the tripping tick (None: no trip)
    max_abs_tau_nm: float         # largest |joint torque command| computed (the tripping one included)
    max_true_force_nm: float      # largest true contact force over the whole trial
    alpha_clamped_fraction: float   # ticks alpha_A was clamped, rate limited or held admissible
    alpha_fallback_fraction: float  # ticks of the small-den fallback (paper) / prior-dominated (robust)
    den_sign_changes: int         # sign changes of den while an estimate existed
    max_alpha_step: float         # largest |alpha_A(k) - alpha_A(k-1)|
    min_force_command_nm: float   # smallest blended force command (ADAPTIVE; inf otherwise)
    ticks_run: int                # ticks the controller ran (up to and including a trip)

    @property
    def failed(self) -> bool:
        return self.trip != Trip.NONE

    @property
    def safety_trips(self) -> list[str]:
        return [] if self.trip == Trip.NONE else [self.trip.reason]

    @classmethod
    def from_vector(cls, s: np.ndarray, period_s: float) -> TrialStats:
        trip = Trip(int(s[S_TRIP]))
        run = max(int(s[S_N_RUN]), 1)
        return cls(
            trip=trip,
            trip_time_s=float(s[S_TRIP_TICK] * period_s) if trip != Trip.NONE else None,
            max_abs_tau_nm=float(s[S_MAX_TAU]),
            max_true_force_nm=float(s[S_MAX_FORCE]),
            alpha_clamped_fraction=float(s[S_N_CLAMPED]) / run,
            alpha_fallback_fraction=float(s[S_N_FALLBACK]) / run,
            den_sign_changes=int(s[S_DEN_SIGN]),
            max_alpha_step=float(s[S_MAX_DALPHA]),
            min_force_command_nm=float(s[S_MIN_FCMD]),
            ticks_run=int(s[S_N_RUN]),
        )


_DEFAULT_SAFETY: list[np.ndarray] = []


def safety_record(limits: LimitsConfig | None = None) -> np.ndarray:
    """The compiled check's record for ``limits`` (default: configs/safety.toml, read once)."""
    if limits is not None:
        return make_safety(limits)
    if not _DEFAULT_SAFETY:
        _DEFAULT_SAFETY.append(make_safety(load_safety_config().limits))
    return _DEFAULT_SAFETY[0].copy()


def make_log_buffer(ticks: int) -> np.ndarray:
    """A buffer for :func:`run_direct`'s ``log_buffer`` of ``ticks`` rows."""
    return np.zeros((ticks, len(LOG_DTYPE.names)))


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


@dataclass
class TrialResult:
    """A trial's log (LOG_DTYPE structured array) and its errors against a reference."""

    log: np.ndarray
    rate_hz: float
    mode: ControlMode
    sample: str
    reference_position_rad: np.ndarray | None = None
    reference_force_nm: np.ndarray | None = None
    stats: TrialStats | None = None

    @property
    def failed(self) -> bool:
        return self.stats is not None and self.stats.failed

    @property
    def rmse_position_measured_rad(self) -> float:
        """Filtered encoder position (what the controller feeds back) vs the reference."""
        return rmse(self.log["x_fb_rad"], self._ref_pos())

    @property
    def rmse_position_true_rad(self) -> float:
        return rmse(self.log["true_position_rad"], self._ref_pos())

    @property
    def rmse_force_measured_nm(self) -> float:
        """Filtered RFOB force vs the reference."""
        return rmse(self.log["f_fb_nm"], self._ref_force())

    @property
    def rmse_force_true_nm(self) -> float:
        return rmse(self.log["true_force_nm"], self._ref_force())

    def _ref_pos(self) -> np.ndarray:
        if self.reference_position_rad is None:
            raise ValueError("trial has no position reference")
        return self.reference_position_rad

    def _ref_force(self) -> np.ndarray:
        if self.reference_force_nm is None:
            raise ValueError("trial has no force reference")
        return self.reference_force_nm

    def demonstration(self, mode: str) -> Demonstration:
        """The recorded response values MRS replays: encoder x, x', x'' and RFOB force."""
        return Demonstration(
            rate_hz=self.rate_hz,
            position_rad=self.log["x_meas_rad"].copy(),
            velocity_rad_s=self.log["v_rad_s"].copy(),
            acceleration_rad_s2=self.log["a_rad_s2"].copy(),
            force_nm=self.log["f_rfob_nm"].copy(),
            mode=mode,
            sample=self.sample,
        )


def run_direct(
    controller: Controller,
    gripper: SimulatedGripper,
    *,
    reference_position_rad: np.ndarray | None = None,
    reference_force_nm: np.ndarray | None = None,
    limits: LimitsConfig | None = None,
    log_buffer: np.ndarray | None = None,
) -> TrialResult:
    """Run the controller against the plant for the whole command, under the safety
    ``limits`` (default configs/safety.toml); return the log and the trial's stats.

    ``log_buffer``: a C-contiguous float64 array of at least (ticks, len(LOG_DTYPE))
    (:func:`make_log_buffer`) to write the log into instead of a new one; the result's log
    is then a view of it, valid until the buffer is used again. The loop writes every
    element of every tick's row, so nothing of an earlier trial shows through; a
    harness running trial after trial saves a fresh 20-MB allocation (and its page
    faults) per trial.
    """
    n = controller.n_ticks - controller.tick
    width = len(LOG_DTYPE.names)
    if log_buffer is None:
        log2d = np.zeros((n, width))
    else:
        if (log_buffer.dtype != np.float64 or log_buffer.ndim != 2 or log_buffer.shape[0] < n
                or log_buffer.shape[1] != width or not log_buffer.flags.c_contiguous):
            raise ValueError(f"log_buffer must be C-contiguous float64 of at least ({n}, {width})")
        log2d = log_buffer[:n]
    out_flat = controller.out.view(np.float64)  # aliases the controller's output record
    stats = np.zeros(N_STATS)
    _run_loop(n, gripper.rec, log2d, out_flat, safety_record(limits), stats, *controller.args)
    return TrialResult(
        log=log2d.view(LOG_DTYPE).reshape(n),
        rate_hz=controller.rate_hz,
        mode=controller.mode,
        sample=gripper.sample.label,
        reference_position_rad=reference_position_rad,
        reference_force_nm=reference_force_nm,
        stats=TrialStats.from_vector(stats, 1.0 / controller.rate_hz),
    )

"""Safety supervisor: limits, link health and estimator health, checked every tick.

:meth:`Supervisor.check` is called once per tick after the controller has computed its
command and before that command is sent. It returns 0 when all is well, or the
:class:`Trip` code of the first condition that failed (in the priority order of
:data:`CHECK_ORDER`); the runtime then sends zero torque and DISABLE at once instead of
the command, so the motor stops within the tick, well inside 2 periods.

Checks (limits from ``configs/safety.toml``, joint-side quantities); the first five are
the compiled core :func:`hil.safety.limits.physical_check`, which the experiment harness
calls too:

=======================  ===========================================================
``nonfinite_command``    the torque command is NaN or infinite
``force_command_limit``  ``|f_cmd_nm|`` of the running motion above the force limit
``torque_limit``         ``|tau_ref_nm|`` above the torque limit
``position_limit``       the measured joint angle outside [min, max]
``force_limit``          ``|f_rfob_nm|`` (reaction force) above the force limit, or the
                         peak force predicted from its rate and the velocity above it
                         (:func:`hil.safety.limits.predict_peak_force`)
``amplifier_disabled``   the amplifier reports itself not enabled while running
``telemetry_timeout``    no fresh telemetry (one answering the latest command) for
                         ``telemetry_timeout_periods`` ticks
``stale_sequence``       the echoed command sequence not advancing for
                         ``stale_sequence_periods``
``estimator_nonfinite``  the estimator rejected a non-finite input, produced a
                         non-finite result, or reports a non-finite estimate as ok
``estimator_unhealthy``  est_ok false for longer than ``unhealthy_s`` after warm-up
=======================  ===========================================================

The estimator checks run only when the motion uses the estimate (ADAPTIVE). Other stop
reasons the runtime reports (``overrun``, ``link_lost``, ``amplifier_fault``,
``exception``, ``interrupted``) are listed in :class:`Trip` too, so every stop has a code
that fits the recording's ``stop_code`` channel.
"""

from __future__ import annotations

import math

from hil.safety.config import SafetyConfig
from hil.safety.limits import make_safety, physical_check, reset_safety
from hil.safety.rate import reset_command_rate_limits, set_command_rate_limits
from hil.safety.trips import CHECK_ORDER, Trip

__all__ = ["CHECK_ORDER", "Supervisor", "Trip"]

# Estimator status codes (hil.estimation.impedance): inputs rejected / result non-finite.
_EST_NONFINITE_STATUS = (3.0, 4.0)


class Supervisor:
    """Per-tick safety checks; see the module docstring.

    Parameters
    ----------
    cfg:
        Limits and watch settings (``configs/safety.toml``).
    rate_hz:
        Loop rate (turns the period counts of ``[link]`` into seconds).
    check_estimator:
        Whether the estimator-health checks apply (the motion uses the estimate).
    """

    def __init__(self, cfg: SafetyConfig | None = None, rate_hz: float = 2000.0, *,
                 check_estimator: bool = False) -> None:
        self.cfg = cfg if cfg is not None else SafetyConfig()
        self.cfg.limits.check()
        self.rate_hz = float(rate_hz)
        self.check_estimator = bool(check_estimator)
        self._safety = make_safety(self.cfg.limits)   # the compiled core's record
        self._timeout_ticks = max(1, int(math.ceil(self.cfg.link.telemetry_timeout_periods - 1e-9)))
        # Ticks whose echo may repeat the previous one before it counts as stale.
        self._stale_ticks = max(1, int(math.ceil(self.cfg.link.stale_sequence_periods - 1e-9)))
        self._warmup_s = self.cfg.estimator.warmup_s
        self._unhealthy_s = self.cfg.estimator.unhealthy_s
        self.reset()

    def reset(self) -> None:
        """Forget the history (call before each run)."""
        self.trip = Trip.NONE
        self.detail = ""
        self.trip_t_s = math.nan
        reset_safety(self._safety)
        self._last_seq = -1
        self._same_seq = 0
        self._not_fresh = 0
        self._bad_since_s = math.nan

    @property
    def safety(self):
        """The compiled core's record (:data:`hil.safety.limits.SAFETY_DTYPE`): limits and
        the force prediction's state (``f_pred_nm``, ``f_pred_max_nm``)."""
        return self._safety

    def arm(self, controller: object) -> None:
        """Give ``controller`` (a :class:`hil.control.method.Controller`) this supervisor's
        command rate limits and restart its limiter; call before each run."""
        set_command_rate_limits(controller.ctrl, self.cfg.limits)
        reset_command_rate_limits(controller.ctrl)

    def check(self, t_s: float, position_rad: float, seq_echo: int, fresh: bool,
              enabled: bool, out: object, tau_nm: float) -> int:
        """Check one tick; returns 0 or the :class:`Trip` code (and latches it).

        ``t_s`` is the run time of the tick; ``position_rad``, ``seq_echo``, ``fresh``
        (the telemetry answered the latest command) and ``enabled`` come from the latest
        telemetry; ``out`` is the controller's one-element output record array
        (``Controller.out``: ``f_cmd_nm``, ``f_rfob_nm``, ``est_ok`` ...) and ``tau_nm`` the
        command it wants sent. Link checks count ticks, not wall time, so a host stall
        is reported as an overrun by the scheduler, not as a lost link.
        """
        code = physical_check(self._safety, out, position_rad, tau_nm)
        if code == 0 and not enabled:
            code = 6
        if fresh:
            self._not_fresh = 0
        else:
            self._not_fresh += 1
            if code == 0 and self._not_fresh >= self._timeout_ticks:
                code = 7
        if seq_echo == self._last_seq:
            self._same_seq += 1
        else:
            self._same_seq = 0
            self._last_seq = seq_echo
        if code == 0 and self._same_seq >= self._stale_ticks:
            code = 8
        if code == 0 and self.check_estimator and t_s >= self._warmup_s:
            code = self._check_estimator(t_s, out)
        if code:
            self._latch(code, t_s, position_rad, tau_nm, out)
        return code

    def _check_estimator(self, t_s: float, out: object) -> int:
        out = out[0]
        ok = out["est_ok"] > 0.5
        if out["est_status"] in _EST_NONFINITE_STATUS:
            return 9
        if ok:
            if not (math.isfinite(out["est_m"]) and math.isfinite(out["est_d"])
                    and math.isfinite(out["est_k"]) and math.isfinite(out["est_h"])):
                return 9
            self._bad_since_s = math.nan
            return 0
        if math.isnan(self._bad_since_s):
            self._bad_since_s = t_s
        elif t_s - self._bad_since_s > self._unhealthy_s:
            return 10
        return 0

    def _latch(self, code: int, t_s: float, position_rad: float, tau_nm: float,
               out: object) -> None:
        """Keep the first trip and a one-line description of it (off the normal path)."""
        if self.trip is not Trip.NONE:
            return
        trip = Trip(code)
        out = out[0]
        self.trip = trip
        self.trip_t_s = t_s
        lim = self.cfg.limits
        text = {
            Trip.NONFINITE_COMMAND: f"torque command is {tau_nm}",
            Trip.FORCE_COMMAND_LIMIT: f"|f_cmd| = {abs(float(out['f_cmd_nm'])):.4g} Nm > "
                                      f"force_command_limit_nm = {lim.force_command_limit_nm:g}",
            Trip.TORQUE_LIMIT: f"|tau_ref| = {abs(tau_nm):.4g} Nm > torque_limit_nm = "
                               f"{lim.torque_limit_nm:g}",
            Trip.POSITION_LIMIT: f"position {position_rad:.4g} rad outside "
                                 f"[{lim.position_min_rad:g}, {lim.position_max_rad:g}] rad",
            Trip.FORCE_LIMIT: self._force_text(out),
            Trip.AMPLIFIER_DISABLED: "the amplifier reports itself disabled",
            Trip.TELEMETRY_TIMEOUT: f"no fresh telemetry for {self._not_fresh} periods (limit "
                                    f"telemetry_timeout_periods = "
                                    f"{self.cfg.link.telemetry_timeout_periods:g})",
            Trip.STALE_SEQUENCE: f"echoed sequence stuck at {self._last_seq} for "
                                 f"{self._same_seq + 1} ticks",
            Trip.ESTIMATOR_NONFINITE: f"estimator status {int(out['est_status'])}, estimate "
                                      f"M={float(out['est_m']):.4g} D={float(out['est_d']):.4g} "
                                      f"K={float(out['est_k']):.4g} H={float(out['est_h']):.4g}",
            Trip.ESTIMATOR_UNHEALTHY: f"est_ok false since t = {self._bad_since_s:.4g} s (> "
                                      f"unhealthy_s = {self._unhealthy_s:g} s)",
        }[trip]
        self.detail = f"{trip.reason} at t = {t_s:.4f} s: {text}"

    def _force_text(self, out: object) -> str:
        f = abs(float(out["f_rfob_nm"]))
        lim = self.cfg.limits.force_limit_nm
        if f > lim:
            return f"|f_rfob| = {f:.4g} Nm > force_limit_nm = {lim:g}"
        s = self._safety[0]
        return (f"predicted peak force {abs(float(s['f_pred_nm'])):.4g} Nm > force_limit_nm = "
                f"{lim:g} (|f_rfob| = {f:.4g} Nm rising at {float(s['f_rate_nm_s']):.4g} Nm/s, "
                f"v = {float(out['v_rad_s']):.4g} rad/s)")

    def latch_external(self, trip: Trip, t_s: float, detail: str) -> None:
        """Record a stop decided outside :meth:`check` (overrun, lost link, exception)."""
        if self.trip is Trip.NONE:
            self.trip = Trip(trip)
            self.trip_t_s = t_s
            self.detail = f"{self.trip.reason} at t = {t_s:.4f} s: {detail}"

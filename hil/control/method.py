"""The paper's method as one per-tick controller.

One tick, given the measured joint position:

1. pseudo-differentiated velocity and acceleration (DOB cutoff);
2. DOB and RFOB from the torque applied over the last period, eqs. (2)-(3);
3. 50 Hz low-pass of the fed-back position and force (Section II-D);
4. impedance estimate from raw position and RFOB force, eq. (7);
5. commands: eq. (19)/(20) for pure position/force control, the recorded
   response for MRS (eq. 6), or the alpha blend of two demonstrations,
   eqs. (10)-(18); FORCE_HANDOVER (force demonstrations that let go) moves the
   law's weights between position and force control at contact and release
   (hil.control.handover); then both commands are slewed at the safety's command
   rate limits (:func:`hil.safety.rate.limit_command_rates`);
6. the control law, eqs. (2)-(6), plus the multisine excitation, eqs. (8)-(9).

All state lives in preallocated numpy records; the tick is compiled with numba.
The HIL runtime calls :meth:`Controller.step` once per tick; the experiment
harness calls the same compiled :func:`controller_tick` inside a compiled loop
(hil.experiments.trial), so both run one implementation.
"""

from __future__ import annotations

import enum

import numpy as np
from numba import njit

from hil.adaptation.alpha import (
    COMPLETE_FORCE,
    COMPLETE_OFF,
    COMPLETE_POSITION,
    blend_alpha,
    blend_commands,
    make_alpha,
)
from hil.adaptation.demonstration import Demonstration, check_pair
from hil.control.config import GainsConfig
from hil.control.excitation import ExcitationBuffers, excitation_step
from hil.control.filters import lowpass_step, make_lowpass, make_pseudodiff, pseudodiff_step
from hil.control.handover import HANDOVER_FIELDS, handover_step, init_handover
from hil.control.law import force_reference_nm
from hil.control.observers import make_observer, observer_step
from hil.control.tickstate import make_tick_state
from hil.errors import UsageError
from hil.estimation.impedance import STATUS_OK, EstimatorBuffers, estimator_step
from hil.safety.config import LimitsConfig
from hil.safety.rate import RATE_FIELDS, limit_command_rates, set_command_rate_limits


class ControlMode(enum.IntEnum):
    POSITION = 0
    FORCE = 1
    MRS = 2
    ADAPTIVE = 3
    FORCE_HANDOVER = 4  # force control in contact, position control to approach and release


OUT_DTYPE = np.dtype(
    [
        ("t_s", "f8"),
        ("x_meas_rad", "f8"),
        ("x_cmd_rad", "f8"),
        ("f_cmd_nm", "f8"),
        ("x_fb_rad", "f8"),
        ("f_fb_nm", "f8"),
        ("f_rfob_nm", "f8"),
        ("f_dis_nm", "f8"),
        ("v_rad_s", "f8"),
        ("a_rad_s2", "f8"),
        ("alpha_a", "f8"),
        ("alpha_state", "f8"),
        ("den", "f8"),
        ("est_m", "f8"),
        ("est_d", "f8"),
        ("est_k", "f8"),
        ("est_h", "f8"),
        ("est_ok", "f8"),
        ("est_status", "f8"),
        ("est_in_contact", "f8"),    # the estimator's contact detector (contact method; 0 for paper)
        ("est_restart_count", "f8"),  # window restarts so far (contact and release edges, detected changes)
        ("noise_nm", "f8"),
        ("tau_ref_nm", "f8"),
        ("w_for", "f8"),
    ]
)

OUT_UNITS = {
    "t_s": "s", "x_meas_rad": "rad", "x_cmd_rad": "rad", "f_cmd_nm": "N m", "x_fb_rad": "rad",
    "f_fb_nm": "N m", "f_rfob_nm": "N m", "f_dis_nm": "N m", "v_rad_s": "rad/s",
    "a_rad_s2": "rad/s^2", "alpha_a": "1", "alpha_state": "enum", "den": "N m", "est_m": "kg m^2",
    "est_d": "N m s/rad", "est_k": "N m/rad", "est_h": "N m", "est_ok": "bool",
    "est_status": "enum", "est_in_contact": "bool", "est_restart_count": "count", "noise_nm": "N m",
    "tau_ref_nm": "N m", "w_for": "1",
}

CTRL_DTYPE = np.dtype(
    [
        ("mode", "i8"),
        ("w_pos", "f8"),
        ("w_for", "f8"),
        ("jn", "f8"),
        ("k_pos", "f8"),
        ("k_vel", "f8"),
        ("k_for", "f8"),
        ("period_s", "f8"),
        ("tau_prev", "f8"),
        ("tick", "i8"),
    ]
    + HANDOVER_FIELDS
    + RATE_FIELDS  # the command rate limiter's limits and state (hil.safety.rate)
)

# Command table columns: 0-3 demonstration A (x, x', x'', f) or the position (0) and
# force (3) commands; 4-7 demonstration B; 8 the grasp intent (FORCE_HANDOVER).
TABLE_COLUMNS = 9
COL_GRASP_INTENT = 8

_WEIGHTS = {
    ControlMode.POSITION: (1.0, 0.0),
    ControlMode.FORCE: (0.0, 1.0),
    ControlMode.MRS: (0.5, 0.5),
    ControlMode.ADAPTIVE: (0.5, 0.5),
    ControlMode.FORCE_HANDOVER: (1.0, 0.0),  # the start; then per tick (hil.control.handover)
}


@njit(cache=True)
def controller_tick(
    c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc, exc_ring, omega,
    est, est_ring, est_normal, est_rhs, est_work, al, out, x_meas_rad,
):
    """One control period; returns the joint torque reference (Nm)."""
    r = c[0]
    k = r.tick
    if k == 0:
        # start the position filters at the first measurement: a run that starts away from
        # x = 0 (a grasp cycle starts open) would otherwise see a step from 0 at t = 0
        vel[0].u_prev = x_meas_rad
        fb_x[0].y = x_meas_rad
    v = pseudodiff_step(vel, x_meas_rad)
    a = pseudodiff_step(acc, v)
    f_dis = observer_step(dob, r.tau_prev, v)
    f_rfob = observer_step(rfob, r.tau_prev, v)
    x_fb = lowpass_step(fb_x, x_meas_rad)
    f_fb = lowpass_step(fb_f, f_rfob)
    estimator_step(est, est_ring, est_normal, est_rhs, est_work, x_meas_rad, f_rfob, rfob[0].coulomb_out_nm,
                   r.tau_prev)
    e = est[0]
    alpha = 1.0
    if r.mode == 3:  # ADAPTIVE: blend A (cols 0-3) and B (cols 4-7), eqs. (10)-(18)
        alpha = blend_alpha(
            al, e.have_estimate, e.m, e.d, e.k, e.h,
            table[k, 0], table[k, 1], table[k, 2], table[k, 3],
            table[k, 4], table[k, 5], table[k, 6], table[k, 7],
        )
        x_cmd, f_cmd = blend_commands(al, alpha, e.have_estimate, e.k, table[k, 0], table[k, 3],
                                      table[k, 4], table[k, 7], f_fb)
    else:
        x_cmd = table[k, 0]
        f_cmd = table[k, 3]
    w_pos = r.w_pos
    w_for = r.w_for
    if r.mode == 4:  # FORCE_HANDOVER: weights and commands per tick from contact and intent
        w_pos, w_for, x_cmd, f_cmd = handover_step(r, table[k, 8], x_cmd, f_cmd, x_fb, f_fb)
    # command rate limits (hil.safety.rate): no command steps faster than the safety allows
    x_cmd, f_cmd = limit_command_rates(c, x_meas_rad, x_cmd, f_cmd)
    e_pos = x_cmd - x_fb
    if k == 0:
        err[0].u_prev = e_pos
    e_dot = pseudodiff_step(err, e_pos)
    f_ref = force_reference_nm(w_pos, w_for, r.jn, r.k_pos, r.k_vel, r.k_for, e_pos, e_dot, f_cmd, f_fb, f_dis)
    noise = excitation_step(exc, exc_ring, omega, k, f_dis)
    tau = f_ref + noise
    r.tau_prev = tau
    r.tick = k + 1
    o = out[0]
    o.t_s = k * r.period_s
    o.x_meas_rad = x_meas_rad
    o.x_cmd_rad = x_cmd
    o.f_cmd_nm = f_cmd
    o.x_fb_rad = x_fb
    o.f_fb_nm = f_fb
    o.f_rfob_nm = f_rfob
    o.f_dis_nm = f_dis
    o.v_rad_s = v
    o.a_rad_s2 = a
    o.alpha_a = alpha
    o.alpha_state = al[0].fallback
    o.den = al[0].den
    o.est_m = e.m
    o.est_d = e.d
    o.est_k = e.k
    o.est_h = e.h
    o.est_ok = 1.0 if (e.have_estimate == 1 and e.status == STATUS_OK) else 0.0
    o.est_status = e.status
    o.est_in_contact = e.in_contact
    o.est_restart_count = e.restarts
    o.noise_nm = noise
    o.tau_ref_nm = tau
    o.w_for = w_for
    return tau


class Controller:
    """DOB + RFOB + position/force control + MRS + estimator + alpha, one tick at a time.

    Exactly one command source, by mode: ``position_cmd_rad`` (POSITION),
    ``force_cmd_nm`` (FORCE), ``demo_a`` (MRS), ``demo_a`` and ``demo_b`` (ADAPTIVE),
    ``position_cmd_rad``, ``force_cmd_nm`` and ``grasp_intent`` (FORCE_HANDOVER,
    e.g. from hil.control.commands.force_cycle_commands).
    ``limits`` gives the command rate limits (default: :class:`LimitsConfig`'s, the same
    as ``configs/safety.toml``'s); the bench runtime writes the run's own with
    :func:`hil.safety.rate.set_command_rate_limits`.
    """

    def __init__(
        self,
        gains: GainsConfig,
        rate_hz: float,
        mode: ControlMode,
        *,
        position_cmd_rad: np.ndarray | None = None,
        force_cmd_nm: np.ndarray | None = None,
        demo_a: Demonstration | None = None,
        demo_b: Demonstration | None = None,
        grasp_intent: np.ndarray | None = None,
        limits: LimitsConfig | None = None,
    ):
        """``limits``: the safety range the robust alpha keeps a blended position in, and
        the command rate limits (default: the defaults of configs/safety.toml's [limits])."""
        gains.check_rate(rate_hz)
        mode = ControlMode(mode)
        self.gains = gains
        self.rate_hz = float(rate_hz)
        self.mode = mode
        period_s = 1.0 / rate_hz
        self.table = self._build_table(mode, rate_hz, position_cmd_rad, force_cmd_nm, demo_a, demo_b, grasp_intent)
        self.n_ticks = self.table.shape[0]
        obs = gains.observer
        g = obs.dob_cutoff_rad_s
        self.ctrl = np.zeros(1, CTRL_DTYPE)
        c = self.ctrl[0]
        c["mode"] = int(mode)
        c["w_pos"], c["w_for"] = _WEIGHTS[mode]
        c["jn"] = obs.nominal_inertia_kgm2
        c["k_pos"] = gains.position.k_pos_per_s2
        c["k_vel"] = gains.position.k_vel_per_s
        c["k_for"] = gains.force.k_for
        c["period_s"] = period_s
        init_handover(c, gains.handover, period_s)
        lim = limits if limits is not None else LimitsConfig()
        # command rate limits: configs/safety.toml's defaults unless the run's are given
        set_command_rate_limits(self.ctrl, lim)
        self.vel = make_pseudodiff(g, period_s)
        self.acc = make_pseudodiff(g, period_s)
        self.err = make_pseudodiff(g, period_s)
        w_fb = 2.0 * np.pi * gains.feedback.lowpass_hz
        self.fb_x = make_lowpass(w_fb, period_s)
        self.fb_f = make_lowpass(w_fb, period_s)
        self.dob = make_observer(obs.nominal_inertia_kgm2, g, period_s)
        self.rfob = make_observer(
            obs.nominal_inertia_kgm2 + obs.rfob_inertia_error_kgm2,
            g,
            period_s,
            obs.rfob_coulomb_friction_nm,
            obs.rfob_viscous_friction_nms_per_rad,
            obs.friction_smoothing_rad_s,
        )
        ex = gains.excitation
        self.excitation = ExcitationBuffers(
            ex.frequencies_hz, ex.scale, ex.window_s, period_s, enabled=mode.name.lower() in ex.modes
        )
        es = gains.estimator
        contact = es.contact_settings()
        if contact:  # the contact method models the RFOB's own pseudo-differentiation (hil.estimation.contact)
            contact["rfob_inertia_kgm2"] = obs.nominal_inertia_kgm2 + obs.rfob_inertia_error_kgm2
            contact["rfob_coulomb_nm"] = obs.rfob_coulomb_friction_nm
            contact["rfob_smoothing_rad_s"] = obs.friction_smoothing_rad_s
        self.estimator = EstimatorBuffers(g, es.fit_window_s, period_s, es.min_relative_pivot, es.method, **contact)
        ad = gains.adaptation
        self.alpha = make_alpha(
            ad.den_min, ad.alpha_min, ad.alpha_max, method=ad.method, period_s=period_s,
            den_rel_min=ad.den_rel_min, force_floor_nm=ad.force_floor_nm, window_s=ad.window_s,
            max_rate_per_ms=ad.max_rate_per_ms, prior_alpha=ad.prior_alpha, position_min_rad=lim.position_min_rad,
            position_max_rad=lim.position_max_rad, complete=self._complete(ad.complete, demo_a),
            contact_floor_nm=ad.contact_floor_nm, release_s=ad.release_s,
        )
        self.out = np.zeros(1, OUT_DTYPE)
        self._tick = 0
        self._args = (
            self.ctrl, self.table, self.vel, self.acc, self.err, self.fb_x, self.fb_f, self.dob,
            self.rfob, self.excitation.rec, self.excitation.ring, self.excitation.omega_rad_s,
            self.estimator.rec, self.estimator.ring, self.estimator.normal, self.estimator.rhs,
            self.estimator.work, self.alpha, self.out,
        )
        self._state = make_tick_state(*self._args)

    def __getstate__(self) -> dict:
        # the compiled TickState cannot be copied or pickled: it is rebuilt on the copied records
        state = self.__dict__.copy()
        del state["_state"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._state = make_tick_state(*self._args)

    @staticmethod
    def _complete(setting: str, demo_a: Demonstration | None) -> int:
        """The channel the robust blend's residual goes into (hil.adaptation.alpha.blend_commands)."""
        if setting == "off" or demo_a is None:
            return COMPLETE_OFF
        if setting == "force" or (setting == "auto" and demo_a.mode == "position"):
            return COMPLETE_FORCE
        if setting == "position":
            return COMPLETE_POSITION
        # auto, force demonstrations: none. Measured (docs/control.md): completing their position
        # command costs a point on Table 2 (-89.4% against -90.4%) and 5 points of the
        # randomized 10th percentile; their blended force is eq. (20) either way.
        return COMPLETE_OFF

    @staticmethod
    def _build_table(mode, rate_hz, position_cmd_rad, force_cmd_nm, demo_a, demo_b, grasp_intent) -> np.ndarray:
        given = {
            "position_cmd_rad": position_cmd_rad is not None,
            "force_cmd_nm": force_cmd_nm is not None,
            "demo_a": demo_a is not None,
            "demo_b": demo_b is not None,
            "grasp_intent": grasp_intent is not None,
        }
        needed = {
            ControlMode.POSITION: {"position_cmd_rad"},
            ControlMode.FORCE: {"force_cmd_nm"},
            ControlMode.MRS: {"demo_a"},
            ControlMode.ADAPTIVE: {"demo_a", "demo_b"},
            ControlMode.FORCE_HANDOVER: {"position_cmd_rad", "force_cmd_nm", "grasp_intent"},
        }[mode]
        have = {k for k, v in given.items() if v}
        if have != needed:
            raise UsageError(
                f"{mode.name} control needs exactly {', '.join(sorted(needed))}; "
                f"got {', '.join(sorted(have)) or 'nothing'}"
            )
        if mode == ControlMode.POSITION:
            cmd = np.asarray(position_cmd_rad, dtype=np.float64)
            table = np.zeros((len(cmd), TABLE_COLUMNS))
            table[:, 0] = cmd
        elif mode == ControlMode.FORCE:
            cmd = np.asarray(force_cmd_nm, dtype=np.float64)
            table = np.zeros((len(cmd), TABLE_COLUMNS))
            table[:, 3] = cmd
        elif mode == ControlMode.FORCE_HANDOVER:
            cols = [np.asarray(a, dtype=np.float64) for a in (position_cmd_rad, force_cmd_nm, grasp_intent)]
            if len({len(a) for a in cols}) != 1:
                raise UsageError(
                    f"FORCE_HANDOVER commands differ in length: position {len(cols[0])}, "
                    f"force {len(cols[1])}, grasp intent {len(cols[2])} samples"
                )
            table = np.zeros((len(cols[0]), TABLE_COLUMNS))
            table[:, 0], table[:, 3], table[:, COL_GRASP_INTENT] = cols
        else:
            for d in (demo_a, demo_b):
                if d is not None and d.rate_hz != rate_hz:
                    raise UsageError(
                        f"demonstration {d.sample!r} was recorded at {d.rate_hz:g} Hz; this run is at {rate_hz:g} Hz"
                    )
            table = np.zeros((demo_a.n_samples, TABLE_COLUMNS))
            table[:, 0:4] = demo_a.table()
            if demo_b is not None:
                check_pair(demo_a, demo_b)
                table[:, 4:8] = demo_b.table()
        if len(table) == 0:
            raise UsageError("empty command")
        if not np.all(np.isfinite(table)):
            raise UsageError("command or demonstration contains non-finite values")
        return np.ascontiguousarray(table)

    @property
    def args(self) -> tuple:
        """The records the compiled tick takes, in order (for compiled loops)."""
        return self._args

    @property
    def tick(self) -> int:
        return self._tick

    def step(self, position_rad: float) -> float:
        """One tick with the measured joint position; returns the joint torque reference (Nm)."""
        if self._tick >= self.n_ticks:
            raise UsageError(f"command exhausted after {self.n_ticks} ticks")
        self._tick += 1
        return controller_step(self._state, position_rad)


@njit(cache=True)
def controller_step(s, x_meas_rad):
    """:func:`controller_tick` on a :class:`hil.control.tickstate.TickState` (one argument to unbox)."""
    return controller_tick(s.c, s.table, s.vel, s.acc, s.err, s.fb_x, s.fb_f, s.dob, s.rfob, s.exc,
                           s.exc_ring, s.omega, s.est, s.est_ring, s.est_normal, s.est_rhs, s.est_work,
                           s.al, s.out, x_meas_rad)

"""The mutants of the mutation check (tests/mutation/check.py): planted bugs the suite must catch.

Each is (name, file, the exact original snippet, its replacement, the tests to run).
The snippet must occur exactly once in the file: a refactor that moves or rewrites
it makes the check fail loudly ("update the mutant"), never skip it. ``warm`` runs
the mutant on a numba cache warmed by the unmutated sources (the cache rule of
hil/_numba_cache.py); the others get a fresh, empty cache. ``ci`` marks the subset
run from pytest (tests/test_mutation_check.py) on every CI run.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Mutant:
    name: str
    file: str
    original: str
    replacement: str
    tests: tuple[str, ...]
    why: str
    warm: bool = False
    ci: bool = False


CLOSED_LOOP = ("tests/test_control_closed_loop.py",)
EQUATIONS = ("tests/test_method_equations.py",)
BOUNDS = ("tests/test_limits_boundaries.py",)
SUPERVISOR = ("tests/test_supervisor.py", "tests/test_limits_boundaries.py")
SIM_AMP = ("tests/test_sim_amplifier.py", "tests/test_limits_boundaries.py")
PLANT = ("tests/test_plant_analytic.py",)
CODEC = ("tests/test_protocol_vectors.py", "tests/test_protocol_messages.py")
UNITS = ("tests/test_control_units.py",)
STOPS = ("tests/test_runtime_stop_reasons.py",)

LAW = "hil/control/law.py"
ALPHA = "hil/adaptation/alpha.py"
EXC = "hil/control/excitation.py"
EST = "hil/estimation/impedance.py"
EST_WINDOW = "hil/estimation/window.py"
EST_CONTACT = "hil/estimation/contact.py"
CONTACT_TESTS = ("tests/test_estimation_contact.py",)
OBS = "hil/control/observers.py"
METHOD = "hil/control/method.py"
# the blend call in method.py: demonstration A is table columns 0-3, B columns 4-7
BLEND_CALL = "table[k, 0], table[k, 3],\n" + " " * 38 + "table[k, 4], table[k, 7], f_fb)"
SUP = "hil/runtime/supervisor.py"
LIMITS = "hil/safety/limits.py"
AMP = "hil/sim/amplifier.py"
PLANT_PY = "hil/sim/plant.py"
RUN = "hil/runtime/run.py"
DRV = "hil/drivers/amplifier.py"
GAINS = "hil/control/config.py"
MSG = "firmware_protocol/messages.py"

PAPER_DEN = ('(alpha_B = 1 - alpha_A)."""\n    r = al[0]\n'
             "    den = fa - fb + k * (xb - xa) + d * (vb - va) + m * (ab - aa)")

MUTANTS: tuple[Mutant, ...] = (
    # --- the control law: every sign, on a warm cache, seen by the closed-loop tests
    Mutant("law-velocity-term-sign", LAW, "k_pos * e_rad + k_vel * e_dot_rad_s",
           "k_pos * e_rad - k_vel * e_dot_rad_s", CLOSED_LOOP, "eq. (2) derivative term", warm=True),
    Mutant("law-position-term-sign", LAW, "w_pos * jn * (", "-w_pos * jn * (", CLOSED_LOOP,
           "eq. (2) position term", warm=True),
    Mutant("law-force-term-sign", LAW, "        + w_for * k_for", "        - w_for * k_for", CLOSED_LOOP,
           "eq. (3) force term added with the wrong sign", warm=True, ci=True),
    Mutant("law-force-error-sign", LAW, "(f_cmd_nm - f_fb_nm)", "(f_fb_nm - f_cmd_nm)", CLOSED_LOOP,
           "eq. (3) force error reversed (the issue's stale-cache case)", warm=True),
    Mutant("law-dob-sign", LAW, "        + f_dis_nm", "        - f_dis_nm", CLOSED_LOOP,
           "eq. (2)-(3) disturbance compensation subtracted", warm=True),
    # --- alpha, eqs. (14)-(18)
    Mutant("alpha-numerator-d-sign", ALPHA, "alpha = (h - fb + k * xb + d * vb + m * ab) / den",
           "alpha = (h - fb + k * xb - d * vb + m * ab) / den",
           EQUATIONS, "eq. (16) d term (issue: every case had d = 0)", ci=True),
    Mutant("alpha-numerator-m-sign", ALPHA, "alpha = (h - fb + k * xb + d * vb + m * ab) / den",
           "alpha = (h - fb + k * xb + d * vb - m * ab) / den",
           EQUATIONS, "eq. (16) m term (issue: every case had m = 0)"),
    # (the paper's rule, alpha_step; the robust rule beside it shares its den and num lines)
    Mutant("alpha-den-d-sign", ALPHA, PAPER_DEN, PAPER_DEN.replace("d * (vb - va)", "d * (va - vb)"), EQUATIONS,
           "eq. (18) d term"),
    Mutant("alpha-den-m-sign", ALPHA, PAPER_DEN, PAPER_DEN.replace("m * (ab - aa)", "m * (aa - ab)"), EQUATIONS,
           "eq. (18) m term"),
    Mutant("alpha-upper-clamp-removed", ALPHA, "if alpha > r.alpha_max:", "if False:", EQUATIONS,
           "issue: only the lower clamp was tested"),
    Mutant("alpha-lower-clamp-removed", ALPHA, "elif alpha < r.alpha_min:", "elif False:", EQUATIONS,
           "lower clamp"),
    Mutant("alpha-den-abs-dropped", ALPHA, "abs(den) < r.den_min", "den < r.den_min", EQUATIONS,
           "a negative den is not 'small'"),
    Mutant("alpha-warmup-ignored", ALPHA,
           "m * ab\n    if have_estimate == 0:\n        r.fallback = FALLBACK_WARMUP",
           "m * ab\n    if have_estimate == 2:\n        r.fallback = FALLBACK_WARMUP", EQUATIONS,
           "alpha_A = 1 while the estimator warms up (Section II-D)"),
    # --- excitation, eqs. (8)-(9)
    Mutant("excitation-output-zeroed", EXC, "r.out_nm = r.amplitude_nm * s", "r.out_nm = 0.0 * s",
           EQUATIONS, "issue: no test saw the excitation at all", ci=True),
    Mutant("excitation-window-not-downdated", EXC, "r.sum_nm -= ring[r.idx]", "r.sum_nm -= 0.0",
           EQUATIONS, "eq. (8) mean over the last window, not since the start"),
    Mutant("excitation-phase-shifted", EXC, "t = tick * r.period_s", "t = (tick + 1) * r.period_s",
           EQUATIONS, "eq. (9) sines at t = k T"),
    Mutant("excitation-frequency-halved", EXC, "2.0 * math.pi * f for f", "math.pi * f for f",
           EQUATIONS, "eq. (9) 50-100 Hz"),
    Mutant("excitation-scale-ignored", EXC, "r.amplitude_nm = r.scale * r.sum_nm / n",
           "r.amplitude_nm = r.sum_nm / n", EQUATIONS, "the configured scale times eq. (8)"),
    Mutant("excitation-cosine", EXC, "s += math.sin(w * t)", "s += math.cos(w * t)", EQUATIONS,
           "eq. (9) sines, not cosines"),
    # --- estimator, eq. (7)
    Mutant("estimator-downdate-broken", EST_WINDOW, "normal[1, 2] -= q1 * q2", "normal[1, 2] -= q1 * q1",
           EQUATIONS, "issue: the drift test ended on an exact recompute", ci=True),
    Mutant("estimator-rhs-downdate-sign", EST_WINDOW, "rhs[2] -= q2 * qy", "rhs[2] += q2 * qy", EQUATIONS,
           "running sum of the K column's right-hand side"),
    Mutant("estimator-velocity-regressor-sign", EST_WINDOW, "g * (y1 - y2), y2", "g * (y2 - y1), y2",
           EQUATIONS, "x'_f of the filter cascade (D column)"),
    Mutant("estimator-force-unfiltered", EST, "r.ff = a * r.ff + (1.0 - a) * f_in", "r.ff = f_in",
           EQUATIONS, "the force needs the same Q(s) as the position"),
    Mutant("contact-alignment-sign", EST, "f_in = force_nm - r.dq", "f_in = force_nm + r.dq",
           ("tests/test_estimation_transient.py",), "the RFOB force aligned with the actuation delay"),
    Mutant("contact-curvature-prior-unfaded", EST_CONTACT, "    if r.quad_fade > 0.0:\n", "    if False:\n",
           ("tests/test_estimation_curvature_prior.py",), "the curvature prior's weight fades to a fixed count"),
    Mutant("contact-curvature-prior-fade-inverted", EST_CONTACT, "q4 *= r.quad_fade / (r.quad_fade + r.tr_next)",
           "q4 *= r.tr_next / (r.quad_fade + r.tr_next)",
           ("tests/test_estimation_curvature_prior.py",), "the fade's weight n / (n + k), k samples since the restart"),
    Mutant("contact-step-reference-not-frozen", EST_CONTACT,
           "        if r.step_run == 0:\n            _step_reference(r)",
           "        if True:\n            _step_reference(r)",
           ("tests/test_estimation_contact.py",),
           "a run of residuals is tested against the fit before it"),
    Mutant("friction-sweep-closes-to-the-start", "hil/jobs/friction.py",
           "((-1.0, -m - x), (1.0, x - s.travel_rad))", "((-1.0, -m - x), (1.0, x - s.travel_rad + m))",
           ("tests/test_friction_identification.py",), "the sweep never comes back to where the object may be"),
    Mutant("friction-law-viscous-dropped", "hil/estimation/friction.py",
           "np.tanh(v / smoothing_rad_s) + viscous_nms_per_rad * v", "np.tanh(v / smoothing_rad_s) + 0.0 * v",
           ("tests/test_friction_identification.py",), "the fitted law's viscous term"),
    Mutant("contact-transient-term-off", EST_CONTACT, "if r.tr_active == 1 and r.tg > 0.0:", "if False:",
           ("tests/test_estimation_transient.py",), "the filters' start-up transient after a restart"),
    Mutant("contact-transient-not-removed", EST_CONTACT, "        _row_sums(r, ring, r.idx, k, -1.0)",
           "        _extra_sums(r, ring[r.idx, 0] / ring[r.idx, 3], ring[r.idx, 1] / ring[r.idx, 3], "
           "ring[r.idx, 2] / ring[r.idx, 3], ring[r.idx, 4] / ring[r.idx, 3], -ring[r.idx, 3] ** 2)",
           ("tests/test_estimation_transient.py",), "the transient's sums follow the samples out of the window"),
    Mutant("edge-late-hold-off", EST_CONTACT, "if r.er_v != 0.0 and r.er_k - r.er_tick > r.er_span:",
           "if False:", ("tests/test_estimation_edge_timing.py",), "an impact: hold at the crossed boundary"),
    Mutant("controller-torque-step-lost", METHOD, "rfob[0].coulomb_out_nm,\n                   r.tau_prev)",
           "rfob[0].coulomb_out_nm,\n                   0.0)",
           ("tests/test_estimation_transient.py",), "the estimator's alignment needs the torque of the tick before"),
    Mutant("contact-window-not-restarted", EST_CONTACT, "    r.count = keep\n", "    r.count = r.count\n",
           CONTACT_TESTS, "the contact estimator must drop the free-space samples at a touch"),
    Mutant("contact-coulomb-not-on-window-velocity", EST_CONTACT,
           "y = y + r.cq2 - coulomb_nm(p1, r.rfob_fc, r.rfob_w)", "y = y",
           CONTACT_TESTS,
           "the RFOB's lagging Coulomb sign: hard springs' and erasers' worst force-cycle grasps"),
    Mutant("contact-weights-off", EST_CONTACT, "w = r.noise2 / (r.noise2 + u * u)", "w = 1.0",
           CONTACT_TESTS,
           "samples near standstill weighted down: the balloons' fast closing"),
    # --- observers, eqs. (2)-(3)
    Mutant("observer-output-sign", OBS, "r.out_nm = r.state - jgv", "r.out_nm = r.state + jgv", UNITS,
           "DOB/RFOB estimate", ci=True),
    Mutant("rfob-friction-added", OBS, "(tau_applied_nm + jgv - friction)", "(tau_applied_nm + jgv + friction)",
           UNITS, "RFOB must subtract the friction model"),
    # --- the blend, eqs. (10)-(13)
    # the blend's call site (both rules): A's and B's columns of the demonstration table
    Mutant("blend-position-demonstrations-swapped", METHOD,
           BLEND_CALL,
           BLEND_CALL.replace("[k, 0], table[k, 3],", "[k, 4], table[k, 3],", 1)
           .replace("[k, 4], table[k, 7]", "[k, 0], table[k, 7]", 1), EQUATIONS,
           "eq. (10) weights (the closed-loop tests alone miss it)", ci=True),
    Mutant("blend-force-demonstrations-swapped", METHOD,
           BLEND_CALL,
           BLEND_CALL.replace("[k, 0], table[k, 3],", "[k, 0], table[k, 7],", 1)
           .replace("[k, 4], table[k, 7]", "[k, 4], table[k, 3]", 1), EQUATIONS, "eq. (13) weights"),
    # the robust rule's blend (the default; the paper's rule has its own line)
    # the robust rule's release rule (issue 14, docs/transitions.md "The release ramp")
    Mutant("alpha-reach-max-force", ALPHA, "reach = min(abs(fa), abs(fb)) / k",
           "reach = max(abs(fa), abs(fb)) / k", ("tests/test_adaptation_robust.py",),
           "the reach is C's deformation under the force both demonstrations exert"),
    Mutant("blend-completion-not-held-by-c", ALPHA,
           "wr = max(wr, contact_weight(f_meas, r.contact_floor_nm))", "wr = wr",
           ("tests/test_adaptation_robust.py",), "the completion drops in one step at a release"),
    Mutant("blend-beta-not-one-minus-alpha", ALPHA, "    beta = 1.0 - alpha\n    x_cmd = alpha * xa",
           "    beta = 1.0 + alpha\n    x_cmd = alpha * xa", CLOSED_LOOP, "eq. (14)"),
    # --- supervisor
    Mutant("supervisor-torque-abs-dropped", LIMITS, "if abs(tau_nm) > s.torque_limit_nm:",
           "if tau_nm > s.torque_limit_nm:", SUPERVISOR, "issue: a -20 N m command never shown to trip",
           ci=True),
    Mutant("supervisor-force-abs-dropped", LIMITS,
           "if abs(o.f_rfob_nm) > s.force_limit_nm or abs(pred) > s.force_limit_nm:",
           "if o.f_rfob_nm > s.force_limit_nm or pred > s.force_limit_nm:", SUPERVISOR,
           "issue: negative reaction force (measured and predicted)"),
    Mutant("supervisor-force-command-abs-dropped", LIMITS, "if abs(o.f_cmd_nm) > s.force_command_limit_nm:",
           "if o.f_cmd_nm > s.force_command_limit_nm:", SUPERVISOR, "negative force command"),
    Mutant("supervisor-position-min-open", LIMITS, "s.position_min_rad <= position_rad",
           "s.position_min_rad < position_rad", SUPERVISOR, "exactly at the lower limit is inside"),
    Mutant("supervisor-position-max-open", LIMITS, "position_rad <= s.position_max_rad)",
           "position_rad < s.position_max_rad)", SUPERVISOR, "exactly at the upper limit is inside"),
    Mutant("supervisor-telemetry-timeout-late", SUP, "self._not_fresh >= self._timeout_ticks",
           "self._not_fresh > self._timeout_ticks", SUPERVISOR, "trip at the N-th tick without telemetry"),
    Mutant("supervisor-stale-late", SUP, "self._same_seq >= self._stale_ticks",
           "self._same_seq > self._stale_ticks", SUPERVISOR, "stale-sequence boundary"),
    Mutant("supervisor-unhealthy-timer-early", SUP, "t_s - self._bad_since_s > self._unhealthy_s",
           "t_s - self._bad_since_s >= self._unhealthy_s", SUPERVISOR,
           "issue: estimator-health timer boundary ('longer than')", ci=True),
    Mutant("supervisor-warmup-boundary", SUP, "self.check_estimator and t_s >= self._warmup_s",
           "self.check_estimator and t_s > self._warmup_s", SUPERVISOR, "estimator checks from the warm-up on"),
    Mutant("supervisor-disabled-check-removed", SUP, "if code == 0 and not enabled:", "if False:",
           SUPERVISOR + STOPS,
           "amplifier_disabled as a stop reason"),
    # --- runtime and driver: stop reasons and refusals
    Mutant("run-link-lost-classified-as-exception", RUN, "return Trip.LINK_LOST, str(exc)",
           "return Trip.EXCEPTION, str(exc)", STOPS, "link_lost as a stop reason"),
    Mutant("run-preflight-upper-position-unchecked", RUN,
           "(x < lim.position_min_rad) | (x > lim.position_max_rad)", "(x < lim.position_min_rad)", STOPS,
           "position command refused before start"),
    Mutant("driver-heartbeat-loss-early", DRV, "if silent > HEARTBEAT_TIMEOUT_PERIODS * self.heartbeat_period_s:",
           "if silent >= HEARTBEAT_TIMEOUT_PERIODS * self.heartbeat_period_s:", STOPS,
           "host-side heartbeat-loss boundary"),
    Mutant("check-rate-excitation-sampling", GAINS, "if f_max > rate_hz / 5.0:", "if f_max > rate_hz / 4.0:",
           STOPS, "check_rate: 5 samples a period of the fastest sine"),
    # --- simulated amplifier
    Mutant("sim-amp-lower-position-limit-removed", AMP,
           "if not self.position_min_counts <= count <= self.position_max_counts:",
           "if not count <= self.position_max_counts:", SIM_AMP, "issue: the lower limit was untested",
           ci=True),
    Mutant("sim-amp-watchdog-late", AMP, "now - self._last_cmd_wall >= self.watchdog_s - WATCHDOG_LEAD_S",
           "now - self._last_cmd_wall > self.watchdog_s - WATCHDOG_LEAD_S", SIM_AMP,
           "issue: watchdog boundary (torque-free by the timeout, inclusive)", ci=True),
    Mutant("sim-amp-torque-limit-abs-dropped", AMP, "if abs(torque_nm) > self.torque_limit_nm:",
           "if torque_nm > self.torque_limit_nm:", SIM_AMP, "a large negative torque must fault"),
    # --- plant
    Mutant("plant-contact-damping-sign", PLANT_PY, "f = fs + r.damping_nms_per_rad * velocity_rad_s",
           "f = fs - r.damping_nms_per_rad * velocity_rad_s", PLANT, "sample damping", ci=True),
    Mutant("plant-no-substeps", PLANT_PY, "n_sub = max(1, math.ceil(period_s / plant.max_substep_s - 1e-9))",
           "n_sub = 1", PLANT, "integration accuracy"),
    Mutant("plant-inertia-mismatch-sign", PLANT_PY, "(1.0 + plant.inertia_mismatch)",
           "(1.0 - plant.inertia_mismatch)", PLANT, "true inertia"),
    Mutant("plant-viscous-friction-sign", PLANT_PY, "+ r.viscous_nms_per_rad * v\n",
           "- r.viscous_nms_per_rad * v\n", PLANT, "motor viscous friction"),
    Mutant("plant-delay-removed", PLANT_PY, "out_idx = r.delay_idx - r.delay", "out_idx = r.delay_idx",
           PLANT, "actuation delay"),
    # --- codec scales
    Mutant("codec-torque-ref-scale", MSG, "TORQUE_REF_SCALE_NM = 1e-6", "TORQUE_REF_SCALE_NM = 1e-5", CODEC,
           "COMMAND torque in micro-N m", ci=True),
    Mutant("codec-torque-meas-scale", MSG, "TORQUE_MEAS_SCALE_NM = 1e-4", "TORQUE_MEAS_SCALE_NM = 2e-4", CODEC,
           "TELEMETRY torque in 0.1 mN m"),
    # --- simulated socketcand daemon, bus-log replay
    Mutant("socketcand-listener-reaches-amplifier", "hil/sim/socketcand_server.py",
           "        if s is not self.controller:\n            self.listen_only_drops += 1",
           "        if False:\n            self.listen_only_drops += 1",
           ("tests/test_socketcand_conformance.py",),
           "one client controls: a listening client's frames never reach the amplifier"),
    Mutant("socketcand-wrong-bus-keeps-connection", "hil/sim/socketcand_server.py",
           'self._send(s, "< error could not open bus >")\n                    self._drop(s)',
           'self._send(s, "< error could not open bus >")',
           ("tests/test_socketcand_conformance.py",),
           "protocol.md: a refused open terminates the connection"),
    Mutant("buslog-replay-everything-is-virtual", "hil/recording/buslog_replay.py",
           "    elif is_virtual(c.interface, c.channel):", "    elif True:",
           ("tests/test_buslog_replay.py",),
           "a real-looking bus without --tx-ids is refused, nothing but the probe sent"),
    Mutant("buslog-replay-sends-early", "hil/recording/buslog_replay.py",
           "            if left <= 0:\n", "            if left <= 0.002:\n",
           ("tests/test_buslog_replay.py",), "no frame before its recorded offset"),
    # --- the compiled tick's one-argument call, the contact window
    Mutant("tickstate-not-rebuilt-on-copy", "hil/control/method.py",
           "        self.__dict__.update(state)\n        self._state = make_tick_state(*self._args)",
           "        self.__dict__.update(state)",
           ("tests/test_control_tickstate.py",),
           "a copied controller steps on its own records (the runtime's warm-up steps a copy)"),
    Mutant("contact-window-is-the-papers", "hil/control/config.py",
           'return "contact_window_s" if self.method == "contact" else "window_s"',
           'return "window_s"', ("tests/test_runtime_stop_reasons.py", "tests/test_estimation_contact.py"),
           "the contact method fits its own 0.15 s window (a hold keeps the closing's samples)"),
    Mutant("study-set-unchecked", "hil/experiments/study_cli.py",
           "        with_estimator(load_gains(), None, **{key: v})\n",
           "        pass\n", ("tests/test_study_cli.py",),
           "a study's --set KEY=VALUE is checked against the setting's range before the run"),
    Mutant("config-key-unescaped", "hil/config.py",
           'return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)',
           "return text", ("tests/test_file_readers.py",),
           "a config key with a control character is escaped in the error line"),
    Mutant("dump-takes-a-list", "hil/jobs/params.py",
           "    if not isinstance(value, int | float):   # a TOML list, table or date\n",
           "    if False:\n", ("tests/test_file_readers.py",),
           "a parameter dump's value that is not a number is one UsageError, not a TypeError"),
)

"""Controller configuration (configs/gains.toml): Table 1 of the paper plus the
filter, excitation, estimator and adaptation settings, all in physical units."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError

from hil.config import CONFIG_DIR, StrictModel, load
from hil.control.handover import HandoverConfig
from hil.errors import ConfigError, UsageError

DEFAULT_GAINS_PATH = CONFIG_DIR / "gains.toml"


class PositionGains(StrictModel):
    k_pos_per_s2: float = Field(22500.0, gt=0, le=1e8)
    k_vel_per_s: float = Field(300.0, gt=0, le=1e5)


class ForceGains(StrictModel):
    k_for: float = Field(1.0, gt=0, le=100)


class ObserverConfig(StrictModel):
    nominal_inertia_kgm2: float = Field(1.3589e-5, gt=0, le=1.0)
    dob_cutoff_rad_s: float = Field(800.0, gt=0, le=1e5)
    # RFOB model: what it subtracts from the DOB so only the object's force is left.
    rfob_inertia_error_kgm2: float = Field(0.0, ge=-1.0, le=1.0)
    rfob_coulomb_friction_nm: float = Field(0.0, ge=0, le=10)
    rfob_viscous_friction_nms_per_rad: float = Field(0.0, ge=0, le=10)
    friction_smoothing_rad_s: float = Field(0.01, gt=0, le=100)


class FeedbackConfig(StrictModel):
    lowpass_hz: float = Field(50.0, gt=0, le=10000)


class ExcitationConfig(StrictModel):
    # Multisine of eq. (9); amplitude = scale * mean DOB output over the window, eq. (8).
    frequencies_hz: list[float] = Field(default=[50.0, 60.0, 70.0, 80.0, 90.0, 100.0], min_length=1)
    scale: float = Field(0.001, ge=0, le=10)
    window_s: float = Field(0.1, gt=0, le=10)
    # Control modes that inject it: "position", "force", "mrs", "adaptive".
    modes: list[str] = Field(default=["mrs", "adaptive"])


class EstimatorConfig(StrictModel):
    # "paper": the fixed 0.1 s window of Section II-C; "contact": the same window restarted at
    # detected contact and release, M and D from the excitation band (hil.estimation.contact).
    method: Literal["paper", "contact"] = "contact"
    window_s: float = Field(0.1, gt=0, le=10)
    # the contact method's window (it grows from each restart up to this, then slides): longer
    # than the paper's so that a hold without motion keeps the closing's samples (docs/control.md)
    contact_window_s: float = Field(0.15, gt=0, le=10)
    # Smallest accepted pivot of the Jacobi-scaled normal matrix (1 = orthogonal regressors).
    min_relative_pivot: float = Field(1e-9, gt=0, lt=1)
    # contact method: detection on the RFOB force (hysteresis), then a window growing from
    # the restart, solved from min_samples_s on
    contact_on_nm: float = Field(0.01, gt=0, le=100)
    contact_off_nm: float = Field(0.005, gt=0, le=100)
    contact_off_s: float = Field(0.002, gt=0, le=1)
    min_samples_s: float = Field(0.002, gt=0, le=1)
    # at a detected contact the window keeps its newest samples whose filtered force exceeds
    # onset_nm (the touch began before contact_on_nm was crossed); 0: the window starts empty
    onset_nm: float = Field(0.003, ge=0, le=100)
    # change detector inside a contact: the window restarts when the one-step residual stays
    # beyond step_nm + step_rel |f|, one sign, for step_s (once the window holds step_min_s); 0: off
    step_nm: float = Field(0.005, ge=0, le=100)
    step_rel: float = Field(0.05, ge=0, le=10)
    step_s: float = Field(0.002, gt=0, le=1)
    step_min_s: float = Field(0.01, ge=0, le=10)
    # contact method: M and D from the high-passed (excitation band) regressors, memory
    # md_memory_s, cut to md_carry_s at each detected contact; solved every md_every ticks
    separate_md: bool = False
    highpass_hz: float = Field(20.0, gt=0, le=10000)
    md_memory_s: float = Field(0.5, gt=0, le=100)
    md_carry_s: float = Field(0.05, gt=0, le=100)
    md_min_s: float = Field(0.02, gt=0, le=100)
    md_every: int = Field(10, ge=1, le=100000)
    md_skip_s: float = Field(0.02, ge=0, le=10)   # a contact's first transient stays out of the band sums
    # prior on the window's curvature term: C = 0 unless the window spans more than this
    quad_ridge_rad: float = Field(0.03, gt=0, le=10)
    # its weight fades as n / (n + samples since the window's restart), n this time in samples:
    # a fixed pseudo-count of prior samples instead of one that grows with the window; 0: no fade
    quad_ridge_fade_s: float = Field(0.01, ge=0, le=100)
    # prior on the window's D (the band's D, else 0): free where x' varies by more than this
    d_ridge_rad_s: float = Field(0.003, gt=0, le=1000)
    # weighted fit: a sample weighs noise^2 / (noise^2 + u^2), u = Fc (1 - tanh(|x'_f| / doubt)),
    # the Coulomb term's doubt where the filtered velocity's sign is unknown; doubt 0: unweighted
    friction_doubt_rad_s: float = Field(1.0, ge=0, le=100)
    force_noise_nm: float = Field(0.00025, gt=0, le=10)
    # the encoder's step at the joint (rad; configs/motor.toml: 2 pi / (counts x gear)): the
    # regressors use the edge-timed position (hil.estimation.contact); 0: the reading as it is
    encoder_step_rad: float = Field(3.1028e-4, ge=0, le=1)
    # after each restart the window also fits the Q(s)^2 filters' start-up transient, a term a^k
    # (hil.estimation.contact); false: it is not fitted
    transient_term: bool = True
    # periods between a torque's computation and its action at the bench (configs/motor.toml's
    # actuation_delay_periods, as identified): the RFOB force is aligned with it; 0: as the RFOB has it
    actuation_delay_periods: int = Field(1, ge=0, le=1)
    # further Q(s) stages on the fitted force and regressors (all alike, so the model holds):
    # they average the edge-timed velocity's tick-quantized edges; 0: none
    regressor_stages: int = Field(0, ge=0, le=2)

    @property
    def fit_window_key(self) -> str:
        """The setting that holds the chosen method's window: window_s (paper) or contact_window_s."""
        return "contact_window_s" if self.method == "contact" else "window_s"

    @property
    def fit_window_s(self) -> float:
        """The window the chosen method fits (s)."""
        return getattr(self, self.fit_window_key)

    def contact_settings(self) -> dict:
        """The keyword settings of hil.estimation.contact.init_contact (contact method only)."""
        if self.method != "contact":
            return {}
        return {k: getattr(self, k) for k in (
            "contact_on_nm", "contact_off_nm", "contact_off_s", "min_samples_s", "onset_nm", "step_nm", "step_s",
            "step_rel", "step_min_s",
            "separate_md",
            "highpass_hz",
            "md_memory_s", "md_carry_s", "md_min_s", "md_every", "md_skip_s", "quad_ridge_rad", "quad_ridge_fade_s",
            "d_ridge_rad_s",
            "friction_doubt_rad_s", "force_noise_nm", "encoder_step_rad", "transient_term", "actuation_delay_periods",
            "regressor_stages")}


class AdaptationConfig(StrictModel):
    # "paper": eqs. (14)-(18) as written; "robust": hil.adaptation.alpha's windowed, rate-limited,
    # admissible rule (docs/control.md).
    method: Literal["paper", "robust"] = "robust"
    den_min: float = Field(0.001, gt=0, le=10)  # paper rule: |den| below this -> alpha_A = 1
    # robust rule: prior weight (den_rel_min * max(|f_A|, |f_B|, force_floor_nm))^2
    den_rel_min: float = Field(0.01, gt=0, le=10)
    force_floor_nm: float = Field(0.1, gt=0, le=100)
    window_s: float = Field(0.002, gt=0, le=1)          # least-squares window (exponential)
    max_rate_per_ms: float = Field(0.2, gt=0, le=1000)  # |delta alpha_A| per millisecond
    prior_alpha: float = Field(1.0, ge=-1000, le=1000)  # where alpha_A goes when den says nothing
    # robust rule: the blend's residual against C's estimated impedance goes into a command:
    # "force" (the force command: for position demonstrations, which agree on x), "position"
    # (for force ones), "off"; "auto": "force" for position demonstrations, "off" for force ones
    # (measured, docs/control.md). Weighted by contact: none while either demonstration presses
    # with less than contact_floor_nm, all of it from twice that.
    complete: Literal["auto", "force", "position", "off"] = "auto"
    contact_floor_nm: float = Field(0.05, gt=0, le=100)
    # robust rule, out of contact: the blended commands close into the demonstrations' envelope
    # over this time after C and the demonstrations let go
    release_s: float = Field(0.01, gt=0, le=1)
    # Safety clamp on alpha_A (not in the paper): extrapolation beyond it is refused.
    alpha_min: float = Field(-10.0, ge=-1000, le=0)
    alpha_max: float = Field(11.0, ge=1, le=1000)


class GainsConfig(StrictModel):
    position: PositionGains = PositionGains()
    force: ForceGains = ForceGains()
    observer: ObserverConfig = ObserverConfig()
    feedback: FeedbackConfig = FeedbackConfig()
    excitation: ExcitationConfig = ExcitationConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    adaptation: AdaptationConfig = AdaptationConfig()
    handover: HandoverConfig = HandoverConfig()

    def check_rate(self, rate_hz: float) -> None:
        """Refuse loop rates at which these settings cannot work, saying why."""
        if not (100.0 <= rate_hz <= 100_000.0):
            raise ConfigError(f"loop rate {rate_hz:g} Hz: must be >= 100 and <= 100000 Hz")
        period_s = 1.0 / rate_hz
        g_t = self.observer.dob_cutoff_rad_s * period_s
        if g_t > 1.0:
            raise ConfigError(
                f"loop rate {rate_hz:g} Hz is too slow for the DOB cutoff "
                f"{self.observer.dob_cutoff_rad_s:g} rad/s: cutoff x period = {g_t:.2f} > 1.0; "
                f"use >= {self.observer.dob_cutoff_rad_s:g} Hz or lower observer.dob_cutoff_rad_s"
            )
        f_max = max(self.excitation.frequencies_hz)
        if f_max > rate_hz / 5.0:
            raise ConfigError(
                f"loop rate {rate_hz:g} Hz: excitation up to {f_max:g} Hz needs >= 5 samples "
                f"a period, i.e. a rate >= {5 * f_max:g} Hz"
            )
        est_key = "estimator." + self.estimator.fit_window_key
        for name, window in ((est_key, self.estimator.fit_window_s), ("excitation.window_s", self.excitation.window_s)):
            if window * rate_hz < 8:
                raise ConfigError(
                    f"loop rate {rate_hz:g} Hz: {name} = {window:g} s holds fewer than "
                    f"8 samples"
                )
        bad = set(self.excitation.modes) - {"position", "force", "mrs", "adaptive"}
        if bad:
            raise ConfigError(
                f"excitation.modes: unknown mode(s) {sorted(bad)}; allowed: position, force, mrs, adaptive"
            )
        if self.feedback.lowpass_hz * 2 * math.pi * period_s > 1.0:
            raise ConfigError(
                f"loop rate {rate_hz:g} Hz is too slow for feedback.lowpass_hz = {self.feedback.lowpass_hz:g}"
            )


def with_estimator(gains: GainsConfig, method: str | None, **settings) -> GainsConfig:
    """``gains`` with estimator.method set to ``method`` (None: unchanged) and any other
    [estimator] ``settings``, validated: a bad name or value is one UsageError line."""
    if method is None and not settings:
        return gains
    update = dict(settings) if method is None else {**settings, "method": method}
    try:
        est = EstimatorConfig.model_validate({**gains.estimator.model_dump(), **update})
    except ValidationError as exc:   # one line: the first bad setting and what it must be
        e = exc.errors()[0]
        where = ".".join(map(str, e["loc"]))
        got = "" if e["type"] == "extra_forbidden" else f", got {e['input']!r}"
        msg = "not an [estimator] setting" if e["type"] == "extra_forbidden" else e["msg"]
        raise UsageError(f"estimator {method!r}: {where}: {msg}{got}") from None
    return gains.model_copy(update={"estimator": est})


def load_gains(path: str | Path | None = None) -> GainsConfig:
    """Load configs/gains.toml (or ``path``)."""
    return load(GainsConfig, path or DEFAULT_GAINS_PATH)

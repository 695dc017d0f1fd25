"""Free-space friction identification (``hil identify-friction``), for any bench.

The RFOB subtracts the joint's friction law (hil.estimation.friction) from its disturbance
estimate; whatever the law gets wrong, the estimator fits as the object's force. So the law
is identified where there is no object: the finger opens from where it stands (an object
may be on the closing side) and comes back, under position control, at a series of
constant speeds; on each constant-velocity stretch the DOB's disturbance estimate is the
joint's friction at that velocity (nothing else acts, and the inertia does not enter at
constant velocity). The law is fitted to the stretches' means by least squares.

:class:`FrictionSweep` runs it one tick at a time, as :class:`hil.jobs.simbench.ContactSearch`
does the zeroing, under a supervisor with the run's limits except the positions, which are
checked against the sweep's own travel from where it starts.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from hil.control.commands import MIN_CYCLE_RATE_HZ
from hil.control.config import GainsConfig
from hil.errors import ConfigError, SafetyTripError, UsageError
from hil.estimation.friction import FrictionFit, fit_friction
from hil.jobs.simbench import BenchRoutine, routine_supervisor
from hil.runtime.supervisor import Supervisor
from hil.safety.config import SafetyConfig

# the sweep may pass its ends under position control before a trip: by a little on the
# closing side (the object's, if any), by more on the opening side, which is free (a 2 rad/s
# stretch ends 0.06 rad past its end over a 1 kHz link)
SWEEP_TRAVEL_MARGIN_RAD = 0.05
SWEEP_OPEN_MARGIN_RAD = 0.15
# it never closes back nearer than this to where it started
RETURN_MARGIN_RAD = 0.02
# of each constant-velocity stretch, the middle part is averaged: the position loop and the
# observers settle after each change of speed
STRETCH_KEEP = 0.6
# observer keys of configs/gains.toml the fit writes
GAINS_KEYS = ("rfob_coulomb_friction_nm", "rfob_viscous_friction_nms_per_rad", "friction_smoothing_rad_s")


@dataclass(frozen=True)
class FrictionSettings:
    """Open by ``travel_rad`` and come back at each of ``speeds_rad_s``, accelerating at
    ``accel_rad_s2``; ``dwell_s`` standing still at each end, ``settle_s`` before the first move."""

    speeds_rad_s: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
    travel_rad: float = 0.25
    accel_rad_s2: float = 50.0
    dwell_s: float = 0.1
    settle_s: float = 0.2

    def check(self) -> FrictionSettings:
        if len(self.speeds_rad_s) < 2:
            raise UsageError(f"friction sweep: needs at least two speeds, got {len(self.speeds_rad_s)}")
        for v in self.speeds_rad_s:
            if not 0 < v <= 10:
                raise UsageError(f"friction sweep: each speed must be > 0 and <= 10 rad/s, got {v!r}")
        if not 0 < self.travel_rad <= 1.5:
            raise UsageError(f"friction sweep: travel_rad must be > 0 and <= 1.5, got {self.travel_rad!r}")
        if not self.accel_rad_s2 > 0:
            raise UsageError(f"friction sweep: accel_rad_s2 must be > 0, got {self.accel_rad_s2!r}")
        for name in ("dwell_s", "settle_s"):
            if not getattr(self, name) >= 0:
                raise UsageError(f"friction sweep: {name} must be >= 0, got {getattr(self, name)!r}")
        for v in self.speeds_rad_s:
            if v * v / self.accel_rad_s2 >= 0.5 * 0.9 * self.travel_rad:
                raise UsageError(f"friction sweep: at {v:g} rad/s and {self.accel_rad_s2:g} rad/s^2 the "
                                 f"speed-up and slow-down take over half of the {self.travel_rad:g} rad travel; "
                                 "raise the acceleration or the travel, or drop that speed")
        return self


@dataclass(frozen=True)
class Stretch:
    """One constant-velocity stretch: its mean velocity (from the encoder's displacement) and
    the mean DOB estimate over its middle part."""

    command_rad_s: float
    velocity_rad_s: float
    friction_nm: float
    ticks: int


@dataclass(frozen=True)
class FrictionResult:
    fit: FrictionFit
    stretches: tuple[Stretch, ...]
    duration_s: float
    ticks: int
    notes: tuple[str, ...] = field(default=())


def _trapezoid(v: float, travel: float, accel: float, rate_hz: float) -> tuple[np.ndarray, int, int]:
    """Positions 0 .. travel at a trapezoidal speed v; returns them and the ticks where the
    constant-speed part starts and ends."""
    t_acc = v / accel
    t_flat = travel / v - t_acc
    total = 2 * t_acc + t_flat
    t = np.arange(int(np.ceil(total * rate_hz)) + 1) / rate_hz
    x = np.where(t < t_acc, 0.5 * accel * t ** 2,
                 np.where(t < t_acc + t_flat, 0.5 * accel * t_acc ** 2 + v * (t - t_acc),
                          travel - 0.5 * accel * np.maximum(total - t, 0.0) ** 2))
    return np.minimum(x, travel), int(np.ceil(t_acc * rate_hz)), int(np.floor((t_acc + t_flat) * rate_hz))


def sweep_command(settings: FrictionSettings, rate_hz: float) -> tuple[np.ndarray, list[tuple[int, int, float]]]:
    """The position command (relative to the start, opening = negative) and its
    constant-velocity stretches (first tick, last tick, commanded velocity). The finger first
    opens by ``RETURN_MARGIN_RAD`` and never comes back closer than that to where it started
    (the object, if any, is on that side)."""
    s = settings
    m = min(RETURN_MARGIN_RAD, 0.1 * s.travel_rad)
    dwell = int(round(s.dwell_s * rate_hz))
    first, _, _ = _trapezoid(min(s.speeds_rad_s), m, s.accel_rad_s2, rate_hz)
    parts = [np.zeros(int(round(s.settle_s * rate_hz))), -first, np.full(dwell, -m)]
    n = sum(p.size for p in parts)
    stretches = []
    for v in s.speeds_rad_s:
        x, a, b = _trapezoid(v, s.travel_rad - m, s.accel_rad_s2, rate_hz)
        for sign, seg in ((-1.0, -m - x), (1.0, x - s.travel_rad)):   # open, then close back to -m
            parts.append(seg)
            stretches.append((n + a, n + b, sign * v))
            n += seg.size
            parts.append(np.full(dwell, seg[-1]))
            n += dwell
    return np.concatenate(parts), stretches


def sweep_supervisor(safety: SafetyConfig | None, settings: FrictionSettings, rate_hz: float) -> Supervisor:
    """The run's limits, positions checked against the sweep's travel from where it starts."""
    return routine_supervisor(safety, rate_hz, position_min_rad=-(settings.travel_rad + SWEEP_OPEN_MARGIN_RAD),
                              position_max_rad=SWEEP_TRAVEL_MARGIN_RAD)


class FrictionSweep(BenchRoutine):
    """The sweep, one tick at a time: ``step(x_raw)`` is this tick's joint torque;
    ``finished`` once the command has run out; then :meth:`outcome` fits the law (or raises
    why it cannot). A supervisor trip (``trip``) ends it torque-free."""

    def __init__(self, settings: FrictionSettings, gains: GainsConfig, rate_hz: float, x0_rad: float,
                 safety: SafetyConfig | None = None):
        self.settings = settings.check()
        if rate_hz < MIN_CYCLE_RATE_HZ:
            # measured: at 1 kHz the 0.2-0.5 rad/s stretches already oscillate (friction read 20-60%
            # low) and a 1 rad/s one runs away, as a grasp cycle's release does
            raise UsageError(
                f"friction sweep at {rate_hz:g} Hz: below {MIN_CYCLE_RATE_HZ:g} Hz free-space motion at "
                "speed oscillates (DOB cutoff x period near 1; docs/transitions.md) and the friction "
                f"read there is wrong; use --rate-hz {MIN_CYCLE_RATE_HZ:g} or more")
        cmd, self.stretches = sweep_command(self.settings, float(rate_hz))
        super().__init__(gains, rate_hz, x0_rad, cmd, sweep_supervisor(safety, self.settings, rate_hz))
        self._x = np.zeros(self.n_ticks)
        self._f_dis = np.zeros(self.n_ticks)

    def step(self, x_raw_rad: float, seq_echo: int | None = None, fresh: bool = True,
             enabled: bool = True) -> float:
        tau = self._tick(x_raw_rad, seq_echo, fresh, enabled)
        if tau is None:
            return 0.0
        k = self._k - 1
        self._x[k] = self._out["x_meas_rad"]
        self._f_dis[k] = self._out["f_dis_nm"]
        return 0.0 if self.finished else tau

    @property
    def finished(self) -> bool:
        return self._k >= self.n_ticks

    def duration_text(self) -> str:
        return f"{self._k / self.rate_hz:.3f} s of {self.n_ticks / self.rate_hz:.3f} s"

    def outcome(self) -> FrictionResult:
        """The fit over the stretches run so far; raises why not (a trip, too few stretches)."""
        if self.trip:
            raise SafetyTripError(f"friction sweep stopped by the supervisor: {self.supervisor.detail}",
                                  reason=self.supervisor.trip.reason)
        stretches = []
        for a, b, v_cmd in self.stretches:
            if b > self._k:
                break
            span = b - a
            lo = a + int(span * (1 - STRETCH_KEEP) / 2)
            hi = b - int(span * (1 - STRETCH_KEEP) / 2)
            if hi - lo < 2:
                continue
            v = (self._x[hi] - self._x[lo]) * self.rate_hz / (hi - lo)
            stretches.append(Stretch(command_rad_s=v_cmd, velocity_rad_s=float(v),
                                     friction_nm=float(np.mean(self._f_dis[lo:hi])), ticks=hi - lo))
        notes = []
        for st in stretches:
            if abs(st.velocity_rad_s / st.command_rad_s - 1) > 0.2:
                notes.append(f"at {st.command_rad_s:+g} rad/s the finger moved at {st.velocity_rad_s:+.4g} rad/s: "
                             "the position loop did not hold the speed (is the finger free?)")
        fit = fit_friction([s.velocity_rad_s for s in stretches], [s.friction_nm for s in stretches])
        if fit.residual_rms_nm > 0.1 * max(fit.coulomb_friction_nm, 1e-9):
            notes.append(f"the law fits the stretches only to {1000 * fit.residual_rms_nm:.3f} mN m rms, "
                         f"{100 * fit.residual_rms_nm / max(fit.coulomb_friction_nm, 1e-9):.0f}% of its Coulomb "
                         "term: the joint's friction is not of this form, or the sweep was disturbed")
        return FrictionResult(fit=fit, stretches=tuple(stretches), duration_s=self._k / self.rate_hz,
                              ticks=self._k, notes=tuple(notes))


def gains_with_friction(source_text: str, fit: FrictionFit, source: str = "gains file") -> str:
    """``source_text`` (a gains TOML) with its [observer] friction keys set to ``fit``'s values;
    its comments and every other line kept. Raises :class:`ConfigError` if it has no [observer]."""
    values = {GAINS_KEYS[0]: fit.coulomb_friction_nm, GAINS_KEYS[1]: fit.viscous_nms_per_rad,
              GAINS_KEYS[2]: fit.smoothing_rad_s}
    lines = source_text.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if re.match(r"\s*\[observer\]\s*(#.*)?$", line))
    except StopIteration:
        raise ConfigError(f"{source}: no [observer] section to write the friction into") from None
    end = next((i for i in range(start + 1, len(lines)) if re.match(r"\s*\[", lines[i])), len(lines))
    for key, value in values.items():
        new = f"{key} = {value:.6g}"
        pat = re.compile(rf"\s*{key}\s*=\s*[^#]*?(\s*#.*)?$")
        for i in range(start + 1, end):
            m = pat.match(lines[i])
            if m:
                lines[i] = new + (m.group(1) or "")
                break
        else:
            lines.insert(start + 1, new + "   # hil identify-friction")
            end += 1
    return "\n".join(lines) + "\n"


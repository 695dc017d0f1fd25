"""The paper's command profiles, eqs. (19)-(20), sampled at a loop rate, and the
grasp-cycle versions that let go of the object (issue 14, docs/transitions.md).

A grasp cycle starts open, closes onto the object, follows eq. (19) or (20) in
contact, opens into free space and closes again. ``GraspCycle`` says where the
object's surface is in the bench's position frame (x = 0 after zeroing at
contact, as everywhere in the project), how far and when the gripper opens;
the in-contact part of every command is the paper's profile at the same time t,
so an RMSE against eq. (19)/(20) over the contact phases compares like with like.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.errors import UsageError

POSITION_AMPLITUDE_RAD = math.pi / 9.0
FORCE_AMPLITUDE_NM = 0.2
# Below this loop rate the release of a grasp throws the simulated finger into a free-space
# oscillation of up to +-0.8 rad (1 kHz) that hits the object again (docs/transitions.md).
MIN_CYCLE_RATE_HZ = 1500.0


def _times(rate_hz: float, duration_s: float) -> np.ndarray:
    return np.arange(int(round(duration_s * rate_hz))) / rate_hz


def _shape(t: np.ndarray) -> np.ndarray:
    return -np.cos(2 * np.pi * t / 10.0) - np.cos(2 * np.pi * t / 2.0) + 2.0


def _profile(rate_hz: float, duration_s: float) -> np.ndarray:
    return _shape(_times(rate_hz, duration_s))


def paper_position_command(rate_hz: float, duration_s: float = 10.0) -> np.ndarray:
    """Eq. (19): x_cmd = pi/9 (-cos(2 pi t/10) - cos(2 pi t/2) + 2) rad."""
    return POSITION_AMPLITUDE_RAD * _profile(rate_hz, duration_s)


def paper_force_command(rate_hz: float, duration_s: float = 10.0) -> np.ndarray:
    """Eq. (20): f_cmd = 0.2 (-cos(2 pi t/10) - cos(2 pi t/2) + 2) Nm."""
    return FORCE_AMPLITUDE_NM * _profile(rate_hz, duration_s)


@dataclass(frozen=True)
class GraspCycle:
    """When and how far the gripper opens during a run (times in s, positions in rad).

    The gripper is open around each of ``open_at_s``: fully open for ``open_hold_s``,
    with raised-cosine ramps of ``ramp_s`` on either side (position cycles). The
    defaults open at the local minima of eq. (19)/(20) (t = 0, 2, 4, 6, 8 s), so a
    10 s run has five grasps and four releases.
    """

    contact_rad: float = 0.0        # the object's surface in the bench's frame (0: zeroed there)
    open_rad: float = 0.15          # commanded free-space excursion below the surface
    open_at_s: tuple[float, ...] = (0.0, 2.0, 4.0, 6.0, 8.0)
    open_hold_s: float = 0.2
    ramp_s: float = 0.15
    approach_speed_rad_s: float = 1.5   # force cycles: closing speed under position control
    press_rad: float = 0.05             # force cycles: the approach aims this far past the surface

    def __post_init__(self) -> None:
        if self.open_rad <= 0 or self.open_hold_s < 0 or self.ramp_s <= 0 or self.approach_speed_rad_s <= 0:
            raise UsageError("grasp cycle: open_rad, ramp_s and approach_speed_rad_s must be > 0, open_hold_s >= 0")
        times = list(self.open_at_s)
        span = self.open_hold_s + 2 * self.ramp_s
        if any(b - a <= span for a, b in zip(times, times[1:], strict=False)):
            raise UsageError(f"grasp cycle: open phases at {times} s overlap (each takes {span:g} s)")

    @property
    def open_position_rad(self) -> float:
        """Where the finger is while open, and where a cycle starts."""
        return self.contact_rad - self.open_rad

    def check_rate(self, rate_hz: float) -> None:
        """Refuse loop rates at which letting go is not under control (MIN_CYCLE_RATE_HZ)."""
        if rate_hz < MIN_CYCLE_RATE_HZ:
            raise UsageError(
                f"grasp cycles at {rate_hz:g} Hz: below {MIN_CYCLE_RATE_HZ:g} Hz the release throws the "
                f"finger into a free-space oscillation (DOB cutoff x period near 1; docs/transitions.md); "
                f"use a rate >= {MIN_CYCLE_RATE_HZ:g} Hz"
            )

    def simulated_plant(self) -> dict[str, float]:
        """The simulated plant's settings (configs/motor.toml [plant]) that put its surface at
        ``contact_rad`` and the finger where the cycle starts, open."""
        if self.contact_rad < 0:
            raise UsageError(f"grasp cycle: the simulated plant needs contact_rad >= 0, got {self.contact_rad:g}")
        return {"contact_gap_rad": self.contact_rad, "start_position_rad": self.open_position_rad}

    def closed_gate(self, rate_hz: float, duration_s: float) -> np.ndarray:
        """0 while fully open, 1 while closed, raised-cosine ramps between (position cycles)."""
        t = _times(rate_hz, duration_s)
        gate = np.ones_like(t)
        half = self.open_hold_s / 2.0
        for tc in self.open_at_s:
            d = np.abs(t - tc) - half          # time past the end of the open hold
            w = np.where(d <= 0, 1.0, np.where(d < self.ramp_s, 0.5 * (1 + np.cos(np.pi * d / self.ramp_s)), 0.0))
            gate = np.minimum(gate, 1.0 - w)
        return gate

    def grasp_intent(self, rate_hz: float, duration_s: float) -> np.ndarray:
        """1 where the demonstration wants to hold the object, 0 from each release to the
        end of its open hold (force cycles: the controller's hand-over input)."""
        t = _times(rate_hz, duration_s)
        intent = np.ones_like(t)
        for tc in self.open_at_s:
            intent[(t >= tc - self.open_hold_s / 2 - self.ramp_s) & (t < tc + self.open_hold_s / 2)] = 0.0
        return intent


def position_cycle_command(rate_hz: float, duration_s: float = 10.0, cycle: GraspCycle | None = None) -> np.ndarray:
    """Eq. (19) from the object's surface while closed, ``open_rad`` short of it while open::

        x_cmd = x_c + s(t) pi/9 P(t) - (1 - s(t)) x_open      s = closed_gate, P = eq. (19)'s shape
    """
    c = cycle or GraspCycle()
    s = c.closed_gate(rate_hz, duration_s)
    return c.contact_rad + s * paper_position_command(rate_hz, duration_s) - (1.0 - s) * c.open_rad


def force_cycle_commands(
    rate_hz: float, duration_s: float = 10.0, cycle: GraspCycle | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position command, force command, grasp intent) of a force demonstration that lets go.

    Force: eq. (20) throughout (the controller uses it once it has handed over to
    force control at contact). Position, used before the hand-over and after the
    release: from each end of an open hold, a closing ramp at ``approach_speed_rad_s``
    from ``open_rad`` short of the surface to ``press_rad`` past it; during each
    release, the open position (the controller blends to it from where the finger
    was, see hil.control.handover).
    """
    c = cycle or GraspCycle()
    t = _times(rate_hz, duration_s)
    intent = c.grasp_intent(rate_hz, duration_s)
    x_open = c.contact_rad - c.open_rad
    x = np.full_like(t, x_open)
    starts = [tc + c.open_hold_s / 2 for tc in c.open_at_s]
    ends = [tc - c.open_hold_s / 2 - c.ramp_s for tc in c.open_at_s[1:]] + [np.inf]
    for t0, t1 in zip(starts, ends, strict=True):
        m = (t >= t0) & (t < t1)
        x[m] = np.minimum(x_open + c.approach_speed_rad_s * (t[m] - t0), c.contact_rad + c.press_rad)
    if c.open_at_s and c.open_at_s[0] > 0:   # closed from t = 0 until the first release
        x[t < c.open_at_s[0] - c.open_hold_s / 2 - c.ramp_s] = c.contact_rad + c.press_rad
    return x, paper_force_command(rate_hz, duration_s), intent

"""First-order filters discretised exactly (zero-order hold), so a cutoff in rad/s
means the same thing at 1, 2, 4 or 10 kHz.

Each filter is a one-element numpy record array (its parameters and state) plus an
``@njit`` step function. The records are what the compiled tick and the compiled
trial loop pass around; :class:`LowPass` and :class:`PseudoDifferentiator` are the
small Python objects for interactive use and tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

LOWPASS_DTYPE = np.dtype([("a", "f8"), ("y", "f8")])
PSEUDODIFF_DTYPE = np.dtype([("a", "f8"), ("inv_period", "f8"), ("u_prev", "f8"), ("y", "f8")])


def pole_factor(cutoff_rad_s: float, period_s: float) -> float:
    """exp(-w T): the exact discrete pole of a first-order low-pass with cutoff w."""
    if cutoff_rad_s <= 0 or period_s <= 0:
        raise ValueError(f"cutoff ({cutoff_rad_s} rad/s) and period ({period_s} s) must be > 0")
    return math.exp(-cutoff_rad_s * period_s)


def make_lowpass(cutoff_rad_s: float, period_s: float, initial: float = 0.0) -> np.ndarray:
    rec = np.zeros(1, LOWPASS_DTYPE)
    rec[0]["a"] = pole_factor(cutoff_rad_s, period_s)
    rec[0]["y"] = initial
    return rec


def make_pseudodiff(cutoff_rad_s: float, period_s: float, initial: float = 0.0) -> np.ndarray:
    rec = np.zeros(1, PSEUDODIFF_DTYPE)
    rec[0]["a"] = pole_factor(cutoff_rad_s, period_s)
    rec[0]["inv_period"] = 1.0 / period_s
    rec[0]["u_prev"] = initial
    return rec


@njit(cache=True)
def lowpass_step(f, u):
    """y <- a y + (1 - a) u; returns y."""
    r = f[0]
    r.y = r.a * r.y + (1.0 - r.a) * u
    return r.y


@njit(cache=True)
def pseudodiff_step(f, u):
    """Low-passed backward difference: s w/(s + w) applied to u; returns the derivative."""
    r = f[0]
    r.y = r.a * r.y + (1.0 - r.a) * (u - r.u_prev) * r.inv_period
    r.u_prev = u
    return r.y


class LowPass:
    """First-order low-pass with cutoff in rad/s (``LowPass.from_hz`` for Hz)."""

    def __init__(self, cutoff_rad_s: float, period_s: float, initial: float = 0.0):
        self.rec = make_lowpass(cutoff_rad_s, period_s, initial)

    @classmethod
    def from_hz(cls, cutoff_hz: float, period_s: float, initial: float = 0.0) -> LowPass:
        return cls(2.0 * math.pi * cutoff_hz, period_s, initial)

    def step(self, u: float) -> float:
        return lowpass_step(self.rec, u)


class PseudoDifferentiator:
    """Derivative through s w / (s + w): the pseudo-differentiation of the paper's DOB."""

    def __init__(self, cutoff_rad_s: float, period_s: float, initial: float = 0.0):
        self.rec = make_pseudodiff(cutoff_rad_s, period_s, initial)

    def step(self, u: float) -> float:
        return pseudodiff_step(self.rec, u)

"""The paper's command profiles, eqs. (19)-(20), sampled at a loop rate."""

from __future__ import annotations

import math

import numpy as np

POSITION_AMPLITUDE_RAD = math.pi / 9.0
FORCE_AMPLITUDE_NM = 0.2


def _profile(rate_hz: float, duration_s: float) -> np.ndarray:
    n = int(round(duration_s * rate_hz))
    t = np.arange(n) / rate_hz
    return -np.cos(2 * np.pi * t / 10.0) - np.cos(2 * np.pi * t / 2.0) + 2.0


def paper_position_command(rate_hz: float, duration_s: float = 10.0) -> np.ndarray:
    """Eq. (19): x_cmd = pi/9 (-cos(2 pi t/10) - cos(2 pi t/2) + 2) rad."""
    return POSITION_AMPLITUDE_RAD * _profile(rate_hz, duration_s)


def paper_force_command(rate_hz: float, duration_s: float = 10.0) -> np.ndarray:
    """Eq. (20): f_cmd = 0.2 (-cos(2 pi t/10) - cos(2 pi t/2) + 2) Nm."""
    return FORCE_AMPLITUDE_NM * _profile(rate_hz, duration_s)

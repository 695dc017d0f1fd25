"""A recorded demonstration: the response values MRS replays, eq. (6)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hil.errors import UsageError

MODES = ("position", "force")


@dataclass
class Demonstration:
    """Recorded response of one grasp, sampled at ``rate_hz`` (all arrays the same length).

    position_rad / velocity_rad_s / acceleration_rad_s2: encoder position and its
    pseudo-derivatives; force_nm: RFOB force. ``mode`` is the control that produced it.
    """

    rate_hz: float
    position_rad: np.ndarray
    velocity_rad_s: np.ndarray
    acceleration_rad_s2: np.ndarray
    force_nm: np.ndarray
    mode: str
    sample: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        arrays = [self.position_rad, self.velocity_rad_s, self.acceleration_rad_s2, self.force_nm]
        self.position_rad, self.velocity_rad_s, self.acceleration_rad_s2, self.force_nm = (
            np.ascontiguousarray(a, dtype=np.float64) for a in arrays
        )
        n = len(self.position_rad)
        if any(len(a) != n for a in arrays) or n == 0:
            raise UsageError("demonstration channels must be non-empty and of equal length")
        if self.mode not in MODES:
            raise UsageError(f"demonstration mode {self.mode!r}: must be one of {', '.join(MODES)}")
        if not self.rate_hz > 0:
            raise UsageError(f"demonstration rate {self.rate_hz} Hz must be > 0")

    @property
    def n_samples(self) -> int:
        return len(self.position_rad)

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.rate_hz

    def table(self) -> np.ndarray:
        """(n, 4) columns x, x', x'', f — the layout the compiled tick reads."""
        return np.column_stack(
            [self.position_rad, self.velocity_rad_s, self.acceleration_rad_s2, self.force_nm]
        )


def check_pair(a: Demonstration, b: Demonstration) -> None:
    """Refuse two demonstrations that cannot be blended (rates, lengths or modes differ)."""
    if a.rate_hz != b.rate_hz:
        raise UsageError(f"demonstrations have different rates: {a.rate_hz:g} Hz and {b.rate_hz:g} Hz")
    if a.n_samples != b.n_samples:
        raise UsageError(
            f"demonstrations have different lengths: {a.n_samples} and {b.n_samples} samples "
            f"({a.duration_s:g} s and {b.duration_s:g} s)"
        )
    if a.mode != b.mode:
        raise UsageError(f"demonstrations have different modes: {a.mode} and {b.mode}")

"""Live progress of a long run: elapsed, achieved rate, alpha, K estimate, force vs limit.

Drawn with rich, at most ``refresh_hz`` times a second, by whoever sees the samples:
the recorder process for runs over the bench runtime (never the control loop), the
tool itself for direct simulations. Quiet (draws nothing) when stdout is not a
terminal; the final line is printed either way when ``final=True``.
"""

from __future__ import annotations

import sys
import time

import numpy as np


class LiveProgress:
    """Call ``update(records)`` with each block of samples; ``close()`` at the end."""

    def __init__(self, *, label: str, duration_s: float, rate_hz: float, force_limit_nm: float,
                 enabled: bool | None = None, refresh_hz: float = 5.0):
        self.label = label
        self.duration_s = float(duration_s)
        self.rate_hz = float(rate_hz)
        self.force_limit_nm = float(force_limit_nm)
        self.enabled = sys.stdout.isatty() if enabled is None else bool(enabled)
        self.min_interval_s = 1.0 / refresh_hz
        self._live = None
        self._t_wall0: float | None = None
        self._last_draw = 0.0
        self._n = 0
        self._n0 = 0
        self._peak_force_nm = 0.0
        self._last: dict[str, float] = {}

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_live"] = None  # drawn in the process that uses it
        return state

    def update(self, records: np.ndarray) -> None:
        if not len(records):
            return
        now = time.monotonic()
        if self._t_wall0 is None:
            # the rate is counted from the arrival of the first block on
            self._t_wall0 = now
            self._n0 = len(records)
        self._n += len(records)
        names = records.dtype.names
        last = records[-1]
        for key in ("t_s", "alpha_a", "est_k", "f_rfob_nm"):
            if key in names:
                self._last[key] = float(last[key])
        if "f_rfob_nm" in names:
            self._peak_force_nm = max(self._peak_force_nm,
                                      float(np.nanmax(np.abs(records["f_rfob_nm"]))))
        if self.enabled and now - self._last_draw >= self.min_interval_s:
            self._last_draw = now
            self._draw()

    def line(self) -> str:
        wall = (time.monotonic() - self._t_wall0) if self._t_wall0 is not None else 0.0
        t = self._last.get("t_s", self._n / self.rate_hz)
        achieved = (self._n - self._n0) / wall if wall > 0 else 0.0
        f = self._last.get("f_rfob_nm", float("nan"))
        return (
            f"{self.label}: {t:6.2f}/{self.duration_s:.2f} s  "
            f"rate {achieved:8.0f} Hz (loop {self.rate_hz:g})  "
            f"alpha_A {self._last.get('alpha_a', float('nan')):6.3f}  "
            f"K {self._last.get('est_k', float('nan')):7.3f} N m/rad  "
            f"force {f:+.3f} N m (peak {self._peak_force_nm:.3f} / limit {self.force_limit_nm:g})"
        )

    def _draw(self) -> None:
        from rich.console import Console
        from rich.live import Live
        from rich.text import Text

        if self._live is None:
            self._live = Live(Text(self.line()), console=Console(), refresh_per_second=4,
                              auto_refresh=False, transient=True)
            self._live.start()
        self._live.update(Text(self.line()), refresh=True)

    def close(self) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None

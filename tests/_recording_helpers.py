"""Shared fixtures for the recording tests: a channel layout like the runtime's."""

from __future__ import annotations

import numpy as np

CHANNELS = np.dtype([
    ("t_s", "f8"), ("x_cmd_rad", "f8"), ("f_cmd_nm", "f8"), ("x_fb_rad", "f8"),
    ("f_rfob_nm", "f8"), ("v_rad_s", "f8"), ("alpha_a", "f8"), ("est_k", "f8"),
    ("est_ok", "?"), ("tick", "i8"), ("late_us", "f4"),
])


def make_samples(n: int, rate_hz: float = 1000.0, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = np.zeros(n, CHANNELS)
    a["tick"] = np.arange(n)
    a["t_s"] = a["tick"] / rate_hz
    a["x_cmd_rad"] = 0.3 * np.sin(2 * np.pi * 0.5 * a["t_s"])
    for name in ("f_cmd_nm", "x_fb_rad", "f_rfob_nm", "v_rad_s", "est_k"):
        a[name] = rng.standard_normal(n) * 10.0 ** rng.integers(-6, 3)
    a["alpha_a"] = rng.uniform(0, 1, n)
    a["est_ok"] = rng.uniform(size=n) > 0.5
    a["late_us"] = rng.exponential(5.0, n).astype("f4")
    return a


def sigkill_once_recorded(proc, path, n_samples: int, *, timeout_s: float, then_s: float) -> int:
    """Wait until ``path`` holds ``n_samples`` (numba may compile first), sleep ``then_s``
    (to land between flushes), SIGKILL ``proc``; returns the kill time (time_ns)."""
    import os
    import signal
    import time
    import warnings

    from hil.recording import read_recording

    deadline = time.monotonic() + timeout_s
    n = 0
    while n < n_samples:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "capture produced no data"
        time.sleep(0.1)
        if path.exists():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    n = read_recording(path).n_samples
                except Exception:
                    n = 0  # header not complete yet
    time.sleep(then_s)
    killed_at_ns = time.time_ns()
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait(timeout=10) == -signal.SIGKILL
    return killed_at_ns

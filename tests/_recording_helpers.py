"""Shared fixtures for the recording tests: a channel layout like the runtime's."""

from __future__ import annotations

import json

import numpy as np
from mcap.writer import CompressionType, Writer

from hil.recording.mcap_writer import FORMAT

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


# -- a file laid out like ours, with whatever JSON in it (tests of untrusted input) ------

GOOD_CHANNELS = [{"name": "t_s", "dtype": "<f8", "unit": "s"},
                 {"name": "tick", "dtype": "<i8", "unit": "1"}]
GOOD_META = {"format": FORMAT, "kind": "run", "rate_hz": 1000.0, "channels": GOOD_CHANNELS}
GOOD_BLOCK = {"first_index": 0, "t_s": [0.0, 0.001], "tick": [0, 1]}


def write_raw(path, meta, blocks=(GOOD_BLOCK,), stop=None, compression=CompressionType.ZSTD):
    """An MCAP file laid out like ours whose meta and blocks are whatever JSON is given."""
    with path.open("wb") as fh:
        w = Writer(fh, compression=compression)
        w.start(profile="", library="test")
        ids = {}
        for topic, title in (("/hil/meta", "hil.Meta"), ("/hil/samples", "hil.SampleBlock"),
                             ("/hil/stop", "hil.Stop")):
            sid = w.register_schema(title, "jsonschema", b'{"type": "object"}')
            ids[topic] = w.register_channel(topic, "json", sid)
        w.add_message(ids["/hil/meta"], 0, json.dumps(meta).encode(), 0)
        for i, b in enumerate(blocks):
            w.add_message(ids["/hil/samples"], i, json.dumps(b).encode(), i)
        w.add_message(ids["/hil/stop"], 9, json.dumps(
            stop if stop is not None else {"stop_reason": "completed", "summary": {}}).encode(), 9)
        w.finish()
    return path

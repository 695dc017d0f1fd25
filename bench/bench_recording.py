"""Cost of writing recordings and bus logs, per sample / per frame, on this machine.

Run: .venv/bin/python bench/bench_recording.py
Figures are recorded in docs/recordings.md. The writer runs in the recorder process and
the bus logger in the driver; both numbers are CPU time that process spends.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hil.recording import RunWriter, infer_units, read_recording  # noqa: E402
from hil.recording.buslog import BusLogger  # noqa: E402

# The controller's output record plus the runtime's timing fields (20 channels).
NAMES = ["t_s", "x_cmd_rad", "f_cmd_nm", "x_fb_rad", "f_fb_nm", "f_rfob_nm", "f_dis_nm",
         "v_rad_s", "alpha_a", "est_m", "est_d", "est_k", "est_h", "noise_nm", "tau_ref_nm",
         "late_us", "x_true_rad", "f_true_nm"]
DTYPE = np.dtype([(n, "f8") for n in NAMES] + [("est_ok", "?"), ("tick", "i8")])


def samples(n: int, rate_hz: float) -> np.ndarray:
    rng = np.random.default_rng(0)
    a = np.zeros(n, DTYPE)
    a["tick"] = np.arange(n)
    a["t_s"] = a["tick"] / rate_hz
    # smooth signals plus sensor-like noise, as a real run has
    for i, name in enumerate(NAMES[1:]):
        a[name] = np.sin(a["t_s"] * (i + 1)) + 1e-4 * rng.standard_normal(n)
    a["est_ok"] = True
    return a


def bench_writer(rate_hz: float, plot_rate_hz: float, seconds: float, d: Path) -> tuple:
    n = int(rate_hz * seconds)
    a = samples(n, rate_hz)
    path = d / f"r{rate_hz:g}-{plot_rate_hz:g}.mcap"
    w = RunWriter(path, kind="run", metadata={"rate_hz": rate_hz}, channels=DTYPE,
                  units=infer_units(DTYPE), force=True, plot_rate_hz=plot_rate_hz)
    # the recorder drains the ring in ~10 ms pieces
    step = max(1, int(rate_hz * 0.01))
    worst = 0.0
    t0 = time.process_time()
    for k in range(0, n, step):
        s = time.perf_counter()
        w.write_block(a[k:k + step])
        worst = max(worst, time.perf_counter() - s)
    w.close("completed", {})
    cpu = time.process_time() - t0
    t1 = time.perf_counter()
    read_recording(path)
    read_s = time.perf_counter() - t1
    return cpu / n * 1e6, worst * 1e3, path.stat().st_size / n, read_s / seconds


def bench_buslog(n: int, d: Path) -> tuple:
    logger = BusLogger(d / "bus.blf", force=True)
    m = can.Message(arbitration_id=0x101, data=bytes(range(8)), timestamp=1.0)
    per = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n):
            logger.log(m, True)
        per.append((time.perf_counter() - t) / n * 1e6)
    t = time.perf_counter()
    logger.close()
    return statistics.median(per), (time.perf_counter() - t) / (5 * n) * 1e6


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        print("RunWriter, 20 channels, 10 ms blocks from the ring, 5 s of data")
        print(f"{'rate':>8} {'plot':>8} {'us/sample':>10} {'worst call ms':>14} "
              f"{'bytes/sample':>13} {'read s per s':>13}")
        for rate, plot in ((1000, 1000), (4000, 1000), (10000, 1000), (10000, 10000)):
            us, worst, size, rd = bench_writer(rate, plot, 5.0, d)
            print(f"{rate:>7}Hz {plot:>7}Hz {us:>10.2f} {worst:>14.2f} {size:>13.1f} {rd:>13.3f}")
        hot, conv = bench_buslog(100_000, d)
        print(f"BusLogger.log: {hot:.2f} us/frame (hot path); close() to BLF: {conv:.2f} us/frame")


if __name__ == "__main__":
    main()

"""Wall time of the main job as files (hil.jobs.demo.run_demo, what `hil demo`
can run): capture on A and B, replay on C with MRS (A, B) and adaptively, figures.

Run: .venv/bin/python bench/bench_demo_job.py   (figures recorded in docs/recordings.md)
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hil.jobs.demo import run_demo  # noqa: E402


def main() -> None:
    for rate in (2000.0, 10000.0):
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            res = run_demo(tmp, a="balloons", b="vinyl_balls", c="sponges", rate_hz=rate,
                           duration_s=10.0, progress=False)
            wall = time.perf_counter() - t
            size = sum(p.stat().st_size for p in Path(tmp).glob("*.mcap")) / 1e6
        print(f"{rate:>7g} Hz, 5 runs of 10 s: {wall:5.1f} s wall, {size:6.1f} MB of MCAP; "
              f"RMSE measured MRS-A {res.rmse['mrs-a']['rmse_measured']:.4f}, "
              f"adaptive {res.rmse['adaptive']['rmse_measured']:.4f} rad")


if __name__ == "__main__":
    main()

"""Does ``--live`` cost the control loop anything? Lateness and RMSE of the same capture
with and without the live view (a client subscribed to every channel), alternating.

Over a link the live server runs in the recorder process, so the loop (this process)
should not see it: the figure to look at is the lateness median / p99 / max and the
position RMSE, with and without.

Run: .venv/bin/python bench/bench_live.py [--pairs N] [--rate-hz HZ] [--link LINK]
(figures recorded in docs/recordings.md, "Live view")
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from _foxglove_client import collect  # noqa: E402

from hil.argtypes import OneLineParser, finite_float, int_range  # noqa: E402
from hil.experiments.study_cli import run_study  # noqa: E402
from hil.recording import read_recording  # noqa: E402

SCHED = ROOT / "tests" / "data" / "scheduler-lenient.toml"
SAFETY = ROOT / "tests" / "data" / "safety-lenient-link.toml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one(out: Path, live: bool, args) -> dict:
    argv = [sys.executable, "-m", "tools.main", "capture", "position", "--sample", "balloons",
            "--link", args.link, "--rate-hz", str(args.rate_hz), "--duration-s",
            str(args.duration_s), "--scheduler", str(SCHED), "--safety", str(SAFETY),
            "--watchdog-ms", "500", "-o", str(out)]
    got = {}
    client = None
    if live:
        port = free_port()
        argv += ["--live", "--live-port", str(port)]

        def run_client():
            got["r"] = collect(f"ws://127.0.0.1:{port}", connect_timeout_s=120,
                               timeout_s=args.duration_s + 120)
        client = threading.Thread(target=run_client)
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    if client is not None:
        client.start()
    _, err = proc.communicate(timeout=args.duration_s + 300)
    if client is not None:
        client.join(timeout=60)
    if proc.returncode != 0:
        raise SystemExit(f"capture failed: {err}")
    rec = read_recording(out)
    late = rec.channel("lateness_us")
    res = {"median_us": float(np.median(late)), "p99_us": float(np.percentile(late, 99)),
           "max_us": float(np.max(late)), "rmse_rad": float(rec.summary["rmse_position_rad"]),
           "overruns": int(rec.summary.get("overruns", 0))}
    if live:
        r = got.get("r")
        res["plot_msgs"] = len(r.messages.get("/hil/plot", [])) if r else 0
    return res


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/bench_live.py")
    ap.add_argument("--pairs", type=int_range(1, 1000), default=5)
    ap.add_argument("--rate-hz", type=finite_float(100, 20_000), default=2000.0)
    ap.add_argument("--duration-s", type=finite_float(0, 3600, lo_open=True), default=10.0)
    ap.add_argument("--link", default="virtual")
    return ap


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    rows = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.pairs):
            for live in (False, True) if i % 2 == 0 else (True, False):
                r = one(Path(tmp) / f"{i}-{int(live)}.mcap", live, args)
                rows[live].append(r)
                print(f"pair {i} live={live!s:<5} " + ", ".join(
                    f"{k} {v:.6g}" for k, v in r.items()), flush=True)
    print(f"\n{args.link}, {args.rate_hz:g} Hz, {args.duration_s:g} s, {args.pairs} pairs "
          "(median over runs of each figure; min..max in brackets)")
    for live in (False, True):
        rs = rows[live]
        cells = []
        for k in ("median_us", "p99_us", "max_us", "rmse_rad", "overruns"):
            vals = [r[k] for r in rs]
            cells.append(f"{k} {statistics.median(vals):.4g} [{min(vals):.4g}..{max(vals):.4g}]")
        print(f"live={live!s:<5} " + ", ".join(cells))


if __name__ == "__main__":
    sys.exit(run_study(main))

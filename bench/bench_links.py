"""Round-trip latency and sustained lockstep cycle rate of every link.

For each transport the host runs the paper's position controller (eq. 19) in a
lockstep closed loop against the simulated amplifier: per cycle one controller
tick, one COMMAND, one plant step in the amplifier, one TELEMETRY back. Reported:

* round trip: ``driver.exchange()`` wall time (send + amplifier + receive), p50/p99/max;
* cycle rate: closed-loop cycles per second including controller and plant.

Targets (issue 5): in-process virtual >= 20 000 cycles/s; cross-process >= 5 000.

    .venv/bin/python bench/bench_links.py                 # all links, 20 000 cycles each
    .venv/bin/python bench/bench_links.py --cycles 5000 --links virtual,serial
    .venv/bin/python bench/bench_links.py --host-spin-us 300   # host polls before sleeping
    .venv/bin/python bench/bench_links.py --firmware python,c  # Python amplifier beside the C core

``--amp-spin-us`` is passed to ``hil sim-amp --spin-us`` (its lockstep default: 300).

The garbage collector is frozen and disabled during each measured loop, as the
runtime does in its hot path. Figures on a shared 2-core VM are noisy; the tails
include the hypervisor's 10-70 ms stalls when one hits.
"""

from __future__ import annotations

import argparse
import gc
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hil.argtypes import OneLineParser, finite_float, int_range  # noqa: E402
from hil.control.commands import paper_position_command  # noqa: E402
from hil.control.config import load_gains  # noqa: E402
from hil.control.method import Controller, ControlMode  # noqa: E402
from hil.drivers.amplifier import AmplifierDriver  # noqa: E402
from hil.drivers.transports import CanTransport, SerialTransport  # noqa: E402
from hil.experiments.study_cli import comma_choices, run_study  # noqa: E402
from hil.sim.amp_config import AmplifierConfig  # noqa: E402
from hil.sim.inprocess import InProcessAmplifier  # noqa: E402

RATE_HZ = 1000.0
LINKS = ("virtual", "slcan", "socketcand", "serial")
TARGET = {"virtual": 20_000, "slcan": 5_000, "socketcand": 5_000, "serial": 5_000}


def closed_loop(drv: AmplifierDriver, cycles: int) -> tuple[np.ndarray, float]:
    """Run ``cycles`` lockstep control cycles; (round-trip ns per cycle, total s)."""
    cmd = paper_position_command(RATE_HZ, cycles / RATE_HZ + 1.0)
    ctrl = Controller(load_gains(), RATE_HZ, ControlMode.POSITION, position_cmd_rad=cmd)
    drv.connect()
    drv.enable()
    rtt = np.zeros(cycles, dtype=np.int64)
    clock = time.perf_counter_ns
    step = ctrl.step
    exchange = drv.exchange
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        t_start = clock()
        for k in range(cycles):
            tau = step(drv.telemetry.position_rad)
            t0 = clock()
            exchange(tau)
            rtt[k] = clock() - t0
        total_s = (clock() - t_start) * 1e-9
    finally:
        gc.enable()
        gc.unfreeze()
    drv.disable()
    if drv.stats.missing or drv.stats.late:
        print(f"  note: {drv.stats.missing} missing, {drv.stats.late} late", file=sys.stderr)
    return rtt, total_s


def run_virtual(cycles: int, firmware: str = "python") -> tuple[np.ndarray, float]:
    cfg = AmplifierConfig(rate_hz=RATE_HZ, watchdog_timeout_s=1.0)
    with InProcessAmplifier(config=cfg, firmware=firmware) as sim, sim.driver() as drv:
        return closed_loop(drv, cycles)


def run_process(serve: str, cycles: int, host_spin_us: float,
                amp_spin_us: float, firmware: str = "python") -> tuple[np.ndarray, float]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.sim.serve", "--serve", serve,
         "--watchdog-ms", "1000", "--rate-hz", str(RATE_HZ), "--spin-us", str(amp_spin_us),
         "--firmware", firmware],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        addr = proc.stdout.readline().strip()
        if serve == "slcan":
            t = CanTransport(1, interface="slcan", channel=addr, bitrate=1_000_000,
                             options={"sleep_after_open": 0.0}, spin_s=host_spin_us * 1e-6)
        elif serve == "socketcand":
            host, port = addr.split(":")
            t = CanTransport(1, interface="socketcand", channel="can0",
                             options={"host": host, "port": int(port), "tcp_tune": True},
                             spin_s=host_spin_us * 1e-6)
        else:
            t = SerialTransport(1, url=addr, spin_s=host_spin_us * 1e-6)
        # lockstep runs faster than the nominal period: judge the link on a generous timeout
        with AmplifierDriver(t, rate_hz=RATE_HZ, telemetry_timeout_s=2.0,
                             exchange_timeout_s=1.0) as drv:
            return closed_loop(drv, cycles)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)
        proc.stdout.close()


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/bench_links.py", description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int_range(1, 100_000_000), default=20_000)
    ap.add_argument("--links", type=comma_choices(LINKS, "links"), default=list(LINKS))
    ap.add_argument("--host-spin-us", type=finite_float(0, 10_000), default=0.0,
                    help="host transports poll this long before sleeping [us]")
    ap.add_argument("--amp-spin-us", type=finite_float(0, 10_000), default=300.0,
                    help="hil sim-amp --spin-us [us]")
    ap.add_argument("--firmware", type=comma_choices(("python", "c"), "firmwares"), default=["python"],
                    help="amplifier implementations to run, comma-separated: python, c")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    links, firmwares = args.links, args.firmware
    print(f"{'link':<12} {'firmware':<8} {'p50 us':>8} {'p99 us':>8} {'max us':>9} {'cycles/s':>9} "
          f"{'target':>7}  (lockstep, position controller + plant, {args.cycles} cycles, "
          f"{os.cpu_count()} CPUs, spin: host {args.host_spin_us:g} us, "
          f"sim-amp {args.amp_spin_us:g} us)")
    for link in links:
        for fw in firmwares:
            if link == "virtual":
                rtt, total = run_virtual(args.cycles, fw)
            else:
                rtt, total = run_process(link, args.cycles, args.host_spin_us, args.amp_spin_us,
                                         fw)
            us = rtt / 1e3
            rate = args.cycles / total
            ok = "ok" if rate >= TARGET[link] else "MISS"
            print(f"{link:<12} {fw:<8} {np.percentile(us, 50):8.1f} {np.percentile(us, 99):8.1f} "
                  f"{us.max():9.1f} {rate:9.0f} {TARGET[link]:>7}  {ok}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(run_study(main))

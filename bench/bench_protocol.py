"""Encode / decode cost per cyclic frame: fast codec vs construct vs bare struct.

Prints the median (p50) and p99 cost per call in microseconds over batches, for the four
cyclic operations (host: encode COMMAND, decode TELEMETRY; device: decode COMMAND, encode
TELEMETRY), and the ratio of the fast path to a bare ``struct.Struct`` pack / unpack of the
same layout (raw integers already computed). Target: fast / struct <= 3.

Run:  .venv/bin/python bench/bench_protocol.py [--batches 300] [--batch 500]
"""

from __future__ import annotations

import argparse
import gc
import statistics
import struct
import sys
import time
from collections.abc import Callable

from firmware_protocol import fastcodec, messages
from firmware_protocol.enums import MessageType
from hil.argtypes import OneLineParser, int_range
from hil.experiments.study_cli import run_study

CMD = MessageType.COMMAND
TEL = MessageType.TELEMETRY


def per_call_us(fn: Callable[[], object], batches: int, batch: int) -> tuple[float, float]:
    """(p50, p99) microseconds per call, from ``batches`` timed batches of ``batch`` calls."""
    for _ in range(batch):  # warm up
        fn()
    samples = []
    for _ in range(batches):
        t0 = time.perf_counter_ns()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter_ns() - t0) / batch / 1e3)
    samples.sort()
    return statistics.median(samples), samples[min(len(samples) - 1, int(0.99 * len(samples)))]


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/bench_protocol.py", description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int_range(1, 1_000_000), default=300)
    ap.add_argument("--batch", type=int_range(1, 1_000_000), default=500)
    return ap


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)

    cmd_fields = {"seq": 17, "torque_ref_nm": 1.234567, "flags": 0}
    tel_fields = {"encoder_count": 40000, "torque_meas_nm": -0.4321, "status": 1,
                  "seq_echo": 17, "device_time_us": 31000}
    cmd_payload = fastcodec.encode_command(17, 1.234567, 0)
    tel_payload = fastcodec.encode_telemetry(40000, -0.4321, 1, 17, 31000)
    cmd_struct = messages.MESSAGES[CMD].struct
    tel_struct = messages.MESSAGES[TEL].struct
    cmd_compiled = cmd_struct.compile()
    tel_compiled = tel_struct.compile()
    cmd_nested = {**cmd_fields, "reserved": 0}
    tel_nested = {"encoder_count": 40000, "device_time_us": 31000,
                  "_word0": {"torque_meas_nm": -0.4321, "status": 1, "seq_echo": 17}}
    # Bare struct of the same layouts, raw integers precomputed (the floor of any codec).
    cmd_s = struct.Struct("<BiBH")
    tel_s = struct.Struct("<HiH")
    cmd_raw = cmd_s.unpack(cmd_payload)
    tel_raw = tel_s.unpack(tel_payload)
    assert cmd_s.pack(*cmd_raw) == cmd_payload and tel_s.pack(*tel_raw) == tel_payload
    assert cmd_struct.build(cmd_nested) == cmd_payload
    assert cmd_compiled.build(cmd_nested) == cmd_payload
    assert tel_compiled.build(tel_nested) == tel_payload

    # Literal positional arguments for every column (no *args unpacking in the baseline).
    c0, c1, c2, c3 = cmd_raw
    t0, t1, t2 = tel_raw
    cmd_pack, tel_pack = cmd_s.pack, tel_s.pack
    enc_cmd, dec_cmd = fastcodec.encode_command, fastcodec.decode_command
    enc_tel, dec_tel = fastcodec.encode_telemetry, fastcodec.decode_telemetry
    rows = [
        ("encode COMMAND (host)", {
            "fast": lambda: enc_cmd(17, 1.234567, 0),
            "construct": lambda: cmd_struct.build(cmd_nested),
            "construct compiled": lambda: cmd_compiled.build(cmd_nested),
            "messages.encode": lambda: messages.encode(CMD, **cmd_fields),
            "bare struct": lambda: cmd_pack(c0, c1, c2, c3),
        }),
        ("decode TELEMETRY (host)", {
            "fast": lambda: dec_tel(tel_payload),
            "construct": lambda: tel_struct.parse(tel_payload),
            "construct compiled": lambda: tel_compiled.parse(tel_payload),
            "messages.decode": lambda: messages.decode(TEL, tel_payload),
            "bare struct": lambda: tel_s.unpack(tel_payload),
        }),
        ("decode COMMAND (device)", {
            "fast": lambda: dec_cmd(cmd_payload),
            "construct": lambda: cmd_struct.parse(cmd_payload),
            "construct compiled": lambda: cmd_compiled.parse(cmd_payload),
            "messages.decode": lambda: messages.decode(CMD, cmd_payload),
            "bare struct": lambda: cmd_s.unpack(cmd_payload),
        }),
        ("encode TELEMETRY (device)", {
            "fast": lambda: enc_tel(40000, -0.4321, 1, 17, 31000),
            "construct": lambda: tel_struct.build(tel_nested),
            "construct compiled": lambda: tel_compiled.build(tel_nested),
            "messages.encode": lambda: messages.encode(TEL, **tel_fields),
            "bare struct": lambda: tel_pack(t0, t1, t2),
        }),
    ]
    # The lambdas add the same call overhead to every column; measure it to report it.
    noop = per_call_us(lambda: None, args.batches, args.batch)[0]
    gc.disable()
    try:
        print(f"per-call cost in us (p50 / p99 over {args.batches} batches of {args.batch}); "
              f"empty-lambda overhead {noop:.3f} us is included in every figure")
        print(f"{'operation':27s} {'fast':>13s} {'construct':>13s} {'compiled':>13s} "
              f"{'messages.*':>13s} {'struct':>13s} {'fast/struct':>11s}")
        for name, fns in rows:
            res = {k: per_call_us(f, args.batches, args.batch) for k, f in fns.items()}
            vals = list(res.values())
            cells = " ".join(f"{p50:6.3f}/{p99:6.3f}" for p50, p99 in vals)
            ratio = res["fast"][0] / res["bare struct"][0]
            print(f"{name:27s} {cells} {ratio:11.2f}")
    finally:
        gc.enable()


if __name__ == "__main__":
    sys.exit(run_study(main))

"""Figures of the C reference core (firmware_protocol/c/) for docs/firmware.md.

1. cost of one cyclic exchange in the core (decode COMMAND, logic, encode TELEMETRY),
   host build -O2, on CAN frames and on UART bytes (c/test/hgp_bench.c);
2. differential fuzz under ASan + UBSan: >= 1e6 random and mutated frames, the C and
   Python decoders' decisions compared one by one (firmware_protocol/cfuzz.py);
3. static RAM and code size for a 32-bit target: arm-none-eabi-gcc -mcpu=cortex-m4
   -mthumb -Os if installed (Debian: apt-get install gcc-arm-none-eabi), else the host
   build's figures, said as such.

    .venv/bin/python bench/bench_firmware.py                 # all three, 1e6 fuzz frames
    .venv/bin/python bench/bench_firmware.py --fuzz-frames 100000 --skip size

The lockstep cycle rate over each link with --firmware c beside python is
bench/bench_links.py --firmware python,c.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from firmware_protocol import cbuild, cfuzz  # noqa: E402
from hil.argtypes import OneLineParser, int_range  # noqa: E402
from hil.experiments.study_cli import SEED_MAX, comma_choices, run_study  # noqa: E402

TEST = cbuild.C_DIR / "test"
ARM = ("arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-Os", "-ffunction-sections",
       "-fdata-sections")


def exchange_cost(tmp: Path) -> dict[str, str]:
    exe = cbuild.compile_program([TEST / "hgp_bench.c"], tmp / "bench", ("-O2",))
    out = subprocess.run([str(exe), "300", "2000"], capture_output=True, text=True, check=True)
    return dict(line.split() for line in out.stdout.splitlines())


def fuzz(tmp: Path, frames: int, seed: int) -> cfuzz.FuzzResult:
    exe = cbuild.compile_program([TEST / "hgp_fuzz.c"], tmp / "fuzz", ("-O1", *cbuild.SANITIZE))
    return cfuzz.run(exe, frames, seed=seed)


def sizes(tmp: Path) -> tuple[str, list[tuple[str, int, int, int]], int, list[tuple[int, str]]]:
    """(target, [(file, text, data, bss)], sizeof(hgp_device_t), largest stack frames)."""
    cross = shutil.which("arm-none-eabi-gcc") is not None
    if cross:
        cc, size, target = list(ARM), "arm-none-eabi-size", "arm-none-eabi-gcc 32-bit Cortex-M4 -Os"
    else:
        cc, size = [*cbuild.compiler(), "-Os"], "size"
        target = f"host build ({os.uname().machine}, no cross compiler), -Os"
    rows = []
    for src in cbuild.CORE_SOURCES:
        obj = tmp / (src + ".o")
        subprocess.run([*cc, *cbuild.WARNINGS, "-fstack-usage", f"-I{cbuild.C_DIR}", "-c",
                        str(cbuild.C_DIR / src), "-o", str(obj)], check=True)
        out = subprocess.run([size, str(obj)], capture_output=True, text=True, check=True)
        text, data, bss = (int(x) for x in out.stdout.splitlines()[1].split()[:3])
        rows.append((src, text, data, bss))
    probe = tmp / "probe.c"
    probe.write_text('#include "hgp_device.h"\nhgp_device_t hgp_probe_device;\n')
    obj = tmp / "probe.o"
    subprocess.run([*cc, *cbuild.WARNINGS, f"-I{cbuild.C_DIR}", "-c", str(probe), "-o", str(obj)],
                   check=True)
    nm = "arm-none-eabi-nm" if cross else "nm"
    out = subprocess.run([nm, "-S", str(obj)], capture_output=True, text=True, check=True)
    m = re.search(r"^\S+ (\S+) [BbCc] hgp_probe_device$", out.stdout, re.M)
    frames = []
    for su in tmp.glob("*.su"):
        for line in su.read_text().splitlines():
            where, nbytes, _kind = line.rsplit("\t", 2)
            frames.append((int(nbytes), where.rsplit(":", 1)[-1]))
    return target, rows, int(m.group(1), 16) if m else -1, sorted(frames, reverse=True)[:6]


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/bench_firmware.py", description=__doc__.splitlines()[0])
    ap.add_argument("--fuzz-frames", type=int_range(0, 1_000_000_000), default=1_000_000)
    ap.add_argument("--seed", type=int_range(0, SEED_MAX), default=2026)
    ap.add_argument("--skip", type=comma_choices(("cost", "fuzz", "size"), "parts", allow_empty=True), default=[],
                    help="comma-separated: cost, fuzz, size")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    skip = set(args.skip)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if "cost" not in skip:
            c = exchange_cost(tmp)
            print(f"cyclic exchange in the C core (host -O2, {os.cpu_count()} CPUs, median / min "
                  f"of 300 batches of 2000): CAN {c['can_ns_median']} / {c['can_ns_min']} ns, "
                  f"UART {c['serial_ns_median']} / {c['serial_ns_min']} ns "
                  f"(sizeof(hgp_device_t) = {c['device_bytes']} bytes)", flush=True)
        if "fuzz" not in skip:
            t0 = time.perf_counter()
            r = fuzz(tmp, args.fuzz_frames, args.seed)
            dt = time.perf_counter() - t0
            sanitizer = [ln for ln in r.harness_stderr.splitlines() if not ln.startswith("records ")]
            print(f"fuzz under ASan+UBSan: {r.frames} frames ({r.can_frames} CAN, "
                  f"{r.frames - r.can_frames} serial in {r.serial_streams} streams of "
                  f"{r.serial_bytes} bytes), {r.accepted} CAN frames accepted, rejected by "
                  f"reason {dict(sorted(r.rejected_by_reason.items()))}; "
                  f"{len(r.disagreements)} disagreements with Python, {len(sanitizer)} "
                  f"sanitizer lines; {dt:.0f} s; harness: {r.harness_stderr.strip()}", flush=True)
        if "size" not in skip:
            target, rows, dev, stack = sizes(tmp)
            print(f"size, {target}:")
            print(f"  {'file':<14} {'text':>6} {'data':>5} {'bss':>5}")
            for name, text, data, bss in rows:
                print(f"  {name:<14} {text:6d} {data:5d} {bss:5d}")
            t = sum(r[1] for r in rows)
            dsum = sum(r[2] for r in rows)
            b = sum(r[3] for r in rows)
            print(f"  {'total':<14} {t:6d} {dsum:5d} {b:5d}   (code + const = text; "
                  f"static RAM = data + bss = {dsum + b})")
            print(f"  one device instance (hgp_device_t, the drive allocates it): {dev} bytes")
            print("  largest stack frames (-fstack-usage, bytes): "
                  + ", ".join(f"{name} {n}" for n, name in stack))
    return 0


if __name__ == "__main__":
    sys.exit(run_study(main))

"""The README's bench table, typed as written, in both columns.

The simulated column over a real cross-process link: ``hil sim-amp --serve slcan`` (or
``socketcand``) as its own process, and every step with ``--link NAME --channel <printed
address>`` added, as the README's step 1 says. Nothing else is added: no scheduler file,
no watchdog, no rate (the link file's 1000 Hz; ``--rate-hz 2000`` on the captures for the
2 kHz case, the replays follow their demonstrations). The host learns that the amplifier
is simulated, sets its sample and period and takes the simulated-link timeout profile.

By default each link runs once, slcan at 1 kHz and socketcand at 2 kHz (every link and every
rate, in about 2 of the 4 minutes the whole matrix takes); ``HIL_README_MATRIX=full`` runs all
four link x rate cases, ``HIL_README_REPEAT`` repeats them (the 10-in-a-row figure is in
docs/bench-procedure.md).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from hil.recording import read_recording
from hil.recording.analysis import rmse_summary

HIL = shutil.which("hil", path=str(Path(sys.executable).parent)) or "hil"
REPEAT = int(os.environ.get("HIL_README_REPEAT", "1"))
FULL_MATRIX = os.environ.get("HIL_README_MATRIX", "") == "full"
# (serve, link, rate): the diagonal of links x rates, or all of it
CASES = [(serve, link, rate) for serve, link in (("slcan", "slcan-pty"), ("socketcand", "socketcand"))
         for rate in (1000, 2000)
         if FULL_MATRIX or (serve, rate) in (("slcan", 1000), ("socketcand", 2000))]
# What every step of the table runs after `--link ... --channel ...` (columns 2 and 3).
STEPS = [
    ["zero", "--sample", "balloons", "--gap-rad", "0.1"],
    ["capture", "position", "--sample", "balloons", "-o", "demo-a.mcap"],
    ["capture", "position", "--sample", "hard_springs", "-o", "demo-b.mcap"],
    ["replay", "demo-a.mcap", "--sample", "sponges", "-o", "mrs.mcap"],
    ["replay", "demo-a.mcap", "demo-b.mcap", "--sample", "sponges", "-o", "adaptive.mcap"],
]


def _run(cwd: Path, *argv: str, timeout_s: float = 180) -> str:
    proc = subprocess.run([HIL, *argv], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout_s)
    assert proc.returncode == 0, (argv, proc.stdout[-2000:], proc.stderr[-2000:])
    return proc.stdout


def _table(cwd: Path, link: list[str], rate: list[str]) -> float:
    """Steps 3-8 in ``cwd``; returns the adaptive replay's RMSE [rad]."""
    for step in STEPS:
        extra = rate if step[0] == "capture" else []
        out = _run(cwd, *step, *link, *extra)
        if step[0] == "zero":
            assert "x = 0 set there" in out, out
    _run(cwd, "report", "mrs.mcap", "adaptive.mcap", "--no-figures")
    for name, sample in (("demo-a", "balloons"), ("demo-b", "hard_springs"),
                         ("mrs", "sponges"), ("adaptive", "sponges")):
        rec = read_recording(cwd / f"{name}.mcap")
        assert rec.stop_reason == "completed", (name, rec.stop_reason)
        assert rec.sample == sample
    # the figure `hil report` prints, recomputed from the file on both benches
    return rmse_summary(read_recording(cwd / "adaptive.mcap").samples, "position")["rmse_measured"]


class SimAmp:
    """`hil sim-amp --serve KIND` in its own process; the address it prints."""

    def __init__(self, serve: str):
        self.err = tempfile.TemporaryFile()  # a pipe nobody reads could fill and stall it
        self.proc = subprocess.Popen([HIL, "sim-amp", "--serve", serve],
                                     stdout=subprocess.PIPE, stderr=self.err, text=True)
        self.address = self.proc.stdout.readline().strip()
        assert self.address, self.proc.wait(timeout=10)

    def close(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        self.proc.wait(timeout=10)
        self.stop_s = time.monotonic() - t0


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    """The in-process column at both rates (it is deterministic: one run each)."""
    rmse = {}
    for rate in (1000, 2000):
        d = tmp_path_factory.mktemp(f"inproc{rate}")
        rmse[rate] = _table(d, [], ["--rate-hz", str(rate)])
    return rmse


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("serve,link,rate", CASES, ids=[f"{s}-{li}-{r}" for s, li, r in CASES])
def test_readme_table_over_a_separate_sim_amp(tmp_path, in_process, serve, link, rate):
    for i in range(REPEAT):
        d = tmp_path / f"run{i}"
        d.mkdir()
        amp = SimAmp(serve)
        try:
            flags = ["--link", link]
            if serve == "slcan":
                flags += ["--channel", amp.address]
            else:  # the socketcand link file names port 29536; the printed one is free
                flags += ["--can-option", f"port={amp.address.rsplit(':', 1)[1]}"]
            rate_flags = [] if rate == 1000 else ["--rate-hz", str(rate)]
            rmse = _table(d, flags, rate_flags)
        finally:
            amp.close()
        # the bound: within 10% of the in-process run (measured: 1-3%)
        assert abs(rmse - in_process[rate]) <= 0.10 * in_process[rate], (rmse, in_process)
        # sim-amp stops within 0.5 s of SIGTERM
        assert amp.stop_s < 0.5, amp.stop_s

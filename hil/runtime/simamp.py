"""Start the simulated amplifier as its own process (``hil sim-amp``) for a bench run.

:class:`SimAmpProcess` runs ``python -m hil.sim.serve --serve ...`` (what ``hil sim-amp`` runs), reads the one
line it prints when ready (a pty path or HOST:PORT) and builds the matching
:class:`~hil.drivers.link_config.LinkConfig`, so a bench script or a test can do::

    with SimAmpProcess("serial", rate_hz=2000.0, time_mode="realtime") as amp:
        drv = AmplifierDriver.from_link(amp.link, rate_hz=2000.0)

Closing sends SIGTERM (the tool stops with the torque off) and waits for the process.
"""

from __future__ import annotations

import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

from hil.errors import DriverError, UsageError

SERVES = ("serial", "slcan", "socketcand")


class SimAmpProcess:
    """One ``hil sim-amp`` child process serving ``serve`` (serial, slcan or socketcand)."""

    def __init__(
        self,
        serve: str = "serial",
        *,
        rate_hz: float,
        time_mode: str = "realtime",
        sample: str = "hard_springs",
        seed: int = 0,
        watchdog_ms: float | None = None,
        torque_limit_nm: float | None = None,
        inject: str = "",
        cpus: tuple[int, ...] | list[int] | None = None,
        rt_priority: int = 0,
        extra_args: tuple[str, ...] = (),
        firmware: str = "python",
        startup_timeout_s: float = 60.0,
    ) -> None:
        if serve not in SERVES:
            raise UsageError(f"serve must be one of {', '.join(SERVES)}, got {serve!r}")
        self.serve = serve
        self.rate_hz = float(rate_hz)
        args = [sys.executable, "-m", "hil.sim.serve", "--serve", serve,
                "--rate-hz", repr(self.rate_hz), "--time-mode", time_mode, "--sample", sample,
                "--seed", str(seed)]
        if watchdog_ms is not None:
            args += ["--watchdog-ms", repr(float(watchdog_ms))]
        if torque_limit_nm is not None:
            args += ["--torque-limit-nm", repr(float(torque_limit_nm))]
        if inject:
            args += ["--inject", inject]
        if firmware != "python":
            args += ["--firmware", firmware]  # the C reference core (docs/firmware.md)
        args += list(extra_args)
        self.args = args
        self.cpus = tuple(cpus) if cpus else None
        self.rt_priority = int(rt_priority)
        self.startup_timeout_s = startup_timeout_s
        self.proc: subprocess.Popen[bytes] | None = None
        self.endpoint = ""
        self.stderr = ""

    def start(self) -> SimAmpProcess:
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        # stderr to a file: a pipe nobody reads could fill and stall the amplifier
        self._err = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=self._err,
                                     cwd=root)
        if self.cpus:
            try:
                os.sched_setaffinity(self.proc.pid, set(self.cpus))
            except OSError:
                pass  # a preference: keep the amplifier off the loop's CPU when possible
        if self.rt_priority:
            # A real amplifier is its own hardware; SCHED_FIFO on its own CPU models that
            # on a shared 2-core VM. Best effort, reset on fork, and only while it runs.
            try:
                os.sched_setscheduler(self.proc.pid, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                                      os.sched_param(self.rt_priority))
            except OSError:
                self.rt_priority = 0
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + self.startup_timeout_s
        line = b""
        while not line.endswith(b"\n"):
            left = deadline - time.monotonic()
            if left <= 0 or not sel.select(left):
                self.close()
                raise DriverError(f"sim-amp did not start within {self.startup_timeout_s:g} s")
            chunk = os.read(self.proc.stdout.fileno(), 256)
            if not chunk:
                err = self.close().strip()
                raise DriverError(f"sim-amp exited at start: {err.splitlines()[-1] if err else '?'}")
            line += chunk
        sel.close()
        self.endpoint = line.decode().strip()
        return self

    @property
    def link(self) -> Any:
        """The LinkConfig of the served endpoint."""
        from hil.drivers.link_config import LinkConfig

        name = f"sim-amp {self.serve} ({self.endpoint})"
        if self.serve == "serial":
            data = {"kind": "serial", "serial": {"url": self.endpoint, "baudrate": 3_000_000}}
        elif self.serve == "slcan":
            data = {"kind": "can", "can": {"interface": "slcan", "channel": self.endpoint,
                                           "bitrate": 1_000_000, "options": {
                                               "sleep_after_open": 0.0,
                                               "tty_baudrate": 3_000_000,
                                               "timeout": 0.0001}}}
        else:
            host, _, port = self.endpoint.rpartition(":")
            data = {"kind": "can", "can": {"interface": "socketcand", "channel": "can0",
                                           "options": {"host": host, "port": int(port),
                                                       "tcp_tune": True}}}
        return LinkConfig.model_validate({"name": name, "rate_hz": self.rate_hz, **data})

    def close(self, timeout_s: float = 10.0) -> str:
        """Stop the process (SIGTERM, then SIGKILL); returns what it wrote on stderr."""
        proc, self.proc = self.proc, None
        if proc is None:
            return ""
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()  # our own child, by its handle
            proc.wait(timeout=5.0)
        if proc.stdout is not None:
            proc.stdout.close()
        self._err.seek(0)
        self.stderr = self._err.read().decode(errors="replace")
        self._err.close()
        return self.stderr

    def __enter__(self) -> SimAmpProcess:
        if self.proc is None:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""The recorder process: drains the hand-off ring and feeds a writer, outside the loop.

:class:`RecorderProcess` starts a separate process (a fresh interpreter: nothing of the
loop's state, scheduling class or memory locks is inherited, and the caller's
``__main__`` is never re-run) that attaches to a
:class:`~hil.runtime.handoff.ShmRing`, copies out whatever the loop has pushed every
``poll_s`` and calls ``writer.write_block(records)``. On :meth:`RecorderProcess.close`
it drains the ring to the last record, then calls ``writer.close(stop_reason, summary)``,
so nothing pushed before a stop is lost. If the control process dies, the recorder
notices (its parent changes), drains what is there and closes the writer with the stop
reason ``"control process died"``. The other way round, :meth:`RecorderProcess.health`
tells the loop (every 20 ms of ticks) when the recorder has died, stalled (its heartbeat
in the ring header stopped) or failed to write (a full disk): the run then stops.

A writer is any picklable object with ``write_block(records: np.ndarray)`` and
``close(stop_reason: str, summary: dict)`` (optionally ``open()``, called at start so
that a bad path fails before the run): :class:`hil.recording.RunWriter` for MCAP, or
:class:`RawRecordWriter` here (raw records, readable up to the last one after a crash).
"""

from __future__ import annotations

import json
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hil.errors import RecordingError, UsageError
from hil.outputs import create_exclusive
from hil.runtime.handoff import ShmRing

STOP_PARENT_DIED = "control process died"


class RecordWriter(Protocol):
    def write_block(self, records: np.ndarray) -> None: ...

    def close(self, stop_reason: str, summary: dict) -> None: ...


@dataclass(frozen=True)
class RecorderReport:
    """What the recorder process did: records written, ring drops, and any error."""

    records_written: int
    dropped: int
    error: str | None
    exitcode: int | None


class _Channel:
    """Length-prefixed pickles over a pair of pipe file descriptors (parent <-> recorder)."""

    def __init__(self, rfd: int, wfd: int) -> None:
        self.rfd = rfd
        self.wfd = wfd
        self._buf = bytearray()

    def send(self, obj: Any) -> None:
        data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        view = memoryview(struct.pack("<I", len(data)) + data)
        while view:
            n = os.write(self.wfd, view)
            view = view[n:]

    def _complete(self) -> bool:
        return len(self._buf) >= 4 and len(self._buf) >= 4 + struct.unpack_from(
            "<I", self._buf)[0]

    def poll(self, timeout_s: float) -> bool:
        """True once a whole message is waiting; raises EOFError if the other end closed."""
        deadline = time.monotonic() + timeout_s
        while not self._complete():
            left = deadline - time.monotonic()
            if not select.select([self.rfd], [], [], max(left, 0.0))[0]:
                return False
            chunk = os.read(self.rfd, 1 << 16)
            if not chunk:
                raise EOFError("the other end of the recorder pipe closed")
            self._buf += chunk
        return True

    def recv(self, timeout_s: float | None = None) -> Any:
        while not self.poll(3600.0 if timeout_s is None else timeout_s):
            if timeout_s is not None:
                raise TimeoutError
        n = struct.unpack_from("<I", self._buf)[0]
        obj = pickle.loads(bytes(self._buf[4:4 + n]))
        del self._buf[:4 + n]
        return obj


def _drain(ring: ShmRing, writer: Any, max_block: int) -> int:
    n = 0
    while len(block := ring.read_block(max_block)):
        ring.beat()
        writer.write_block(block)
        n += len(block)
    return n


def _child_main() -> None:
    """Entry of the recorder process (``python -I -c``; see RecorderProcess.start)."""
    # Ctrl-C goes to the whole process group; the loop process decides when to stop and
    # this process must stay alive to drain the ring.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Messages go on the original stdout; anything a writer prints goes to stderr.
    chan = _Channel(0, os.dup(1))
    os.dup2(2, 1)
    written = 0
    ring = None
    writer: Any = None
    try:
        _, sys_path, spec, writer_bytes, poll_s, max_block, cpus = chan.recv(60.0)
        # The loop process's import path (writers defined in tests or scripts), appended
        # after the interpreter's own: nothing there can shadow the standard library or
        # an installed package, and the current directory ('') is never added.
        for entry in sys_path:
            if entry and entry not in sys.path:
                sys.path.append(entry)
        if cpus:
            try:
                os.sched_setaffinity(0, set(cpus))
            except OSError:
                pass  # affinity is a preference here, not a requirement
        writer = pickle.loads(writer_bytes)
        ring = ShmRing.attach(spec, track=False)
        opener = getattr(writer, "open", None)
        if callable(opener):
            opener()
        chan.send(("ready",))
        parent = os.getppid()
        while True:
            ring.beat()
            block = ring.read_block(max_block)
            if len(block):
                writer.write_block(block)
                written += len(block)
                continue
            try:
                msg = chan.recv() if chan.poll(poll_s) else None
            except EOFError:  # the control process is gone (its end of the pipe closed)
                msg = ("died",)
            if msg is None and os.getppid() != parent:
                msg = ("died",)
            if msg is None:
                continue
            written += _drain(ring, writer, max_block)
            if msg[0] == "close":
                summary = dict(msg[2] or {})
                summary.setdefault("records_written", written)
                summary.setdefault("dropped", ring.dropped)
                writer.close(msg[1], summary)
                chan.send(("done", written))
            else:
                writer.close(STOP_PARENT_DIED, {"records_written": written,
                                                "dropped": ring.dropped})
                ring.owner = True   # its creator is gone: nobody else removes the ring
                ring.unlink()
                ring = None
            return
    except BaseException as exc:  # report to the loop process, then leave
        text = f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
        try:
            chan.send(("error", text, written))
        except OSError:
            pass
        if writer is not None:
            try:
                writer.close(f"recorder error: {type(exc).__name__}: {exc}",
                             {"records_written": written})
            except Exception:
                pass
    finally:
        if ring is not None:
            ring.close()


def _child_cmd() -> str:
    """The recorder's ``-c`` program: this package's root at the END of the path (an
    uninstalled checkout), nothing of the current directory, then the entry point."""
    root = str(Path(__file__).resolve().parents[2])
    return (f"import sys; sys.path.append({root!r}); "
            "from hil.runtime.recorder import _child_main; _child_main()")


class RecorderProcess:
    """Run a writer in its own process, fed from ``ring``; see the module docstring.

    Parameters
    ----------
    ring:
        The ring the loop pushes into (this process created it).
    writer:
        Picklable writer object, not yet opened (it is used in the child only).
    poll_s:
        How long the recorder sleeps when the ring is empty.
    cpus:
        CPUs the recorder runs on (e.g. those the loop is not pinned to); None = any.
    stall_s:
        :meth:`health` reports the recorder lost when its heartbeat (bumped every pass
        of its loop, at least every ``poll_s``) has not moved for this long: a stopped
        (SIGSTOP) or starved process. Below the ring's length, so nothing is dropped
        before the loop knows.
    close_stall_s:
        The same limit while it drains and closes the file at the end.
    """

    def __init__(self, ring: ShmRing, writer: RecordWriter, *, poll_s: float = 0.002,
                 max_block_records: int | None = None,
                 cpus: tuple[int, ...] | list[int] | None = None,
                 stall_s: float = 1.5, close_stall_s: float = 10.0) -> None:
        if not poll_s > 0:
            raise UsageError(f"poll_s must be > 0, got {poll_s!r}")
        if not (stall_s > poll_s and close_stall_s > poll_s):
            raise UsageError(f"stall_s and close_stall_s must be > poll_s, got {stall_s!r}, "
                             f"{close_stall_s!r}")
        self.stall_s = float(stall_s)
        self.close_stall_s = float(close_stall_s)
        self._hb = -1
        self._hb_t = 0.0
        self._lost: str | None = None     # why health() declared the recorder lost
        self._early: tuple | None = None  # an error message the recorder sent before close
        self.ring = ring
        self.writer = writer
        self.poll_s = float(poll_s)
        self.max_block = int(max_block_records or max(1, ring.capacity // 2))
        self.cpus = tuple(cpus) if cpus else None
        self._chan: _Channel | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._report: RecorderReport | None = None

    def start(self, timeout_s: float = 60.0) -> RecorderProcess:
        """Start the process and wait until the writer is open (errors surface here)."""
        if self._proc is not None:
            raise UsageError("recorder process already started")
        try:
            writer_bytes = pickle.dumps(self.writer, protocol=pickle.HIGHEST_PROTOCOL)
        except RecordingError:
            raise
        except Exception as exc:
            raise RecordingError(f"the recorder's writer cannot be sent to its process: "
                                 f"{type(exc).__name__}: {exc}") from None
        # A fresh interpreter (not multiprocessing's spawn): it never re-runs the caller's
        # __main__, so a script without a main guard cannot open the bus a second time.
        # -I (isolated): no current directory or script directory on the path, no
        # PYTHON* variables, no user site: a struct.py where the user stands is never run.
        self._proc = subprocess.Popen([sys.executable, "-I", "-c", _child_cmd()],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      close_fds=True)
        self._chan = _Channel(self._proc.stdout.fileno(), self._proc.stdin.fileno())
        try:
            self._chan.send(("init", list(sys.path), self.ring.spec, writer_bytes, self.poll_s,
                             self.max_block, self.cpus))
            msg = self._chan.recv(timeout_s)
        except TimeoutError:
            self._kill()
            raise RecordingError(f"recorder process did not start within {timeout_s:g} s") \
                from None
        except (EOFError, OSError):
            code = self._proc.wait(5.0)
            raise RecordingError(f"recorder process died at start (exit code {code})") \
                from None
        if msg[0] == "error":
            self._proc.wait(5.0)
            raise RecordingError("recorder could not start: " + msg[1].splitlines()[0])
        self._hb, self._hb_t = self.ring.heartbeat, time.monotonic()
        return self

    def health(self) -> str | None:
        """None while the recorder runs and makes progress, else one line saying why not.

        Cheap (one ``waitpid`` and a header read): the control loop calls it every few
        ticks. Once it has said the recorder is lost it keeps saying so.
        """
        if self._lost is not None or self._proc is None:
            return self._lost
        code = self._proc.poll()
        if code is not None:
            why = f"recorder process {exit_text(code)}"
            try:  # the recorder says what failed (e.g. a full disk) before it leaves
                if self._chan is not None and self._chan.poll(0.0):
                    msg = self._chan.recv(0.0)
                    if msg[0] == "error":
                        self._early = msg
                        why = f"recorder failed: {msg[1].splitlines()[0]}"
            except (EOFError, OSError, TimeoutError):
                pass
            self._lost = why
            return why
        now = time.monotonic()
        hb = self.ring.heartbeat
        if hb != self._hb:
            self._hb, self._hb_t = hb, now
        elif now - self._hb_t > self.stall_s:
            self._lost = (f"recorder process made no progress for {now - self._hb_t:.1f} s "
                          f"(stopped or starved; limit {self.stall_s:g} s)")
        return self._lost

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def close(self, stop_reason: str, summary: dict | None = None,
              timeout_s: float = 60.0) -> RecorderReport:
        """Mark the ring closed, let the recorder drain it and close the writer.

        Idempotent: a second call returns the first report. Never raises for a recorder
        failure; the report's ``error`` says what went wrong.
        """
        if self._report is not None:
            return self._report
        self.ring.close_producer()
        written = 0
        error: str | None = None
        proc, chan = self._proc, self._chan
        if proc is None or chan is None:
            error = "recorder process was never started"
        elif self._lost is not None and self._early is None and proc.poll() is None:
            # declared stalled during the run: waiting would only add the stall again
            self._kill()
            error = self._lost + "; killed"
        else:
            try:
                if self._early is not None:
                    msg = self._early
                else:
                    chan.send(("close", str(stop_reason), _plain(summary or {})))
                    msg = self._await_close(chan, proc, timeout_s)
                if msg[0] == "done":
                    written = int(msg[1])
                else:
                    error = msg[1].splitlines()[0]
                    written = int(msg[2])
            except TimeoutError as exc:
                error = str(exc) or f"recorder did not finish within {timeout_s:g} s"
            except (EOFError, OSError):
                error = (f"recorder process {exit_text(proc.wait(5.0))} before closing "
                         "the recording")
            try:
                proc.wait(timeout_s if error is None else 2.0)
            except subprocess.TimeoutExpired:
                self._kill()
            for fh in (proc.stdin, proc.stdout):
                if fh is not None:
                    fh.close()
        self._report = RecorderReport(written, self.ring.dropped, error,
                                      None if proc is None else proc.returncode)
        return self._report

    def _await_close(self, chan: _Channel, proc: subprocess.Popen, timeout_s: float) -> Any:
        """The recorder's answer to "close"; TimeoutError if it stalls (no heartbeat for
        ``close_stall_s``) or takes longer than ``timeout_s`` in all."""
        t0 = last_t = time.monotonic()
        last_hb = self.ring.heartbeat
        while not chan.poll(0.05):
            now = time.monotonic()
            hb = self.ring.heartbeat
            if hb != last_hb:
                last_hb, last_t = hb, now
            if now - last_t > self.close_stall_s or now - t0 > timeout_s:
                raise TimeoutError(f"recorder made no progress for {now - last_t:.1f} s while "
                                   "closing the recording")
        return chan.recv(0.0)

    def _kill(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()  # this process's own child, by its handle
            self._proc.wait(5.0)

    def __enter__(self) -> RecorderProcess:
        if self._proc is None:
            self.start()
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if self._report is None:
            reason = "normal" if exc_type is None else f"exception: {exc_type.__name__}"
            self.close(reason, {})


def exit_text(code: int) -> str:
    """``"killed by SIGKILL"`` or ``"exited with code 1"`` for a Popen return code."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with code {code}"


def _plain(obj: Any) -> Any:
    """Summary values the pipe and a JSON writer both take: numpy scalars to Python."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj


# -- a raw writer: records as they are, readable to the last one after a crash ----------

_RAW_MAGIC = "hil-raw-records-1"


class RawRecordWriter:
    """Append records to a raw file: one JSON header line, then the packed records.

    Every block is written with one ``os.write`` (unbuffered), so after a SIGKILL the
    file is readable up to the last whole record. ``close`` writes the stop reason and
    summary to ``<path>.stop.json``. Read back with :func:`read_raw_records`.
    """

    def __init__(self, path: str | os.PathLike, *, force: bool = False) -> None:
        self.path = Path(path)
        self.force = force
        if self.path.exists() and not force:
            raise RecordingError(f"{self.path} already exists; pass force=True to overwrite it")
        self._fd: int | None = None
        self._dtype: np.dtype | None = None
        self.n_records = 0

    def __getstate__(self) -> dict:
        if self._fd is not None:
            raise RecordingError("an open RawRecordWriter cannot be moved to another process")
        return self.__dict__.copy()

    @property
    def stop_path(self) -> Path:
        return self.path.with_name(self.path.name + ".stop.json")

    def open(self) -> None:
        if self._fd is not None:
            return
        try:
            self._fd = create_exclusive(self.path, force=self.force)
        except FileExistsError:
            raise RecordingError(f"{self.path} already exists") from None
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create: {exc.strerror}") from None

    def write_block(self, records: np.ndarray) -> None:
        self.open()
        if self._dtype is None:
            self._dtype = records.dtype
            header = {"format": _RAW_MAGIC, "dtype": [list(d) for d in records.dtype.descr]}
            os.write(self._fd, (json.dumps(header) + "\n").encode())
        elif records.dtype != self._dtype:
            raise UsageError(f"records dtype changed from {self._dtype} to {records.dtype}")
        os.write(self._fd, np.ascontiguousarray(records).tobytes())
        self.n_records += len(records)

    def close(self, stop_reason: str, summary: dict | None = None) -> None:
        if self._fd is None:
            self.open()
        os.fsync(self._fd)
        os.close(self._fd)
        self._fd = -1  # closed; not None so it is not reopened
        stop = {"stop_reason": stop_reason, "summary": _plain(summary or {}),
                "n_records": self.n_records}
        fd = create_exclusive(self.stop_path, force=True)
        with os.fdopen(fd, "w") as fh:
            fh.write(json.dumps(stop, indent=1) + "\n")


def read_raw_records(path: str | os.PathLike) -> tuple[np.ndarray, dict | None]:
    """Records of a :class:`RawRecordWriter` file and its stop record (None if missing).

    A torn last record (the writer was killed mid-write) is left out.
    """
    p = Path(path)
    raw = p.read_bytes()
    nl = raw.find(b"\n")
    if nl < 0:
        if not raw:
            return np.empty(0, dtype=[("empty", "u1")]), _read_stop(p)
        raise RecordingError(f"{p}: no header line (not a raw record file?)")
    try:
        header = json.loads(raw[:nl])
    except json.JSONDecodeError:
        raise RecordingError(f"{p}: header is not JSON (not a raw record file?)") from None
    if header.get("format") != _RAW_MAGIC:
        raise RecordingError(f"{p}: format {header.get('format')!r}, expected {_RAW_MAGIC!r}")
    dtype = np.dtype([tuple(d) for d in header["dtype"]])
    body = raw[nl + 1:]
    n = len(body) // dtype.itemsize
    records = np.frombuffer(body[: n * dtype.itemsize], dtype=dtype).copy()
    return records, _read_stop(p)


def _read_stop(p: Path) -> dict | None:
    sp = p.with_name(p.name + ".stop.json")
    return json.loads(sp.read_text()) if sp.exists() else None

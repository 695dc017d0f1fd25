"""The live view of a recording: a Foxglove WebSocket server beside the MCAP file.

:class:`LiveServer` is started by the :class:`~hil.recording.RunWriter` that writes the
file, in the process that writes it (the recorder process over a link, never the control
loop), and carries exactly what goes into the file: the same topics, the same
``jsonschema`` schemas, the same JSON bytes, the same log times. Foxglove (Open
connection -> Foxglove WebSocket -> ``ws://127.0.0.1:8765``) then shows the run as it
happens. Built on foxglove-sdk (its server runs in native threads: publishing a message
costs about 0.4 us of this process's time and never waits for a client).

What a client sees, per topic (``block_s`` = 0.05 s, ``plot_rate_hz`` = 1000 Hz by
default):

- ``/hil/meta``: the file's metadata message, at the start and again every
  ``meta_period_s`` (1 s; live only: a client that connects late still gets it);
- ``/hil/samples``: one columnar block per ``block_s`` of samples (20 Hz), plus a
  short block at each flush;
- ``/hil/plot``: one sample every ``plot_every`` samples (at most ``plot_rate_hz``);
- ``/hil/stop``: once, at the end.

Rates are of sample time: over a link, wall-clock time too; on the in-process simulated
bench (which runs as fast as it can), pass ``--pace`` to see it at wall-clock speed.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

from hil.errors import UsageError

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765


@dataclass(frozen=True)
class LiveConfig:
    """Where to serve (picklable: the writer may be built in one process, opened in another)."""

    port: int = DEFAULT_PORT
    host: str = "127.0.0.1"
    meta_period_s: float = 1.0
    linger_s: float = 0.5   # keep serving this long after the stop message

    def check(self) -> LiveConfig:
        if not 0 <= self.port <= 65535:
            raise UsageError(f"--live-port must be 0..65535, got {self.port}")
        if self.host not in ("127.0.0.1", "localhost", "::1"):
            raise UsageError(f"the live view serves on the loopback interface only, not "
                             f"{self.host!r}")
        return self


class LiveServer:
    """One Foxglove WebSocket server with the recording's channels."""

    def __init__(self, cfg: LiveConfig, name: str = "hil-gripper"):
        try:
            import foxglove
        except ImportError as exc:  # a dependency of the project; a broken install says so
            raise UsageError(f"--live needs foxglove-sdk: {exc}") from None
        self._fg = foxglove
        self.cfg = cfg
        self.ctx = foxglove.Context()
        try:
            self.server = foxglove.start_server(context=self.ctx, host=cfg.host, port=cfg.port,
                                                name=name)
        except Exception as exc:  # the SDK raises its own error types (e.g. port in use)
            raise UsageError(f"--live: cannot serve on {cfg.host}:{cfg.port}: {exc}") from None
        self.port = self.server.port
        self._channels: dict[str, object] = {}
        self._meta: tuple[bytes, int] | None = None
        self._next_meta = 0.0
        log.info("live view: ws://%s:%d (Foxglove WebSocket)", cfg.host, self.port)

    @property
    def url(self) -> str:
        return f"ws://{self.cfg.host}:{self.port}"

    def add_channel(self, topic: str, schema_name: str, schema: bytes) -> None:
        fg = self._fg
        self._channels[topic] = fg.Channel(
            topic, schema=fg.Schema(name=schema_name, encoding="jsonschema", data=schema),
            message_encoding="json", context=self.ctx)

    def publish(self, topic: str, data: bytes, log_time_ns: int) -> None:
        self._channels[topic].log(data, log_time=log_time_ns)
        if self._meta is not None and time.monotonic() >= self._next_meta:
            self._send_meta()

    def set_meta(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """The metadata message, sent now and again every ``meta_period_s``."""
        self._meta_topic = topic
        self._meta = (data, log_time_ns)
        self._send_meta()

    def _send_meta(self) -> None:
        data, t = self._meta  # type: ignore[misc]
        self._channels[self._meta_topic].log(data, log_time=t)
        self._next_meta = time.monotonic() + self.cfg.meta_period_s

    def close(self) -> None:
        """Serve ``linger_s`` more (clients get the stop message), then stop."""
        if self.server is None:
            return
        time.sleep(self.cfg.linger_s)
        try:
            self.server.stop()
        finally:
            self.server = None

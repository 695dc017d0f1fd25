"""A simulated socketcand daemon served from its own thread, for tests: python-can's
client blocks in its handshake, so the test cannot pump the server itself. The frames
the daemon hands to the amplifier collect in ``frames``; frames put on ``to_write`` are
written from the serving thread, as the amplifier's would be."""

from __future__ import annotations

import queue
import threading
import time

from hil.sim.socketcand_server import SocketcandServer


class SocketcandPump:
    def __init__(self, server: SocketcandServer) -> None:
        self.server = server
        self.frames: list = []
        self.to_write: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.frames.extend(self.server.read_frames())
            while not self.to_write.empty():
                self.server.write_frame(*self.to_write.get())
            self.server.wait(0.002)

    def until(self, cond, what, wait_s=5.0):
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            if cond():
                return
            time.sleep(0.005)
        raise AssertionError(what)

    def stop(self) -> None:
        self._stop.set()
        self._t.join(5)

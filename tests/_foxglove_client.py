"""A Foxglove WebSocket client (subprotocol foxglove.sdk.v1, what foxglove-sdk 0.30
serves; the older foxglove.websocket.v1 is offered too: same messages) over the websockets
package: connect (retrying until the server is up), subscribe to every advertised
channel, collect messages until ``/hil/stop`` arrives or the server goes away."""

from __future__ import annotations

import asyncio
import json
import struct
import time
from dataclasses import dataclass, field

import websockets

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01  # binary opcode: u8 op, u32 subscription id, u64 log time, payload


@dataclass
class Received:
    channels: dict[str, dict] = field(default_factory=dict)   # topic -> advertised channel
    messages: dict[str, list[tuple[float, int, bytes]]] = field(default_factory=dict)
    server_info: dict = field(default_factory=dict)

    def json(self, topic: str) -> list[dict]:
        return [json.loads(p) for _, _, p in self.messages.get(topic, [])]

    def wall_rate_hz(self, topic: str, skip_s: float = 0.0) -> float:
        """Messages per second of wall clock over the middle of the stream."""
        ts = [t for t, _, _ in self.messages.get(topic, [])]
        ts = [t for t in ts if t >= ts[0] + skip_s] if ts else ts
        return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 and ts[-1] > ts[0] else 0.0

    def log_rate_hz(self, topic: str) -> float:
        """Messages per second of their log time (the samples' own time)."""
        ts = [lt for _, lt, _ in self.messages.get(topic, [])]
        return (len(ts) - 1) / ((ts[-1] - ts[0]) * 1e-9) if len(ts) > 1 and ts[-1] > ts[0] else 0.0


async def _collect(url: str, connect_timeout_s: float, timeout_s: float) -> Received:
    out = Received()
    deadline = time.monotonic() + connect_timeout_s
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.05)
    subs: dict[int, str] = {}
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end:
            try:
                m = await asyncio.wait_for(ws.recv(), max(end - time.monotonic(), 0.01))
            except (TimeoutError, websockets.ConnectionClosed):
                break
            now = time.monotonic()
            if isinstance(m, str):
                d = json.loads(m)
                if d["op"] == "serverInfo":
                    out.server_info = d
                elif d["op"] == "advertise":
                    req = []
                    for ch in d["channels"]:
                        sid = len(subs) + 1
                        subs[sid] = ch["topic"]
                        out.channels[ch["topic"]] = ch
                        req.append({"id": sid, "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": req}))
                continue
            if m[0] != MESSAGE_DATA:
                continue
            sid, log_time = struct.unpack_from("<IQ", m, 1)
            topic = subs[sid]
            out.messages.setdefault(topic, []).append((now, log_time, bytes(m[13:])))
            if topic == "/hil/stop":
                break
    finally:
        await ws.close()
    return out


def collect(url: str, *, connect_timeout_s: float = 60.0, timeout_s: float = 60.0) -> Received:
    return asyncio.run(_collect(url, connect_timeout_s, timeout_s))

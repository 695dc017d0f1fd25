"""What ``hil monitor`` shows: every frame on a CAN bus decoded by the wire protocol, per
message and node, and each amplifier's state as its frames tell it.

:class:`BusMonitor` is the model (no terminal, no I/O: feed it frames, ask for a
:meth:`~BusMonitor.snapshot`); tools/monitor.py draws the snapshot with rich. Frames that
are not ours (another protocol on the same bus, an extended id, a bad payload) are
counted by reason and shown raw, never dropped silently.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

from firmware_protocol.can_ids import CanFrameCounter
from firmware_protocol.enums import DeviceState, FaultCode, MessageType, StatusBits
from firmware_protocol.messages import MESSAGES


@dataclass
class Row:
    """One (message, node) seen on the bus."""

    arbitration_id: int
    name: str
    node: int
    direction: str
    count: int = 0
    first_t_s: float = 0.0
    last_t_s: float = 0.0
    rate_hz: float = 0.0
    fields: dict[str, Any] = field(default_factory=dict)
    _count_at: tuple[float, int] = (0.0, 0)


@dataclass
class NodeState:
    """An amplifier as its frames show it."""

    node: int
    state: str = "?"
    fault: str = "NONE"
    status: list[str] = field(default_factory=list)
    encoder_count: int | None = None
    torque_meas_nm: float | None = None
    uptime_s: float | None = None
    identity: str = ""
    last_fault_report: str = ""


def _fmt_value(v: Any) -> str:
    if isinstance(v, enum.Enum):  # IntEnum / IntFlag members: their names (0 flags: 0)
        return v.name or "0"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def format_fields(fields: dict[str, Any]) -> str:
    return " ".join(f"{k}={_fmt_value(v)}" for k, v in fields.items())


class BusMonitor:
    """Decodes and tallies frames; rates are frames per second over the last second (or
    more) between snapshots."""

    def __init__(self) -> None:
        self.rows: dict[int, Row] = {}
        self.nodes: dict[int, NodeState] = {}
        self.decoder = CanFrameCounter()
        self.frames = 0
        self.foreign: dict[int, tuple[int, bytes]] = {}  # id -> (count, last data)
        self.t0_s: float | None = None
        self.last_t_s = 0.0
        self.last: tuple[MessageType, int, dict[str, Any]] | None = None  # last decoded

    def feed(self, arbitration_id: int, data: bytes, t_s: float, *,
             is_extended_id: bool = False, is_remote: bool = False) -> None:
        if self.t0_s is None:
            self.t0_s = t_s
        self.last_t_s = t_s
        self.frames += 1
        self.last = None
        got = None if is_remote else self.decoder.accept(arbitration_id, bytes(data),
                                                         is_extended_id=is_extended_id)
        if got is None:
            if is_remote:
                self.decoder.rejected["remote"] += 1
            n, _ = self.foreign.get(arbitration_id, (0, b""))
            self.foreign[arbitration_id] = (n + 1, bytes(data))
            return
        mt, node, fields = got
        row = self.rows.get(arbitration_id)
        if row is None:
            row = self.rows[arbitration_id] = Row(arbitration_id, mt.name, node,
                                                  MESSAGES[mt].direction, first_t_s=t_s,
                                                  _count_at=(t_s, 0))
        row.count += 1
        row.last_t_s = t_s
        row.fields = fields
        self.last = (mt, node, fields)
        if node:
            self._node_update(mt, node, fields)

    def _node_update(self, mt: MessageType, node: int, f: dict[str, Any]) -> None:
        ns = self.nodes.get(node)
        if ns is None and mt in (MessageType.COMMAND, MessageType.STATE_CONTROL,
                                 MessageType.PARAM_READ, MessageType.PARAM_WRITE,
                                 MessageType.IDENTITY_REQUEST):
            return  # a host's frame says nothing about the device yet
        ns = self.nodes.setdefault(node, NodeState(node))
        if mt is MessageType.HEARTBEAT:
            ns.state = DeviceState(int(f["state"])).name
            code = int(f["fault_code"])
            ns.fault = FaultCode(code).name if code in FaultCode._value2member_map_ else str(code)
            ns.status = [b.name for b in StatusBits if int(f["status"]) & b]
            ns.uptime_s = int(f["uptime_ms"]) / 1e3
        elif mt is MessageType.TELEMETRY:
            ns.encoder_count = int(f["encoder_count"])
            ns.torque_meas_nm = float(f["torque_meas_nm"])
            ns.status = [b.name for b in StatusBits if int(f["status"]) & b]
        elif mt is MessageType.FAULT_REPORT:
            code = int(f["fault_code"])
            name = FaultCode(code).name if code in FaultCode._value2member_map_ else str(code)
            ns.last_fault_report = f"{name} (detail {int(f['detail'])})"
        elif mt is MessageType.IDENTITY:
            ns.identity = (f"vendor {int(f['vendor_id']):#06x} product {int(f['product_id']):#06x}"
                           f" firmware {f['firmware_major']}.{f['firmware_minor']} protocol "
                           f"{f['protocol_major']}.{f['protocol_minor']}")

    def snapshot(self, now_s: float | None = None) -> dict[str, Any]:
        """Plain data of everything seen; updates each row's rate since the last call."""
        now = self.last_t_s if now_s is None else now_s
        for row in self.rows.values():
            t_prev, n_prev = row._count_at
            dt = now - t_prev
            if dt >= 1.0:  # a one-second window: a 10 Hz heartbeat reads 10, not 8 or 12
                row.rate_hz = (row.count - n_prev) / dt
                row._count_at = (now, row.count)
        return {
            "elapsed_s": (now - self.t0_s) if self.t0_s is not None else 0.0,
            "frames": self.frames,
            "rows": [
                {"id": r.arbitration_id, "message": r.name, "node": r.node,
                 "direction": r.direction, "count": r.count, "rate_hz": r.rate_hz,
                 "fields": format_fields(r.fields)}
                for r in sorted(self.rows.values(), key=lambda r: r.arbitration_id)
            ],
            "nodes": [vars(n).copy() for n in sorted(self.nodes.values(), key=lambda n: n.node)],
            "rejected": dict(self.decoder.rejected),
            "foreign": {i: {"count": n, "data": d.hex()} for i, (n, d) in
                        sorted(self.foreign.items())},
        }


# ----------------------------------------------------------------- live view

CAN_TOPIC_PREFIX = "/hil/can/"
TOPIC_MONITOR = "/hil/monitor"


def live_schemas() -> dict[str, tuple[str, bytes]]:
    """Topic -> (schema name, jsonschema bytes) of the monitor's live view: one topic per
    message type (its fields as the protocol defines them, units in the descriptions),
    and ``/hil/monitor`` (each node's state, at the screen's refresh rate)."""
    import json

    out: dict[str, tuple[str, bytes]] = {}
    for mt, spec in MESSAGES.items():
        props: dict[str, Any] = {"node": {"type": "integer", "description": "node id"}}
        for f in spec.fields():
            kind = "number" if f.kind == "scaled" else "integer"
            desc = f.doc + (f" (unit: {f.unit})" if f.unit else "")
            props[f.field_name] = {"type": kind, "description": desc}
        if spec.has_param_value:
            props["value"] = {"type": "number",
                              "description": "parameter value; unit per param_id (PARAMS)"}
        schema = {"title": f"hil.can.{mt.name}", "type": "object", "description": spec.doc,
                  "properties": props}
        out[CAN_TOPIC_PREFIX + mt.name] = (schema["title"], json.dumps(schema).encode())
    node_schema = {"title": "hil.MonitorNodes", "type": "object",
                   "properties": {"nodes": {"type": "array", "items": {"type": "object"}},
                                  "frames": {"type": "integer"}}}
    out[TOPIC_MONITOR] = (node_schema["title"], json.dumps(node_schema).encode())
    return out


def frame_message(node: int, fields: dict[str, Any]) -> bytes:
    """One decoded frame as the JSON its live topic carries (enums and flags as numbers)."""
    import json

    return json.dumps({"node": node, **{k: (int(v) if isinstance(v, enum.Enum) else v)
                                        for k, v in fields.items()}}).encode()

"""DBC export, generated with cantools from the construct definitions (never hand written).

What the DBC says beyond the field layout:

* every flags field (``status``, ``flags``) as one 1-bit signal per bit, named
  ``<field>_<flag>`` (``status_enabled``, ``status_fault``, ...) or ``<field>_bit<n>`` for a
  bit this version does not name, so a DBC tool shows each status bit by name;
* ``GenMsgCycleTime`` of the cyclic messages (``MessageSpec.cycle_time_ms``);
* the parameter value multiplexed by ``param_id``: one signal per known parameter and a
  default, ``value_raw`` (the raw int32), for every other id, so an id a newer minor
  version adds still decodes.

The shipped ``firmware_protocol/hil_gripper.dbc`` holds the ids of node 1; ``hil protocol
dbc --node-id N`` writes the same database for another node. Regenerate the shipped file
with ``hil protocol dbc`` and check it with ``hil protocol dbc --check``.
"""

from __future__ import annotations

from pathlib import Path

import construct as c
from cantools.database.can import Database, Message, Node, Signal
from cantools.database.conversion import BaseConversion

from firmware_protocol.can_ids import can_id
from firmware_protocol.fields import Field
from firmware_protocol.messages import HOST_TO_DEVICE, MESSAGES, MessageSpec
from firmware_protocol.version import PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR

DBC_PATH = Path(__file__).with_name("hil_gripper.dbc")
DEFAULT_NODE_ID = 1
HOST_NODE = "HOST"
DEVICE_NODE = "AMPLIFIER"


def _signal(field: Field, start: int, **mux: object) -> Signal:
    scale = getattr(field, "scale", 1)
    choices = None
    if field.kind == "enum":
        choices = {int(m): m.name for m in field.enum}
    if field.kind == "modular":
        lo, hi = 0, field.modulus - 1
    else:
        lo, hi = field.value_min, field.value_max
    comment = field.doc
    if field.kind == "flags":
        comment += ": " + ", ".join(f"bit{m.value.bit_length() - 1}={m.name}" for m in field.flags)
    if field.kind == "modular":
        comment += f" (wraps modulo {field.modulus})"
    return Signal(
        name=field.field_name,
        start=start,
        length=field.bits,
        byte_order="little_endian",
        is_signed=field.signed,
        conversion=BaseConversion.factory(scale=scale, offset=0, choices=choices),
        minimum=lo,
        maximum=hi,
        unit=field.unit or None,
        comment=comment,
        **mux,
    )


def _flag_bits(field: Field, start: int) -> list[Signal]:
    """One 1-bit signal per bit of a flags field (unnamed bits too: nothing is lost)."""
    names = {m.value.bit_length() - 1: m.name for m in field.flags}
    out = []
    for bit in range(field.bits):
        flag = names.get(bit)
        label = flag.lower() if flag else f"bit{bit}"
        what = f"flag {flag}" if flag else "not defined by this protocol version (0)"
        out.append(Signal(name=f"{field.field_name}_{label}", start=start + bit, length=1,
                          byte_order="little_endian", is_signed=False,
                          conversion=BaseConversion.factory(scale=1, offset=0),
                          minimum=0, maximum=1, comment=f"{field.doc}, bit {bit}: {what}"))
    return out


def _signals(spec: MessageSpec) -> list[Signal]:
    signals: list[Signal] = []
    offset = 0
    switch_offset = None
    for sc in spec.struct.subcons:
        if isinstance(sc.subcon, c.Switch):
            switch_offset = offset
            offset += 4
            continue
        offset += sc.subcon.sizeof()
    for field, start in spec.leaves():
        if field.kind == "reserved":
            continue  # left zero by cantools' encoder (unused bits)
        if switch_offset is not None and start == switch_offset * 8:
            continue  # parameter values, added below as multiplexed signals
        if field.kind == "flags":
            signals.extend(_flag_bits(field, start))
            continue
        is_mux = spec.has_param_value and field.field_name == "param_id"
        signals.append(_signal(field, start, is_multiplexer=is_mux))
    if switch_offset is not None:
        switch = next(sc.subcon for sc in spec.struct.subcons if isinstance(sc.subcon, c.Switch))
        for pid, field in switch.cases.items():
            signals.append(
                _signal(
                    field, switch_offset * 8, multiplexer_ids=[pid], multiplexer_signal="param_id"
                )
            )
        # the default: every id the table does not define (param_id is one byte)
        others = [i for i in range(256) if i not in switch.cases]
        signals.append(_signal(switch.default, switch_offset * 8, multiplexer_ids=others,
                               multiplexer_signal="param_id"))
    return signals


def build_database(node_id: int = DEFAULT_NODE_ID) -> Database:
    """The cantools database of every message to or from ``node_id``."""
    messages = []
    for spec in MESSAGES.values():
        host_sends = spec.direction == HOST_TO_DEVICE
        messages.append(
            Message(
                frame_id=can_id(spec.type, node_id),
                name=spec.name,
                length=spec.size,
                signals=_signals(spec),
                comment=f"{spec.doc} {spec.timing}",
                senders=[HOST_NODE if host_sends else DEVICE_NODE],
                cycle_time=spec.cycle_time_ms,
            )
        )
    for m in messages:
        for s in m.signals:
            s.receivers.append(DEVICE_NODE if HOST_NODE in m.senders else HOST_NODE)
    return Database(
        messages=messages,
        nodes=[
            Node(HOST_NODE, comment="host running the HIL controller"),
            Node(DEVICE_NODE, comment=f"MDH-4018 amplifier, node id {node_id}"),
        ],
        version=f"hil-gripper protocol {PROTOCOL_VERSION_MAJOR}.{PROTOCOL_VERSION_MINOR}",
    )


def dbc_text(node_id: int = DEFAULT_NODE_ID) -> str:
    return build_database(node_id).as_dbc_string()


def write_dbc(path: Path = DBC_PATH, node_id: int = DEFAULT_NODE_ID) -> Path:
    # Bytes, not text: cantools writes CRLF line ends (the DBC convention); keep them as is.
    path.write_bytes(dbc_text(node_id).encode("utf-8"))
    return path


def dbc_is_current(path: Path = DBC_PATH, node_id: int = DEFAULT_NODE_ID) -> bool:
    """True if ``path`` holds what the definitions generate now (line ends aside, in case a
    checkout converted cantools' CRLF)."""
    if not path.exists():
        return False
    want = dbc_text(node_id).encode("utf-8").replace(b"\r\n", b"\n")
    return path.read_bytes().replace(b"\r\n", b"\n") == want

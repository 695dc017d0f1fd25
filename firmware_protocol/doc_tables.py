"""Markdown tables of docs/protocol.md, rendered from the definitions so the docs cannot
drift from the wire format. ``hil protocol docs`` rewrites the generated sections;
``--check`` (and a test) fail when they are stale."""

from __future__ import annotations

import re
from pathlib import Path

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import FAULT_MEANINGS, LATCHING_FAULTS, FaultCode
from firmware_protocol.fields import Field, format_limit
from firmware_protocol.link_budget import cyclic_budget
from firmware_protocol.messages import MESSAGES
from firmware_protocol.params import PARAMS
from firmware_protocol.serial_framing import frame_length

DOC_PATH = Path(__file__).resolve().parent.parent / "docs" / "protocol.md"
_SECTION = re.compile(
    r"(<!-- BEGIN GENERATED: (?P<name>[a-z_]+) -->\n)(?P<body>.*?)(<!-- END GENERATED -->)",
    re.S,
)


def _cell(text: str) -> str:
    """Text safe inside a Markdown table cell."""
    return text.replace("|", "\\|")


def _bits(start: int, n: int) -> str:
    if start % 8 == 0 and n % 8 == 0:
        first, last = start // 8, (start + n) // 8 - 1
        return f"byte {first}" if first == last else f"bytes {first}-{last}"
    return f"bits {start}-{start + n - 1}"


def _type(f: Field) -> str:
    return f"{'int' if f.signed else 'uint'}{f.bits}"


def _range(f: Field) -> str:
    if f.kind == "modular":
        return f"any (wraps mod {f.modulus})"
    if f.kind == "enum":
        names = ", ".join(f"{int(m)} {m.name}" for m in f.enum)
        return names + ("" if f.strict else "; others: newer minor")
    if f.kind == "reserved":
        return "0"
    unit = f" {f.unit}" if f.unit else ""
    return f"{format_limit(f.value_min)} .. {format_limit(f.value_max)}{unit}"


def messages_table() -> str:
    out = []
    for spec in MESSAGES.values():
        out.append(f"### {spec.name} (type 0x{int(spec.type):02X}, {spec.direction}, "
                   f"{spec.size} byte{'' if spec.size == 1 else 's'})\n")
        out.append(f"{spec.doc} **Timing:** {spec.timing}\n")
        out.append(f"CAN id for node n: `0x{can_id(spec.type, 1) - 1:03X} + n`"
                   + (" (node 0 = broadcast allowed)" if spec.broadcast_ok else "")
                   + f"; serial frame {frame_length(spec.size)} bytes.\n")
        rows = []
        for field, start in spec.leaves():
            if spec.has_param_value and start == 8 * (spec.size - 4):
                continue
            scale = getattr(field, "scale", None)
            rows.append(
                f"| {_bits(start, field.bits)} | `{field.field_name}` | {_type(field)} | "
                f"{field.unit or '-'} | {scale if scale else 1} | {_range(field)} | "
                f"{_cell(field.doc)} |"
            )
        if spec.has_param_value:
            rows.append(
                f"| bytes {spec.size - 4}-{spec.size - 1} | `value` | int32 | per parameter | "
                "per parameter | per parameter | see Parameters |"
            )
        if rows:
            out.append("| position | field | type | unit | scale | range | meaning |")
            out.append("| --- | --- | --- | --- | --- | --- | --- |")
            out.extend(rows)
        else:
            out.append("No payload (DLC 0).")
        out.append("")
    return "\n".join(out)


def params_table() -> str:
    rows = ["| id | name | unit | scale | range | default | access | meaning |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for p in PARAMS.values():
        rows.append(
            f"| 0x{int(p.id):02X} | `{p.name}` | {p.unit or '-'} | {p.scale or 1} | "
            f"{format_limit(p.lo)} .. {format_limit(p.hi)} | {format_limit(p.default)} | "
            f"{'read-only' if p.read_only else 'read/write'} | {_cell(p.doc)} |"
        )
    return "\n".join(rows) + "\n"


def faults_table() -> str:
    rows = ["| code | name | effect | meaning (and FAULT_REPORT detail) |",
            "| --- | --- | --- | --- |"]
    for code in FaultCode:
        effect = ("latches FAULT, torque off" if code in LATCHING_FAULTS
                  else "none" if code == FaultCode.NONE else "warning, state unchanged")
        rows.append(
            f"| {int(code)} | `{code.name}` | {effect} | {_cell(FAULT_MEANINGS[code])} |"
        )
    return "\n".join(rows) + "\n"


def budget_table() -> str:
    rows = ["| link | command / telemetry frame (worst case) | cycle (worst) | max rate worst "
            "/ nominal | 1 kHz | 2 kHz | 4 kHz | 10 kHz |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    links = [
        ("classic CAN 1 Mbit/s", "can", {"bitrate": 1e6}),
        ("classic CAN 500 kbit/s", "can", {"bitrate": 5e5}),
        ("CAN FD 1 / 5 Mbit/s", "canfd", {"bitrate": 1e6, "data_bitrate": 5e6}),
        ("CAN FD 1 / 8 Mbit/s", "canfd", {"bitrate": 1e6, "data_bitrate": 8e6}),
        ("UART 1 Mbaud", "uart", {"baud": 1e6}),
        ("UART 3 Mbaud", "uart", {"baud": 3e6}),
    ]
    for label, link, params in links:
        b = cyclic_budget(link, 1000, **params)
        cells = []
        for rate in (1000, 2000, 4000, 10000):
            u = cyclic_budget(link, rate, **params).utilisation
            cells.append(f"{u * 100:.0f}%" + ("" if u <= 1 else " (no)"))
        rows.append(
            f"| {label} | {b.command_frame_s * 1e6:.1f} / {b.telemetry_frame_s * 1e6:.1f} us | "
            f"{b.cycle_s * 1e6:.1f} us | {b.max_rate_hz:.0f} / {b.max_rate_nominal_hz:.0f} Hz | "
            + " | ".join(cells) + " |"
        )
    return "\n".join(rows) + "\n"


SECTIONS = {
    "messages": messages_table,
    "params": params_table,
    "faults": faults_table,
    "budget": budget_table,
}


def render(text: str) -> str:
    """``text`` with every generated section replaced by its current rendering."""

    def sub(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in SECTIONS:
            raise KeyError(f"unknown generated section {name!r} in {DOC_PATH}")
        return m.group(1) + SECTIONS[name]() + m.group(4)

    return _SECTION.sub(sub, text)


def docs_are_current(path: Path = DOC_PATH) -> bool:
    text = path.read_text(encoding="utf-8")
    return render(text) == text


def update_docs(path: Path = DOC_PATH) -> Path:
    path.write_text(render(path.read_text(encoding="utf-8")), encoding="utf-8")
    return path

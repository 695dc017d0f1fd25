"""Hypothesis strategies that draw valid field values for every protocol message, read from
the construct definitions themselves (so a new field is covered without editing tests)."""

from __future__ import annotations

from typing import Any

import construct as c
from hypothesis import strategies as st

from firmware_protocol.enums import MessageType
from firmware_protocol.fields import Field
from firmware_protocol.messages import MESSAGES


def field_values(f: Field) -> st.SearchStrategy[Any]:
    """Valid inputs of one field (modular counters: any int, the encoder wraps it)."""
    if f.kind == "modular":
        return st.integers(-(1 << 40), 1 << 40)
    if f.kind == "scaled":
        # Exact raw multiples and arbitrary floats inside the range.
        return st.one_of(
            st.integers(f.raw_min, f.raw_max).map(lambda r, s=f.scale: r * s),
            st.floats(f.value_min, f.value_max, allow_nan=False, allow_infinity=False),
        )
    if f.kind == "enum":
        if f.strict:
            return st.sampled_from(list(f.enum))
        return st.one_of(st.sampled_from(list(f.enum)), st.integers(f.raw_min, f.raw_max))
    return st.integers(f.raw_min, f.raw_max)


@st.composite
def message_fields(draw: st.DrawFn, mt: MessageType) -> dict[str, Any]:
    spec = MESSAGES[mt]
    out = {f.field_name: draw(field_values(f)) for f in spec.fields()}
    if spec.has_param_value:
        switch = next(sc.subcon for sc in spec.struct.subcons if isinstance(sc.subcon, c.Switch))
        case = switch.cases.get(int(out["param_id"]), switch.default)
        out["value"] = draw(field_values(case))
    return out


@st.composite
def any_message(draw: st.DrawFn) -> tuple[MessageType, dict[str, Any]]:
    mt = draw(st.sampled_from(list(MessageType)))
    return mt, draw(message_fields(mt))


def wire_value(f: Field, value: Any) -> Any:
    """What decoding returns for ``value`` (modular wrap, scaled rounding)."""
    if f.kind == "modular":
        return value % f.modulus
    if f.kind == "scaled":
        return round(value / f.scale) * f.scale
    return value

"""construct building blocks that carry each field's meaning (unit, scaling, range).

Every leaf field of a message is one of the :class:`Field` adapters below, wrapping a raw
little-endian integer (a construct ``FormatField`` or a ``BitsInteger`` inside a
:class:`BitWord`). The fast codec, the DBC export and the docs read their metadata, so the
construct definitions in :mod:`firmware_protocol.messages` stay the single source of truth.
"""

from __future__ import annotations

import math
import operator
import struct
from enum import IntEnum, IntFlag
from typing import Any

import construct as c

from firmware_protocol.errors import EncodeError, FrameError


def raw_shape(subcon: c.Construct) -> tuple[int, bool]:
    """(bits, signed) of a raw integer subcon."""
    if isinstance(subcon, c.FormatField):
        code = subcon.fmtstr[1]
        if code not in "bBhHiIlLqQ" or subcon.fmtstr[0] != "<":
            raise TypeError(f"only little-endian integer fields are allowed, not {subcon.fmtstr}")
        return 8 * struct.calcsize(subcon.fmtstr), code.islower()
    if isinstance(subcon, c.BitsInteger):
        return int(subcon.length), bool(subcon.signed)
    raise TypeError(f"unsupported raw field type {type(subcon).__name__}")


def format_limit(value: float) -> str:
    """A limit as a human reads it (6.5535, not 6.553499999999999)."""
    if isinstance(value, int):
        return str(value)
    text = repr(round(value, 12))
    return text[:-2] if text.endswith(".0") else text


class Field(c.Adapter):
    """A leaf field: raw integer on the wire, with a name, unit, raw range and meaning.

    ``message_name`` is filled in when the message is defined, for error texts.
    """

    kind = "int"

    def __init__(self, subcon: c.Construct, name: str, *, unit: str = "", doc: str = ""):
        super().__init__(subcon)
        self.field_name = name
        self.unit = unit
        self.doc = doc
        self.bits, self.signed = raw_shape(subcon)
        self.raw_min = -(1 << (self.bits - 1)) if self.signed else 0
        self.raw_max = (1 << (self.bits - 1)) - 1 if self.signed else (1 << self.bits) - 1
        self.message_name = "?"
        self.default: Any = None  # value used when the caller omits the field (None: required)

    @property
    def narrowed(self) -> bool:
        """The documented raw range is narrower than the raw width: decoders check it."""
        full_min = -(1 << (self.bits - 1)) if self.signed else 0
        full_max = (1 << (self.bits - 1)) - 1 if self.signed else (1 << self.bits) - 1
        return (self.raw_min, self.raw_max) != (full_min, full_max)

    # -- value limits in physical units (for DBC, docs and checks)
    @property
    def value_min(self) -> float:
        return self.raw_min

    @property
    def value_max(self) -> float:
        return self.raw_max

    def _unit_suffix(self) -> str:
        return f" {self.unit}" if self.unit else ""

    def range_error(self, value: Any) -> EncodeError:
        """cantools-style message naming field, message and the violated limit."""
        where = f'field "{self.field_name}" value'
        msg = f'in message "{self.message_name}", but got {value!r}.'
        try:
            low = value < self.value_min
        except TypeError:
            return EncodeError(f"Expected {where} to be a number {msg}")
        if value != value or (isinstance(value, float) and math.isinf(value)):
            return EncodeError(f"Expected {where} to be a finite number {msg}")
        if low:
            limit = f"greater than or equal to {format_limit(self.value_min)}{self._unit_suffix()}"
        else:
            limit = f"less than or equal to {format_limit(self.value_max)}{self._unit_suffix()}"
        return EncodeError(f"Expected {where} {limit} {msg}")

    def _as_int(self, obj: Any) -> int:
        if isinstance(obj, float) or isinstance(obj, str):
            raise EncodeError(
                f'Expected field "{self.field_name}" value to be an integer in message '
                f'"{self.message_name}", but got {obj!r}.'
            )
        try:
            return operator.index(obj)
        except TypeError:
            raise EncodeError(
                f'Expected field "{self.field_name}" value to be an integer in message '
                f'"{self.message_name}", but got {obj!r}.'
            ) from None

    def _encode(self, obj: Any, context: Any, path: Any) -> int:
        raw = self._as_int(obj)
        if not self.raw_min <= raw <= self.raw_max:
            raise self.range_error(obj)
        return raw

    def shown(self, raw: int) -> str:
        """A received raw value as the error text shows it."""
        return f"{raw}{self._unit_suffix()}"

    def received_range_error(self, raw: int) -> FrameError:
        """FrameError "range" for a received raw value outside the documented range: names
        the message, the field, the value and the range (what the encoder would accept)."""
        return FrameError(
            f'field "{self.field_name}" of message "{self.message_name}" holds '
            f"{self.shown(raw)}, outside its range {format_limit(self.value_min)} .. "
            f"{format_limit(self.value_max)}{self._unit_suffix()}",
            "range",
            field=self.field_name,
        )

    def _decode(self, obj: int, context: Any, path: Any) -> Any:
        # a decoder accepts exactly what the encoder can produce (a no-op for full-width fields)
        if not self.raw_min <= obj <= self.raw_max:
            raise self.received_range_error(obj)
        return obj


class IntField(Field):
    """A plain integer with an optional narrower range than its raw width."""

    def __init__(
        self,
        subcon: c.Construct,
        name: str,
        *,
        lo: int | None = None,
        hi: int | None = None,
        unit: str = "",
        doc: str = "",
    ):
        super().__init__(subcon, name, unit=unit, doc=doc)
        if lo is not None:
            self.raw_min = lo
        if hi is not None:
            self.raw_max = hi


class ScaledField(Field):
    """A physical quantity: ``value = raw * scale`` on decode, ``raw = round(value / scale)``
    (round half to even) on encode; the rounded raw value must lie in the raw range."""

    kind = "scaled"

    def __init__(
        self,
        subcon: c.Construct,
        name: str,
        *,
        scale: float,
        unit: str,
        raw_lo: int | None = None,
        raw_hi: int | None = None,
        doc: str = "",
    ):
        super().__init__(subcon, name, unit=unit, doc=doc)
        self.scale = scale
        if raw_lo is not None:
            self.raw_min = raw_lo
        if raw_hi is not None:
            self.raw_max = raw_hi

    @property
    def value_min(self) -> float:
        return round(self.raw_min * self.scale, 12)

    @property
    def value_max(self) -> float:
        return round(self.raw_max * self.scale, 12)

    def _encode(self, obj: Any, context: Any, path: Any) -> int:
        # The range is checked on the rounded raw value, so every decoded value (e.g.
        # 65535 * 1e-4 = 6.5535000000000005) encodes back to its own bytes.
        if isinstance(obj, str):
            raise self.range_error(obj)
        try:
            raw = round(obj / self.scale)
        except (TypeError, ValueError, OverflowError):
            raise self.range_error(obj) from None
        if not self.raw_min <= raw <= self.raw_max:
            raise self.range_error(obj)
        return raw

    def shown(self, raw: int) -> str:
        return f"{format_limit(raw * self.scale)}{self._unit_suffix()} (raw {raw})"

    def _decode(self, obj: int, context: Any, path: Any) -> float:
        if not self.raw_min <= obj <= self.raw_max:
            raise self.received_range_error(obj)
        return obj * self.scale


class ModularField(Field):
    """A free-running counter: any integer is wrapped to the raw width (modulus 2**bits)."""

    kind = "modular"

    @property
    def modulus(self) -> int:
        return 1 << self.bits

    def _decode(self, obj: int, context: Any, path: Any) -> int:
        return obj  # every raw value is a valid count

    def _encode(self, obj: Any, context: Any, path: Any) -> int:
        return self._as_int(obj) & (self.modulus - 1)


class EnumField(Field):
    """An enumeration. ``strict``: values outside the enum are refused both ways (a decoded
    unknown value raises FrameError "range"). Lenient: unknown values within the raw width pass
    as plain ints, so a host can read codes added by a newer minor version."""

    kind = "enum"

    def __init__(
        self,
        subcon: c.Construct,
        name: str,
        enum: type[IntEnum],
        *,
        strict: bool = True,
        doc: str = "",
    ):
        super().__init__(subcon, name, doc=doc)
        self.enum = enum
        self.strict = strict
        self.valid = frozenset(int(m) for m in enum)
        if strict:
            self.raw_min, self.raw_max = min(self.valid), max(self.valid)

    def _encode(self, obj: Any, context: Any, path: Any) -> int:
        if isinstance(obj, str):
            try:
                return int(self.enum[obj])
            except KeyError:
                raise EncodeError(
                    f'Expected field "{self.field_name}" value to be one of '
                    f'{", ".join(m.name for m in self.enum)} in message "{self.message_name}", '
                    f"but got {obj!r}."
                ) from None
        raw = self._as_int(obj)
        if self.strict and raw not in self.valid:
            raise EncodeError(
                f'Expected field "{self.field_name}" value to be one of '
                f'{", ".join(f"{m.name}={int(m)}" for m in self.enum)} in message '
                f'"{self.message_name}", but got {obj!r}.'
            )
        if not self.raw_min <= raw <= self.raw_max:
            raise self.range_error(obj)
        return raw

    def _decode(self, obj: int, context: Any, path: Any) -> Any:
        if obj in self.valid:
            return self.enum(obj)
        if self.strict:
            raise FrameError(
                f'field "{self.field_name}" of message "{self.message_name}" holds {obj}, '
                f"which is no {self.enum.__name__}",
                "range",
                field=self.field_name,
            )
        return obj


class FlagsField(Field):
    """A set of bits; unknown (reserved) bits are kept on decode so newer devices can add
    flags, but the encoder refuses values wider than the field."""

    kind = "flags"

    def __init__(self, subcon: c.Construct, name: str, flags: type[IntFlag], *, doc: str = ""):
        super().__init__(subcon, name, doc=doc)
        self.flags = flags
        self.default = 0

    def _decode(self, obj: int, context: Any, path: Any) -> Any:
        return self.flags(obj)


class ReservedField(Field):
    """Reserved bits: sent as zero; a nonzero value is refused (FrameError "reserved") so a
    later minor version can give them a meaning without being misread."""

    kind = "reserved"

    def __init__(self, subcon: c.Construct, name: str = "reserved"):
        super().__init__(subcon, name, doc="reserved, must be 0")
        self.default = 0
        self.raw_min = self.raw_max = 0

    def _decode(self, obj: int, context: Any, path: Any) -> int:
        if obj != 0:
            raise FrameError(
                f'reserved field "{self.field_name}" of message "{self.message_name}" is {obj}, '
                "not 0",
                "reserved",
                field=self.field_name,
            )
        return 0


class BitWord(c.Subconstruct):
    """Several fields packed into one little-endian integer of 1, 2, 4 or 8 bytes.

    ``fields`` are listed from the most significant bit down (construct's BitStruct order);
    the first field is thus the top bits, so a signed first field is sign-extended by an
    arithmetic shift of the whole (signed) word.
    """

    def __init__(self, *fields: c.Renamed):
        total = 0
        for f in fields:
            if not isinstance(f.subcon, Field) or not isinstance(f.subcon.subcon, c.BitsInteger):
                raise TypeError("BitWord takes named Field adapters over BitsInteger")
            total += f.subcon.bits
        if total not in (8, 16, 32, 64):
            raise TypeError(f"BitWord fields must fill 8, 16, 32 or 64 bits, not {total}")
        super().__init__(c.ByteSwapped(c.BitStruct(*fields)))
        self.fields = fields
        self.nbytes = total // 8

    def leaves(self) -> list[tuple[Field, int]]:
        """(field, lsb position within the word) for every field, MSB field first."""
        out = []
        pos = self.nbytes * 8
        for f in self.fields:
            pos -= f.subcon.bits
            out.append((f.subcon, pos))
        return out

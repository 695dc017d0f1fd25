"""Hot-path codec: ``struct``-based encoders and decoders generated at import time from the
construct definitions in :mod:`firmware_protocol.messages` (not a second spec).

For each fixed-layout message the generator reads the construct Struct field by field
(raw widths, bit positions, scales, ranges, moduli) and writes one specialised Python
function that does a single ``struct.Struct`` pack or unpack plus the minimum of integer
arithmetic. Values, ranges, rounding (round half to even of ``value / scale``) and the
decoded floats (``raw * scale``) are exactly those of the construct path; the tests prove
the two byte-identical. On any bad input the encoder falls back to the construct path, so
the EncodeError text is the same too.

Fast decoders return plain ints for enums and flags (no IntEnum construction: it costs
more than the whole decode) and skip nothing: strict enums, reserved fields and every field
whose documented range is narrower than its raw width are checked (a refused value is re-run
through construct, so the FrameError text is the same).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import construct as c

from firmware_protocol import messages as _messages
from firmware_protocol.enums import MessageType
from firmware_protocol.errors import EncodeError, FrameError
from firmware_protocol.fields import BitWord, Field

_FMT_BY_BYTES = {1: "B", 2: "H", 4: "I", 8: "Q"}


def _slow_encode(msg_type: MessageType, names: tuple[str, ...], args: tuple[Any, ...]) -> bytes:
    """Re-run a refused or unusual input through the construct path: it either raises the
    precise EncodeError or (e.g. an enum given by name) encodes it."""
    return _messages.encode(msg_type, **dict(zip(names, args, strict=True)))


def _slow_decode(msg_type: MessageType, payload: bytes) -> None:
    """A field out of its documented range: the construct path raises the FrameError naming
    message, field, value and range (the same text on both paths)."""
    _messages.decode(msg_type, payload)
    raise AssertionError(f"{msg_type!r}: fast decoder refused what construct accepts")


def _length_error(name: str, size: int, payload: Any) -> FrameError:
    try:
        got = len(payload)
    except TypeError:
        got = type(payload).__name__
    return FrameError(f'message "{name}" is {size} bytes, got {got}', "length")


class _Gen:
    """Builds the source of one message's encoder and decoder."""

    def __init__(self, spec: _messages.MessageSpec):
        self.spec = spec
        self.ns: dict[str, Any] = {
            "EncodeError": EncodeError,
            "FrameError": FrameError,
            "_slow": _slow_encode,
            "_slowdec": _slow_decode,
            "_lenerr": _length_error,
            "_mt": spec.type,
            "struct_error": struct.error,
        }
        self.fmt = "<"  # decode layout: every field, so reserved ones can be checked
        self.enc_fmt = "<"  # encode layout: reserved bytes as pad ("x")
        self.args: list[str] = []  # encoder parameters (non-reserved fields, definition order)
        self.defaults: dict[str, Any] = {}
        self.pre: list[str] = []  # encoder statements before the guard
        self.checks: list[str] = []  # encoder guard expressions (True = OK)
        self.pack_items: list[str] = []  # encoder: one expression per struct item
        self.unpack_vars: list[str] = []
        self.decode_stmts: list[str] = []
        self.results: list[str] = []
        self._n = 0

    def const(self, value: Any) -> str:
        self._n += 1
        name = f"_k{self._n}"
        self.ns[name] = value
        return name

    # -- encoder side ---------------------------------------------------------------------
    def enc_raw(self, f: Field) -> str:
        """Expression of the raw integer of field ``f`` (after its guard), or '0'."""
        a = f.field_name
        if f.kind == "reserved":
            return "0"
        self.args.append(a)
        if f.default is not None:
            self.defaults[a] = f.default
        if f.kind == "modular":
            return f"({a} & {f.modulus - 1})"
        if f.kind == "scaled":
            # Round first, check the raw integer (as the construct path does).
            var = f"_raw_{a}"
            self.pre.append(f"{var} = round({a} / {f.scale!r})")
            self.checks.append(f"{f.raw_min} <= {var} <= {f.raw_max}")
            return var
        if f.kind == "enum" and f.strict:
            self.checks.append(f"{a} in {self.const(f.valid)}")
            return a
        native = isinstance(f.subcon, c.FormatField) and (
            (f.raw_min, f.raw_max) == (-(1 << (f.bits - 1)), (1 << (f.bits - 1)) - 1)
            if f.signed
            else (f.raw_min, f.raw_max) == (0, (1 << f.bits) - 1)
        )
        if not native:  # struct.pack itself refuses values outside a native full range
            self.checks.append(f"{f.raw_min} <= {a} <= {f.raw_max}")
        return a

    # -- decoder side ---------------------------------------------------------------------
    def dec_value(self, f: Field, raw: str) -> None:
        """Append statements/results turning ``raw`` (an expression) into the field value."""
        if f.kind == "reserved":
            self.decode_stmts.append(
                f"if {raw} != 0: raise FrameError('reserved field of message "
                f"\"{self.spec.name}\" is not 0', 'reserved')"
            )
            return
        if f.kind in ("scaled", "int") and f.narrowed:
            var = f"_v_{f.field_name}"
            self.decode_stmts.append(f"{var} = {raw}")
            self.decode_stmts.append(
                f"if not {f.raw_min} <= {var} <= {f.raw_max}: _slowdec(_mt, payload)"
            )
            raw = var
        if f.kind == "scaled":
            self.results.append(f"{raw} * {f.scale!r}")
            return
        if f.kind == "enum" and f.strict:
            var = f"_v_{f.field_name}"
            self.decode_stmts.append(f"{var} = {raw}")
            self.decode_stmts.append(
                f"if {var} not in {self.const(f.valid)}: raise FrameError("
                f"'field \"{f.field_name}\" of message \"{self.spec.name}\" holds %d, which is "
                f"no {f.enum.__name__}' % {var}, 'range')"
            )
            self.results.append(var)
            return
        self.results.append(raw)

    def add_plain(self, f: Field) -> None:
        self.fmt += f.subcon.fmtstr[1]
        if f.kind == "reserved":
            self.enc_fmt += "x" * (f.bits // 8)  # struct writes the zero bytes itself
        else:
            self.enc_fmt += f.subcon.fmtstr[1]
            self.pack_items.append(self.enc_raw(f))
        var = f"_r{len(self.unpack_vars)}"
        self.unpack_vars.append(var)
        self.dec_value(f, var)

    def add_word(self, word: BitWord) -> None:
        leaves = word.leaves()  # MSB first
        top_signed = leaves[0][0].signed
        code = _FMT_BY_BYTES[word.nbytes]
        self.fmt += code.lower() if top_signed else code
        self.enc_fmt += code.lower() if top_signed else code
        parts = []
        for i, (f, pos) in enumerate(leaves):
            raw = self.enc_raw(f)
            if raw == "0":
                continue
            mask = (1 << f.bits) - 1
            if f.signed and i > 0:
                raw = f"({raw} & {mask})"
            parts.append(f"({raw} << {pos})" if pos else raw)
        self.pack_items.append(" | ".join(parts) if parts else "0")
        var = f"_r{len(self.unpack_vars)}"
        self.unpack_vars.append(var)
        for i, (f, pos) in enumerate(leaves):
            mask = (1 << f.bits) - 1
            shifted = f"({var} >> {pos})" if pos else var
            if i == 0:
                raw = shifted  # top field: nothing above it; arithmetic shift sign-extends
            else:
                raw = f"({shifted} & {mask})"
                if f.signed:
                    sign = 1 << (f.bits - 1)
                    raw = f"(({raw} ^ {sign}) - {sign})"
            self.dec_value(f, raw)

    def build(self) -> tuple[Callable[..., bytes], Callable[[bytes], tuple], str]:
        for sc in self.spec.struct.subcons:
            inner = sc.subcon
            if isinstance(inner, BitWord):
                self.add_word(inner)
            elif isinstance(inner, Field):
                self.add_plain(inner)
            else:
                raise TypeError(f"{self.spec.name}: no fast codec for {type(inner).__name__}")
        st = struct.Struct(self.fmt)
        if st.size != self.spec.size:
            raise AssertionError(f"{self.spec.name}: fast layout {st.size} != {self.spec.size}")
        self.ns["_pack"] = struct.Struct(self.enc_fmt).pack
        self.ns["_unpack"] = st.unpack
        self.ns["_names"] = tuple(self.args)
        lname = self.spec.name.lower()
        # Python allows defaults only on a trailing run of parameters.
        trailing: set[str] = set()
        for a in reversed(self.args):
            if a not in self.defaults:
                break
            trailing.add(a)
        params = ", ".join(f"{a}={self.defaults[a]!r}" if a in trailing else a for a in self.args)
        argtuple = "(" + "".join(f"{a}, " for a in self.args) + ")"
        guard = " and ".join(self.checks) if self.checks else "True"
        src = [
            f"def encode_{lname}({params}):",
            "    try:",
            *[f"        {p}" for p in self.pre],
            f"        if {guard}:",
            f"            return _pack({', '.join(self.pack_items)})",
            "    except (TypeError, ValueError, OverflowError, struct_error):",
            "        pass",
            f"    return _slow(_mt, _names, {argtuple})",
            "",
            f"def decode_{lname}(payload):",
        ]
        if self.unpack_vars:
            src += [
                "    try:",
                f"        {', '.join(self.unpack_vars)}, = _unpack(payload)",
                "    except struct_error:",
                f"        raise _lenerr({self.spec.name!r}, {st.size}, payload) from None",
            ]
        else:
            src += [
                "    if len(payload) != 0:",
                f"        raise _lenerr({self.spec.name!r}, 0, payload)",
            ]
        src += [f"    {s}" for s in self.decode_stmts]
        src.append(f"    return ({''.join(r + ', ' for r in self.results)})")
        text = "\n".join(src) + "\n"
        exec(compile(text, f"<fastcodec {self.spec.name}>", "exec"), self.ns)  # noqa: S102
        return self.ns[f"encode_{lname}"], self.ns[f"decode_{lname}"], text


ENCODERS: dict[MessageType, Callable[..., bytes]] = {}
DECODERS: dict[MessageType, Callable[[bytes], tuple]] = {}
FIELD_NAMES: dict[MessageType, tuple[str, ...]] = {}
SOURCES: dict[MessageType, str] = {}  # generated source, for review and the docs

for _spec in _messages.MESSAGES.values():
    if _spec.has_param_value:
        continue  # parameter messages use the construct path (not cyclic)
    _g = _Gen(_spec)
    _enc, _dec, _src = _g.build()
    ENCODERS[_spec.type] = _enc
    DECODERS[_spec.type] = _dec
    FIELD_NAMES[_spec.type] = tuple(_g.args)
    SOURCES[_spec.type] = _src


def _modulus(spec: _messages.MessageSpec, name: str) -> int:
    for f in spec.fields():
        if f.field_name == name:
            return f.modulus
    raise KeyError(name)


_CMD = _messages.MESSAGES[MessageType.COMMAND]
_TEL = _messages.MESSAGES[MessageType.TELEMETRY]

ENCODER_COUNT_MODULUS: int = _modulus(_TEL, "encoder_count")
SEQ_MODULUS: int = _modulus(_CMD, "seq")
DEVICE_TIME_MODULUS_US: int = _modulus(_TEL, "device_time_us")
if _modulus(_TEL, "seq_echo") != SEQ_MODULUS:
    raise AssertionError("seq and seq_echo must share one modulus")

#: ``encode_command(seq, torque_ref_nm, flags=0) -> bytes`` (8 bytes). seq is wrapped to
#: SEQ_MODULUS; torque outside -6.5536..6.5535 Nm raises EncodeError.
encode_command: Callable[..., bytes] = ENCODERS[MessageType.COMMAND]
#: ``decode_command(payload) -> (seq, torque_ref_nm, flags)``
decode_command: Callable[[bytes], tuple[int, float, int]] = DECODERS[MessageType.COMMAND]
#: ``encode_telemetry(encoder_count, torque_meas_nm, status, seq_echo, device_time_us)``;
#: encoder_count, seq_echo and device_time_us are wrapped to their moduli.
encode_telemetry: Callable[..., bytes] = ENCODERS[MessageType.TELEMETRY]
#: ``decode_telemetry(payload) -> (encoder_count, torque_meas_nm, status, seq_echo,
#: device_time_us)``
decode_telemetry: Callable[[bytes], tuple[int, float, int, int, int]] = DECODERS[
    MessageType.TELEMETRY
]
if FIELD_NAMES[MessageType.COMMAND] != ("seq", "torque_ref_nm", "flags") or FIELD_NAMES[
    MessageType.TELEMETRY
] != ("encoder_count", "torque_meas_nm", "status", "seq_echo", "device_time_us"):
    raise AssertionError("cyclic message field order changed: the public fast API depends on it")


def unwrap_delta(new_raw: int, old_raw: int, modulus: int) -> int:
    """Signed shortest difference ``new - old`` of two counters modulo ``modulus``, in
    ``[-modulus/2, modulus/2)``. Accumulate it to unwrap an encoder count, a device clock or
    a sequence number."""
    half = modulus >> 1
    return ((new_raw - old_raw + half) % modulus) - half


__all__ = [
    "DECODERS",
    "DEVICE_TIME_MODULUS_US",
    "ENCODERS",
    "ENCODER_COUNT_MODULUS",
    "FIELD_NAMES",
    "SEQ_MODULUS",
    "decode_command",
    "decode_telemetry",
    "encode_command",
    "encode_telemetry",
    "unwrap_delta",
]


"""ctypes binding of the C reference core (firmware_protocol/c/), built on first use.

``load()`` compiles the core with the system C compiler into the cache of
:mod:`firmware_protocol.cbuild` (once per source hash) and loads it; the prototypes below
mirror ``hgp_device.h``, ``hgp_frames.h`` and ``hgp_codec.h``. ``CDeframer`` and
``c_frame`` are the C serial framing with the interface of the Python ``Deframer`` and
``frame`` (the simulated amplifier's serial port uses them under ``--firmware c``).
"""

from __future__ import annotations

import ctypes
from collections import Counter
from functools import cache

from firmware_protocol.enums import MessageType
from firmware_protocol.errors import FRAME_ERROR_REASONS

NOW_FN = ctypes.CFUNCTYPE(ctypes.c_uint32, ctypes.c_void_p)


class Sample(ctypes.Structure):
    _fields_ = [("encoder_count", ctypes.c_int32), ("torque_meas_raw", ctypes.c_int32),
                ("time_us", ctypes.c_uint32), ("encoder_fault", ctypes.c_uint8)]


SAMPLE_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.POINTER(Sample))
TORQUE_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int32)
SEND_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_uint, ctypes.POINTER(ctypes.c_uint8),
                           ctypes.c_size_t)


class Hw(ctypes.Structure):
    _fields_ = [("ctx", ctypes.c_void_p), ("now_us", NOW_FN), ("read_sample", SAMPLE_FN),
                ("apply_torque", TORQUE_FN), ("send_frame", SEND_FN)]


class SerialMsg(ctypes.Structure):
    _fields_ = [("type", ctypes.c_uint8), ("node_id", ctypes.c_uint8), ("len", ctypes.c_uint8),
                ("payload", ctypes.c_uint8 * 8)]


# enum hgp_info (hgp_device.h)
INFO = {name: i for i, name in enumerate((
    "state", "fault_code", "warning_code", "quick_stopped", "stale_command", "last_seq",
    "torque_ref_raw", "rx_frames", "rx_errors", "tx_frames", "watchdog_trips", "status",
    "foreign_frames", "serial_frames_ok", "serial_rejected"))}

_P = ctypes.c_void_p
_U8P = ctypes.POINTER(ctypes.c_uint8)
_PROTOTYPES = {
    "hgp_device_size": (ctypes.c_size_t, ()),
    "hgp_device_init": (None, (_P, ctypes.POINTER(Hw), ctypes.c_uint8)),
    "hgp_device_set_param": (ctypes.c_int, (_P, ctypes.c_uint, ctypes.c_int32, ctypes.c_int)),
    "hgp_device_get_param": (ctypes.c_int32, (_P, ctypes.c_uint)),
    "hgp_device_start": (None, (_P, ctypes.c_int)),
    "hgp_device_on_can": (None, (_P, ctypes.c_uint32, ctypes.c_int, ctypes.c_char_p,
                                 ctypes.c_size_t)),
    "hgp_device_on_message": (None, (_P, ctypes.c_uint, ctypes.c_uint, ctypes.c_char_p,
                                     ctypes.c_size_t)),
    "hgp_device_on_serial_bytes": (None, (_P, ctypes.c_char_p, ctypes.c_size_t)),
    "hgp_device_tick": (None, (_P,)),
    "hgp_device_poll": (None, (_P,)),
    "hgp_device_hw_fault": (None, (_P, ctypes.c_uint, ctypes.c_int32)),
    "hgp_device_us_to_deadline": (ctypes.c_uint32, (_P,)),
    "hgp_device_shutdown": (None, (_P,)),
    "hgp_device_info": (ctypes.c_int64, (_P, ctypes.c_int)),
    "hgp_deframer_size": (ctypes.c_size_t, ()),
    "hgp_deframer_init": (None, (_P,)),
    "hgp_deframer_count": (ctypes.c_uint32, (_P, ctypes.c_int)),
    "hgp_deframer_feed": (ctypes.c_size_t, (_P, ctypes.c_char_p, ctypes.c_size_t,
                                            ctypes.POINTER(SerialMsg), ctypes.c_size_t)),
    "hgp_serial_frame": (ctypes.c_int, (ctypes.c_uint, ctypes.c_uint, ctypes.c_char_p,
                                        ctypes.c_size_t, _U8P)),
    "hgp_serial_parse": (ctypes.c_int, (ctypes.c_char_p, ctypes.c_size_t,
                                        ctypes.POINTER(ctypes.c_uint),
                                        ctypes.POINTER(ctypes.c_uint), _U8P,
                                        ctypes.POINTER(ctypes.c_size_t))),
    "hgp_can_parse_id": (ctypes.c_int, (ctypes.c_uint32, ctypes.c_int,
                                        ctypes.POINTER(ctypes.c_uint),
                                        ctypes.POINTER(ctypes.c_uint))),
    "hgp_decode_raw": (ctypes.c_int, (ctypes.c_uint, ctypes.c_char_p, ctypes.c_size_t,
                                      ctypes.POINTER(ctypes.c_int64))),
    "hgp_reason_name": (ctypes.c_char_p, (ctypes.c_int,)),
}


@cache
def load() -> ctypes.CDLL:
    """The core as a loaded shared library (compiled into the cache on first use)."""
    from firmware_protocol.cbuild import shared_library

    lib = ctypes.CDLL(str(shared_library()))
    for name, (res, args) in _PROTOTYPES.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args
    return lib


def reason_name(result: int) -> str:
    return load().hgp_reason_name(result).decode()


class CDeframer:
    """The C deframer behind the Python Deframer's interface (feed, rejected, frames_ok)."""

    MAX_FRAMES = 64

    def __init__(self) -> None:
        self.lib = lib = load()
        self._d = ctypes.create_string_buffer(lib.hgp_deframer_size())
        lib.hgp_deframer_init(self._d)
        self._out = (SerialMsg * self.MAX_FRAMES)()

    def feed(self, data: bytes) -> list[tuple[MessageType, int, bytes]]:
        out: list[tuple[MessageType, int, bytes]] = []
        view = memoryview(bytes(data))
        step = 6 * (self.MAX_FRAMES - 1)  # a frame is at least 6 bytes: no frame is lost
        for start in range(0, len(view), step):
            chunk = bytes(view[start:start + step])
            n = self.lib.hgp_deframer_feed(self._d, chunk, len(chunk), self._out, self.MAX_FRAMES)
            for m in self._out[:n]:
                out.append((MessageType(m.type), m.node_id, bytes(m.payload[:m.len])))
        return out

    @property
    def rejected(self) -> Counter[str]:
        count = self.lib.hgp_deframer_count
        got = {r: count(self._d, -(i + 1)) for i, r in enumerate(FRAME_ERROR_REASONS)}
        return Counter({r: n for r, n in got.items() if n})

    @property
    def frames_ok(self) -> int:
        return self.lib.hgp_deframer_count(self._d, 0)


def c_frame(msg_type: int, node_id: int, payload: bytes) -> bytes:
    """One serial frame built by the C framer (same bytes as serial_framing.frame)."""
    buf = (ctypes.c_uint8 * 32)()
    n = load().hgp_serial_frame(int(msg_type), node_id, bytes(payload), len(payload), buf)
    if n < 0:
        from firmware_protocol.errors import EncodeError

        raise EncodeError(f"C framer refused message {int(msg_type)} node {node_id}: "
                          f"{reason_name(n)}")
    return bytes(buf[:n])

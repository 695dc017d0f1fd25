"""Link budget of the cyclic exchange (one COMMAND down, one TELEMETRY up per cycle).

Frame lengths are exact bit counts (ISO 11898-1 field by field, as the Linux kernel's
``can_frame_bits()`` in include/linux/can/length.h counts them):

* classic CAN, 11-bit id: 47 + 8n bits without stuffing (SOF 1, id 11, RTR 1, IDE 1, r0 1,
  DLC 4, data 8n, CRC 15, CRC delimiter 1, ACK 2, EOF 7, intermission 3); worst-case
  stuffing adds floor((34 + 8n) / 4) bits over the 35 + 8n stuffable bits (SOF..CRC);
* CAN FD, 11-bit id: header 22 bits (SOF..DLC incl. FDF, res, BRS, ESI), data 8n, CRC field
  28 bits (n <= 16: stuff count 4, CRC-17, 6 fixed stuff bits, delimiter 1) or 33 (n > 16),
  ACK 2 + EOF 7, intermission 3; worst-case dynamic stuffing adds floor((21 + 8n) / 4) over
  the 22 + 8n bits before the CRC field. With bit-rate switch the data phase runs from the
  ESI bit to the CRC delimiter (5 + 8n + 27 bits plus the stuff bits after BRS); SOF..BRS
  (17 bits, 4 stuff bits at worst) and CRC delimiter..intermission (13 bits) run at the
  arbitration rate;
* UART 8N1: 10 bits per byte of the COBS frame (delimiter included).

CAN is one shared bus: command and telemetry frames of every node add up in one cycle.
A UART is full duplex: each direction has its own wire, the slower one sets the cycle.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_protocol.enums import MessageType
from firmware_protocol.errors import LinkBudgetError
from firmware_protocol.messages import MESSAGES
from firmware_protocol.serial_framing import frame_length

CAN_SFF_HEADER_BITS = 19
CAN_CRC_FIELD_BITS = 16
CAN_FOOTER_BITS = 9  # ACK slot, ACK delimiter, EOF 7
CAN_INTERMISSION_BITS = 3
CANFD_SFF_HEADER_BITS = 22
CANFD_ARBITRATION_HEADER_BITS = 17  # SOF .. BRS, sent at the arbitration rate
CANFD_CRC17_FIELD_BITS = 28
CANFD_CRC21_FIELD_BITS = 33
UART_BITS_PER_BYTE = 10  # 8N1: start + 8 data + stop

CANFD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)

LINKS = ("can", "canfd", "uart")
DEFAULTS = {"bitrate": 1_000_000, "data_bitrate": 5_000_000, "baud": 3_000_000}


def _stuff(bits: int) -> int:
    """Worst-case stuff bits over ``bits`` stuffable bits: one after the first 5, then one
    per 4 (a stuff bit starts the next run)."""
    return (bits - 1) // 4


def can_frame_phase_bits(
    data_len: int,
    fd: bool = False,
    brs: bool = True,
    worst_case_stuffing: bool = True,
    intermission: bool = True,
) -> tuple[int, int]:
    """(bits at the arbitration rate, bits at the data rate) of one 11-bit-id frame.

    The second item is 0 for classic CAN and for CAN FD without bit-rate switch.
    """
    if fd:
        if data_len not in CANFD_LENGTHS:
            raise ValueError(f"CAN FD carries {CANFD_LENGTHS} bytes, not {data_len}")
        crc = CANFD_CRC17_FIELD_BITS if data_len <= 16 else CANFD_CRC21_FIELD_BITS
        dynamic = CANFD_SFF_HEADER_BITS + 8 * data_len
        stuff = _stuff(dynamic) if worst_case_stuffing else 0
        tail = CAN_FOOTER_BITS + (CAN_INTERMISSION_BITS if intermission else 0)
        total = dynamic + stuff + crc + tail
        if not brs:
            return total, 0
        arb_stuff = _stuff(CANFD_ARBITRATION_HEADER_BITS) if worst_case_stuffing else 0
        arbitration = CANFD_ARBITRATION_HEADER_BITS + arb_stuff + 1 + tail  # +1: CRC delim
        return arbitration, total - arbitration
    if not 0 <= data_len <= 8:
        raise ValueError(f"classic CAN carries 0..8 bytes, not {data_len}")
    # SOF .. CRC delimiter, as Linux counts (the delimiter itself is never stuffed, but
    # counting it gives the same floor for every n: floor((34 + 8n) / 4)).
    stuffable = CAN_SFF_HEADER_BITS + 8 * data_len + CAN_CRC_FIELD_BITS
    stuff = _stuff(stuffable) if worst_case_stuffing else 0
    total = (
        CAN_SFF_HEADER_BITS + 8 * data_len + CAN_CRC_FIELD_BITS + stuff + CAN_FOOTER_BITS
        + (CAN_INTERMISSION_BITS if intermission else 0)
    )
    return total, 0


def can_frame_bits(
    data_len: int,
    fd: bool = False,
    brs: bool = True,
    worst_case_stuffing: bool = True,
    intermission: bool = True,
) -> int:
    """Bits of one 11-bit-id CAN (FD) frame, the same count as Linux ``can_frame_bits()``."""
    arbitration, data = can_frame_phase_bits(data_len, fd, brs, worst_case_stuffing, intermission)
    return arbitration + data


def can_frame_time_s(
    data_len: int,
    *,
    fd: bool = False,
    bitrate: float = 1_000_000,
    data_bitrate: float | None = None,
    brs: bool = True,
    worst_case_stuffing: bool = True,
) -> float:
    """Seconds one frame occupies the bus (intermission included)."""
    arbitration, data = can_frame_phase_bits(data_len, fd, brs, worst_case_stuffing)
    rate = data_bitrate if data_bitrate else bitrate
    return arbitration / bitrate + data / rate


def uart_frame_time_s(frame_bytes: int, baud: float) -> float:
    """Seconds one serial frame of ``frame_bytes`` bytes takes at ``baud`` (8N1)."""
    return frame_bytes * UART_BITS_PER_BYTE / baud


@dataclass(frozen=True)
class LinkBudget:
    """The cyclic exchange on one link. Times in seconds."""

    link: str
    link_desc: str
    rate_hz: float
    nodes: int
    command_bytes: int  # payload (CAN) or framed bytes (UART)
    telemetry_bytes: int
    command_frame_s: float  # worst case (CAN: worst-case stuffing)
    telemetry_frame_s: float
    command_frame_nominal_s: float  # CAN: no stuffing; UART: same as worst
    telemetry_frame_nominal_s: float
    cycle_s: float  # bus / wire time one cycle needs (worst case)
    cycle_nominal_s: float
    shared_medium: bool

    @property
    def utilisation(self) -> float:
        """Fraction of the link the cyclic exchange uses at ``rate_hz`` (worst case)."""
        return self.cycle_s * self.rate_hz

    @property
    def max_rate_hz(self) -> float:
        """Highest loop rate the link carries (worst case: every frame fully stuffed)."""
        return 1.0 / self.cycle_s

    @property
    def max_rate_nominal_hz(self) -> float:
        return 1.0 / self.cycle_nominal_s

    @property
    def fits(self) -> bool:
        return self.utilisation <= 1.0

    def describe(self) -> str:
        """One paragraph for a human."""
        us = 1e6
        if self.shared_medium:
            how = (
                f"one shared bus carries {self.nodes} x (command + telemetry) per cycle: "
                f"{self.cycle_s * us:.1f} us worst case ({self.cycle_nominal_s * us:.1f} us "
                "without stuffing)"
            )
        else:
            how = (
                "full duplex, each direction on its own wire, the slower one sets the cycle: "
                f"{self.cycle_s * us:.1f} us"
            )
        frames = (
            f"command frame {self.command_frame_s * us:.1f} us"
            f" ({self.command_frame_nominal_s * us:.1f} us nominal), telemetry frame "
            f"{self.telemetry_frame_s * us:.1f} us ({self.telemetry_frame_nominal_s * us:.1f} "
            "us nominal)"
        )
        verdict = "fits" if self.fits else "does NOT fit"
        return (
            f"{self.link_desc}: {frames}; {how}. At {self.rate_hz:g} Hz the cyclic exchange "
            f"uses {self.utilisation * 100:.1f}% of the link and {verdict}; the link carries "
            f"at most {self.max_rate_hz:.0f} Hz worst case ({self.max_rate_nominal_hz:.0f} Hz "
            "nominal)."
        )


def cyclic_budget(
    link: str,
    rate_hz: float,
    *,
    bitrate: float = DEFAULTS["bitrate"],
    data_bitrate: float = DEFAULTS["data_bitrate"],
    baud: float = DEFAULTS["baud"],
    nodes: int = 1,
    telemetry_divider: int = 1,
    command_bytes: int | None = None,
    telemetry_bytes: int | None = None,
) -> LinkBudget:
    """Budget of ``nodes`` motors exchanging COMMAND and TELEMETRY at ``rate_hz``.

    ``link``: "can" (classic, ``bitrate``), "canfd" (``bitrate`` arbitration,
    ``data_bitrate`` data phase, bit-rate switch on) or "uart" (``baud``, 8N1).
    ``command_bytes`` / ``telemetry_bytes`` override the payload lengths (default: the
    messages' lengths); ``telemetry_divider`` N sends telemetry every Nth cycle.
    """
    if link not in LINKS:
        raise LinkBudgetError(f"unknown link {link!r}; choose one of {', '.join(LINKS)}")
    if not rate_hz > 0:
        raise LinkBudgetError(f"rate_hz must be > 0, got {rate_hz!r}")
    if nodes < 1 or telemetry_divider < 1:
        raise LinkBudgetError("nodes and telemetry_divider must be >= 1")
    cmd_n = MESSAGES[MessageType.COMMAND].size if command_bytes is None else command_bytes
    tel_n = MESSAGES[MessageType.TELEMETRY].size if telemetry_bytes is None else telemetry_bytes
    for name, value in (("bitrate", bitrate), ("data_bitrate", data_bitrate), ("baud", baud)):
        if not value > 0:
            raise LinkBudgetError(f"{name} must be > 0, got {value!r}")
    if link == "uart":
        cmd_bytes, tel_bytes = frame_length(cmd_n), frame_length(tel_n)
        cmd_s = uart_frame_time_s(cmd_bytes, baud)
        tel_s = uart_frame_time_s(tel_bytes, baud)
        # Each direction separately; several nodes on one UART (RS-485 style) would share it.
        cycle = max(nodes * cmd_s, nodes * tel_s / telemetry_divider)
        return LinkBudget(
            link, f"UART {baud / 1e6:g} Mbaud 8N1, COBS+CRC frames ({cmd_bytes} / {tel_bytes} "
            "bytes)", rate_hz, nodes, cmd_bytes, tel_bytes, cmd_s, tel_s, cmd_s, tel_s, cycle,
            cycle, False,
        )
    fd = link == "canfd"
    try:
        times = {
            (n, worst): can_frame_time_s(
                n, fd=fd, bitrate=bitrate, data_bitrate=data_bitrate if fd else None,
                worst_case_stuffing=worst,
            )
            for n in (cmd_n, tel_n)
            for worst in (True, False)
        }
    except ValueError as exc:
        raise LinkBudgetError(str(exc)) from None
    per_cycle = {
        worst: nodes * (times[cmd_n, worst] + times[tel_n, worst] / telemetry_divider)
        for worst in (True, False)
    }
    desc = (
        f"CAN FD {bitrate / 1e6:g} Mbit/s arbitration / {data_bitrate / 1e6:g} Mbit/s data, "
        f"11-bit ids, {cmd_n} + {tel_n} byte payloads"
        if fd
        else f"classic CAN {bitrate / 1e6:g} Mbit/s, 11-bit ids, {cmd_n} + {tel_n} byte payloads"
    )
    return LinkBudget(
        link, desc, rate_hz, nodes, cmd_n, tel_n, times[cmd_n, True], times[tel_n, True],
        times[cmd_n, False], times[tel_n, False], per_cycle[True], per_cycle[False], True,
    )


def check_rate(link: str, rate_hz: float, **link_params: float) -> LinkBudget:
    """The budget if the link carries ``rate_hz`` (worst case); LinkBudgetError otherwise,
    whose message is the budget paragraph."""
    budget = cyclic_budget(link, rate_hz, **link_params)
    if not budget.fits:
        raise LinkBudgetError(
            f"{rate_hz:g} Hz cannot be carried on this link. " + budget.describe()
        )
    return budget

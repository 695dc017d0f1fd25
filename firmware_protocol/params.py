"""Parameter table: what PARAM_READ / PARAM_WRITE / PARAM_RESPONSE carry in ``value``.

On the wire every value is a little-endian int32; each parameter gives it a unit, a scale
and a range here, and :mod:`firmware_protocol.messages` turns this table into the construct
``Switch`` of those messages (and the DBC into multiplexed signals).
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_protocol.enums import ParamId


@dataclass(frozen=True)
class ParamSpec:
    id: ParamId
    name: str  # lowercase, with unit suffix; the DBC signal name
    unit: str
    lo: float  # smallest value, physical units
    hi: float  # largest value, physical units
    default: float  # value after power-up (identity values: an example)
    read_only: bool
    doc: str
    scale: float | None = None  # None: the value is an integer, raw == value

    def raw_range(self) -> tuple[int, int]:
        if self.scale is None:
            return int(self.lo), int(self.hi)
        return round(self.lo / self.scale), round(self.hi / self.scale)


INT32_MAX = 2**31 - 1
INT32_MIN = -(2**31)

PARAMS: dict[ParamId, ParamSpec] = {
    p.id: p
    for p in (
        ParamSpec(
            ParamId.WATCHDOG_TIMEOUT_US, "watchdog_timeout_us", "us", 100, 1_000_000, 5000, False,
            "longest time without a fresh COMMAND while ENABLED before the device faults "
            "with WATCHDOG_TIMEOUT and removes torque",
        ),
        ParamSpec(
            ParamId.TORQUE_LIMIT_NM, "torque_limit_nm", "Nm", 0.0, 6.5535, 1.0, False,
            "largest |torque_ref_nm| accepted (motor side); a larger command faults with "
            "TORQUE_LIMIT",
            scale=1e-6,
        ),
        ParamSpec(
            ParamId.POSITION_LIMIT_MIN_COUNTS, "position_limit_min_counts", "counts",
            INT32_MIN, INT32_MAX, -20250, False,
            "lowest allowed motor encoder position (device's 32-bit multi-turn count, zero at "
            "power-up); below it the device faults with POSITION_LIMIT",
        ),
        ParamSpec(
            ParamId.POSITION_LIMIT_MAX_COUNTS, "position_limit_max_counts", "counts",
            INT32_MIN, INT32_MAX, 20250, False,
            "highest allowed motor encoder position (same count as position_limit_min_counts)",
        ),
        ParamSpec(
            ParamId.TELEMETRY_DIVIDER, "telemetry_divider", "", 0, 1000, 1, False,
            "send TELEMETRY after every Nth fresh COMMAND (1: every command; 0: only when a "
            "COMMAND sets TELEMETRY_REQUEST)",
        ),
        ParamSpec(
            ParamId.HEARTBEAT_PERIOD_MS, "heartbeat_period_ms", "ms", 0, 10_000, 100, False,
            "HEARTBEAT period (0: off)",
        ),
        ParamSpec(
            ParamId.CONTROL_PERIOD_US, "control_period_us", "us", 50, 10_000, 1000, False,
            "period of the cyclic COMMAND / TELEMETRY exchange the device expects (its plant "
            "step in lockstep); the host reads it at connect and refuses another rate",
        ),
        ParamSpec(
            ParamId.VENDOR_ID, "vendor_id", "", 0, 0xFFFF, 0x4D54, True, "vendor id",
        ),
        ParamSpec(
            ParamId.PRODUCT_ID, "product_id", "", 0, 0xFFFF, 0x4018, True, "product id",
        ),
        ParamSpec(
            ParamId.SERIAL_NUMBER, "serial_number", "", 0, INT32_MAX, 1, True,
            "device serial number",
        ),
        ParamSpec(
            ParamId.FIRMWARE_VERSION, "firmware_version", "", 0, 0xFFFF, 0x0100, True,
            "firmware version, major * 256 + minor",
        ),
        ParamSpec(
            ParamId.PROTOCOL_VERSION, "protocol_version", "", 0, 0xFFFF, 0x0100, True,
            "protocol version the firmware speaks, major * 256 + minor",
        ),
        ParamSpec(
            ParamId.ENCODER_COUNTS_PER_REV, "encoder_counts_per_rev", "counts", 1, INT32_MAX,
            6750, True, "encoder counts per motor revolution (MDH-4018: 6750)",
        ),
        ParamSpec(
            ParamId.SIM_SAMPLE_INDEX, "sim_sample_index", "", 0, 255, 0, False,
            "simulation only: the sample in the simulated gripper, as its index in the "
            "samples file (file order); writing it puts a fresh plant with that sample in",
        ),
        ParamSpec(
            ParamId.SIM_SAMPLES_CRC32, "sim_samples_crc32", "", 0, INT32_MAX, 0, True,
            "simulation only: CRC-32 of the samples file (low 31 bits), so host and simulator "
            "agree on what each index means",
        ),
        ParamSpec(
            ParamId.SIM_RESET, "sim_reset", "", 0, 1, 0, False,
            "simulation only: writing 1 puts the plant back in its start state (at rest, "
            "open, position 0); reads 0",
        ),
        ParamSpec(
            ParamId.SIM_CONTACT_GAP_RAD, "sim_contact_gap_rad", "rad", 0.0, 3.0, 0.0, False,
            "simulation only: free travel before contact of the simulated plant (joint side); "
            "writing it resets the plant",
            scale=1e-6,
        ),
        ParamSpec(
            ParamId.SIM_MUTE_AFTER_COMMANDS, "sim_mute_after_commands", "", 0, 1_000_000, 0,
            False,
            "simulation only (link-loss tests): after this many more fresh commands the device "
            "hears and says nothing for 0.3 s (its watchdog and plant still run); 0: never",
        ),
    )
}


def param_spec(param_id: int) -> ParamSpec | None:
    """The spec of a parameter id, or None for an id this protocol version does not know."""
    try:
        return PARAMS.get(ParamId(param_id))
    except ValueError:
        return None

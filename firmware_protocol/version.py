"""Protocol version and the rule a host applies to a device of another version.

Rule (docs/protocol.md, "Versioning"):

* a different MAJOR version is refused: the layout of some message differs;
* a newer MINOR on the device is accepted: minor versions only add (messages, parameters,
  fault codes, flag bits, meanings of reserved fields); the host ignores what it does not
  know (unknown parameters answer UNKNOWN_PARAM or are never asked for);
* an older MINOR on the device is accepted if it has every feature the host needs
  (``FEATURE_MINOR`` says in which minor each optional feature appeared); otherwise refused.
"""

from __future__ import annotations

from firmware_protocol.errors import VersionError

PROTOCOL_VERSION_MAJOR: int = 1
PROTOCOL_VERSION_MINOR: int = 0

# Feature -> first minor version (of PROTOCOL_VERSION_MAJOR) that has it. Every message and
# parameter of version 1.0 is baseline; later minors add entries here.
FEATURE_MINOR: dict[str, int] = {
    "cyclic": 0,
    "heartbeat": 0,
    "params": 0,
    "identity": 0,
    "fault_report": 0,
    "quick_stop_broadcast": 0,
}


def check_version(
    device_major: int, device_minor: int, *, required_features: tuple[str, ...] = ()
) -> None:
    """Raise VersionError unless a host of this version may drive the device."""
    host = f"{PROTOCOL_VERSION_MAJOR}.{PROTOCOL_VERSION_MINOR}"
    dev = f"{device_major}.{device_minor}"
    if device_major != PROTOCOL_VERSION_MAJOR:
        raise VersionError(
            f"device speaks protocol {dev}, this host speaks {host}: major versions differ, so "
            f"message layouts differ; update the "
            f"{'host software' if device_major > PROTOCOL_VERSION_MAJOR else 'device firmware'}"
        )
    for feature in required_features:
        if feature not in FEATURE_MINOR:
            raise VersionError(f"unknown protocol feature {feature!r}")
        needed = FEATURE_MINOR[feature]
        if device_minor < needed:
            raise VersionError(
                f"device speaks protocol {dev}, but feature {feature!r} needs "
                f"{PROTOCOL_VERSION_MAJOR}.{needed} or newer; update the device firmware"
            )


def pack_version(major: int, minor: int) -> int:
    """major * 256 + minor, as in the PROTOCOL_VERSION and FIRMWARE_VERSION parameters."""
    return (major << 8) | minor


def unpack_version(packed: int) -> tuple[int, int]:
    return packed >> 8, packed & 0xFF

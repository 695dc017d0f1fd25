"""Fault injection for the simulated amplifier's outgoing frames.

``FaultInjection.parse("drop=0.01,delay_ms=2,duplicate=0.001")`` is what
``hil sim-amp --inject`` accepts. Probabilities are per outgoing frame and drawn
from a seeded generator, so an injected run is reproducible.

Keys:

========================  =====================================================
drop                      probability a frame is lost
duplicate                 probability a frame is sent twice
corrupt                   probability a frame is damaged on the wire (serial: a
                          flipped bit the CRC rejects; CAN: an error frame where
                          the link can carry one, else the frame is lost)
delay_ms                  every frame is held this long before it is sent
freeze_encoder_after_s    from this device time on, the encoder count stops
mute_after_s              from this device time on, the amplifier answers nothing
fault_after_s             at this device time the amplifier faults with fault_code
fault_code                protocol fault code used by fault_after_s
seed                      generator seed
========================  =====================================================
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, fields

from hil.errors import UsageError


@dataclass
class FaultInjection:
    drop: float = 0.0
    duplicate: float = 0.0
    corrupt: float = 0.0
    delay_ms: float = 0.0
    freeze_encoder_after_s: float | None = None
    mute_after_s: float | None = None
    fault_after_s: float | None = None
    fault_code: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "corrupt"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise UsageError(f"--inject {name}: must be a probability in [0, 1], got {v:g}")
        if self.delay_ms < 0:
            raise UsageError(f"--inject delay_ms: must be >= 0, got {self.delay_ms:g}")
        for name in ("freeze_encoder_after_s", "mute_after_s", "fault_after_s"):
            v = getattr(self, name)
            if v is not None and v < 0:
                raise UsageError(f"--inject {name}: must be >= 0, got {v:g}")
        from firmware_protocol import FaultCode

        codes = {int(c) for c in FaultCode}
        if self.fault_code not in codes:
            raise UsageError(f"--inject fault_code: {self.fault_code} is not a protocol fault "
                             f"code (known: {', '.join(map(str, sorted(codes)))})")
        for name in ("drop", "duplicate", "corrupt", "delay_ms", "freeze_encoder_after_s",
                     "mute_after_s", "fault_after_s"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                raise UsageError(f"--inject {name}: must be a finite number, got {v:g}")
        if self.delay_ms > 1000:
            raise UsageError(f"--inject delay_ms: must be <= 1000, got {self.delay_ms:g}")
        if not 0 <= self.seed < 2**63:
            raise UsageError(f"--inject seed: must be >= 0, got {self.seed}")
        self.rng = random.Random(self.seed)

    @property
    def active(self) -> bool:
        """True if any per-frame fault is configured (the clean path skips the draws)."""
        return bool(self.drop or self.duplicate or self.corrupt or self.delay_ms)

    @classmethod
    def parse(cls, spec: str | None) -> FaultInjection:
        """``"drop=0.01,delay_ms=2"`` -> FaultInjection; empty or None -> no faults."""
        if not spec:
            return cls()
        known = {f.name: f for f in fields(cls)}
        values: dict[str, float | int] = {}
        for item in spec.split(","):
            item = item.strip()
            if not item:
                continue
            key, sep, raw = item.partition("=")
            key = key.strip()
            if not sep:
                raise UsageError(f"--inject: '{item}' is not KEY=VALUE")
            if key not in known:
                raise UsageError(
                    f"--inject: unknown key '{key}' (known: {', '.join(sorted(known))})"
                )
            try:
                values[key] = int(raw) if key in ("seed", "fault_code") else float(raw)
            except ValueError:
                raise UsageError(f"--inject {key}: '{raw}' is not a number") from None
        return cls(**values)  # type: ignore[arg-type]

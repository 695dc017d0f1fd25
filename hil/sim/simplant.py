"""What the simulated amplifier may change about its plant over the wire.

The real amplifier's period is fixed by its firmware; the simulated one builds its plant
for a period, a sample and a contact gap, and rebuilds it when the host writes the
simulation-only parameters (``SIM_SAMPLE_INDEX``, ``SIM_RESET``, ``SIM_CONTACT_GAP_RAD``)
or ``CONTROL_PERIOD_US``. A sample travels as its index in the samples file (file
order); the file's CRC-32 (``SIM_SAMPLES_CRC32``) lets the host check that both sides
read the same file before it trusts an index.
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import Any

from hil.errors import UsageError


def samples_crc32(path: str | Path) -> int:
    """CRC-32 of the samples file's bytes, low 31 bits (the parameter is a positive int32)."""
    return zlib.crc32(Path(path).read_bytes()) & 0x7FFFFFFF


class PlantFactory:
    """Builds the simulated gripper for (sample index, rate, gap); holds the current choice."""

    def __init__(self, sample: str, *, samples_path: str | Path | None = None,
                 motor_path: str | Path | None = None, seed: int = 0) -> None:
        from hil.sim.plant import DEFAULT_MOTOR_PATH, load_plant_config
        from hil.sim.samples import DEFAULT_SAMPLES_PATH, load_samples

        self.samples_path = Path(samples_path) if samples_path is not None else DEFAULT_SAMPLES_PATH
        self.motor_path = Path(motor_path) if motor_path is not None else DEFAULT_MOTOR_PATH
        self.samples = load_samples(self.samples_path)
        self.names = list(self.samples)
        if sample not in self.samples:
            raise UsageError(f"unknown sample '{sample}' in {self.samples_path} (known: "
                             f"{', '.join(sorted(self.samples))})")
        self.crc32 = samples_crc32(self.samples_path)
        self.plant_cfg = load_plant_config(self.motor_path)
        self.default_gap_rad = float(self.plant_cfg.plant.contact_gap_rad)
        self.index = self.names.index(sample)
        self.gap_rad = self.default_gap_rad
        self.seed = seed

    @property
    def sample(self) -> str:
        return self.names[self.index]

    def build(self, rate_hz: float) -> Any:
        """A fresh plant (at rest, open, position 0) with the current sample and gap."""
        from hil.sim.plant import SimulatedGripper

        cfg = self.plant_cfg
        if self.gap_rad != cfg.plant.contact_gap_rad:
            cfg = cfg.model_copy(update={"plant": cfg.plant.model_copy(
                update={"contact_gap_rad": self.gap_rad})})
        return SimulatedGripper(cfg, self.samples[self.sample], 1.0 / rate_hz, seed=self.seed)

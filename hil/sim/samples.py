"""Contact models of the grasped samples (configs/samples/table2.toml).

Each sample is a hardening spring with damping, starting at the contact point::

    f_spring(p) = (k_ref / b - f_ref) * expm1(b p)      p = penetration >= 0 (rad)
    f        = max(0, f_spring + d p')                  (a sample cannot pull)

Its tangent stiffness b (f_spring + a) equals ``stiffness_at_ref_nm_per_rad``
exactly where f_spring = f_ref (0.2 Nm, Table 2's measurement); b -> 0 is a
linear spring of that stiffness.
"""

from __future__ import annotations

import math
from pathlib import Path

from pydantic import Field, model_validator

from hil.config import CONFIG_DIR, StrictModel, read_toml, validate
from hil.errors import ConfigError

DEFAULT_SAMPLES_PATH = CONFIG_DIR / "samples" / "table2.toml"


class Sample(StrictModel):
    label: str = Field(min_length=1)
    stiffness_at_ref_nm_per_rad: float = Field(gt=0, le=1e4)
    reference_force_nm: float = Field(0.2, gt=0, le=100)
    hardening_per_rad: float = Field(ge=0, le=100)
    damping_nms_per_rad: float = Field(ge=0, le=10)
    position_number: int | None = Field(None, ge=1, le=99)
    force_number: int | None = Field(None, ge=1, le=99)

    @model_validator(mode="after")
    def _hardening_leaves_positive_scale(self) -> Sample:
        b = self.hardening_per_rad
        if b > 0 and self.stiffness_at_ref_nm_per_rad / b <= self.reference_force_nm:
            raise ValueError(
                f"hardening_per_rad must be < stiffness_at_ref / reference_force = "
                f"{self.stiffness_at_ref_nm_per_rad / self.reference_force_nm:g}"
            )
        return self

    @property
    def scale_nm(self) -> float:
        """a = k_ref / b - f_ref (Nm); for a linear sample, 0."""
        b = self.hardening_per_rad
        return self.stiffness_at_ref_nm_per_rad / b - self.reference_force_nm if b > 0 else 0.0

    def spring_force_nm(self, penetration_rad: float) -> float:
        if penetration_rad <= 0:
            return 0.0
        b = self.hardening_per_rad
        if b == 0:
            return self.stiffness_at_ref_nm_per_rad * penetration_rad
        return self.scale_nm * math.expm1(b * penetration_rad)

    def tangent_stiffness_nm_per_rad(self, penetration_rad: float) -> float:
        b = self.hardening_per_rad
        if penetration_rad <= 0:
            return 0.0
        if b == 0:
            return self.stiffness_at_ref_nm_per_rad
        return b * (self.spring_force_nm(penetration_rad) + self.scale_nm)

    def penetration_at_force_rad(self, force_nm: float) -> float:
        """Inverse of the spring law (static penetration that gives ``force_nm``)."""
        if force_nm <= 0:
            return 0.0
        b = self.hardening_per_rad
        if b == 0:
            return force_nm / self.stiffness_at_ref_nm_per_rad
        return math.log1p(force_nm / self.scale_nm) / b


class SampleFile(StrictModel):
    samples: dict[str, Sample]


def load_samples(path: str | Path | None = None) -> dict[str, Sample]:
    """All samples of a file, by name (``[samples.NAME]`` tables)."""
    p = Path(path) if path else DEFAULT_SAMPLES_PATH
    data = read_toml(p)
    if "samples" not in data or not isinstance(data["samples"], dict) or not data["samples"]:
        raise ConfigError(f"{p}: needs at least one [samples.NAME] table")
    return validate(SampleFile, data, p).samples


def experiment_samples(samples: dict[str, Sample], experiment: str) -> dict[int, str]:
    """Sample number -> name for the 'position' or 'force' row of Table 2."""
    key = {"position": "position_number", "force": "force_number"}[experiment]
    numbered: dict[int, str] = {}
    for name, s in samples.items():
        num = getattr(s, key)
        if num is None:
            continue
        if num in numbered:
            raise ConfigError(f"samples {numbered[num]!r} and {name!r} share {key} = {num}")
        numbered[num] = name
    return dict(sorted(numbered.items()))

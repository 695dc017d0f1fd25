"""Contact models of the grasped samples (configs/samples/*.toml).

A ``spring`` sample (``kind = "spring"``, the default, Table 2's samples) is a
hardening spring with damping, starting at the contact point::

    f_spring(p) = (k_ref / b - f_ref) * expm1(b p)      p = penetration >= 0 (rad)
    f        = max(0, f_spring + d p')   if p > 0      (a sample cannot pull)
    f        = 0                         if p <= 0     (free space: no spring, no damping)

Its tangent stiffness b (f_spring + a) equals ``stiffness_at_ref_nm_per_rad``
exactly where f_spring = f_ref (0.2 Nm, Table 2's measurement); b -> 0 is a
linear spring of that stiffness.

A ``layered`` sample is a soft skin of thickness ``layer_depth_rad`` over a hard
core: the skin law above (its own k_ref, b) up to the depth, where the skin is
fully compressed, and the core beyond it::

    p <= depth:  f_spring = f_skin(p)
    p >  depth:  f_spring = f_skin(depth) + (k_c / b_c) expm1(b_c (p - depth))

so the tangent stiffness steps from the skin's tangent at the depth to the
core's ``core_stiffness_nm_per_rad`` (k_c) inside one grasp; b_c = 0 is a
linear core. The damping d acts on the whole penetration, skin or core.

A samples file may also describe object swaps (``[swaps.NAME]``): the sample in
the gripper at the start and the samples put in at given times, which the
simulated plant applies only while the gripper is open (hil.sim.plant).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from hil.config import CONFIG_DIR, StrictModel, read_toml, validate
from hil.errors import ConfigError

DEFAULT_SAMPLES_PATH = CONFIG_DIR / "samples" / "table2.toml"
CHANGING_SAMPLES_PATH = CONFIG_DIR / "samples" / "changing.toml"
MAX_SWAPS = 8  # swaps per run the plant record holds (hil.sim.plant)


def _scale(k_nm_per_rad: float, b_per_rad: float, f_ref_nm: float) -> float:
    return k_nm_per_rad / b_per_rad - f_ref_nm if b_per_rad > 0 else 0.0


def _law_force(k_lin: float, scale: float, b: float, p: float) -> float:
    return scale * math.expm1(b * p) if b > 0 else k_lin * p


def _law_tangent(k_lin: float, scale: float, b: float, p: float) -> float:
    return b * (scale * math.expm1(b * p) + scale) if b > 0 else k_lin


def _law_inverse(k_lin: float, scale: float, b: float, f: float) -> float:
    return math.log1p(f / scale) / b if b > 0 else f / k_lin


class Sample(StrictModel):
    label: str = Field(min_length=1)
    kind: Literal["spring", "layered"] = "spring"
    stiffness_at_ref_nm_per_rad: float = Field(gt=0, le=1e4)
    reference_force_nm: float = Field(0.2, gt=0, le=100)
    hardening_per_rad: float = Field(ge=0, le=100)
    damping_nms_per_rad: float = Field(ge=0, le=10)
    # layered only: skin thickness (joint rad of travel) and the core's law
    layer_depth_rad: float | None = Field(None, gt=0, le=3.0)
    core_stiffness_nm_per_rad: float | None = Field(None, gt=0, le=1e4)
    core_hardening_per_rad: float = Field(0.0, ge=0, le=100)
    position_number: int | None = Field(None, ge=1, le=99)
    force_number: int | None = Field(None, ge=1, le=99)

    @model_validator(mode="after")
    def _check(self) -> Sample:
        b = self.hardening_per_rad
        if b > 0 and self.stiffness_at_ref_nm_per_rad / b <= self.reference_force_nm:
            raise ValueError(
                f"hardening_per_rad must be < stiffness_at_ref / reference_force = "
                f"{self.stiffness_at_ref_nm_per_rad / self.reference_force_nm:g}"
            )
        layered_keys = {
            "layer_depth_rad": self.layer_depth_rad,
            "core_stiffness_nm_per_rad": self.core_stiffness_nm_per_rad,
        }
        if self.kind == "layered":
            missing = [k for k, v in layered_keys.items() if v is None]
            if missing:
                raise ValueError(f"a layered sample needs {', '.join(missing)}")
        else:
            given = [k for k, v in layered_keys.items() if v is not None]
            if self.core_hardening_per_rad != 0:
                given.append("core_hardening_per_rad")
            if given:
                raise ValueError(f"{', '.join(given)} only apply to kind = \"layered\"")
        return self

    @property
    def scale_nm(self) -> float:
        """a = k_ref / b - f_ref (Nm) of the (skin) law; for a linear law, 0."""
        return _scale(self.stiffness_at_ref_nm_per_rad, self.hardening_per_rad, self.reference_force_nm)

    @property
    def depth_rad(self) -> float:
        """Where the core starts (rad of penetration); infinite for a single-layer sample."""
        return self.layer_depth_rad if self.kind == "layered" else math.inf

    @property
    def core_scale_nm(self) -> float:
        """k_c / b_c (Nm) of the core's law; 0 for a linear core or a single-layer sample."""
        bc = self.core_hardening_per_rad
        return self.core_stiffness_nm_per_rad / bc if self.kind == "layered" and bc > 0 else 0.0

    @property
    def skin_force_at_depth_nm(self) -> float:
        """Spring force where the skin bottoms out (Nm); 0 for a single-layer sample."""
        if self.kind != "layered":
            return 0.0
        return self._skin_force(self.layer_depth_rad)

    def _skin_force(self, p: float) -> float:
        return _law_force(self.stiffness_at_ref_nm_per_rad, self.scale_nm, self.hardening_per_rad, p)

    def spring_force_nm(self, penetration_rad: float) -> float:
        p = penetration_rad
        if p <= 0:
            return 0.0
        if p <= self.depth_rad:
            return self._skin_force(p)
        q = p - self.layer_depth_rad
        return self.skin_force_at_depth_nm + _law_force(
            self.core_stiffness_nm_per_rad, self.core_scale_nm, self.core_hardening_per_rad, q)

    def tangent_stiffness_nm_per_rad(self, penetration_rad: float) -> float:
        p = penetration_rad
        if p <= 0:
            return 0.0
        if p <= self.depth_rad:
            return _law_tangent(self.stiffness_at_ref_nm_per_rad, self.scale_nm, self.hardening_per_rad, p)
        q = p - self.layer_depth_rad
        return _law_tangent(self.core_stiffness_nm_per_rad, self.core_scale_nm, self.core_hardening_per_rad, q)

    def penetration_at_force_rad(self, force_nm: float) -> float:
        """Inverse of the spring law (static penetration that gives ``force_nm``)."""
        if force_nm <= 0:
            return 0.0
        f_depth = self.skin_force_at_depth_nm
        if self.kind != "layered" or force_nm <= f_depth:
            return _law_inverse(self.stiffness_at_ref_nm_per_rad, self.scale_nm, self.hardening_per_rad, force_nm)
        return self.layer_depth_rad + _law_inverse(
            self.core_stiffness_nm_per_rad, self.core_scale_nm, self.core_hardening_per_rad, force_nm - f_depth)


class SwapSequence(StrictModel):
    """The object in the gripper at the start, and the objects put in at ``at_s``."""

    first: str = Field(min_length=1)
    at_s: list[float] = Field(min_length=1, max_length=MAX_SWAPS)
    then: list[str] = Field(min_length=1, max_length=MAX_SWAPS)

    @model_validator(mode="after")
    def _check(self) -> SwapSequence:
        if len(self.at_s) != len(self.then):
            raise ValueError(f"at_s has {len(self.at_s)} times but then names {len(self.then)} samples")
        if self.at_s[0] <= 0 or any(b <= a for a, b in zip(self.at_s, self.at_s[1:], strict=False)):
            raise ValueError(f"at_s must be > 0 and strictly increasing, got {self.at_s}")
        return self


class SampleFile(StrictModel):
    samples: dict[str, Sample]
    swaps: dict[str, SwapSequence] = {}

    @model_validator(mode="after")
    def _swap_names(self) -> SampleFile:
        for name, sw in self.swaps.items():
            unknown = [s for s in (sw.first, *sw.then) if s not in self.samples]
            if unknown:
                raise ValueError(
                    f"swaps.{name} names unknown sample(s) {', '.join(unknown)}; "
                    f"the file has {', '.join(self.samples)}"
                )
        return self


def load_sample_file(path: str | Path | None = None) -> SampleFile:
    """A samples file: its samples and its swap sequences."""
    p = Path(path) if path else DEFAULT_SAMPLES_PATH
    data = read_toml(p)
    if "samples" not in data or not isinstance(data["samples"], dict) or not data["samples"]:
        raise ConfigError(f"{p}: needs at least one [samples.NAME] table")
    return validate(SampleFile, data, p)


def load_samples(path: str | Path | None = None) -> dict[str, Sample]:
    """All samples of a file, by name (``[samples.NAME]`` tables)."""
    return load_sample_file(path).samples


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

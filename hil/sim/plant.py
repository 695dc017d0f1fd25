"""The simulated gripper: motor + gear + finger + sample, with what a bench
measures (quantised encoder counts at the motor) beside the ground truth.

Dynamics (joint side, semi-implicit Euler over sub-steps no longer than
``max_substep_s``)::

    J x'' = tau(t - delay) + noise - f_contact(x - gap, x') - Fc tanh(x'/w) - B x'

f_contact is the sample's law (hil.sim.samples) and is exactly zero, spring and
damping alike, while x <= gap (the gripper open): the finger leaves the object
freely and nothing sticks. ``in_contact`` (x > gap) is part of the ground truth.

Object swaps: up to MAX_SWAPS (time, sample) entries in the record; at the first
step whose start time reaches an entry, the plant puts that sample in if the
finger is not in contact, and refuses (counts ``swaps_refused``, keeps the
sample) if it is, as a person would not pull an object out of a closed gripper.

The amplifier's view is motor side: counts at the motor shaft and torque at the
motor shaft (joint torque = gear * motor torque).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit
from pydantic import Field

from hil.config import CONFIG_DIR, StrictModel, load
from hil.errors import UsageError
from hil.sim.samples import MAX_SWAPS, Sample

DEFAULT_MOTOR_PATH = CONFIG_DIR / "motor.toml"
MAX_DELAY_PERIODS = 8


class MotorConfig(StrictModel):
    model: str = "MDH-4018-6750EG03SH"
    nominal_inertia_kgm2: float = Field(1.3589e-5, gt=0, le=1.0)
    gear_ratio: float = Field(3.0, gt=0, le=1000)
    encoder_counts_per_rev: int = Field(6750, ge=4, le=1 << 24)

    @property
    def joint_rad_per_count(self) -> float:
        return 2.0 * math.pi / (self.encoder_counts_per_rev * self.gear_ratio)


class PlantConfig(StrictModel):
    inertia_mismatch: float = Field(0.10, gt=-0.9, le=10)
    coulomb_friction_nm: float = Field(0.004, ge=0, le=10)
    viscous_friction_nms_per_rad: float = Field(0.0005, ge=0, le=10)
    friction_smoothing_rad_s: float = Field(0.05, gt=0, le=100)
    torque_noise_nm: float = Field(0.001, ge=0, le=10)
    actuation_delay_periods: int = Field(1, ge=0, le=MAX_DELAY_PERIODS)
    max_substep_s: float = Field(5e-5, ge=1e-6, le=0.01)  # below 1 us: a hang, not accuracy
    contact_gap_rad: float = Field(0.0, ge=0, le=3.0)
    # where the finger is at the start; the encoder reads it (x = 0 is the plant's origin), so
    # a negative start with no gap is a gripper zeroed at the surface and then opened
    start_position_rad: float = Field(0.0, ge=-3.0, le=3.0)


class MotorFile(StrictModel):
    motor: MotorConfig = MotorConfig()
    plant: PlantConfig = PlantConfig()


def load_plant_config(path: str | Path | None = None) -> MotorFile:
    """configs/motor.toml: ``.motor`` (datasheet) and ``.plant`` (simulated truth)."""
    return load(MotorFile, path or DEFAULT_MOTOR_PATH)


CONTACT_PARAMS = (
    "contact_scale_nm", "hardening_per_rad", "linear_k_nm_per_rad", "damping_nms_per_rad",
    "layer_depth_rad", "core_scale_nm", "core_hardening_per_rad", "core_k_nm_per_rad",
    "skin_force_at_depth_nm",
)


PLANT_DTYPE = np.dtype(
    [
        ("inertia_kgm2", "f8"),
        ("coulomb_nm", "f8"),
        ("viscous_nms_per_rad", "f8"),
        ("smoothing_rad_s", "f8"),
        ("noise_nm", "f8"),
        ("dt_sub_s", "f8"),
        ("n_sub", "i8"),
        ("delay", "i8"),
        ("delay_line", "f8", (MAX_DELAY_PERIODS + 1,)),
        ("delay_idx", "i8"),
        ("gap_rad", "f8"),
        # the sample in the gripper, in CONTACT_PARAMS order (hil.sim.samples)
        ("contact_scale_nm", "f8"),
        ("hardening_per_rad", "f8"),
        ("linear_k_nm_per_rad", "f8"),
        ("damping_nms_per_rad", "f8"),
        ("layer_depth_rad", "f8"),
        ("core_scale_nm", "f8"),
        ("core_hardening_per_rad", "f8"),
        ("core_k_nm_per_rad", "f8"),
        ("skin_force_at_depth_nm", "f8"),
        # object swaps: times, samples (CONTACT_PARAMS rows), progress
        ("swap_time_s", "f8", (MAX_SWAPS,)),
        ("swap_params", "f8", (MAX_SWAPS, len(CONTACT_PARAMS))),
        ("n_swaps", "i8"),
        ("swap_next", "i8"),
        ("swaps_done", "i8"),
        ("swaps_refused", "i8"),
        ("sample_index", "i8"),
        ("motor_rad_per_count", "f8"),
        ("gear", "f8"),
        ("rng", "u8"),
        ("spare_normal", "f8"),
        ("have_spare", "i8"),
        ("position_rad", "f8"),
        ("velocity_rad_s", "f8"),
        ("applied_nm", "f8"),
        ("contact_force_nm", "f8"),
        ("tangent_nm_per_rad", "f8"),
        ("in_contact", "i8"),
        ("time_s", "f8"),
        ("encoder_frozen", "i8"),
        ("frozen_count", "i8"),
    ]
)




def contact_params(sample: Sample) -> np.ndarray:
    """The sample's law as the plant record holds it (CONTACT_PARAMS order)."""
    return np.array([
        sample.scale_nm, sample.hardening_per_rad, sample.stiffness_at_ref_nm_per_rad,
        sample.damping_nms_per_rad, sample.depth_rad, sample.core_scale_nm,
        sample.core_hardening_per_rad, sample.core_stiffness_nm_per_rad or 0.0,
        sample.skin_force_at_depth_nm,
    ])


def make_plant(motor: MotorConfig, plant: PlantConfig, sample: Sample, period_s: float, seed: int = 0) -> np.ndarray:
    rec = np.zeros(1, PLANT_DTYPE)
    r = rec[0]
    r["inertia_kgm2"] = motor.nominal_inertia_kgm2 * (1.0 + plant.inertia_mismatch)
    r["coulomb_nm"] = plant.coulomb_friction_nm
    r["viscous_nms_per_rad"] = plant.viscous_friction_nms_per_rad
    r["smoothing_rad_s"] = plant.friction_smoothing_rad_s
    r["noise_nm"] = plant.torque_noise_nm
    n_sub = max(1, math.ceil(period_s / plant.max_substep_s - 1e-9))
    r["n_sub"] = n_sub
    r["dt_sub_s"] = period_s / n_sub
    r["delay"] = plant.actuation_delay_periods
    r["gap_rad"] = plant.contact_gap_rad
    r["position_rad"] = plant.start_position_rad
    r["in_contact"] = 1 if plant.start_position_rad > plant.contact_gap_rad else 0
    for name, value in zip(CONTACT_PARAMS, contact_params(sample), strict=True):
        r[name] = value
    r["motor_rad_per_count"] = 2.0 * math.pi / motor.encoder_counts_per_rev
    r["gear"] = motor.gear_ratio
    # splitmix-style seeding so seeds 0, 1, 2... give unrelated streams
    r["rng"] = np.uint64((seed * 0x9E3779B97F4A7C15 + 0x2545F4914F6CDD1D) & 0xFFFFFFFFFFFFFFFF) | np.uint64(1)
    return rec


_XS_MULT = np.uint64(0x2545F4914F6CDD1D)
_S12 = np.uint64(12)
_S25 = np.uint64(25)
_S27 = np.uint64(27)
_S11 = np.uint64(11)
_INV_2_53 = 1.0 / 9007199254740992.0


@njit(cache=True)
def _uniform(r):
    """xorshift64*: a uniform in (0, 1), state in the record (no global RNG)."""
    x = r.rng
    x ^= x >> _S12
    x ^= x << _S25
    x ^= x >> _S27
    r.rng = x
    return ((x * _XS_MULT) >> _S11) * _INV_2_53 + 0.5 * _INV_2_53


@njit(cache=True)
def _normal(r):
    if r.have_spare == 1:
        r.have_spare = 0
        return r.spare_normal
    u1 = _uniform(r)
    u2 = _uniform(r)
    mag = math.sqrt(-2.0 * math.log(u1))
    r.spare_normal = mag * math.sin(2.0 * math.pi * u2)
    r.have_spare = 1
    return mag * math.cos(2.0 * math.pi * u2)


@njit(cache=True)
def _law(scale_nm, b_per_rad, k_lin_nm_per_rad, p_rad):
    """One layer's spring force and tangent (hil.sim.samples' closed form)."""
    if b_per_rad > 0.0:
        fs = scale_nm * math.expm1(b_per_rad * p_rad)
        return fs, b_per_rad * (fs + scale_nm)
    return k_lin_nm_per_rad * p_rad, k_lin_nm_per_rad


@njit(cache=True)
def contact_force(r, position_rad, velocity_rad_s):
    """Object reaction (Nm, >= 0) and tangent stiffness (Nm/rad) at this state."""
    p = position_rad - r.gap_rad
    if p <= 0.0:  # free space: no spring and no damping force
        return 0.0, 0.0
    if p <= r.layer_depth_rad:
        fs, tangent = _law(r.contact_scale_nm, r.hardening_per_rad, r.linear_k_nm_per_rad, p)
    else:  # through the skin: the core's law from the depth on
        fc, tangent = _law(r.core_scale_nm, r.core_hardening_per_rad, r.core_k_nm_per_rad, p - r.layer_depth_rad)
        fs = r.skin_force_at_depth_nm + fc
    f = fs + r.damping_nms_per_rad * velocity_rad_s
    if f < 0.0:  # a sample pushes, never pulls (no sticking on the way out)
        f = 0.0
    return f, tangent


@njit(cache=True)
def _swap_due(r):
    """Apply (or refuse, in contact) the next scheduled object swap once its time is reached."""
    if r.swap_next >= r.n_swaps or r.time_s < r.swap_time_s[r.swap_next] - 0.5 * r.dt_sub_s:
        return
    i = r.swap_next
    r.swap_next = i + 1
    if r.position_rad - r.gap_rad > 0.0:
        r.swaps_refused += 1
        return
    row = r.swap_params[i]
    r.contact_scale_nm = row[0]
    r.hardening_per_rad = row[1]
    r.linear_k_nm_per_rad = row[2]
    r.damping_nms_per_rad = row[3]
    r.layer_depth_rad = row[4]
    r.core_scale_nm = row[5]
    r.core_hardening_per_rad = row[6]
    r.core_k_nm_per_rad = row[7]
    r.skin_force_at_depth_nm = row[8]
    r.swaps_done += 1
    r.sample_index = i + 1


@njit(cache=True)
def plant_step(p, joint_torque_nm):
    """Advance one control period with this joint torque command."""
    r = p[0]
    _swap_due(r)
    # delay line: the command computed now acts ``delay`` periods later
    n_line = r.delay + 1
    r.delay_line[r.delay_idx] = joint_torque_nm
    out_idx = r.delay_idx - r.delay
    if out_idx < 0:
        out_idx += n_line
    tau = r.delay_line[out_idx]
    r.delay_idx = r.delay_idx + 1 if r.delay_idx + 1 < n_line else 0
    r.applied_nm = tau
    noise = r.noise_nm * _normal(r)
    x = r.position_rad
    v = r.velocity_rad_s
    dt = r.dt_sub_s
    inv_j = 1.0 / r.inertia_kgm2
    fc = 0.0
    tangent = 0.0
    for _ in range(r.n_sub):
        fc, tangent = contact_force(r, x, v)
        friction = r.coulomb_nm * math.tanh(v / r.smoothing_rad_s) + r.viscous_nms_per_rad * v
        v += (tau + noise - fc - friction) * inv_j * dt
        x += v * dt
    r.position_rad = x
    r.velocity_rad_s = v
    fc, tangent = contact_force(r, x, v)
    r.contact_force_nm = fc
    r.tangent_nm_per_rad = tangent
    r.in_contact = 1 if x > r.gap_rad else 0
    r.time_s += dt * r.n_sub


@njit(cache=True)
def plant_encoder_count(p):
    """Motor-side encoder count (floor quantisation); frozen if fault-injected."""
    r = p[0]
    if r.encoder_frozen == 1:
        return r.frozen_count
    return np.int64(math.floor(r.position_rad * r.gear / r.motor_rad_per_count))


@njit(cache=True)
def plant_measured_position(p):
    """The joint position a bench computes from the encoder count (rad)."""
    r = p[0]
    return plant_encoder_count(p) * r.motor_rad_per_count / r.gear


class Truth:
    """Ground truth of the simulated finger and sample (joint side)."""

    __slots__ = ("_rec",)

    def __init__(self, rec: np.ndarray):
        self._rec = rec

    @property
    def position_rad(self) -> float:
        return float(self._rec[0]["position_rad"])

    @property
    def velocity_rad_s(self) -> float:
        return float(self._rec[0]["velocity_rad_s"])

    @property
    def contact_force_nm(self) -> float:
        return float(self._rec[0]["contact_force_nm"])

    @property
    def tangent_stiffness_nm_per_rad(self) -> float:
        return float(self._rec[0]["tangent_nm_per_rad"])

    @property
    def in_contact(self) -> bool:
        """The finger is past the contact point (penetration > 0)."""
        return bool(self._rec[0]["in_contact"])



class SimulatedGripper:
    """The plant as an amplifier sees it: motor-side torque in, encoder counts out."""

    def __init__(self, config: MotorFile, sample: Sample, period_s: float, seed: int = 0):
        self.config = config
        self.sample = sample
        self.period_s = period_s
        self.rec = make_plant(config.motor, config.plant, sample, period_s, seed)
        self.truth = Truth(self.rec)
        self._gear = config.motor.gear_ratio
        self._first = sample
        self._swap_samples: list[Sample] = []

    def schedule_swaps(self, swaps: list[tuple[float, Sample]]) -> None:
        """Put each sample in at its plant time (s), if the gripper is open then (see module docstring)."""
        if len(swaps) > MAX_SWAPS:
            raise UsageError(f"{len(swaps)} object swaps: the plant holds at most {MAX_SWAPS}")
        times = [t for t, _ in swaps]
        if any(b <= a for a, b in zip(times, times[1:], strict=False)) or (times and times[0] < self.time_s):
            raise UsageError(f"swap times must be increasing and not before now ({self.time_s:g} s): {times}")
        r = self.rec[0]
        r["n_swaps"] = len(swaps)
        r["swap_next"] = 0
        for i, (t, s) in enumerate(swaps):
            r["swap_time_s"][i] = t
            r["swap_params"][i] = contact_params(s)
        self._swap_samples = [s for _, s in swaps]

    def swap_sample(self, sample: Sample) -> None:
        """Put another object in now; refused (UsageError) while the finger touches the current one."""
        if self.rec[0]["position_rad"] - self.rec[0]["gap_rad"] > 0.0:
            raise UsageError(
                f"cannot swap {self.current_sample.label!r} for {sample.label!r}: the gripper is closed on it "
                f"(penetration {self.rec[0]['position_rad'] - self.rec[0]['gap_rad']:.4f} rad); open it first"
            )
        r = self.rec[0]
        if r["swap_next"] < r["n_swaps"]:
            raise UsageError("cannot swap by hand while scheduled swaps are pending")
        for name, value in zip(CONTACT_PARAMS, contact_params(sample), strict=True):
            r[name] = value
        self._first = sample
        r["n_swaps"] = r["swap_next"] = r["sample_index"] = 0
        self._swap_samples = []

    @property
    def sample_index(self) -> int:
        """Which sample is in: 0 the first, i after the i-th scheduled swap."""
        return int(self.rec[0]["sample_index"])

    @property
    def current_sample(self) -> Sample:
        """The sample in the gripper now."""
        i = int(self.rec[0]["sample_index"])
        return self._first if i == 0 else self._swap_samples[i - 1]

    @property
    def swaps_refused(self) -> int:
        return int(self.rec[0]["swaps_refused"])

    def step(self, motor_torque_nm: float) -> None:
        """Advance one period with this motor-shaft torque command."""
        plant_step(self.rec, motor_torque_nm * self._gear)

    def step_joint(self, joint_torque_nm: float) -> None:
        plant_step(self.rec, joint_torque_nm)

    @property
    def encoder_count(self) -> int:
        return int(plant_encoder_count(self.rec))

    @property
    def measured_position_rad(self) -> float:
        return float(plant_measured_position(self.rec))

    @property
    def applied_motor_torque_nm(self) -> float:
        return float(self.rec[0]["applied_nm"]) / self._gear

    @property
    def time_s(self) -> float:
        return float(self.rec[0]["time_s"])

    def freeze_encoder(self, frozen: bool = True) -> None:
        """Fault injection: the encoder keeps reporting its current count."""
        r = self.rec[0]
        r["frozen_count"] = plant_encoder_count(self.rec)
        r["encoder_frozen"] = 1 if frozen else 0

"""From recordings to the demonstrations a replay uses, and the checks a pair must pass."""

from __future__ import annotations

import warnings

import numpy as np

from hil.adaptation.demonstration import Demonstration, check_pair
from hil.errors import RecordingError
from hil.recording.reader import Recording

# Channels MRS replays (eq. 6): encoder position and its pseudo-derivatives, RFOB force.
DEMO_CHANNELS = {
    "position_rad": "x_meas_rad",
    "velocity_rad_s": "v_rad_s",
    "acceleration_rad_s2": "a_rad_s2",
    "force_nm": "f_rfob_nm",
}


class IdenticalDemonstrationsWarning(UserWarning):
    """Demonstrations A and B are (nearly) the same: alpha cannot be determined."""


def to_demonstration(rec: Recording) -> Demonstration:
    """The recorded response of a demonstration file, as hil.adaptation's Demonstration."""
    if rec.kind != "demonstration":
        raise RecordingError(f"{rec.path}: is a {rec.kind} recording, not a demonstration")
    if rec.truncated:
        raise RecordingError(
            f"{rec.path}: truncated demonstration (the capture was killed after "
            f"{rec.duration_s:.3f} s; no stop record); capture it again"
        )
    if rec.stop_reason != "completed":
        raise RecordingError(
            f"{rec.path}: the capture did not complete (stop reason: {rec.stop_reason!r}); "
            "capture it again"
        )
    mode = rec.mode
    if mode not in ("position", "force"):
        raise RecordingError(f"{rec.path}: demonstration mode {mode!r} is not position or force")
    arrays = {key: rec.channel(ch) for key, ch in DEMO_CHANNELS.items()}
    for key, arr in arrays.items():
        if not np.all(np.isfinite(arr)):
            raise RecordingError(f"{rec.path}: channel {DEMO_CHANNELS[key]!r} has non-finite values")
    return Demonstration(rate_hz=rec.rate_hz, mode=mode, sample=str(rec.sample or ""),
                         meta={"path": str(rec.path)}, **arrays)


def den_profile(a: Demonstration, b: Demonstration, *, m: float, d: float, k: float) -> np.ndarray:
    """den of eq. (14) along the demonstrations for an object of impedance (m, d, k)."""
    return (a.force_nm - b.force_nm + k * (b.position_rad - a.position_rad)
            + d * (b.velocity_rad_s - a.velocity_rad_s)
            + m * (b.acceleration_rad_s2 - a.acceleration_rad_s2))


def _rel_rms(a: np.ndarray, b: np.ndarray) -> float:
    scale = float(np.sqrt(np.mean(a * a)))
    return float(np.sqrt(np.mean((a - b) ** 2))) / scale if scale > 0 else 0.0


def check_replay_pair(a: Demonstration, b: Demonstration, *, den_min: float = 0.001,
                      k_range_nm_per_rad: tuple[float, float] = (0.5, 20.0),
                      small_fraction: float = 0.95, min_difference: float = 0.02) -> bool:
    """Refuse a pair that cannot be blended; warn when alpha cannot be determined.

    Different rates, lengths or modes are a UsageError (hil.adaptation's check).

    alpha_A comes from den of eq. (14), the difference between A and B weighed by
    the object's impedance. It cannot be determined, and the replay should be MRS
    with A, when

    - |den| stays below ``den_min`` (where alpha_A falls back to 1) on at least
      ``small_fraction`` of the ticks for every object stiffness in
      ``k_range_nm_per_rad`` (identical demonstrations), or
    - A and B differ by less than ``min_difference`` (relative RMS) in position and
      in force: two grasps of the same object, whose den is measurement noise that
      would swing alpha_A between its clamps.

    Either case gets an IdenticalDemonstrationsWarning saying so, and False is
    returned; True otherwise.
    """
    check_pair(a, b)
    fractions = []
    for k in np.geomspace(*k_range_nm_per_rad, 7):
        den = den_profile(a, b, m=1.5e-5, d=0.005, k=float(k))
        fractions.append(float(np.mean(np.abs(den) < den_min)))
    rel_x = _rel_rms(a.position_rad, b.position_rad)
    rel_f = _rel_rms(a.force_nm, b.force_nm)
    same = a.meta.get("path") and a.meta.get("path") == b.meta.get("path")
    who = f"demonstrations A ({a.sample or '?'}) and B ({b.sample or '?'})"
    if min(fractions) >= small_fraction:
        why = (("are the same file" if same else "are identical")
               + f": |den| of eq. (14) stays below adaptation.den_min = {den_min:g} on "
               f"{100 * min(fractions):.0f}% or more of the ticks for any object stiffness "
               f"from {k_range_nm_per_rad[0]:g} to {k_range_nm_per_rad[1]:g} N m/rad")
    elif max(rel_x, rel_f) < min_difference:
        why = (f"differ by only {100 * rel_x:.2f}% in position and {100 * rel_f:.2f}% in "
               f"force (RMS): two grasps of the same object, whose den (eq. 14) is "
               "measurement noise that would swing alpha_A between its clamps")
    else:
        return True
    warnings.warn(
        f"{who} {why}; alpha cannot be determined, so the adaptive replay falls back to "
        "alpha_A = 1, i.e. MRS with A. Capture B on an object of a different stiffness.",
        IdenticalDemonstrationsWarning, stacklevel=2,
    )
    return False

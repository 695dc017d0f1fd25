"""How deep the position experiment presses a row of samples.

Eq. (19) presses 4 pi / 9 = 1.40 rad into every sample. A sample with a tangent
stiffness of 15 N m/rad at 0.2 N m (the top of the randomized range) would need
more than 21 N m for that, beyond configs/safety.toml's 12 N m force limit and
the motor's joint command range: its own pure-position demonstration would trip.
So the harness scales eq. (19) for a row by ``s <= 1`` such that pure position
control of the row's stiffest sample presses at most ``PRESS_FORCE_FRACTION`` of
the force limit at the peak (a static figure; the spring law of hil.sim.samples).
Table 2's row needs no scaling (hard springs: 8.36 N m at 1.40 rad, under 8.4).
"""

from __future__ import annotations

from hil.control.commands import POSITION_AMPLITUDE_RAD
from hil.safety.config import LimitsConfig
from hil.sim.samples import Sample, experiment_samples

PRESS_FORCE_FRACTION = 0.7
POSITION_PEAK_RAD = 4.0 * POSITION_AMPLITUDE_RAD   # eq. (19)'s peak: pi/9 x 4


def position_scale(samples: dict[str, Sample], limits: LimitsConfig) -> float:
    """The factor on eq. (19) for the position row of ``samples`` (1 for Table 2's)."""
    names = experiment_samples(samples, "position").values()
    if not names:
        return 1.0
    f_max = PRESS_FORCE_FRACTION * limits.force_limit_nm
    depth = min(samples[n].penetration_at_force_rad(f_max) for n in names)
    return min(1.0, depth / POSITION_PEAK_RAD)

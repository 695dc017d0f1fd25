"""How deep the position experiment presses a row of samples.

Eq. (19) presses 4 pi / 9 = 1.40 rad into every sample. A sample with a tangent
stiffness of 15 N m/rad at 0.2 N m (the top of the randomized range) would need
more than 21 N m for that, beyond configs/safety.toml's 12 N m force limit and
the motor's joint command range: its own pure-position demonstration would trip.
So the harness scales eq. (19) for a row by ``s <= 1`` such that pure position
control of the row's stiffest sample presses at most ``PRESS_FORCE_NM`` at the
peak (a static figure from the spring law of hil.sim.samples): 70% of the 12 N m
force limit of configs/safety.toml. It is a property of the samples, not of the
run's safety file: a tighter ``--safety`` makes trials trip as it would at the
bench instead of making the experiment shallower. Table 2's row needs no
scaling (hard springs: 8.36 N m at 1.40 rad, under 8.4).
"""

from __future__ import annotations

from hil.control.commands import POSITION_AMPLITUDE_RAD
from hil.sim.samples import Sample, experiment_samples

PRESS_FORCE_NM = 8.4   # 70% of configs/safety.toml's force_limit_nm = 12
POSITION_PEAK_RAD = 4.0 * POSITION_AMPLITUDE_RAD   # eq. (19)'s peak: pi/9 x 4


def position_scale(samples: dict[str, Sample]) -> float:
    """The factor on eq. (19) for the position row of ``samples`` (1 for Table 2's)."""
    names = experiment_samples(samples, "position").values()
    if not names:
        return 1.0
    depth = min(samples[n].penetration_at_force_rad(PRESS_FORCE_NM) for n in names)
    return min(1.0, depth / POSITION_PEAK_RAD)

"""Hand-over between position and force control at contact and at release.

A force demonstration that lets go (hil.control.commands.force_cycle_commands)
approaches the object under position control, hands over to force control when
the bench sees the contact, and hands back to position control to open. The
weights of the control law (eqs. 2-6, hil.control.law) move between
(w_pos, w_for) = (1, 0) and (0, 1) as ramps; what triggers them is what a bench
measures. Per tick, with the demonstration's grasp intent g (1 hold, 0 let go):

    approach   g = 1, not touched: (1, 0), x_cmd from the table (closing ramp)
    touch      g = 1 and the 50 Hz-filtered RFOB force f_fb >= touch_force_nm:
               latch x_t = x_fb and f_t = f_fb once per grasp
    hand-over  w_for ramps 0 -> 1 over blend_s; meanwhile the position term holds
               x_t and the force command ramps from f_t to eq. (20) with w_for, so
               neither term asks for a step
    in contact (0, 1), eq. (20)
    release    g = 0: latch x_r = x_fb; w_for ramps 1 -> 0 over blend_s and x_cmd
               goes from x_r to the table's open position along a raised cosine
               of release_s. Position control takes over where the finger is: the
               DOB term of the law already cancels the object's push, so holding
               x_r needs no force step.

Why the filtered RFOB force: it is the force the force loop feeds back, so the
hand-over starts exactly when the force loop would see the object. Position
cannot tell contact by itself at a bench (the object's surface is where zeroing
found it, to a few mrad). Why ramps and not a switch: at the switch the two
terms ask for different torques (the position term for what it took to get to
x_t, the force term K_for (f_cmd - f_fb)); a ramp of a few force-loop time
constants turns that difference into a smooth transfer. The figures that chose
blend_s and the measured force overshoot are in docs/transitions.md.
"""

from __future__ import annotations

import math

from numba import njit
from pydantic import Field

from hil.config import StrictModel

# fields of the controller record (hil.control.method.CTRL_DTYPE) the hand-over uses
HANDOVER_FIELDS = [
    ("ho_touch_nm", "f8"),       # contact threshold on the filtered RFOB force
    ("ho_blend_step", "f8"),     # weight change per tick (period / blend_s)
    ("ho_release_step", "f8"),   # release ramp progress per tick (period / release_s)
    ("ho_w_for", "f8"),          # current force weight; w_pos = 1 - w_for
    ("ho_touched", "i8"),        # 1 from the touch to the release of a grasp
    ("ho_x_latch", "f8"),        # position held at touch / left from at release (rad)
    ("ho_f_latch", "f8"),        # filtered RFOB force at touch (Nm)
    ("ho_release", "f8"),        # release ramp progress, 0..1
]


class HandoverConfig(StrictModel):
    touch_force_nm: float = Field(0.02, gt=0, le=10)
    blend_s: float = Field(0.05, gt=0, le=1)
    release_s: float = Field(0.15, gt=0, le=10)


def init_handover(rec, cfg: HandoverConfig, period_s: float) -> None:
    """Set the hand-over fields of a controller record (one row) for this loop period."""
    rec["ho_touch_nm"] = cfg.touch_force_nm
    rec["ho_blend_step"] = min(1.0, period_s / cfg.blend_s)
    rec["ho_release_step"] = min(1.0, period_s / cfg.release_s)
    rec["ho_w_for"] = 0.0
    rec["ho_touched"] = 0
    rec["ho_release"] = 1.0


@njit(cache=True)
def handover_step(r, intent, x_table_rad, f_table_nm, x_fb_rad, f_fb_nm):
    """One tick of the hand-over; returns (w_pos, w_for, x_cmd_rad, f_cmd_nm)."""
    if intent > 0.5:
        if r.ho_touched == 0 and f_fb_nm >= r.ho_touch_nm:
            r.ho_touched = 1
            r.ho_x_latch = x_fb_rad
            r.ho_f_latch = f_fb_nm
        if r.ho_touched == 1:
            w = min(1.0, r.ho_w_for + r.ho_blend_step)
            r.ho_w_for = w
            x_cmd = r.ho_x_latch
            # raised cosine: no slope step in the force command at either end of the blend
            f_cmd = r.ho_f_latch + (f_table_nm - r.ho_f_latch) * (0.5 - 0.5 * math.cos(math.pi * w))
        else:
            # approach (or still releasing when the next grasp starts: finish the blend)
            w = max(0.0, r.ho_w_for - r.ho_blend_step)
            r.ho_w_for = w
            x_cmd = x_table_rad
            f_cmd = f_table_nm
    else:
        if r.ho_touched == 1:
            r.ho_touched = 0
            r.ho_x_latch = x_fb_rad
            r.ho_release = 0.0
        w = max(0.0, r.ho_w_for - r.ho_blend_step)
        r.ho_w_for = w
        rel = min(1.0, r.ho_release + r.ho_release_step)
        r.ho_release = rel
        s = 0.5 - 0.5 * math.cos(math.pi * rel)
        x_cmd = r.ho_x_latch + (x_table_rad - r.ho_x_latch) * s
        f_cmd = f_table_nm
    return 1.0 - w, w, x_cmd, f_cmd

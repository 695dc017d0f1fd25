"""Hypothesis strategies for the bounded argparse types of hil.argtypes (finite_float,
int_range): values outside an option's range, and values inside it."""

from __future__ import annotations

import math

from hypothesis import strategies as st


def outside(t) -> st.SearchStrategy[str]:
    lo, hi, lo_open, hi_open = t.bounds
    bad = [st.sampled_from(["nan", "inf", "-inf", "NaN", "1e400", "", "abc", "0x", "1,5",
                            "--", " "])]
    if lo is not None:
        below = st.floats(max_value=lo, allow_nan=False, allow_infinity=False,
                          exclude_max=not lo_open)
        if t.kind == "int":
            below = st.integers(max_value=math.ceil(lo) - 1)
        bad.append(below.map(repr))
    if hi is not None:
        above = st.floats(min_value=hi, allow_nan=False, allow_infinity=False,
                          exclude_min=not hi_open)
        if t.kind == "int":
            above = st.integers(min_value=math.floor(hi) + 1)
        bad.append(above.map(repr))
    if t.kind == "int":
        bad.append(st.floats(allow_nan=False, allow_infinity=False)
                   .filter(lambda v: v != int(v)).map(repr))
    return st.one_of(bad)


def inside(t) -> st.SearchStrategy:
    lo, hi, lo_open, hi_open = t.bounds
    if t.kind == "int":
        return st.integers(min_value=lo, max_value=hi)
    return st.floats(min_value=lo, max_value=hi, exclude_min=lo_open, exclude_max=hi_open,
                     allow_nan=False, allow_infinity=False)

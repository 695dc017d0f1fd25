"""Hardware-in-the-loop position/force control of a 1-DOF rotary gripper.

Subpackages: ``jobs`` (capture, replay, zero, demo over either bench), ``recording``
(MCAP files, bus logs), ``control`` (DOB, RFOB, filters, position/force/hybrid control,
MRS, excitation), ``estimation`` (sliding-window impedance regression),
``adaptation`` (alpha blending of two demonstrations), ``sim`` (plant, samples,
simulated amplifier), ``drivers`` (transports, amplifier driver), ``runtime``
(fixed-rate scheduler, supervisor, recorder hand-off), ``experiments`` (the
paper's Section III harness).
"""

from hil import _numba_cache

__version__ = "0.1.0"

# Before any @njit(cache=True) below is decorated: cache keyed on the package source.
NUMBA_CACHE_PATH = _numba_cache.configure()

"""One closed-loop trial run directly against the simulated plant (no bus).

The loop is compiled, but it calls the very same ``controller_tick`` the HIL
runtime calls per tick, and the same ``plant_step`` the simulated amplifier
calls: one implementation of the method, two ways to drive it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from hil.adaptation.demonstration import Demonstration
from hil.control.method import OUT_DTYPE, Controller, ControlMode, controller_tick
from hil.sim.plant import SimulatedGripper, plant_measured_position, plant_step

TRUTH_FIELDS = [
    ("true_position_rad", "f8"),
    ("true_velocity_rad_s", "f8"),
    ("true_force_nm", "f8"),
    ("true_stiffness_nm_per_rad", "f8"),
    ("true_in_contact", "f8"),  # 1.0 while the finger is past the contact point (issue 14)
]
LOG_DTYPE = np.dtype(OUT_DTYPE.descr + TRUTH_FIELDS)
N_OUT = len(OUT_DTYPE.names)


@njit(cache=True)
def _run_loop(
    n, plant, log, out_flat,
    c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc, exc_ring, omega,
    est, est_ring, est_normal, est_rhs, est_work, al, out,
):
    for k in range(n):
        pr = plant[0]
        log[k, N_OUT] = pr.position_rad
        log[k, N_OUT + 1] = pr.velocity_rad_s
        log[k, N_OUT + 2] = pr.contact_force_nm
        log[k, N_OUT + 3] = pr.tangent_nm_per_rad
        log[k, N_OUT + 4] = pr.in_contact
        x = plant_measured_position(plant)
        tau = controller_tick(
            c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc, exc_ring, omega,
            est, est_ring, est_normal, est_rhs, est_work, al, out, x,
        )
        plant_step(plant, tau)
        for i in range(N_OUT):
            log[k, i] = out_flat[i]


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


@dataclass
class TrialResult:
    """A trial's log (LOG_DTYPE structured array) and its errors against a reference."""

    log: np.ndarray
    rate_hz: float
    mode: ControlMode
    sample: str
    reference_position_rad: np.ndarray | None = None
    reference_force_nm: np.ndarray | None = None

    @property
    def rmse_position_measured_rad(self) -> float:
        """Filtered encoder position (what the controller feeds back) vs the reference."""
        return rmse(self.log["x_fb_rad"], self._ref_pos())

    @property
    def rmse_position_true_rad(self) -> float:
        return rmse(self.log["true_position_rad"], self._ref_pos())

    @property
    def rmse_force_measured_nm(self) -> float:
        """Filtered RFOB force vs the reference."""
        return rmse(self.log["f_fb_nm"], self._ref_force())

    @property
    def rmse_force_true_nm(self) -> float:
        return rmse(self.log["true_force_nm"], self._ref_force())

    def _ref_pos(self) -> np.ndarray:
        if self.reference_position_rad is None:
            raise ValueError("trial has no position reference")
        return self.reference_position_rad

    def _ref_force(self) -> np.ndarray:
        if self.reference_force_nm is None:
            raise ValueError("trial has no force reference")
        return self.reference_force_nm

    def demonstration(self, mode: str) -> Demonstration:
        """The recorded response values MRS replays: encoder x, x', x'' and RFOB force."""
        return Demonstration(
            rate_hz=self.rate_hz,
            position_rad=self.log["x_meas_rad"].copy(),
            velocity_rad_s=self.log["v_rad_s"].copy(),
            acceleration_rad_s2=self.log["a_rad_s2"].copy(),
            force_nm=self.log["f_rfob_nm"].copy(),
            mode=mode,
            sample=self.sample,
        )


def run_direct(
    controller: Controller,
    gripper: SimulatedGripper,
    *,
    reference_position_rad: np.ndarray | None = None,
    reference_force_nm: np.ndarray | None = None,
) -> TrialResult:
    """Run the controller against the plant for the whole command; return the log."""
    n = controller.n_ticks - controller.tick
    log2d = np.zeros((n, len(LOG_DTYPE.names)))
    out_flat = controller.out.view(np.float64)  # aliases the controller's output record
    _run_loop(n, gripper.rec, log2d, out_flat, *controller.args)
    return TrialResult(
        log=log2d.view(LOG_DTYPE).reshape(n),
        rate_hz=controller.rate_hz,
        mode=controller.mode,
        sample=gripper.sample.label,
        reference_position_rad=reference_position_rad,
        reference_force_nm=reference_force_nm,
    )

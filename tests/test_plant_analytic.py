"""The simulated plant, the ground truth of every physics test, against a closed form.

With a linear sample (no hardening), no Coulomb friction and no torque noise, the
plant is J x'' + (c + B) x' + k x = tau(t - T_delay): a torque step gives the
textbook underdamped step response, computed here from J, c, B, k alone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.sim.plant import MotorConfig, MotorFile, PlantConfig, SimulatedGripper
from hil.sim.samples import Sample

RATE = 2000.0
PERIOD = 1.0 / RATE
K_NM_PER_RAD = 3.0
C_NMS_PER_RAD = 0.0022      # the sample's damping
B_NMS_PER_RAD = 0.0005      # the motor's viscous friction
MISMATCH = 0.1              # true inertia = nominal * 1.1
TAU_NM = 0.3                # joint torque step: x settles at 0.1 rad
DELAY_PERIODS = 1


def _gripper(delay=DELAY_PERIODS, max_substep_s=5e-5):
    motor = MotorConfig()
    plant = PlantConfig(inertia_mismatch=MISMATCH, coulomb_friction_nm=0.0,
                        viscous_friction_nms_per_rad=B_NMS_PER_RAD, torque_noise_nm=0.0,
                        actuation_delay_periods=delay, contact_gap_rad=0.0,
                        max_substep_s=max_substep_s)
    sample = Sample(label="linear", stiffness_at_ref_nm_per_rad=K_NM_PER_RAD,
                    hardening_per_rad=0.0, damping_nms_per_rad=C_NMS_PER_RAD)
    return SimulatedGripper(MotorFile(motor=motor, plant=plant), sample, PERIOD, seed=0)


def _step_response(t_s):
    """x(t) of J x'' + c x' + k x = tau 1(t), from rest (underdamped)."""
    j = MotorConfig().nominal_inertia_kgm2 * (1 + MISMATCH)
    c = C_NMS_PER_RAD + B_NMS_PER_RAD
    wn = math.sqrt(K_NM_PER_RAD / j)
    zeta = c / (2 * math.sqrt(K_NM_PER_RAD * j))
    wd = wn * math.sqrt(1 - zeta**2)
    t = np.maximum(t_s, 0.0)
    x = TAU_NM / K_NM_PER_RAD * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
    v = TAU_NM / K_NM_PER_RAD * np.exp(-zeta * wn * t) * (wn**2 / wd) * np.sin(wd * t)
    return x, v, zeta


def _simulate(n, **kw):
    g = _gripper(**kw)
    x = np.zeros(n)
    v = np.zeros(n)
    f = np.zeros(n)
    for i in range(n):
        g.step_joint(TAU_NM)
        x[i] = g.truth.position_rad
        v[i] = g.truth.velocity_rad_s
        f[i] = g.truth.contact_force_nm
    return g, x, v, f


def test_torque_step_matches_the_closed_form_spring_damper_response():
    n = 400  # 0.2 s: about 14 periods of the 71 Hz oscillation
    g, x, v, f = _simulate(n)
    t_end = np.arange(1, n + 1) * PERIOD
    x_ref, v_ref, zeta = _step_response(t_end - DELAY_PERIODS * PERIOD)  # the torque acts one period late
    assert 0.15 < zeta < 0.25  # underdamped: the overshoot and the ringing are tested too
    assert x.max() > 0.15      # overshoot of ~50% seen
    # measured: max |x - x_ref| 1.07e-3 rad (of a 0.1 rad step), max |v - v_ref| 0.18 rad/s
    # (of 34): the first-order error of semi-implicit Euler at 50 us sub-steps; bounds 2x
    err_x = np.max(np.abs(x - x_ref))
    assert err_x < 2.2e-3
    assert np.max(np.abs(v - v_ref)) < 0.36
    # the contact force is the spring-damper of the sample (not the motor's friction)
    np.testing.assert_allclose(f, K_NM_PER_RAD * x + C_NMS_PER_RAD * v, rtol=1e-12, atol=1e-15)
    assert g.truth.tangent_stiffness_nm_per_rad == K_NM_PER_RAD
    # and that error is the integrator's: 10x smaller sub-steps, ~10x smaller error
    _, x_fine, _, _ = _simulate(n, max_substep_s=5e-6)
    assert np.max(np.abs(x_fine - x_ref)) < err_x / 5


def test_actuation_delay_holds_the_first_periods_at_rest():
    g = _gripper(delay=3)
    for _ in range(3):
        g.step_joint(TAU_NM)
        assert g.truth.position_rad == 0.0 and g.truth.velocity_rad_s == 0.0
    g.step_joint(TAU_NM)
    assert g.truth.position_rad > 0.0


def test_encoder_count_is_the_floor_of_the_motor_angle():
    g = _gripper()
    for _ in range(40):
        g.step_joint(TAU_NM)
    motor_rad_per_count = 2 * math.pi / MotorConfig().encoder_counts_per_rev
    x = g.truth.position_rad
    assert g.encoder_count == math.floor(x * MotorConfig().gear_ratio / motor_rad_per_count)
    assert 0 <= x - g.measured_position_rad < motor_rad_per_count / MotorConfig().gear_ratio
    assert g.applied_motor_torque_nm == pytest.approx(TAU_NM / MotorConfig().gear_ratio)

"""The contact estimator's edge-timed position (hil.estimation.contact.edge_timed_position, run
here over a series by edge_timed_series): between encoder edges the finger moves on at the
edge-to-edge velocity while the motion is regular, inside the reading's cell, and holds at the
crossed boundary otherwise."""

from __future__ import annotations

import math

import numpy as np

from hil.control.config import load_gains
from hil.estimation.contact import edge_timed_series
from hil.estimation.impedance import EstimatorBuffers
from hil.sim.plant import load_plant_config

RATE_HZ = 10_000.0
STEP_RAD = load_plant_config().motor.joint_rad_per_count


def _refined(x_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    es = load_gains().estimator.model_copy(update={"method": "contact"})
    buf = EstimatorBuffers(800.0, 0.1, 1 / RATE_HZ, 1e-9, "contact", **es.contact_settings())
    readings = np.floor(x_true / STEP_RAD) * STEP_RAD      # the simulated encoder's quantization
    out = np.zeros_like(x_true)
    edge_timed_series(buf.rec, readings, out)
    return readings, out


def test_the_configured_step_is_the_motor_files():
    assert math.isclose(load_gains().estimator.encoder_step_rad, STEP_RAD, rel_tol=1e-4)


def test_a_slow_press_is_tracked_closer_than_the_reading_and_never_leaves_its_cell():
    t = np.arange(20_000) / RATE_HZ
    # 0.02 rad/s: one step every 15 ms, the slow motion of a hold
    ramp = 0.02 * t + 0.3 * STEP_RAD
    readings, refined = _refined(ramp)
    err_reading = np.sqrt(np.mean((readings - ramp)[1000:] ** 2))
    assert np.sqrt(np.mean((refined - ramp)[1000:] ** 2)) < err_reading / 50   # measured 1/135: regular motion
    # with a 3 Hz wobble the intervals are irregular near its turns and the estimate holds there;
    # it also holds wherever an edge comes later than the last interval (the wobble slowing):
    # measured 1/1.38 (1/2.1 before that rule, which the impacts of force cycles need: next test)
    wobble = ramp + 0.001 * np.sin(2 * math.pi * 3 * t)
    readings, refined = _refined(wobble)
    err_reading = np.sqrt(np.mean((readings - wobble)[1000:] ** 2))
    assert np.sqrt(np.mean((refined - wobble)[1000:] ** 2)) < err_reading / 1.25
    assert np.all(refined >= readings) and np.all(refined <= readings + STEP_RAD)


def test_at_a_reversal_the_estimate_stops_and_on_an_edge_it_is_on_the_crossed_boundary():
    x = np.concatenate([np.linspace(0.0, 10.5 * STEP_RAD, 2000), np.linspace(10.5 * STEP_RAD, 2.2 * STEP_RAD, 2000)])
    readings, refined = _refined(x)
    edges = np.flatnonzero(np.diff(readings)) + 1
    for i in edges:
        up = readings[i] > readings[i - 1]
        boundary = readings[i] if up else readings[i - 1]
        assert abs(refined[i] - boundary) < 1e-12 * 1e3  # on the boundary (float rounding of c x step)
    # after the turn (at tick 2000) the estimate holds at each crossed boundary until two
    # intervals in the new direction agree; from the third edge down it moves on, downward
    down = [i for i in edges if i > 2000]
    assert np.ptp(refined[down[0]:down[1]]) < 1e-12 and np.ptp(refined[down[1]:down[2]]) < 1e-12
    assert refined[down[2] + 5] < refined[down[2]]
    assert np.all(refined <= readings + STEP_RAD)


def test_when_the_next_edge_is_late_the_estimate_holds_at_the_crossed_boundary():
    """An impact: the finger closes at 1.5 rad/s (an edge every 2 ticks) and stops dead 0.4 of a
    step into a cell. Once the next edge is later than the last interval the finger has slowed,
    and the estimate holds at the boundary it crossed (0.4 step off) instead of running on to the
    cell's far end (0.6 step off, where the old rule kept it until the next edge)."""
    v = 1.5
    n_move = int(round((20.4 * STEP_RAD / v) * RATE_HZ))
    x = np.concatenate([v * np.arange(n_move) / RATE_HZ, np.full(200, v * n_move / RATE_HZ)])
    readings, refined = _refined(x)
    last_edge = int(np.flatnonzero(np.diff(readings))[-1]) + 1
    boundary = readings[last_edge]
    # while edges come on time it runs ahead with the motion, inside the cell
    assert refined[last_edge + 1] > boundary
    # from one interval (2 ticks) after the last edge on: at the crossed boundary
    assert np.all(np.abs(refined[last_edge + 3:] - boundary) < 1e-12)
    assert np.all(np.abs(refined[last_edge + 3:] - x[last_edge + 3:]) < 0.5 * STEP_RAD)

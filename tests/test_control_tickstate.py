"""Controller.step through its TickState (hil.control.tickstate): the same torques as the
compiled tick on the records themselves, on the same records, and a copied controller is
an independent one (the runtime's warm-up steps a deep copy before the real run)."""

from __future__ import annotations

import copy
import pickle

import numpy as np

from hil.control.commands import paper_position_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode, controller_tick

RATE_HZ = 10_000.0


def _pair():
    xc = paper_position_command(RATE_HZ, 0.05)
    g = load_gains()
    return (Controller(g, RATE_HZ, ControlMode.POSITION, position_cmd_rad=xc),
            Controller(g, RATE_HZ, ControlMode.POSITION, position_cmd_rad=xc))


def _positions(n: int) -> np.ndarray:
    return 0.02 * np.sin(np.arange(n) * 2e-3) + 1e-3 * np.cos(np.arange(n) * 0.37)


def test_step_gives_the_compiled_ticks_torques_and_writes_the_same_records():
    a, b = _pair()
    xs = _positions(400)
    tau_step = [a.step(float(x)) for x in xs]
    tau_tick = [controller_tick(*b.args, float(x)) for x in xs]
    assert tau_step == tau_tick  # bit for bit: one compiled body
    assert a.out.tobytes() == b.out.tobytes()
    assert a.estimator.rec.tobytes() == b.estimator.rec.tobytes()
    assert int(a.ctrl[0]["tick"]) == 400


def test_a_deep_copy_steps_on_its_own_records_and_pickles():
    a, b = _pair()
    xs = _positions(300)
    for x in xs[:100]:
        a.step(float(x))
        b.step(float(x))
    twin = copy.deepcopy(a)
    assert twin.ctrl is not a.ctrl
    for x in xs[100:200]:
        twin.step(float(x))  # moves only the copy
    assert int(a.ctrl[0]["tick"]) == 100 and int(twin.ctrl[0]["tick"]) == 200
    assert a.out.tobytes() == b.out.tobytes()
    for x in xs[100:200]:
        a.step(float(x))
    assert a.out.tobytes() == twin.out.tobytes()  # the copy ran the same ticks as the original
    again = pickle.loads(pickle.dumps(a))
    assert again.step(float(xs[200])) == a.step(float(xs[200]))

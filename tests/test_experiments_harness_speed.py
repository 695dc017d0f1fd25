"""What the reproduction's speed-ups must not change: a reused log buffer gives the same
log as a fresh one (tripping trials included), the forked pool with shared demonstration
tables gives the numbers and kept logs of one job, and the side-by-side figure calls
return what the calls return, in order, or raise the first call's error."""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest

from hil.control.commands import paper_position_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.experiments import reproduce as rp
from hil.experiments.parallel import run_calls
from hil.experiments.patterns import PATTERNS
from hil.experiments.trial import LOG_DTYPE, make_log_buffer, run_direct
from hil.safety.config import LimitsConfig
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples

RATE = 2000.0


def _trial(limits: LimitsConfig, buffer=None):
    cmd = paper_position_command(RATE, 2.0)
    ctrl = Controller(load_gains(), RATE, ControlMode.POSITION, position_cmd_rad=cmd, limits=limits)
    grip = SimulatedGripper(load_plant_config(), load_samples()["hard_springs"], 1 / RATE, seed=1)
    return run_direct(ctrl, grip, reference_position_rad=cmd, limits=limits, log_buffer=buffer)


@pytest.mark.parametrize("force_limit_nm", [1.0, 30.0])   # 1 N m trips about 0.6 s in; 30 N m never
def test_a_reused_log_buffer_gives_the_fresh_log(force_limit_nm):
    limits = LimitsConfig(force_limit_nm=force_limit_nm)
    fresh = _trial(limits)
    buf = make_log_buffer(int(RATE * 2.0) + 7)
    buf[:] = np.nan   # an earlier trial's leftovers must not show through anywhere
    reused = _trial(limits, buf)
    assert fresh.failed == (force_limit_nm == 1.0) == reused.failed
    assert reused.log.dtype == LOG_DTYPE and len(reused.log) == len(fresh.log) == 4000
    assert np.shares_memory(reused.log, buf)
    assert fresh.log.tobytes() == reused.log.tobytes()
    assert reused.stats == fresh.stats


def test_a_log_buffer_of_the_wrong_shape_is_refused():
    with pytest.raises(ValueError, match="log_buffer must be C-contiguous float64 of at least"):
        _trial(LimitsConfig(), make_log_buffer(100))
    with pytest.raises(ValueError, match="log_buffer must be C-contiguous float64"):
        _trial(LimitsConfig(), make_log_buffer(8000)[::2])


@pytest.mark.timeout(120)
def test_forked_pool_gives_the_numbers_and_kept_logs_of_one_job():
    keep = (("position", 3, 4, "proposed"), ("force", 3, 5, "mrs-b"))
    cfg = rp.ReproduceConfig(patterns=(PATTERNS[3],), rate_hz=RATE, duration_s=1.0, jobs=1, keep_logs=keep)
    one = rp.run(cfg)
    two = rp.run(replace(cfg, jobs=2))
    assert two.timing["jobs"] == 2 and len(two.trials) == 24
    assert [t for t in two.trials] == [t for t in one.trials]
    assert two.demos == one.demos
    for key in keep:
        assert two.logs[key].tobytes() == one.logs[key].tobytes()


def _pid_and(x):
    return os.getpid(), x * x


def _fails():
    raise RuntimeError("figure 2 failed")


def test_run_calls_returns_in_order_from_other_processes():
    from functools import partial

    out = run_calls([partial(_pid_and, i) for i in range(5)], jobs=2)
    assert [v for _, v in out] == [0, 1, 4, 9, 16]
    assert os.getpid() not in {pid for pid, _ in out}
    assert [v for _, v in run_calls([partial(_pid_and, 3)], jobs=2)] == [9]   # one call: here
    assert run_calls([partial(_pid_and, 3)], jobs=2)[0][0] == os.getpid()
    with pytest.raises(RuntimeError, match="figure 2 failed"):
        run_calls([partial(_pid_and, 1), _fails, partial(_pid_and, 2)], jobs=2)


def test_reproduce_called_in_process_leaves_the_garbage_collector_alone(tmp_path):
    """tools.main freezes the collector before the program's exit (QUICK_EXIT_COMMANDS), but
    a caller's process (this test session) must keep collecting everything."""
    import gc

    from tools.main import QUICK_EXIT_COMMANDS, main

    assert "reproduce" in QUICK_EXIT_COMMANDS
    before = gc.get_freeze_count()
    assert main(["reproduce", "--out", str(tmp_path / "o"), "--experiment", "position", "--patterns", "3",
                 "--rate-hz", "2000", "--duration-s", "0.5", "--jobs", "1", "--no-figures"]) == 0
    assert (tmp_path / "o" / "results.json").exists()
    assert gc.get_freeze_count() == before

"""Helpers of the runtime tests: controllers, demonstrations and an in-process bench."""

from __future__ import annotations

from functools import lru_cache

from hil.control.commands import paper_force_command, paper_position_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.experiments.trial import run_direct
from hil.runtime.config import LimitsConfig, RealtimeConfig, SafetyConfig, SchedulerConfig
from hil.runtime.supervisor import Supervisor
from hil.sim.amp_config import AmplifierConfig
from hil.sim.inprocess import InProcessAmplifier, make_gripper

RATE = 2000.0
# Motor-side amplifier torque limit for these runs: the default 1 Nm (3 Nm joint) is below
# what eq. (19) needs on the stiffer samples.
AMP_TORQUE_LIMIT_NM = 5.0

NO_RT = SchedulerConfig(realtime=RealtimeConfig(mode="off"))


@lru_cache(maxsize=1)
def gains():
    return load_gains()


def position_controller(rate: float = RATE, seconds: float = 10.0) -> Controller:
    cmd = paper_position_command(rate, seconds)
    return Controller(gains(), rate, ControlMode.POSITION, position_cmd_rad=cmd)


def force_controller(cmd, rate: float = RATE) -> Controller:
    return Controller(gains(), rate, ControlMode.FORCE, force_cmd_nm=cmd)


@lru_cache(maxsize=4)
def position_demos(rate: float = RATE, a: str = "balloons", b: str = "hard_springs"):
    """Position-control demonstrations on samples A and B (pattern 1), by direct trials."""
    demos = []
    for sample in (a, b):
        ctrl = position_controller(rate)
        tr = run_direct(ctrl, make_gripper(sample, rate, seed=1))
        demos.append(tr.demonstration("position"))
    return tuple(demos)


def adaptive_controller(rate: float = RATE) -> Controller:
    a, b = position_demos(rate)
    return Controller(gains(), rate, ControlMode.ADAPTIVE, demo_a=a, demo_b=b)


_warm: set = set()


def in_process_amp(sample: str = "sponges", rate: float = RATE, **kw) -> InProcessAmplifier:
    if (sample, rate) not in _warm:
        # Load the compiled plant step now: loading it inside the first exchange takes
        # longer than the amplifier's 5 ms watchdog (hil sim-amp does the same at start).
        make_gripper(sample, rate).step(0.0)
        _warm.add((sample, rate))
    # The watchdog runs on the wall clock even in lockstep; a CPU-bound test process on a
    # busy 2-core VM is preempted for 5-15 ms now and then, so it is widened here (what
    # these tests check is the runtime, not the amplifier's watchdog).
    cfg = AmplifierConfig(rate_hz=rate, torque_limit_nm=AMP_TORQUE_LIMIT_NM,
                          watchdog_timeout_s=1.0)
    return InProcessAmplifier(config=cfg, sample=sample, **kw)


def supervisor(rate: float = RATE, **limits) -> Supervisor:
    cfg = SafetyConfig(limits=LimitsConfig(**limits)) if limits else SafetyConfig()
    return Supervisor(cfg, rate)


def paper_force(rate: float = RATE, seconds: float = 10.0, scale: float = 1.0):
    return scale * paper_force_command(rate, seconds)


def paper_position(rate: float = RATE, seconds: float = 10.0):
    return paper_position_command(rate, seconds)


class SlowRawWriter:
    """A recorder writer that falls behind: sleeps ``delay_s`` per block (picklable)."""

    def __init__(self, path, delay_s: float) -> None:
        from hil.runtime.recorder import RawRecordWriter

        self.inner = RawRecordWriter(path)
        self.delay_s = delay_s

    def open(self) -> None:
        self.inner.open()

    def write_block(self, records) -> None:
        import time

        time.sleep(self.delay_s)
        self.inner.write_block(records)

    def close(self, stop_reason, summary) -> None:
        self.inner.close(stop_reason, summary)

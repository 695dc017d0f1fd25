"""The harness that repeats Section III of the paper on the simulated bench.

Plan, then run:

1. :func:`plan` resolves every pattern against the samples file and lists the
   trials, so bad input (unknown names, too few samples) fails before any
   trial runs (:mod:`.planning`, which also documents the noise seeds).
2. :func:`run` records the demonstrations (pure position control for the
   position experiment, pure force control for the force experiment; one per
   sample and repeat, reused by every pattern that names the sample), then
   replays them: MRS with A's data, MRS with B's data, the proposed method
   with both, on each sample C (:mod:`.worker`). Trials are independent tasks on
   a process pool; a replay is submitted as soon as its demonstrations exist
   (:mod:`.pool`). :mod:`.collect` puts the records in plan order and summarizes.

Every trial calls the one compiled implementation of the method
(``hil.experiments.trial.run_direct``); nothing here re-implements it. Every
trial (demonstrations included) runs under the bench's safety limits
(configs/safety.toml, or ``safety_path``): a trial that trips stops there and
is recorded as failed, with its reason and time.
"""

from hil.experiments.reproduce.planning import (
    DemoTask,
    Plan,
    ReplayTask,
    ReproduceConfig,
    estimator_name,
    plan,
    trial_seed,
)
from hil.experiments.reproduce.runner import ProgressFn, run, run_sweep

__all__ = ["DemoTask", "Plan", "ProgressFn", "ReplayTask", "ReproduceConfig", "estimator_name", "plan", "run",
           "run_sweep", "trial_seed"]

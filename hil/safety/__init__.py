"""Safety limits shared by the bench runtime and the experiment harness.

- ``config``: ``configs/safety.toml`` (limits, command rates, link and estimator watch);
- ``trips``: :class:`Trip`, one code per stop reason;
- ``limits``: the compiled physical-limit check (force, torque, position) and the
  predicted peak force, called every tick by :class:`hil.runtime.supervisor.Supervisor`
  and by ``hil.experiments.trial``;
- ``rate``: the compiled command rate limiter the controller's tick calls.

What they promise together (the true contact force within 1.05 x ``force_limit_nm``):
docs/runtime.md, "The force promise".
"""

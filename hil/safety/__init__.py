"""Safety limits shared by the bench runtime and the experiment harness.

- ``config``: ``configs/safety.toml`` (limits, link and estimator watch settings);
- ``trips``: :class:`Trip`, one code per stop reason;
- ``limits``: the compiled physical-limit check (force, torque, position) called every
  tick by :class:`hil.runtime.supervisor.Supervisor` and by ``hil.experiments.trial``.
"""

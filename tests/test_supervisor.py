"""Safety supervisor: each check trips with its own reason, at the right tick."""

import math

import numpy as np
import pytest

from hil.config import validate
from hil.control.method import OUT_DTYPE
from hil.errors import ConfigError
from hil.runtime.config import LimitsConfig, SafetyConfig, load_safety_config
from hil.runtime.supervisor import CHECK_ORDER, Supervisor, Trip

RATE = 2000.0


def _out(**fields):
    arr = np.zeros(1, OUT_DTYPE)
    rec = arr[0]
    rec["est_ok"] = 1.0
    rec["est_status"] = 1.0
    rec["est_k"] = 3.0
    for k, v in fields.items():
        rec[k] = v
    return arr


def _sup(check_estimator=False, **limits):
    cfg = SafetyConfig(limits=LimitsConfig(**limits)) if limits else SafetyConfig()
    return Supervisor(cfg, RATE, check_estimator=check_estimator)


def _ok_tick(s, k, out=None, **kw):
    args = dict(position_rad=0.5, seq_echo=k + 1, fresh=True, enabled=True, tau_nm=0.3)
    args.update(kw)
    return s.check(k / RATE, out=out if out is not None else _out(), **args)


def test_a_healthy_tick_passes():
    s = _sup(check_estimator=True)
    for k in range(2000):
        assert _ok_tick(s, k) == 0
    assert s.trip is Trip.NONE and s.detail == ""


@pytest.mark.parametrize("kw, out, trip, text", [
    (dict(tau_nm=math.nan), None, Trip.NONFINITE_COMMAND, "torque command is nan"),
    ({}, _out(f_cmd_nm=-12.5), Trip.FORCE_COMMAND_LIMIT,
     "|f_cmd| = 12.5 Nm > force_command_limit_nm = 12"),
    (dict(tau_nm=15.5), None, Trip.TORQUE_LIMIT, "|tau_ref| = 15.5 Nm > torque_limit_nm = 15"),
    (dict(position_rad=1.8), None, Trip.POSITION_LIMIT,
     "position 1.8 rad outside [-0.35, 1.75] rad"),
    (dict(position_rad=-0.4), None, Trip.POSITION_LIMIT,
     "position -0.4 rad outside [-0.35, 1.75] rad"),
    ({}, _out(f_rfob_nm=12.01), Trip.FORCE_LIMIT, "|f_rfob| = 12.01 Nm > force_limit_nm = 12"),
    (dict(enabled=False), None, Trip.AMPLIFIER_DISABLED, "reports itself disabled"),
])
def test_each_limit_trips_with_its_reason(kw, out, trip, text):
    s = _sup()
    for k in range(10):
        assert _ok_tick(s, k) == 0
    assert _ok_tick(s, 10, out=out, **kw) == trip
    assert s.trip is trip
    assert s.detail.startswith(f"{trip.reason} at t = 0.0050 s: ")
    assert text in s.detail


def test_limits_are_configurable_per_run():
    s = _sup(force_limit_nm=0.5)
    assert _ok_tick(s, 0, out=_out(f_rfob_nm=0.49)) == 0
    assert _ok_tick(s, 1, out=_out(f_rfob_nm=0.51)) == Trip.FORCE_LIMIT


def test_the_first_trip_is_kept():
    s = _sup()
    assert _ok_tick(s, 0, position_rad=2.0) == Trip.POSITION_LIMIT
    assert _ok_tick(s, 1, tau_nm=math.inf) == Trip.NONFINITE_COMMAND
    assert s.trip is Trip.POSITION_LIMIT and "t = 0.0000 s" in s.detail


def test_command_checks_come_before_measurement_checks():
    s = _sup()
    out = _out(f_cmd_nm=80.0, f_rfob_nm=19.0)
    assert _ok_tick(s, 0, out=out, tau_nm=18.0) == Trip.FORCE_COMMAND_LIMIT
    assert CHECK_ORDER[0] is Trip.NONFINITE_COMMAND


def test_telemetry_timeout_after_three_periods_without_fresh_telemetry():
    s = _sup()
    assert _ok_tick(s, 0) == 0
    assert _ok_tick(s, 1, fresh=False, seq_echo=2) == 0
    assert _ok_tick(s, 2, fresh=False, seq_echo=3) == 0
    assert _ok_tick(s, 3, fresh=False, seq_echo=4) == Trip.TELEMETRY_TIMEOUT
    assert "no fresh telemetry for 3 periods" in s.detail


def test_late_but_fresh_again_telemetry_does_not_trip():
    s = _sup()
    for k in range(100):
        assert _ok_tick(s, k, fresh=(k % 3 != 0)) == 0


def test_stale_sequence_when_the_echo_stops_advancing():
    s = _sup()
    assert _ok_tick(s, 0, seq_echo=41) == 0
    assert _ok_tick(s, 1, seq_echo=42) == 0
    assert _ok_tick(s, 2, seq_echo=42) == 0
    assert _ok_tick(s, 3, seq_echo=42) == 0
    assert _ok_tick(s, 4, seq_echo=42) == Trip.STALE_SEQUENCE
    assert "echoed sequence stuck at 42 for 4 ticks" in s.detail


def test_estimator_nonfinite_status_trips_at_once_after_warmup():
    s = _sup(check_estimator=True)
    bad = _out(est_status=3.0, est_ok=0.0)  # STATUS_NONFINITE_INPUT
    assert _ok_tick(s, 10, out=bad) == 0  # t = 5 ms: still in the 0.2 s warm-up
    assert _ok_tick(s, 400, out=_out()) == 0
    assert _ok_tick(s, 401, out=bad) == Trip.ESTIMATOR_NONFINITE
    assert "estimator status 3" in s.detail


def test_estimator_nonfinite_estimate_reported_ok_trips():
    s = _sup(check_estimator=True)
    assert _ok_tick(s, 500, out=_out(est_k=math.nan)) == Trip.ESTIMATOR_NONFINITE
    assert "K=nan" in s.detail


def test_estimator_unhealthy_after_unhealthy_s():
    s = _sup(check_estimator=True)
    bad = _out(est_ok=0.0, est_status=2.0)  # ill-conditioned: kept last estimate
    k0 = 1000  # t = 0.5 s
    for k in range(k0, k0 + 1000):  # 0.5 s of est_ok false: at the limit, not over
        assert _ok_tick(s, k, out=bad) == 0
    assert _ok_tick(s, k0 + 1001, out=bad) == Trip.ESTIMATOR_UNHEALTHY
    assert "est_ok false since t = 0.5 s" in s.detail


def test_estimator_recovering_resets_the_unhealthy_timer():
    s = _sup(check_estimator=True)
    bad = _out(est_ok=0.0, est_status=2.0)
    for k in range(1000, 4000):
        o = _out() if k % 800 == 0 else bad
        assert _ok_tick(s, k, out=o) == 0


def test_estimator_checks_are_off_unless_the_motion_uses_the_estimate():
    s = _sup(check_estimator=False)
    for k in range(1000, 4000):
        assert _ok_tick(s, k, out=_out(est_ok=0.0, est_status=3.0)) == 0


def test_safety_config_file_and_errors():
    cfg = load_safety_config()
    assert cfg.limits.force_limit_nm > 0.8  # above the paper's force-command peak
    with pytest.raises(ConfigError, match=r"x.toml: key 'limits.force_limit_nm': must be > 0 "
                                          r"and <= 100, got -1"):
        validate(SafetyConfig, {"limits": {"force_limit_nm": -1}}, "x.toml")


def test_inverted_position_range_is_a_config_error(tmp_path):
    p = tmp_path / "safety.toml"
    p.write_text("[limits]\nposition_min_rad = 1.0\nposition_max_rad = 0.5\n")
    with pytest.raises(ConfigError, match=r"safety.toml: key 'limits.position_min_rad': must be "
                                          r"< limits.position_max_rad \(0.5\), got 1"):
        load_safety_config(p)

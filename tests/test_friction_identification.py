"""Free-space friction identification: the law's fit (hil.estimation.friction), the sweep on
the simulated bench against the plant's own law (configs/motor.toml), the sweep's safety, the
gains file it writes, and ``hil identify-friction`` in-process and over a link to a separate
``hil sim-amp`` process."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.control.config import DEFAULT_GAINS_PATH, load_gains
from hil.errors import ConfigError, SafetyTripError, UsageError
from hil.estimation.friction import fit_friction, friction_nm
from hil.jobs.friction import FrictionSettings, FrictionSweep, gains_with_friction, sweep_command
from hil.jobs.jobs import BenchSpec, _open_bench
from hil.safety.config import SafetyConfig
from hil.sim.plant import load_plant_config
from tools.main import main

SPEEDS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
QUICK = FrictionSettings(speeds_rad_s=(0.02, 0.05, 0.1, 0.5, 2.0), travel_rad=0.2)


def _points(fc, b, w, speeds=SPEEDS):
    v = np.concatenate([-np.asarray(speeds), np.asarray(speeds)])
    return v, friction_nm(v, fc, b, w)


@settings(max_examples=60, deadline=None)
@given(fc=st.floats(1e-3, 0.05), b=st.floats(0.0, 0.01), w=st.floats(0.01, 0.2))
def test_the_fit_recovers_the_law_from_exact_points(fc, b, w):
    v, f = _points(fc, b, w)
    fit = fit_friction(v, f)
    assert fit.coulomb_friction_nm == pytest.approx(fc, rel=1e-3, abs=1e-7)
    assert fit.smoothing_rad_s == pytest.approx(w, rel=1e-2)
    assert fit.viscous_nms_per_rad == pytest.approx(b, abs=1e-5 + 1e-3 * b)
    assert fit.residual_rms_nm < 1e-7


def test_the_fit_refuses_what_it_cannot_fit():
    v, f = _points(0.004, 0.0005, 0.05)
    with pytest.raises(UsageError, match="needs at least two speeds in each direction, got 8 closing and 0 opening"):
        fit_friction(v[v > 0], f[v > 0])
    bad = f.copy()
    bad[3] = math.nan
    with pytest.raises(UsageError, match="a velocity or friction value is not finite"):
        fit_friction(v, bad)
    with pytest.raises(UsageError, match="16 velocities against 15 friction values"):
        fit_friction(v, f[:-1])


def test_the_sweep_opens_first_and_every_stretch_is_at_its_speed():
    cmd, stretches = sweep_command(QUICK, 2000.0)
    assert cmd.max() <= 1e-12 and cmd.min() == pytest.approx(-QUICK.travel_rad)
    assert np.all(cmd[int(QUICK.settle_s * 2000) + 2000:] <= -0.015 + 1e-12)   # never back to the start
    assert len(stretches) == 2 * len(QUICK.speeds_rad_s)
    for a, b, v in stretches:
        slope = np.diff(cmd[a:b + 1]) * 2000.0
        assert np.allclose(slope, v, rtol=1e-9, atol=1e-9), (a, b, v)


@pytest.mark.parametrize("kwargs, message", [
    (dict(speeds_rad_s=(0.1,)), "needs at least two speeds, got 1"),
    (dict(speeds_rad_s=(0.1, 0.0)), "each speed must be > 0 and <= 10 rad/s, got 0.0"),
    (dict(travel_rad=2.0), "travel_rad must be > 0 and <= 1.5, got 2.0"),
    (dict(speeds_rad_s=(0.1, 3.0), accel_rad_s2=10.0), "at 3 rad/s and 10 rad/s^2 the speed-up and slow-down"),
])
def test_bad_sweep_settings_are_one_line(kwargs, message):
    with pytest.raises(UsageError, match=message.replace("^", r"\^")):
        FrictionSettings(**kwargs).check()


def _sim(sample="sponges", seed=5):
    bench, _ = _open_bench(BenchSpec(sample=sample, seed=seed), 2000.0)
    truth = {"x": [], "f": [], "tau": []}
    step = bench.gripper.step_joint

    def recording_step(tau):
        truth["tau"].append(tau)
        step(tau)
        truth["x"].append(bench.gripper.rec[0]["position_rad"])
        truth["f"].append(bench.gripper.rec[0]["contact_force_nm"])

    bench.gripper.step_joint = recording_step
    return bench, truth


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_sweep_finds_the_plants_friction_and_never_touches_the_object():
    """Against the simulated plant's own law (configs/motor.toml: 4.0 mN m, 0.0005 N m s/rad,
    0.05 rad/s): measured Coulomb 3.86 mN m, the law within 0.17 mN m of the plant's from 0.02
    to 2 rad/s (the gains file's, 3.5 / 0.0004 / 0.02, is up to 1.2 mN m off)."""
    bench, truth = _sim()
    res = bench.identify_friction(FrictionSettings(), load_gains())
    p = load_plant_config().plant
    fit = res.fit
    assert fit.coulomb_friction_nm == pytest.approx(p.coulomb_friction_nm, rel=0.06)
    v = np.array([s.velocity_rad_s for s in res.stretches])
    plant_law = friction_nm(v, p.coulomb_friction_nm, p.viscous_friction_nms_per_rad, p.friction_smoothing_rad_s)
    fitted = friction_nm(v, fit.coulomb_friction_nm, fit.viscous_nms_per_rad, fit.smoothing_rad_s)
    obs = load_gains().observer
    shipped = friction_nm(v, obs.rfob_coulomb_friction_nm, obs.rfob_viscous_friction_nms_per_rad,
                          obs.friction_smoothing_rad_s)
    assert np.max(np.abs(fitted - plant_law)) < 0.25e-3
    assert np.max(np.abs(shipped - plant_law)) > 4 * np.max(np.abs(fitted - plant_law))
    # ground truth: the finger only opened (the object is at the start) and, once open, touched nothing
    x = np.asarray(truth["x"])
    assert x.max() < 1e-3 and x.min() > -(0.25 + 0.05)   # measured -0.252
    f = np.asarray(truth["f"])
    opened = int(np.argmax(x < -0.01))   # the finger rests on the surface before it opens
    assert opened > 0 and np.max(f[opened:]) == 0.0 and np.max(f[:opened]) < 1e-3
    assert res.notes == ()


@pytest.mark.timeout(120)
def test_a_trip_ends_the_sweep_torque_free_and_says_why():
    bench, truth = _sim()
    cfg = SafetyConfig()
    tight = cfg.model_copy(update={"limits": cfg.limits.model_copy(update={"torque_limit_nm": 0.002})})
    with pytest.raises(SafetyTripError, match="friction sweep stopped by the supervisor: torque"):
        bench.identify_friction(QUICK, load_gains(), tight)
    # the plant was never driven again after the trip: its last torques are the ones before it
    n = len(truth["tau"])
    assert 0 < n < FrictionSweep(QUICK, load_gains(), 2000.0, 0.0).n_ticks
    assert max(abs(t) for t in truth["tau"]) <= 0.002 + 1e-12


def test_the_gains_file_keeps_its_comments_and_gets_the_three_keys():
    fit = fit_friction(*_points(0.0039, 0.00052, 0.055))
    text = DEFAULT_GAINS_PATH.read_text()
    out = gains_with_friction(text, fit)
    assert sum(a != b for a, b in zip(text.splitlines(), out.splitlines(), strict=True)) == 3
    assert "rfob_coulomb_friction_nm = 0.0039" in out
    assert "friction_smoothing_rad_s = 0.055   # tanh width" in out or "friction_smoothing_rad_s = 0.055" in out
    no_keys = "[observer]\nnominal_inertia_kgm2 = 1\n[estimator]\n"
    got = gains_with_friction(no_keys, fit)
    assert got.index("rfob_coulomb_friction_nm") < got.index("[estimator]")
    with pytest.raises(ConfigError, match="x.toml: no \\[observer\\] section to write the friction into"):
        gains_with_friction("[estimator]\n", fit, "x.toml")


def hil(*argv) -> int:
    return main([str(a) for a in argv])


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_tool_saves_a_gains_file_the_tools_accept(tmp_path, capsys):
    out = tmp_path / "g.toml"
    args = ["identify-friction", "--sample", "sponges", "--speeds", "0.02,0.05,0.1,0.5,2", "--travel-rad", "0.2"]
    assert hil(*args, "--save", out) == 0
    printed = capsys.readouterr().out
    assert "friction sweep: 10 constant-speed stretches" in printed and f"saved {out}" in printed
    obs = load_gains(out).observer
    assert obs.rfob_coulomb_friction_nm == pytest.approx(0.004, rel=0.08)
    # never clobbered without --force, and the refusal comes before the sweep
    assert hil(*args, "--save", out) == 2
    assert f"{out} already exists; pass --force to overwrite it" in capsys.readouterr().err
    assert hil(*args, "--save", tmp_path / "no" / "g.toml") == 2
    assert "--save" in capsys.readouterr().err
    assert hil("identify-friction", "--sample", "sponges", "--speeds", "0.1") == 2
    assert "error: friction sweep: needs at least two speeds, got 1" in capsys.readouterr().err
    assert hil("identify-friction", "--sample", "sponges", "--rate-hz", "1000") == 2
    assert ("error: friction sweep at 1000 Hz: below 1500 Hz free-space motion at speed oscillates"
            in capsys.readouterr().err)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_sweep_over_a_link_to_a_separate_sim_amp(capsys):
    from hil.runtime.simamp import SimAmpProcess

    with SimAmpProcess("socketcand", rate_hz=2000.0, time_mode="lockstep") as amp:
        link = ["--link", "socketcand", "--can-option", f"port={amp.endpoint.rsplit(':', 1)[1]}",
                "--rate-hz", "2000"]
        assert hil("identify-friction", "--sample", "sponges", *link, "--speeds", "0.1,0.5,2",
                   "--travel-rad", "0.2") == 0
    printed = capsys.readouterr().out
    coulomb = float(printed.split("fit: Coulomb ")[1].split()[0])
    assert 3.6 < coulomb < 4.3, printed   # mN m; the plant's 4.0

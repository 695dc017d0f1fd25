"""The paper's method in closed loop against the simulated gripper (ground truth)."""

import numpy as np
import pytest

from hil.control.commands import paper_force_command, paper_position_command
from hil.control.method import Controller, ControlMode
from hil.errors import ConfigError, UsageError
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper

RATE_HZ = 10000
POSITION_SAMPLES = ["balloons", "puffs", "sponges", "vinyl_balls", "soft_springs", "hard_springs"]
FORCE_SAMPLES = ["balloons", "sponges", "vinyl_balls", "hard_springs", "erasers", "wood_blocks"]


def _position_run(gains, plant_cfg, sample, rate=RATE_HZ, seconds=10.0, seed=1):
    xc = paper_position_command(rate, seconds)
    ctrl = Controller(gains, rate, ControlMode.POSITION, position_cmd_rad=xc)
    return run_direct(ctrl, SimulatedGripper(plant_cfg, sample, 1 / rate, seed=seed), reference_position_rad=xc)


def _force_run(gains, plant_cfg, sample, rate=RATE_HZ, seconds=10.0, seed=1):
    fc = paper_force_command(rate, seconds)
    ctrl = Controller(gains, rate, ControlMode.FORCE, force_cmd_nm=fc)
    return run_direct(ctrl, SimulatedGripper(plant_cfg, sample, 1 / rate, seed=seed), reference_force_nm=fc)


def _dob_bandwidth_error_rad(gains, sample, rate=RATE_HZ):
    """Predicted RMS tracking error from the DOB's finite bandwidth: the residual
    (1 - Q) f_env ~ (k_t x')/g, divided by the position loop's stiffness J_n K_pos."""
    xc = paper_position_command(rate, 10.0)
    kt = np.array([sample.tangent_stiffness_nm_per_rad(x) for x in xc])
    v = np.gradient(xc, 1 / rate)
    obs = gains.observer
    return float(np.sqrt(np.mean((kt * v) ** 2)) / (obs.dob_cutoff_rad_s * obs.nominal_inertia_kgm2 * 22500.0))


@pytest.mark.parametrize("name", ["balloons", "puffs"])
def test_position_control_tracks_eq19_under_10_mrad_on_soft_samples(gains, plant_cfg, samples, name):
    r = _position_run(gains, plant_cfg, samples[name])
    assert r.rmse_position_true_rad < 0.01


@pytest.mark.parametrize("name", POSITION_SAMPLES)
def test_position_error_is_the_dob_bandwidth_limit(gains, plant_cfg, samples, name):
    """With Table 1's 800 rad/s DOB, stiffer samples cannot track to 10 mrad: the error
    is what the DOB's bandwidth predicts (docs/control.md), not a defect."""
    r = _position_run(gains, plant_cfg, samples[name])
    predicted = _dob_bandwidth_error_rad(gains, samples[name])
    assert 0.6 * predicted < r.rmse_position_true_rad <= predicted


@pytest.mark.parametrize("name", POSITION_SAMPLES)
def test_position_control_under_10_mrad_on_every_sample_with_faster_dob(gains, plant_cfg, samples, name):
    fast = gains.model_copy(update={"observer": gains.observer.model_copy(update={"dob_cutoff_rad_s": 3000.0})})
    r = _position_run(fast, plant_cfg, samples[name])
    assert r.rmse_position_true_rad < 0.01


@pytest.mark.parametrize("name", FORCE_SAMPLES)
def test_force_control_tracks_eq20_under_3_mnm(gains, plant_cfg, samples, name):
    # measured at 10 kHz, 10 s: true-force RMSE 0.00095 (balloons) .. 0.00154 N m (wood
    # blocks), filtered RFOB force 0.00063 .. 0.00094 N m; bounds about 2x the worst
    r = _force_run(gains, plant_cfg, samples[name])
    assert r.rmse_force_true_nm < 0.003
    assert r.rmse_force_measured_nm < 0.002


@pytest.mark.parametrize("name", list(__import__("hil.sim.samples", fromlist=["x"]).load_samples()))
def test_estimated_stiffness_within_5_percent_of_true_tangent_at_0_2_s(gains, plant_cfg, samples, name):
    sample = samples[name]
    excited = gains.model_copy(
        update={"excitation": gains.excitation.model_copy(update={"modes": ["position", "force", "mrs", "adaptive"]})}
    )
    k = int(0.2 * RATE_HZ)
    if sample.position_number is not None:
        r = _position_run(excited, plant_cfg, sample, seconds=0.2 + 1 / RATE_HZ, seed=5)
    else:
        r = _force_run(excited, plant_cfg, sample, seconds=0.2 + 1 / RATE_HZ, seed=5)
    log = r.log
    assert log["est_ok"][k] == 1.0
    assert log["est_k"][k] == pytest.approx(log["true_stiffness_nm_per_rad"][k], rel=0.05)


@pytest.fixture(scope="module")
def pattern1_position_demos(gains, plant_cfg, samples):
    """Position-control demonstrations on balloons (A) and hard springs (B)."""
    demo = {}
    for label, name in (("A", "balloons"), ("B", "hard_springs")):
        demo[label] = _position_run(gains, plant_cfg, samples[name], seed=2).demonstration("position")
    return demo


def _linear(sample):
    return sample.model_copy(update={"hardening_per_rad": 0.0})


@pytest.mark.parametrize("name", ["puffs", "vinyl_balls", "soft_springs"])
def test_alpha_settles_within_5_percent_of_linear_closed_form(gains, plant_cfg, samples, name):
    """Linear A, B, C: alpha* = (k_C - k_B)/(k_A - k_B) in every 1 s window after warm-up."""
    a, b, c = _linear(samples["balloons"]), _linear(samples["hard_springs"]), _linear(samples[name])
    da = _position_run(gains, plant_cfg, a, seed=2).demonstration("position")
    db = _position_run(gains, plant_cfg, b, seed=2).demonstration("position")
    log = run_direct(
        Controller(gains, RATE_HZ, ControlMode.ADAPTIVE, demo_a=da, demo_b=db),
        SimulatedGripper(plant_cfg, c, 1 / RATE_HZ, seed=3),
    ).log
    k_a, k_b, k_c = (s.stiffness_at_ref_nm_per_rad for s in (a, b, c))
    alpha_star = (k_c - k_b) / (k_a - k_b)
    t = log["t_s"]
    for start in np.arange(1.0, 9.0, 1.0):
        sel = (t >= start) & (t < start + 1.0)
        assert np.mean(log["alpha_a"][sel]) == pytest.approx(alpha_star, rel=0.05), f"window {start} s"


@pytest.mark.parametrize("name", ["puffs", "vinyl_balls", "soft_springs"])
def test_alpha_tracks_the_force_matching_value_on_table2_samples(
    gains, plant_cfg, samples, pattern1_position_demos, name
):
    """Nonlinear samples: alpha* = (f_C(x_cmd) - f_B)/(f_A - f_B) varies with time. Over the
    settled run alpha is within 5 % of it; within any 1 s window, within 15 % (the 0.1 s
    estimation window lags a tangent stiffness that changes with the grasp)."""
    da, db = pattern1_position_demos["A"], pattern1_position_demos["B"]
    ctrl = Controller(gains, RATE_HZ, ControlMode.ADAPTIVE, demo_a=da, demo_b=db)
    log = run_direct(ctrl, SimulatedGripper(plant_cfg, samples[name], 1 / RATE_HZ, seed=3)).log
    xc = paper_position_command(RATE_HZ, 10.0)
    f_c = np.array([samples[name].spring_force_nm(x) for x in xc])
    den = da.force_nm - db.force_nm
    t = log["t_s"]
    settled = (t >= 1.0) & (t < 9.0) & (np.abs(den) > 0.3)
    alpha_star = (f_c - db.force_nm) / np.where(settled, den, 1.0)
    assert np.mean(log["alpha_a"][settled]) == pytest.approx(np.mean(alpha_star[settled]), rel=0.05)
    for start in np.arange(1.0, 9.0, 1.0):
        sel = settled & (t >= start) & (t < start + 1.0)
        if sel.sum() > 0.2 * RATE_HZ:
            assert np.mean(log["alpha_a"][sel]) == pytest.approx(np.mean(alpha_star[sel]), rel=0.15)


def test_adaptive_beats_both_mrs_replays(gains, plant_cfg, samples, pattern1_position_demos):
    da, db = pattern1_position_demos["A"], pattern1_position_demos["B"]
    xc = paper_position_command(RATE_HZ, 10.0)
    rmse = {}
    plan = (("mrs_a", {"demo_a": da}), ("mrs_b", {"demo_a": db}), ("adaptive", {"demo_a": da, "demo_b": db}))
    for method, kw in plan:
        mode = ControlMode.ADAPTIVE if method == "adaptive" else ControlMode.MRS
        ctrl = Controller(gains, RATE_HZ, mode, **kw)
        grip = SimulatedGripper(plant_cfg, samples["sponges"], 1 / RATE_HZ, seed=3)
        r = run_direct(ctrl, grip, reference_position_rad=xc)
        rmse[method] = r.rmse_position_true_rad
    assert rmse["adaptive"] < 0.25 * min(rmse["mrs_a"], rmse["mrs_b"])


@pytest.mark.parametrize("rate", [1000, 2000, 4000, 10000])
def test_every_supported_rate_is_stable_with_default_gains(gains, plant_cfg, samples, rate):
    pos = _position_run(gains, plant_cfg, samples["hard_springs"], rate=rate, seconds=10.0)
    frc = _force_run(gains, plant_cfg, samples["wood_blocks"], rate=rate, seconds=10.0)
    assert np.all(np.isfinite(pos.log["true_position_rad"]))
    assert pos.rmse_position_true_rad < 0.03
    assert frc.rmse_force_true_nm < 0.01


def test_rate_too_slow_for_the_dob_is_refused(gains):
    with pytest.raises(ConfigError, match=r"loop rate 500 Hz is too slow for the DOB cutoff 800 rad/s"):
        Controller(gains, 500, ControlMode.POSITION, position_cmd_rad=np.zeros(10))


def test_wrong_command_source_for_the_mode_is_refused(gains):
    with pytest.raises(UsageError, match="MRS control needs exactly demo_a; got position_cmd_rad"):
        Controller(gains, 1000, ControlMode.MRS, position_cmd_rad=np.zeros(10))


def test_python_tick_loop_equals_compiled_trial_loop(gains, plant_cfg, samples):
    """The per-tick API the runtime uses and the compiled harness loop give identical logs."""
    rate, seconds = 2000, 0.5
    xc = paper_position_command(rate, seconds)
    direct = run_direct(
        Controller(gains, rate, ControlMode.POSITION, position_cmd_rad=xc),
        SimulatedGripper(plant_cfg, samples["sponges"], 1 / rate, seed=9),
    )
    ctrl = Controller(gains, rate, ControlMode.POSITION, position_cmd_rad=xc)
    grip = SimulatedGripper(plant_cfg, samples["sponges"], 1 / rate, seed=9)
    taus = []
    for _ in range(ctrl.n_ticks):
        tau = ctrl.step(grip.measured_position_rad)
        grip.step_joint(tau)
        taus.append(tau)
    np.testing.assert_array_equal(np.array(taus), direct.log["tau_ref_nm"])
    with pytest.raises(UsageError, match="command exhausted after 1000 ticks"):
        ctrl.step(0.0)


def test_gap_before_contact_delays_the_contact_force(gains, plant_cfg, samples):
    gap = plant_cfg.model_copy(update={"plant": plant_cfg.plant.model_copy(update={"contact_gap_rad": 0.1})})
    r = _position_run(gains, gap, samples["sponges"], seconds=2.0)
    log = r.log
    before = log["true_position_rad"] < 0.1
    assert np.all(log["true_force_nm"][before] == 0.0)
    assert log["true_force_nm"][~before].max() > 0.1

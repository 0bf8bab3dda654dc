"""Tests of the MuJoCo soft arm (thesis Ch. 3.3, 4.3, 5.3 hardware, simulated)."""
import numpy as np
import pytest

from softkoop.systems.soft_arm import (InputOutOfBoundsError, NonFiniteInputError,
                                       SimulationUnstableError, SoftArm, SoftArmParams)
from softkoop.analysis.repeatability import (mean_period_distance, period_scatter,
                                                     sinusoid_inputs)
from softkoop.data.trajectory import Trajectory

QUIET = dict(noise_std=0.0, velocity_noise_std=0.0, disturbance_std=0.0)


def quiet(preset: str, **changes) -> SoftArm:
    """A noise-free arm of the given preset."""
    return getattr(SoftArm, preset)(**QUIET, **changes)


def hold(arm: SoftArm, u, seconds: float) -> np.ndarray:
    """Reset, hold ``u`` for ``seconds`` and return the true output."""
    arm.reset()
    for _ in range(int(round(seconds / arm.Ts))):
        arm.step(u)
    return arm.true_output()


@pytest.mark.parametrize("preset, m, n, Ts", [("laser", 3, 2, 0.083), ("tip6", 3, 6, 0.02),
                                              ("manipulator", 9, 9, 0.083)])
def test_shapes_and_interface_per_preset(preset, m, n, Ts):
    arm = SoftArm(preset, seed=0)
    assert (arm.n_inputs, arm.n_outputs, arm.Ts) == (m, n, Ts)
    lo, hi = arm.u_bounds
    np.testing.assert_array_equal(lo, np.zeros(m))
    np.testing.assert_array_equal(hi, np.full(m, 10.0))
    assert arm.reset(seed=1).shape == (n,)
    y = arm.step(np.full(m, 2.0))
    assert y.shape == (n,) and np.all(np.isfinite(y))
    assert arm.true_output().shape == (n,) and arm.pressure().shape == (m,)
    assert arm.t == pytest.approx(Ts)


def test_rest_outputs_match_geometry():
    tip = quiet("tip6").reset()
    assert tip[:2] == pytest.approx([0, 0], abs=1e-9) and tip[2] == pytest.approx(-0.30, abs=0.005)
    np.testing.assert_allclose(quiet("laser").reset(), [0, 0], atol=1e-9)    # board centre below tip
    ends = quiet("manipulator").reset().reshape(3, 3)
    np.testing.assert_allclose(ends[:, 2], [-0.7 / 3, -1.4 / 3, -0.7], atol=0.005)


@pytest.mark.parametrize("preset", ["tip6", "laser"])
def test_each_pam_bends_toward_its_side_120_degrees_apart(preset):
    arm = quiet(preset)
    for k in range(3):
        u = np.zeros(3)
        u[k] = 6.0
        xy = hold(arm, u, 3.0)[:2]
        assert np.hypot(*xy) > 0.05
        angle = np.degrees(np.arctan2(xy[1], xy[0]))
        assert (angle - 120.0 * k + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=3.0)


def test_tip6_bends_upward_and_contracts():
    arm = quiet("tip6")
    y = hold(arm, [6.0, 0, 0], 3.0)
    assert y[2] > -0.30 + 0.02                      # a bend lifts the tip
    y_all = hold(arm, [8.0, 8.0, 8.0], 3.0)
    np.testing.assert_allclose(y_all[:2], 0.0, atol=1e-6)
    assert -0.30 < y_all[2] < -0.25                 # equal pressures shorten the arm axially


def test_saturation_and_force_falling_with_shortening():
    arm = quiet("tip6")
    y = {v: hold(arm, [v, 0, 0], 3.0)[:3] for v in (4.0, 5.0, 9.0, 10.0)}
    high = np.linalg.norm(y[10.0] - y[9.0])
    low = np.linalg.norm(y[5.0] - y[4.0])
    assert high < 0.6 * low
    # at 10 V the shortened PAM pulls far less than its isometric force
    force = arm.tendon_forces()[0]
    shortening = 1.0 - arm.data.ten_length[0] / arm.model.tendon_length0[0]
    p = arm.params
    assert shortening > 0.05
    assert force == pytest.approx(p.max_force * (1.0 - shortening / p.strain_zero_force), rel=0.02)
    assert force < 0.7 * p.max_force
    np.testing.assert_array_equal(arm.tendon_forces()[1:], 0.0)   # unpressurized PAMs do not push


def test_payload_sags_the_bent_manipulator():
    arm = quiet("manipulator")
    u = np.zeros(9)
    u[[0, 3, 6]] = 7.0
    z = []
    for w in (0.0, 0.15, 0.3):
        arm.reset(payload=w)
        assert arm.payload == w
        for _ in range(36):
            arm.step(u)
        z.append(arm.true_output()[8])
    assert z[0] > z[1] + 0.005 > z[2] + 0.01
    arm.set_load([0.0])                             # dropping the load mid-run lifts the tip
    for _ in range(36):
        arm.step(u)
    assert arm.true_output()[8] == pytest.approx(z[0], abs=0.002)
    tr = arm.simulate(np.tile(u, (5, 1)), payload=0.2)
    np.testing.assert_array_equal(tr.w, np.full((5, 1), 0.2))


def test_pressure_lag_is_first_order_with_0p2_s():
    arm = quiet("tip6")
    arm.reset()
    pressures, tips = [], []
    for _ in range(50):
        arm.step([10.0, 0, 0])
        pressures.append(arm.pressure()[0])
        tips.append(arm.true_output()[0])
    p_max = arm.params.pressure_max
    assert pressures[9] / p_max == pytest.approx(1.0 - np.exp(-1.0), abs=1e-3)   # 63% at 0.2 s
    assert pressures[-1] / p_max == pytest.approx(1.0 - np.exp(-5.0), abs=1e-3)
    assert tips[4] < 0.15 * tips[-1]               # the tip barely moves in the first 0.1 s


def test_same_seed_same_output_different_seed_different_noise():
    u = sinusoid_inputs(2.0, 0.02, 1)
    a = SoftArm("tip6").simulate(u, seed=3)
    b = SoftArm("tip6").simulate(u, seed=3)
    c = SoftArm("tip6").simulate(u, seed=4)
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.allclose(a.y, c.y)
    assert np.std(a.y[:, :3] - a.meta["y_true"][:, :3]) == pytest.approx(0.001, rel=0.2)
    # without the regulator error, seeds change only the measurement noise
    d = SoftArm.tip6(disturbance_std=0.0).simulate(u, seed=3)
    e = SoftArm.tip6(disturbance_std=0.0).simulate(u, seed=4)
    np.testing.assert_allclose(d.meta["y_true"], e.meta["y_true"], atol=1e-12)
    assert not np.allclose(d.y, e.y)


def test_bad_inputs_raise_named_errors():
    arm = SoftArm("tip6", seed=0)
    arm.reset()
    with pytest.raises(NonFiniteInputError, match="finite"):
        arm.step([np.nan, 0, 0])
    with pytest.raises(InputOutOfBoundsError, match=r"\[0, 10\]"):
        arm.step([10.5, 0, 0])
    with pytest.raises(InputOutOfBoundsError, match="out of bounds"):
        arm.step([0, -0.1, 0])
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        arm.step([1.0, 2.0])
    with pytest.raises(ValueError, match="payload >= 0"):
        arm.set_load([-0.1])
    with pytest.raises(ValueError, match="preset"):
        SoftArm("octopus")
    with pytest.raises(ValueError, match="u_seq"):
        arm.simulate(np.zeros((4, 2)))
    np.testing.assert_array_equal(arm.clip([-1.0, 11.0, 5.0]), [0.0, 10.0, 5.0])
    with pytest.raises(NonFiniteInputError):
        arm.clip([np.inf, 0, 0])


def test_params_validation():
    with pytest.raises(ValueError, match="output"):
        SoftArmParams(output="camera")
    with pytest.raises(ValueError, match="antagonistic"):
        SoftArmParams(antagonistic=True, n_sections=1)
    with pytest.raises(ValueError, match="strain_zero_force"):
        SoftArmParams(strain_zero_force=1.5)
    with pytest.raises(ValueError, match="stiffness_scale"):
        SoftArmParams(n_sections=2, stiffness_scale=(1.0,))
    with pytest.raises(TypeError, match="unknown"):
        SoftArmParams().with_(stiffnes=1.0)
    assert SoftArmParams.manipulator().n_inputs == 9 and SoftArmParams.laser().n_inputs == 3


def test_simulate_returns_a_trajectory():
    arm = SoftArm("laser", seed=0)
    u = np.full((6, 3), 4.0)
    tr = arm.simulate(u, seed=2)
    assert isinstance(tr, Trajectory)
    np.testing.assert_allclose(tr.t, 0.083 * np.arange(6))
    assert tr.y.shape == (6, 2) and tr.meta["y_true"].shape == (6, 2)
    assert arm.t == pytest.approx(5 * 0.083)        # the last row is not applied


def test_laser_repeatability_matches_fig_4_4():
    """Fig. 4.4: repeated periods of the sinusoids (4.13) scatter with a standard deviation of 0.215 cm."""
    arm = SoftArm("laser")
    T = 6.0
    tr = arm.simulate(sinusoid_inputs(T, arm.Ts, 11), seed=0)
    scatter = period_scatter(tr.t, tr.y, T)
    assert 0.0015 < scatter < 0.003
    assert np.ptp(tr.y, axis=0).min() > 0.15                    # the dot draws a circle of ~20 cm
    quiet_tr = quiet("laser").simulate(sinusoid_inputs(T, arm.Ts, 4), seed=0)
    assert period_scatter(quiet_tr.t, quiet_tr.y, T) < 1e-4     # no noise, no scatter


def test_manipulator_repeatability_matches_ch_5_3_1():
    """Ch. 5.3.1: under 10 s sinusoids the end effector strays 9.45 mm from its mean period on average."""
    arm = SoftArm("manipulator")
    u3 = sinusoid_inputs(10.0, arm.Ts, 7)
    tr = arm.simulate(np.hstack([u3, u3, u3]), seed=0)
    assert 0.006 < mean_period_distance(tr.t, tr.y[:, 6:], 10.0) < 0.014


def test_period_statistics_on_a_known_signal():
    t = np.arange(0, 40.0, 0.01)
    rng = np.random.default_rng(0)
    y = np.column_stack([np.sin(2 * np.pi * t / 4.0), np.cos(2 * np.pi * t / 4.0)])
    noisy = y + 0.01 * rng.standard_normal(y.shape)
    assert period_scatter(t, y, 4.0) < 1e-3
    assert period_scatter(t, noisy, 4.0, n_phase=50) == pytest.approx(0.01, rel=0.1)
    assert mean_period_distance(t, noisy, 4.0, n_phase=50) == pytest.approx(0.01 * np.sqrt(np.pi / 2), rel=0.1)
    with pytest.raises(ValueError, match="complete periods"):
        period_scatter(t[:500], y[:500], 4.0)


def test_diverging_integration_raises_instead_of_resetting():
    arm = SoftArm.tip6(bend_stiffness=50.0, bend_damping=1e-4, **QUIET)
    arm.reset()
    with pytest.raises(SimulationUnstableError, match="timestep"):
        for _ in range(20):
            arm.step([10.0, 0, 0])


def test_material_drift_softens_the_arm_and_follows_its_schedule():
    # Sec. 6.2.2: a material that softens over a run; stiffness scales the bending springs
    u = np.array([1.0, 0.0, 0.0])      # small bend (the PAM force falls as it shortens)
    stiff = quiet("tip6")
    bent = hold(stiff, u, 3.0)
    rest = (stiff.reset(), stiff.true_output())[1]
    soft = quiet("tip6")
    soft.set_material(stiffness=0.6, damping=0.6)
    bent_soft = hold(soft, u, 3.0)
    assert np.linalg.norm(bent_soft[:3] - rest[:3]) > 1.15 * np.linalg.norm(bent[:3] - rest[:3])
    soft.set_material(1.0, 1.0)
    np.testing.assert_allclose(hold(soft, u, 3.0), bent, atol=1e-9)      # back to nominal exactly
    seen = []
    sched = quiet("tip6")
    sched.material_schedule = lambda t: (seen.append(t), (1.0 - 0.3 * min(t / 1.0, 1.0), 1.0))[1]
    sched.reset()
    for _ in range(60):
        sched.step(u)
    assert seen[0] == 0.0 and sched.material[0] == pytest.approx(0.7)
    with pytest.raises(ValueError, match="stiffness"):
        sched.set_material(0.0)
    with pytest.raises(TypeError, match="material_schedule"):
        SoftArm("tip6", material_schedule=0.5)

"""Tests of softkoop.loads (thesis Ch. 5.1): load-aware lifting, models, estimation, observer, KL-MPC."""
import numpy as np
import pytest

import softkoop as sk
from softkoop.loads import (KLBMPC, KLMPC, LoadDimensionError, LoadedBilinearKoopman, LoadedLinearKoopman,
                            LoadedNonlinearKoopman, LoadObserver, estimate_load, gamma_matrix, load_lift,
                            load_matrices)
from softkoop.mpc import MPCWeights
from softkoop.data.trajectory import Trajectory

from loaded_plant import LoadedPlant, _data


def test_gamma_matrix_times_augmented_load_is_the_load_lift():
    g = np.array([1.0, 2.0, 3.0])
    w = np.array([0.5, -2.0, 4.0])
    expected = np.concatenate([g, g * 0.5, g * -2.0, g * 4.0])          # (5.1)
    np.testing.assert_allclose(gamma_matrix(g, 3) @ np.concatenate([[1.0], w]), expected)
    np.testing.assert_allclose(load_lift(g[None], w)[0], expected)


@pytest.mark.parametrize("p", [1, 2, 3])
def test_linear_model_recovers_a_known_load_dependence_and_its_load(p):
    plant = LoadedPlant(p=p, seed=p)
    model = LoadedLinearKoopman(sk.Monomials(1)).fit(_data(plant))
    assert model.n_loads_ == p and model.n_basis_ == 3 * (p + 1) + 2
    w = np.linspace(-0.7, 0.6, p)
    A_true = sum(a * s for a, s in zip(plant.A, np.concatenate([[1.0], w])))
    np.testing.assert_allclose(model.at_load(w).A_[:2, :2], A_true, atol=1e-8)
    tr = plant.trajectory(w, 25, np.random.default_rng(9))
    est = estimate_load(model, tr.y, tr.u[:-1])                       # (5.5-5.7)
    np.testing.assert_allclose(est.w, w, atol=1e-8)
    assert est.n_pairs == 24 and est.residual < 1e-8
    free = estimate_load(model, tr.y, tr.u[:-1], pin_constant=False)  # (5.7) as printed
    np.testing.assert_allclose(free.w, w, atol=1e-6)
    assert free.scale == pytest.approx(1.0, abs=1e-6)


def test_bilinear_model_recovers_a_known_load_dependence_and_its_load():
    plant = LoadedPlant(p=2, bilinear=True, seed=4)
    model = LoadedBilinearKoopman(sk.Monomials(1)).fit(_data(plant))
    w = np.array([0.3, -0.8])
    tr = plant.trajectory(w, 30, np.random.default_rng(2))
    np.testing.assert_allclose(model.predict_trajectory(tr), tr.y, atol=1e-7)
    np.testing.assert_allclose(estimate_load(model, tr.y, tr.u[:-1]).w, w, atol=1e-8)   # (5.11-5.12)


def test_nonlinear_model_with_delay_recovers_its_load():
    plant = LoadedPlant(p=2, seed=7)
    model = LoadedNonlinearKoopman(sk.Monomials(1), n_delays=1).fit(_data(plant))
    w = np.array([-0.4, 0.9])
    tr = plant.trajectory(w, 30, np.random.default_rng(3))
    LA, LB = load_matrices(model, tr.y, tr.u[:-1])                    # (5.18-5.19)
    assert LA.shape == ((30 - 2) * 2, 3) and LB.shape == ((30 - 2) * 2,)
    np.testing.assert_allclose(estimate_load(model, tr.y, tr.u[:-1]).w, w, atol=1e-8)
    np.testing.assert_allclose(model.simulate(tr.y[1], tr.u[1:10], history=(tr.y[:1], tr.u[:1]), w=w),
                               tr.y[1:11], atol=1e-8)


def test_saved_loaded_model_gives_the_same_matrices(tmp_path):
    plant = LoadedPlant(p=2, bilinear=True, seed=5)
    model = LoadedBilinearKoopman(sk.Monomials(2)).fit(_data(plant))
    back = sk.load_model(model.save(tmp_path / "m.npz"))
    w = np.array([0.2, 0.1])
    for a, b in zip(model.matrices(w), back.matrices(w)):
        np.testing.assert_allclose(a, b)
    assert back.n_loads_ == 2 and type(back) is LoadedBilinearKoopman


def test_wrong_load_dimensions_raise_named_errors():
    plant = LoadedPlant(p=2, seed=0)
    data = _data(plant, n_traj=3, T=30)
    with pytest.raises(LoadDimensionError, match="n_loads=3"):
        LoadedLinearKoopman(sk.Monomials(1), n_loads=3).fit(data)
    with pytest.raises(LoadDimensionError, match="pairs.w"):
        LoadedLinearKoopman(sk.Monomials(1)).fit([Trajectory(d.t, d.y, d.u) for d in data])
    model = LoadedLinearKoopman(sk.Monomials(1)).fit(data)
    with pytest.raises(LoadDimensionError, match="p=2"):
        model.at_load([1.0, 2.0, 3.0])
    with pytest.raises(LoadDimensionError, match="w: expected the load"):
        model.simulate(np.zeros(2), np.zeros((3, 2)))
    with pytest.raises(LoadDimensionError, match="w0"):
        LoadObserver(model, 5, 2, w0=[0.0])
    with pytest.raises(ValueError, match="bounds"):
        estimate_load(model, data[0].y, data[0].u[:-1], bounds=(1.0, 0.0))


def test_observer_schedule_and_averaging_follow_algorithm_8():
    plant = LoadedPlant(p=1, seed=2)
    model = LoadedLinearKoopman(sk.Monomials(1)).fit(_data(plant))
    tr = plant.trajectory(np.array([0.5]), 40, np.random.default_rng(0))
    obs = LoadObserver(model, n_window=4, n_update=3, n_average=2, w0=[-1.0])
    rng = np.random.default_rng(1)
    out = []
    for k in range(25):
        y = tr.y[k] + 1e-3 * rng.normal(size=2)                       # noisy: estimates differ
        out.append(obs.step(y, None if k == 0 else tr.u[k - 1]))
    # k = 0 has no pair yet; then every N_e = 3 steps
    assert obs.update_steps == [3, 6, 9, 12, 15, 18, 21, 24]
    np.testing.assert_allclose(out[0], [-1.0])
    np.testing.assert_allclose(out[1], out[2])
    # estimate = mean of the new raw estimate and the previous N_r = 2 ones, held in between
    raw = np.array([e.w for e in obs.estimates])
    np.testing.assert_allclose(out[12], raw[1:4].mean(axis=0))
    np.testing.assert_allclose(out[13], out[12])
    assert [e.n_pairs for e in obs.estimates][:3] == [3, 4, 4]         # window N_w = 4 once full


def test_estimation_converges_and_stays_bounded_under_noise():
    plant = LoadedPlant(p=2, seed=3)
    model = LoadedLinearKoopman(sk.Monomials(1)).fit(_data(plant))
    w_true = np.array([0.4, -0.3])
    tr = plant.trajectory(w_true, 400, np.random.default_rng(4))
    noisy = sk.data.snapshots.add_measurement_noise(tr, 0.01, seed=5)[0]
    obs = LoadObserver(model, n_window=30, n_update=10, n_average=20, bounds=(-0.5, 0.5))
    for k in range(400):
        w = obs.step(noisy.y[k], None if k == 0 else noisy.u[k - 1])
    raw = np.array([e.w for e in obs.estimates])
    assert np.all(raw >= -0.5) and np.all(raw <= 0.5)
    assert np.max(np.abs(w - w_true)) < 0.05
    first_err = np.max(np.abs(raw[0] - w_true))
    assert np.max(np.abs(w - w_true)) < first_err or first_err < 0.05


@pytest.mark.parametrize("cls, bilinear", [(KLMPC, False), (KLBMPC, True)])
def test_kl_controller_uses_the_observer_estimate_and_tracks(cls, bilinear):
    plant = LoadedPlant(p=2, bilinear=bilinear, seed=6)
    model_cls = LoadedBilinearKoopman if bilinear else LoadedLinearKoopman
    model = model_cls(sk.Monomials(1)).fit(_data(plant, n_traj=8, T=100))
    w_true = np.array([0.6, -0.5])
    obs = LoadObserver(model, n_window=10, n_update=5)
    ctrl = cls(model, 5, MPCWeights(running=10.0, input=1e-3), observer=obs, u_bounds=plant.u_bounds)
    ref = np.tile([0.3, -0.2], (60, 1))
    res = sk.mpc.closed_loop.run_closed_loop(plant, ctrl, ref, reset_kwargs={"w": w_true}, progress=False)
    np.testing.assert_allclose(ctrl.w, w_true, atol=1e-6)
    mats = model.matrices(w_true)
    np.testing.assert_allclose(ctrl.inner.A, mats[0], atol=1e-6)
    assert ctrl.n_updates >= 2
    assert res.errors[-10:].max() < 1e-3


def test_known_load_controller_needs_a_load():
    plant = LoadedPlant(p=1, seed=1)
    model = LoadedLinearKoopman(sk.Monomials(1)).fit(_data(plant, n_traj=3, T=30))
    with pytest.raises(ValueError, match="w: expected the known load"):
        KLMPC(model, 3)
    ctrl = KLMPC(model, 3, w=[0.2])
    ctrl.set_load([0.4])
    np.testing.assert_allclose(ctrl.inner.A, model.matrices([0.4])[0])


def test_observer_average_as_printed_in_algorithm_8():
    plant = LoadedPlant(p=1, seed=2)
    model = LoadedLinearKoopman(sk.Monomials(1)).fit(_data(plant))
    tr = plant.trajectory(np.array([0.5]), 30, np.random.default_rng(0))
    obs = LoadObserver(model, n_window=4, n_update=3, n_average=4, w0=[-1.0], average="steps")
    out = [obs.step(tr.y[k], None if k == 0 else tr.u[k - 1]) for k in range(10)]
    raw = np.array([e.w for e in obs.estimates])
    # k = 3: mean(w'[0], w_bar[2], w_bar[1], w_bar[0]) with w_bar[0..2] = w0 (only 3 steps so far)
    np.testing.assert_allclose(out[3], (raw[0] - 3.0) / 4)
    # k = 6: mean(w'[1], w_bar[5], w_bar[4], w_bar[3], w_bar[2]) = mean(w'[1], 3 x w_bar[3], w0)
    np.testing.assert_allclose(out[6], (raw[1] + 3 * out[3] - 1.0) / 5)
    with pytest.raises(ValueError, match="average"):
        LoadObserver(model, 4, 3, average="median")


def test_observer_history_is_the_estimate_returned_at_each_step():
    # issue 10 sec. 4: the ch5_2 figure plots the observer's own history, not a recomputed average
    plant = LoadedPlant(p=1, seed=2)
    model = LoadedLinearKoopman(sk.Monomials(1)).fit(_data(plant))
    tr = plant.trajectory(np.array([0.5]), 30, np.random.default_rng(0))
    obs = LoadObserver(model, n_window=4, n_update=3, n_average=2, w0=[-1.0])
    out = np.array([obs.step(tr.y[k], None if k == 0 else tr.u[k - 1]) for k in range(20)])
    assert obs.history_.shape == (20, 1)
    np.testing.assert_array_equal(obs.history_, out)
    np.testing.assert_allclose(obs.history_[obs.update_steps[0] - 1], [-1.0])
    assert obs.accepted_ == [True] * len(obs.estimates) and set(obs.reasons_) == {""}
    obs.reset()
    assert obs.history_.shape == (0, 1)


def test_excitation_monitor_holds_the_estimate_without_information():
    plant = LoadedPlant(p=1, seed=2)
    model = LoadedLinearKoopman(sk.Monomials(1)).fit(_data(plant))
    rng = np.random.default_rng(3)
    tr = plant.trajectory(np.array([0.5]), 60, rng)
    noisy = tr.y + 0.05 * rng.normal(size=tr.y.shape)
    free = LoadObserver(model, n_window=4, n_update=3, w0=[0.0])
    guarded = LoadObserver(model, n_window=4, n_update=3, w0=[0.0], max_std=1e-3)
    for k in range(60):
        u = None if k == 0 else tr.u[k - 1]
        free.step(noisy[k], u)
        guarded.step(noisy[k], u)
    stds = np.array([e.std[0] for e in free.estimates])
    assert np.all(stds > 1e-3)                              # noise dominates every short window
    assert not any(guarded.accepted_) and set(guarded.reasons_) == {"excitation"}
    np.testing.assert_array_equal(guarded.history_, 0.0)   # held at w0
    assert np.ptp(free.history_) > 0


def test_validation_guard_rejects_an_estimate_that_predicts_worse():
    plant = LoadedPlant(p=1, seed=2)
    model = LoadedLinearKoopman(sk.Monomials(1)).fit(_data(plant))
    tr = plant.trajectory(np.array([0.5]), 40, np.random.default_rng(0))
    # a calibration that maps every (exact) raw estimate 0.5 to 1.5: worse than the true w0 = 0.5
    obs = LoadObserver(model, n_window=5, n_update=5, w0=[0.5], validate=20, calibration=(1.0, -1.0))
    for k in range(40):
        obs.step(tr.y[k], None if k == 0 else tr.u[k - 1])
    assert obs.reasons_ and set(obs.reasons_) == {"prediction"}
    np.testing.assert_allclose(obs.w, [0.5])
    ok = LoadObserver(model, n_window=5, n_update=5, w0=[0.0], validate=20)
    for k in range(40):
        ok.step(tr.y[k], None if k == 0 else tr.u[k - 1])
    assert all(ok.accepted_)
    np.testing.assert_allclose(ok.w, [0.5], atol=1e-6)
    with pytest.raises(ValueError, match="calibration"):
        LoadObserver(model, 5, 5, calibration=(0.0, 1.0))
    with pytest.raises(ValueError, match="max_std"):
        LoadObserver(model, 5, 5, max_std=-1.0)

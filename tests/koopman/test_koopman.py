"""Tests of the four Koopman realizations (Algorithms 1-4): Table 3.1 counts, exact recovery of
linear / bilinear / polynomial systems, the continuous generator (3.44-3.47), LASSO (3.48), the
projection operator (3.49-3.55), delays (3.18), persistence and the python-control export."""
import json
import logging

import control
import numpy as np
import pytest
from scipy.linalg import expm
from sklearn.linear_model import Lasso

from softkoop import BilinearKoopman, ContinuousKoopman, LinearKoopman, NonlinearKoopman, Trajectory, load_model
from softkoop.koopman import LogarithmError, generator
from softkoop.koopman.lifting import Monomials, n_monomials
from softkoop.koopman.reduction import svd_reduce
from softkoop.analysis.metrics import mean_euclidean_error
from softkoop.data.snapshots import snapshot_pairs


# -- plants -------------------------------------------------------------------------------------
def _run(f, y0, u, Ts):
    """Trajectory of the discrete map y[k+1] = f(y[k], u[k])."""
    y = np.zeros((u.shape[0], len(y0)))
    y[0] = y0
    for k in range(u.shape[0] - 1):
        y[k + 1] = f(y[k], u[k])
    return Trajectory(Ts * np.arange(u.shape[0]), y, u)


def _inputs(T, m, seed, hold=1, amp=1.0):
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-amp, amp, (T // hold + 1, m)), hold, axis=0)[:T]


def _stable_linear(n, m, seed, radius=0.9):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.normal(size=(n, m))


def _linear_data(n, m, T, seed, Ts=0.1):
    A, B = _stable_linear(n, m, seed)
    y0 = np.random.default_rng(seed + 1).normal(size=n)
    return A, B, _run(lambda y, u: A @ y + B @ u, y0, _inputs(T, m, seed + 2), Ts)


# Continuous linear ODE x' = Ac x + Bc u, sampled with a zero-order hold at Ts (exact via expm).
AC = np.array([[0.0, 1.0], [-2.0, -0.5]])
BC = np.array([[0.0], [1.0]])
TS_C = 0.1


def _zoh_data(T=300, seed=0):
    M = expm(np.block([[AC, BC], [np.zeros((1, 3))]]) * TS_C)
    Ad, Bd = M[:2, :2], M[:2, 2:]
    return _run(lambda y, u: Ad @ y + Bd @ u, np.array([1.0, -0.5]), _inputs(T, 1, seed), TS_C)


def _pendulum_data(n_traj, T, seed):
    Ts = 0.05

    def f(y, u):
        th, w = y
        return np.array([th + Ts * w, w + Ts * (-9.81 * np.sin(th) - 0.5 * w + u[0])])

    rng = np.random.default_rng(seed)
    return [_run(f, rng.uniform(-1, 1, 2), _inputs(T, 1, seed + 10 * i + 1, hold=20), Ts) for i in range(n_traj)]


# -- Table 3.1 ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def arm_like_data():
    """n = 6 outputs, m = 3 inputs (the 3-link arm's dimensions), 400 samples of a stable system."""
    return _linear_data(6, 3, 400, seed=3)[2]


@pytest.mark.parametrize("rho, expected", [(1, 10), (2, 31), (3, 87)])
def test_table_3_1_linear_from_fitted_models(arm_like_data, rho, expected):
    model = LinearKoopman(Monomials(rho)).fit(arm_like_data)
    assert model.n_basis_ == expected
    assert model.A_.shape == (expected - 3, expected - 3) and model.B_.shape == (expected - 3, 3)


@pytest.mark.parametrize("rho, expected", [(4, 213), (5, 465), (6, 927)])
def test_table_3_1_linear_large_degrees_from_counts(rho, expected):
    assert n_monomials(6, rho) + 3 == expected == Monomials(rho, 6).n_features + 3


@pytest.mark.parametrize("rho, expected", [(1, 28), (2, 112), (3, 336)])
def test_table_3_1_bilinear_from_fitted_models(arm_like_data, rho, expected):
    model = BilinearKoopman(Monomials(rho)).fit(arm_like_data)
    assert model.n_basis_ == expected
    assert model.n_dropped_ == 3                        # exactly the m duplicates 1 * u_j
    N = model.state_dim_
    assert model.H_.shape == (3, N, N) and expected == N * (3 + 1)


@pytest.mark.parametrize("rho, expected", [(1, 10), (2, 55), (3, 220)])
def test_table_3_1_nonlinear_from_fitted_models(arm_like_data, rho, expected):
    model = NonlinearKoopman(Monomials(rho)).fit(arm_like_data)
    assert model.n_basis_ == expected and model.W_.shape == (expected, 6)


def test_table_3_1_nonlinear_rho_4_from_counts():
    assert n_monomials(6 + 3, 4) == 715 == Monomials(4, 9).n_features


def test_bilinear_without_constant_drops_nothing():
    tr = _linear_data(2, 2, 200, seed=4)[2]
    model = BilinearKoopman(Monomials(2, constant=False)).fit(tr)
    N = model.state_dim_
    assert model.n_dropped_ == 0 and model.n_basis_ == N * 3 + 2


# -- exact recovery ----------------------------------------------------------------------------
@pytest.mark.parametrize("normalize", [True, False])
def test_linear_system_is_recovered_exactly(normalize):
    A, B, tr = _linear_data(3, 2, 300, seed=5)
    model = LinearKoopman(Monomials(1), normalize=normalize).fit(tr)
    # z = g(y) = [y, 1]: the identity rows carry A, B; the constant is invariant
    np.testing.assert_allclose(model.A_[:3, :3], A, atol=1e-10)
    np.testing.assert_allclose(model.B_[:3], B, atol=1e-10)
    np.testing.assert_allclose(model.A_[:3, 3], 0.0, atol=1e-10)
    np.testing.assert_allclose(model.A_[3], [0, 0, 0, 1], atol=1e-10)
    np.testing.assert_allclose(model.B_[3], 0.0, atol=1e-10)
    np.testing.assert_array_equal(model.C_, np.hstack([np.eye(3), np.zeros((3, 1))]))      # (3.27)
    for relift in (False, True):
        np.testing.assert_allclose(model.predict_trajectory(tr, relift=relift), tr.y, atol=1e-8)


def test_bilinear_system_is_recovered_exactly():
    rng = np.random.default_rng(6)
    A, B = _stable_linear(2, 2, seed=6, radius=0.7)
    H = 0.2 * rng.normal(size=(2, 2, 2))
    tr = _run(lambda y, u: A @ y + B @ u + np.einsum("j,jik,k->i", u, H, y), np.array([0.5, -0.5]),
              _inputs(300, 2, 7, amp=0.5), 0.1)
    model = BilinearKoopman(Monomials(1)).fit(tr)
    assert model.n_dropped_ == 2
    np.testing.assert_allclose(model.A_[:2, :2], A, atol=1e-10)
    np.testing.assert_allclose(model.B_[:2], B, atol=1e-10)
    np.testing.assert_allclose(model.H_[:, :2, :2], H, atol=1e-10)
    np.testing.assert_allclose(model.H_[:, :, 2], 0.0, atol=1e-10)       # dropped 1 * u_j columns
    np.testing.assert_allclose(model.predict_trajectory(tr), tr.y, atol=1e-8)
    # state-dependent input matrix (4.8): the step is affine in u with this matrix
    z = model.lift_state(tr.y[10])
    Bz = model.input_matrix(z)
    u = np.array([0.3, -0.2])
    np.testing.assert_allclose(model.step(z, u), model.A_ @ z + Bz @ u, atol=1e-12)


def _polynomial_map(y, u):
    return np.array([0.9 * y[0] + 0.1 * y[1] * u[0], 0.8 * y[1] - 0.1 * y[0] ** 2 + 0.5 * u[0]])


@pytest.mark.parametrize("n_delays", [0, 1, 2])
def test_polynomial_system_is_recovered_by_the_nonlinear_realization(n_delays):
    tr = _run(_polynomial_map, np.array([0.5, 0.2]), _inputs(300, 1, 8), 0.1)
    model = NonlinearKoopman(Monomials(2), n_delays=n_delays).fit(tr)
    np.testing.assert_allclose(model.predict_trajectory(tr), tr.y, atol=1e-8)
    f = model.casadi_step()
    x = snapshot_pairs(tr, n_delays).x[5]
    u = np.array([0.3])
    np.testing.assert_allclose(np.array(f(x, u)).ravel(), model.step_state(x, u), atol=1e-12)


# -- continuous realization (3.41-3.47) -------------------------------------------------------
def test_generator_of_a_sampled_linear_ode():
    model = ContinuousKoopman(Monomials(1)).fit(_zoh_data())
    # psi = [y, u, 1]; d/dt psi = G^T psi with G^T = [[Ac, Bc, 0], [0, 0, 0], [0, 0, 0]] (u held)
    Gt = np.zeros((4, 4))
    Gt[:2, :2], Gt[:2, 2:3] = AC, BC
    np.testing.assert_allclose(model.G_.T, Gt, atol=1e-8)
    np.testing.assert_allclose(expm(model.G_ * TS_C), model.K_, atol=1e-10)     # (3.43)


@pytest.mark.parametrize("vector_field", ["lstsq", "output"])
def test_vector_field_of_a_sampled_linear_ode(vector_field):
    tr = _zoh_data()
    model = ContinuousKoopman(Monomials(2), vector_field=vector_field).fit(tr)
    F = model.casadi_vector_field()
    rng = np.random.default_rng(9)
    for _ in range(5):
        y, u = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 1)
        np.testing.assert_allclose(model.vector_field_at(y, u), AC @ y + BC @ u, atol=1e-6)
        np.testing.assert_allclose(np.array(F(y, u)).ravel(), AC @ y + BC @ u, atol=1e-6)
    np.testing.assert_allclose(model.simulate(tr.y[0], tr.u[:40]), tr.y[:41], atol=1e-5)


def test_negative_real_eigenvalue_has_no_real_logarithm():
    with pytest.raises(LogarithmError, match="expected no eigenvalue on the closed negative real axis"):
        generator(np.diag([-0.5, 0.9]), 0.1)
    with pytest.raises(LogarithmError, match="received 1 such eigenvalue"):
        generator(np.array([[0.9, 0.0], [0.0, -0.2]]), 0.1)
    # through fitting: y+ = -0.5 y + u has the Koopman eigenvalue -0.5
    tr = _run(lambda y, u: -0.5 * y + u, np.array([1.0]), _inputs(100, 1, 10), 0.1)
    with pytest.raises(LogarithmError, match="closed negative real axis"):
        ContinuousKoopman(Monomials(1)).fit(tr)
    assert issubclass(LogarithmError, ValueError)


def test_generator_of_a_positive_definite_matrix():
    Ac = np.array([[-1.0, 0.3], [0.0, -2.0]])
    np.testing.assert_allclose(generator(expm(Ac * 0.2), 0.2), Ac, atol=1e-12)


# -- LASSO (3.48) and projection (3.49-3.55) -----------------------------------------------------
def test_lasso_model_matches_sklearn_on_raw_regressors():
    tr = _run(_polynomial_map, np.array([0.5, 0.2]), _inputs(120, 1, 11), 0.1)
    lam = 0.5
    model = LinearKoopman(Monomials(2), lam=lam, normalize=False, chunk_size=7).fit(tr)
    p = snapshot_pairs(tr)
    g = model.lift_
    Phi, Y = np.hstack([g(p.x), p.u]), g(p.x_next)
    ref = Lasso(alpha=lam / (2 * len(p)), fit_intercept=False, tol=1e-12, max_iter=200_000).fit(Phi, Y)
    np.testing.assert_allclose(np.hstack([model.A_, model.B_]), ref.coef_, atol=1e-6)
    ls = LinearKoopman(Monomials(2), normalize=False).fit(tr)
    assert np.sum(model.A_ == 0) > np.sum(ls.A_ == 0)


def test_projection_at_lambda_zero_is_the_identity():
    # least squares: Omega_a = Phi K is the projection of Psi_b onto Phi's span, so P = I (3.51)
    tr = _pendulum_data(2, 300, seed=12)
    model = LinearKoopman(Monomials(3), projection=True).fit(tr)
    np.testing.assert_allclose(model.P_, np.eye(model.state_dim_), atol=1e-6)


def test_projection_lowers_the_error_of_a_sparse_model():
    train, val = _pendulum_data(5, 400, seed=13), _pendulum_data(3, 200, seed=14)
    errors = {}
    for projection in (False, True):
        model = LinearKoopman(Monomials(3), lam=100.0, projection=projection).fit(train)
        errors[projection] = np.mean([mean_euclidean_error(v.y, model.predict_trajectory(v)) for v in val])
        if not projection:
            assert np.mean(model.A_ == 0) > 0.5                        # sparse without P
        else:
            assert model.P_.shape == (model.state_dim_, model.state_dim_)
    assert errors[True] < 0.8 * errors[False]


@pytest.mark.parametrize("cls", [LinearKoopman, BilinearKoopman, NonlinearKoopman])
def test_chunked_accumulation_equals_a_single_chunk(cls):
    tr = _run(_polynomial_map, np.array([0.5, 0.2]), _inputs(150, 1, 15), 0.1)
    small = cls(Monomials(3), chunk_size=7).fit(tr)
    big = cls(Monomials(3), chunk_size=10**6).fit(tr)
    for a in cls._array_attrs:
        if getattr(big, a) is not None:
            np.testing.assert_allclose(getattr(small, a), getattr(big, a), atol=1e-10)


# -- delays -------------------------------------------------------------------------------------
def _arx_data(T=200):
    """y[k+1] = 1.2 y[k] - 0.5 y[k-1] + 0.3 u[k] + 0.7 u[k-1]: needs one delay."""
    u = _inputs(T, 1, 16)
    y = np.zeros((T, 1))
    y[1] = 0.2
    for k in range(1, T - 1):
        y[k + 1] = 1.2 * y[k] - 0.5 * y[k - 1] + 0.3 * u[k] + 0.7 * u[k - 1]
    return Trajectory(0.1 * np.arange(T), y, u)


def test_arx_system_is_recovered_with_one_delay():
    tr = _arx_data()
    model = LinearKoopman(Monomials(1), n_delays=1).fit(tr)
    # x = [y[k], y[k-1], u[k-1]], z = [x, 1]
    np.testing.assert_allclose(model.A_, [[1.2, -0.5, 0.7, 0], [1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]],
                               atol=1e-10)
    np.testing.assert_allclose(model.B_.ravel(), [0.3, 0, 1, 0], atol=1e-10)
    np.testing.assert_allclose(model.predict_trajectory(tr), tr.y, atol=1e-8)
    y_sim = model.simulate(tr.y[5], tr.u[5:30], history=(tr.y[4:5], tr.u[4:5]))
    np.testing.assert_allclose(y_sim, tr.y[5:31], atol=1e-8)


def test_history_is_read_oldest_row_first():
    # third order: y[k+1] = 1.2 y[k] - 0.5 y[k-1] + 0.1 y[k-2] + 0.3 u[k] + 0.7 u[k-1] - 0.2 u[k-2]
    T = 150
    u = _inputs(T, 1, 20)
    y = np.zeros((T, 1))
    y[2] = 0.2
    for k in range(2, T - 1):
        y[k + 1] = 1.2 * y[k] - 0.5 * y[k - 1] + 0.1 * y[k - 2] + 0.3 * u[k] + 0.7 * u[k - 1] - 0.2 * u[k - 2]
    tr = Trajectory(0.1 * np.arange(T), y, u)
    model = LinearKoopman(Monomials(1), n_delays=2).fit(tr)
    np.testing.assert_allclose(model.A_[0, :6], [1.2, -0.5, 0.1, 0.7, -0.2, 0.0], atol=1e-10)
    y_sim = model.simulate(tr.y[40], tr.u[40:70], history=(tr.y[38:40], tr.u[38:40]))
    np.testing.assert_allclose(y_sim, tr.y[40:71], atol=1e-8)
    reversed_history = (tr.y[38:40][::-1], tr.u[38:40][::-1])
    assert not np.allclose(model.simulate(tr.y[40], tr.u[40:70], history=reversed_history), tr.y[40:71])


@pytest.mark.parametrize("cls", [LinearKoopman, BilinearKoopman, NonlinearKoopman])
@pytest.mark.parametrize("d", [0, 1, 2])
def test_predict_trajectory_starts_with_the_data(cls, d):
    tr = _run(_polynomial_map, np.array([0.5, 0.2]), _inputs(60, 1, 17), 0.1)
    model = cls(Monomials(2), n_delays=d).fit(tr)
    y_hat = model.predict_trajectory(tr)
    assert y_hat.shape == tr.y.shape
    np.testing.assert_array_equal(y_hat[: d + 1], tr.y[: d + 1])
    assert not np.allclose(y_hat[d + 1:], 0.0)


@pytest.mark.parametrize("cls", [LinearKoopman, BilinearKoopman, NonlinearKoopman])
def test_missing_or_wrong_history_raises(cls):
    tr = _arx_data(60)
    model = cls(Monomials(2), n_delays=2).fit(tr)
    with pytest.raises(ValueError, match=r"history: this model has n_delays=2; pass history="):
        model.simulate(tr.y[2], tr.u[2:10])
    with pytest.raises(ValueError, match=r"history\[0\] \(y_past\): expected at least 2 rows, received 1"):
        model.simulate(tr.y[2], tr.u[2:10], history=(tr.y[:1], tr.u[:2]))
    with pytest.raises(ValueError, match=r"history\[1\] \(u_past\): expected shape \(2, 1\), received \(3, 1\)"):
        model.simulate(tr.y[2], tr.u[2:10], history=(tr.y[:2], tr.u[:3]))
    with pytest.raises(ValueError, match=r"traj: expected at least start \+ steps \+ 1 = 4 samples \(start=2, history=2\), received 3"):
        model.predict_trajectory(tr.slice(0, 3))


# -- persistence and export ---------------------------------------------------------------------
def _fitted_models():
    tr = _zoh_data(200)
    X = snapshot_pairs(tr).x
    return tr, [
        LinearKoopman(Monomials(2), n_delays=1).fit(tr),
        LinearKoopman(svd_reduce(Monomials(3, 2), X, rank=4), projection=True).fit(tr),
        BilinearKoopman(Monomials(2), n_delays=1, lam=10.0, projection=True).fit(tr),
        NonlinearKoopman(Monomials(2), n_delays=2).fit(tr),
        ContinuousKoopman(Monomials(2), vector_field="output").fit(tr),
    ]


def test_save_load_round_trip_for_all_realizations(tmp_path):
    tr, models = _fitted_models()
    for i, model in enumerate(models):
        path = model.save(tmp_path / f"model{i}")
        assert path.suffix == ".npz" and path.exists()
        with np.load(path, allow_pickle=False) as f:          # no object arrays inside
            meta = json.loads(str(f["meta"]))
            assert meta["class"] == type(model).__name__
            for a in model._array_attrs:
                if getattr(model, a) is not None:
                    np.testing.assert_array_equal(f[a], getattr(model, a))
        back = load_model(path)
        assert type(back) is type(model) and back.Ts_ == model.Ts_ == model.Ts
        assert back.n_basis_ == model.n_basis_ and back.n_delays == model.n_delays
        for a in model._array_attrs:
            if getattr(model, a) is None:
                assert getattr(back, a) is None
        np.testing.assert_array_equal(back.predict_trajectory(tr.slice(0, 30)),
                                      model.predict_trajectory(tr.slice(0, 30)))


def test_loaded_model_refits_with_the_same_settings(tmp_path):
    # a loaded estimator keeps its parameters (sklearn-style): refitting it gives the same model
    tr = _zoh_data(100)
    model = LinearKoopman(Monomials(3, constant=False), n_delays=1).fit(tr)
    back = load_model(model.save(tmp_path / "m.npz"))
    back.fit(tr)
    assert back.n_basis_ == model.n_basis_
    np.testing.assert_allclose(back.A_, model.A_, atol=1e-12)


def test_to_statespace_simulates_like_the_model():
    tr = _zoh_data(200)
    model = LinearKoopman(Monomials(2)).fit(tr)
    sys = model.to_statespace()
    assert isinstance(sys, control.StateSpace) and sys.isdtime(strict=True) and sys.dt == model.Ts_
    assert sys.nstates == model.state_dim_ and (sys.noutputs, sys.ninputs) == (2, 1)
    u = tr.u[:50]
    resp = control.forced_response(sys, inputs=np.vstack([u, u[-1:]]).T,
                                   initial_state=model.lift_state(tr.y[0]))
    np.testing.assert_allclose(resp.outputs.T, model.simulate(tr.y[0], u), rtol=1e-10, atol=1e-12)


# -- divergence and argument errors ------------------------------------------------------------
@pytest.mark.parametrize("cls", [LinearKoopman, BilinearKoopman, NonlinearKoopman])
def test_diverging_simulation_is_inf_not_nan(cls, caplog):
    # y+ = 1.5 y + u, learned exactly: 1.5^k overflows near k = 1750 (range check off)
    tr = _run(lambda y, u: 1.5 * y + u, np.array([0.1]), _inputs(15, 1, 18), 0.1)
    model = cls(Monomials(1), divergence_factor=None).fit(tr)
    steps = 2000
    with caplog.at_level(logging.WARNING, logger="softkoop"):
        y = model.simulate([1.0], np.zeros((steps, 1)))
    assert y.shape == (steps + 1, 1)
    assert not np.isnan(y).any()
    assert np.all(np.isfinite(y[:20])) and np.isinf(y[-1]).all()
    first_inf = np.argmax(~np.isfinite(y[:, 0]))
    assert first_inf > 1700 and model.divergence_step(y) == first_inf
    assert np.all(np.isinf(y[first_inf:]))                     # inf from divergence on, no recovery
    assert f"diverged at step {first_inf} of {steps}" in caplog.text


@pytest.mark.parametrize("cls", [LinearKoopman, BilinearKoopman, NonlinearKoopman])
@pytest.mark.parametrize("factor", [10.0, 3.0])
def test_divergence_is_flagged_where_the_output_leaves_the_stated_multiple_of_the_range(cls, factor, caplog):
    # issue 12: flagged once the rollout leaves factor x the training range, not only at inf
    tr = _run(lambda y, u: 1.5 * y + u, np.array([0.1]), _inputs(15, 1, 18), 0.1)
    model = cls(Monomials(1), divergence_factor=factor).fit(tr)
    lo, hi = tr.y.min(), tr.y.max()
    bound = (hi + lo) / 2 + factor * (hi - lo)
    expected = int(np.argmax(1.5 ** np.arange(200) > bound))    # y[k] = 1.5^k from y0 = 1, u = 0
    with caplog.at_level(logging.WARNING, logger="softkoop"):
        y = model.simulate([1.0], np.zeros((200, 1)))
    assert expected < 40 and model.divergence_step(y) == expected
    assert np.all(np.isfinite(y[:expected])) and np.all(np.isinf(y[expected:]))
    np.testing.assert_allclose(y[:expected, 0], 1.5 ** np.arange(expected), rtol=1e-8)
    assert f"diverged at step {expected} of 200 (the output left {factor:g} x the training output range)" in caplog.text


def test_diverging_continuous_simulation_is_inf_not_nan(caplog):
    # an unstable ODE ydot = 2 y + u, fitted, then started near the float limit
    M = expm(np.array([[2.0, 1.0], [0.0, 0.0]]) * 0.5)
    tr = _run(lambda y, u: M[:1, :1] @ y + M[:1, 1:] @ u, np.array([0.3]), _inputs(15, 1, 19), 0.5)
    model = ContinuousKoopman(Monomials(1), divergence_factor=None).fit(tr)
    np.testing.assert_allclose(model.G_.T[0, :2], [2.0, 1.0], atol=1e-6)
    with caplog.at_level(logging.WARNING, logger="softkoop"):
        y = model.simulate([1e300], np.zeros((20, 1)))
    assert not np.isnan(y).any()
    assert y[0, 0] == 1e300 and np.isinf(y[-1]).all()
    k = int(np.argmax(np.isinf(y[:, 0])))
    assert k > 1 and f"diverged at step {k} of 20 (the output became non-finite)" in caplog.text
    flagged = ContinuousKoopman(Monomials(1)).fit(tr).simulate([10.0], np.zeros((30, 1)))
    bound = (tr.y.max() + tr.y.min()) / 2 + 10 * (tr.y.max() - tr.y.min())   # 10 x the range
    expected = int(np.argmax(10.0 * np.exp(np.arange(30)) > bound))          # y[k] = 10 e^(2 k Ts)
    assert 1 < expected < 30 and int(np.argmax(np.isinf(flagged[:, 0]))) == expected


def test_argument_errors_name_the_argument():
    tr = _zoh_data(50)
    with pytest.raises(RuntimeError, match="LinearKoopman: call fit"):
        LinearKoopman().simulate([0.0, 0.0], np.zeros((3, 1)))
    model = LinearKoopman(Monomials(2)).fit(tr)
    with pytest.raises(ValueError, match=r"u: expected shape \(\?, 1\), received \(5, 2\)"):
        model.simulate(tr.y[0], np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"y0: expected shape \(2,\), received \(3,\)"):
        model.simulate(np.zeros(3), np.zeros((5, 1)))
    with pytest.raises(ValueError, match="u: expected finite values"):
        model.simulate(tr.y[0], np.full((5, 1), np.nan))
    with pytest.raises(ValueError, match="n_delays: expected an integer >= 0, received -1"):
        LinearKoopman(n_delays=-1).fit(tr)
    with pytest.raises(ValueError, match="chunk_size: expected an integer >= 1, received 0"):
        NonlinearKoopman(chunk_size=0).fit(tr)
    with pytest.raises(ValueError, match="lam: expected a finite number >= 0, received -1.0"):
        BilinearKoopman(lam=-1.0).fit(tr)
    with pytest.raises(ValueError, match="pairs: expected snapshots with n_delays=1, received n_delays=0"):
        LinearKoopman(n_delays=1).fit_pairs(snapshot_pairs(tr))
    with pytest.raises(ValueError, match="vector_field: expected 'lstsq' or 'output', received 'exact'"):
        ContinuousKoopman(vector_field="exact").fit(tr)
    with pytest.raises(ValueError, match=r"z: expected shape \(3,\)"):
        BilinearKoopman(Monomials(1)).fit(tr).input_matrix(np.zeros(4))


def test_continuous_realization_drops_repeated_basis_functions_before_the_logarithm():
    """With the input held at zero, every u-term of the basis is a zero column; kept in K they would
    give zero eigenvalues and no real logarithm (3.44). They are dropped and F is still recovered."""
    import numpy as np
    from scipy.linalg import expm

    from softkoop import ContinuousKoopman, Monomials, Trajectory

    Ac = np.array([[-0.4, 1.0], [-1.0, -0.3]])
    Ts, T = 0.1, 200
    Ad = expm(Ac * Ts)
    rng = np.random.default_rng(2)
    trajs = []
    for _ in range(3):
        y = np.zeros((T, 2))
        y[0] = rng.normal(size=2)
        for k in range(T - 1):
            y[k + 1] = Ad @ y[k]
        trajs.append(Trajectory(np.arange(T) * Ts, y, np.zeros((T, 1))))
    model = ContinuousKoopman(Monomials(1)).fit(trajs)
    assert model.keep_.tolist() == [True, True, False, True]      # y1, y2, u (zero), constant
    np.testing.assert_allclose(model.vector_field_at([0.3, -0.2], [0.0]), Ac @ [0.3, -0.2], atol=1e-8)
    f = model.casadi_vector_field()
    np.testing.assert_allclose(np.asarray(f([0.3, -0.2], [0.0])).ravel(), Ac @ [0.3, -0.2], atol=1e-8)


# -- rank and PCA reduction (issue 12 section 5) -------------------------------------------------
@pytest.fixture(scope="module")
def three_link_data():
    """Noise-free 3-link arm trials (Sec. 3.2.3 set-up): the link ends lie exactly on circles."""
    from softkoop.data.collect import collect
    from softkoop.data.inputs import RampAndHold
    from softkoop.systems import ThreeLinkArm

    arm = ThreeLinkArm()
    lo, hi = arm.u_bounds
    return collect(arm, RampAndHold(lo, hi, arm.Ts, ramp_time=1.0, hold_time=1.0), n_trials=6, duration=6.0,
                   seed=0, progress=False)


def test_noise_free_three_link_fit_is_rank_deficient_without_reduction(three_link_data, caplog):
    with caplog.at_level(logging.WARNING, logger="softkoop"):
        model = NonlinearKoopman(Monomials(2)).fit(three_link_data)
    # |end_1|^2 = L1^2 etc.: three exact quadratic identities among the degree-2 monomials of y
    assert model.null_dim_ == 3 and model.rank_ == model.n_basis_ - 3
    assert "rank-deficient regression, rank 52 with a null space of dimension 3" in caplog.text


def test_pca_reduction_removes_the_null_space(three_link_data, caplog):
    with caplog.at_level(logging.WARNING, logger="softkoop"):
        model = NonlinearKoopman(Monomials(2), reduce=0.99).fit(three_link_data)
    assert model.null_dim_ == 0 and "rank-deficient" not in caplog.text
    r = model.reduce_basis_.shape[1]
    # features: the 6 + 3 variables themselves, then the constant and degree 2 in the r + 3 coordinates
    assert r == 5 and model.reduce_explained_ >= 0.99 and model.n_basis_ == 9 + n_monomials(r + 3, 2) - (r + 3)
    # the output is still the arm's y in metres: one-step predictions on the training data are close
    tr = three_link_data[0]
    y_hat = model.predict_trajectory(tr, steps=1, start=10)
    assert np.abs(y_hat[11] - tr.y[11]).max() < 0.02


@pytest.mark.parametrize("reduce, r", [(0.99, 5), (3, 3), (6, 6)])
def test_reduce_as_variance_fraction_or_rank(three_link_data, reduce, r):
    model = LinearKoopman(Monomials(2), reduce=reduce).fit(three_link_data)
    assert model.reduce_basis_.shape == (6, r) and model.reduce_center_.shape == (6,)
    assert model.lift_.n_vars == 6 and model.state_dim_ == 6 + n_monomials(r, 2) - r


@pytest.mark.parametrize("bad", [0.0, 1.0, 1.5, 0, 7, True, "all"])
def test_reduce_argument_errors(three_link_data, bad):
    with pytest.raises((ValueError, TypeError), match="reduce: expected"):
        LinearKoopman(Monomials(2), reduce=bad).fit(three_link_data)


@pytest.mark.parametrize("cls", [LinearKoopman, BilinearKoopman])
def test_reduced_lifted_model_keeps_y_in_the_lifted_state(three_link_data, cls):
    model = cls(Monomials(2), n_delays=1, reduce=0.99).fit(three_link_data)
    assert model.null_dim_ == 0
    tr = three_link_data[1]
    x = snapshot_pairs(tr, 1).x
    Z = model.lift_(x)                                       # what the MPC lifts
    assert Z.shape[1] == model.state_dim_ == model.C_.shape[1]
    np.testing.assert_array_equal(model.C_, np.eye(6, model.state_dim_))    # C = [I 0] (3.27)
    np.testing.assert_array_equal(Z[:, :15], x)                             # the snapshot state itself
    # the MPC's view (lift_, A_, B_, C_) predicts what simulate predicts, also re-lifted
    for relift in (False, True):
        z = model.lift_(x[5])
        y_sim = model.simulate(tr.y[6], tr.u[6:9], history=(tr.y[5:6], tr.u[5:6]), relift=relift)
        for k in range(3):
            z = model.step(z, tr.u[6 + k])
            if relift:
                z = model.lift_(z[:15])
            np.testing.assert_allclose(model.C_ @ z, y_sim[k + 1], atol=1e-12)


def test_reduced_models_are_consistent_in_jacobian_and_symbolic_form(three_link_data):
    import casadi as ca

    model = NonlinearKoopman(Monomials(2), reduce=0.99).fit(three_link_data)
    x = three_link_data[2].y[7]
    u = three_link_data[2].u[7]
    np.testing.assert_allclose(np.array(model.casadi_step()(x, u)).ravel(), model.step_state(x, u), atol=1e-12)
    v = np.concatenate([x, u])
    eps = 1e-6
    J_num = np.array([(model.lift_(v + eps * e) - model.lift_(v - eps * e)) / (2 * eps) for e in np.eye(9)]).T
    np.testing.assert_allclose(model.lift_.jacobian(v), J_num, atol=1e-6)
    assert isinstance(model.lift_.symbolic(ca.SX.sym("v", 9)), ca.SX)


def test_reduced_models_round_trip_through_files(three_link_data, tmp_path):
    tr = three_link_data[3]
    for model in (LinearKoopman(Monomials(2), n_delays=1, reduce=0.99).fit(three_link_data),
                  BilinearKoopman(Monomials(2), reduce=4).fit(three_link_data),
                  NonlinearKoopman(Monomials(2), reduce=0.99).fit(three_link_data)):
        back = load_model(model.save(tmp_path / "m.npz"))
        np.testing.assert_array_equal(back.reduce_basis_, model.reduce_basis_)
        np.testing.assert_array_equal(back.reduce_center_, model.reduce_center_)
        np.testing.assert_array_equal(back.predict_trajectory(tr, steps=20), model.predict_trajectory(tr, steps=20))


def test_load_aware_models_offer_reduce_too(three_link_data):
    from softkoop.loads.models import LoadedBilinearKoopman, LoadedNonlinearKoopman

    for cls in (LoadedBilinearKoopman, LoadedNonlinearKoopman):
        model = cls(Monomials(2), reduce=0.99).fit(three_link_data)
        assert model.reduce_basis_.shape == (6, 5) and model.null_dim_ >= 0
        plain = model.at_load(three_link_data[0].w[0])
        assert plain.reduce_basis_ is model.reduce_basis_
        tr = three_link_data[0]
        np.testing.assert_array_equal(model.predict_trajectory(tr, steps=10), plain.predict_trajectory(tr, steps=10))


# -- hostile inputs (issue 13 row 19) ------------------------------------------------------------
def test_data_that_overflows_when_lifted_is_refused_before_the_regression():
    from softkoop.koopman import LiftedOverflowError

    tr = _zoh_data(100)
    huge = Trajectory(tr.t, tr.y * 1e200, tr.u)
    with pytest.raises(LiftedOverflowError, match=r"data: expected values whose regression sums stay finite .* "
                                                  r"received max\|v\| = \d\.\d+e\+200 over K = 99 pairs"):
        BilinearKoopman(Monomials(2)).fit(huge)
    # the raw data pass (1e100^2 * 99 is finite), their unnormalized squares (1e200) times u do not
    with pytest.raises(LiftedOverflowError, match="lifted data: expected values whose regression sums stay finite"):
        BilinearKoopman(Monomials(2), normalize=False).fit(Trajectory(tr.t, tr.y * 1e100, tr.u * 1e60))
    assert np.all(np.isfinite(LinearKoopman(Monomials(1)).fit(Trajectory(tr.t, tr.y * 1e100, tr.u)).A_))


def test_inputs_far_outside_the_training_range_give_a_named_error():
    from softkoop.koopman import ExtrapolationError

    tr = _zoh_data(200)
    model = NonlinearKoopman(Monomials(3)).fit(tr)
    with pytest.raises(ExtrapolationError, match=r"u: expected inputs within 10 x the training range.*received u\[0, 0\] = 1e\+06"):
        model.simulate(tr.y[0], np.full((20, 1), 1e6))
    free = NonlinearKoopman(Monomials(3), divergence_factor=None).fit(_pendulum_data(2, 200, 3))
    y = free.simulate([0.1, 0.0], np.full((400, 1), 1e6))  # allowed, but never silent non-finite output
    k = free.divergence_step(y)
    assert k is not None and np.isinf(y[k:]).all() and np.isfinite(y[:k]).all() and not np.isnan(y).any()


def test_complex_inputs_are_refused():
    tr = _zoh_data(100)
    model = LinearKoopman(Monomials(2)).fit(tr)
    with pytest.raises(TypeError, match="u: expected real inputs, received a complex array"):
        model.simulate(tr.y[0], np.ones((3, 1)) * (1 + 1j))

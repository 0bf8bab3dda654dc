"""The load-aware linear fit's accumulation (softkoop.loads.lifting.accumulate_load_lifted): each state
lifted once, rows of one load grouped. It must give the model a dense least-squares fit gives, whatever
the pairs look like: delays, several trajectories, pairs that do not follow each other, loads that vary."""
import numpy as np
import pytest

import softkoop as sk
from softkoop.data.snapshots import SnapshotPairs, snapshot_pairs
from softkoop.data.trajectory import Trajectory
from softkoop.koopman.regression import accumulate_pairs
from softkoop.loads import LoadedLinearKoopman, load_lift
from softkoop.loads.lifting import accumulate_load_lifted

N_OUT, N_IN, DELAYS = 2, 2, 1


def _trajectories(p=2, n_traj=8, T=60, varying=False, seed=0):
    """Trajectories of a noisy plant that depends on the load; ``varying``: the load changes every sample."""
    rng = np.random.default_rng(seed)
    A = [0.5 * np.eye(N_OUT)] + [0.2 * rng.normal(size=(N_OUT, N_OUT)) for _ in range(p)]
    B = rng.normal(size=(N_OUT, N_IN))
    out = []
    for _ in range(n_traj):
        u = rng.uniform(-1, 1, (T, N_IN))
        w = rng.uniform(-1, 1, (T, p)) if varying else np.tile(rng.uniform(-1, 1, p), (T, 1))
        y = np.zeros((T, N_OUT))
        for k in range(T - 1):
            Aw = A[0] + sum(w[k, i] * A[i + 1] for i in range(p))
            # process noise: the delayed outputs are not a function of the rest of the state (conditioning)
            y[k + 1] = Aw @ y[k] + B @ u[k] + 0.1 * np.tanh(y[k]) * u[k, 0] + 0.5 * rng.normal(size=N_OUT)
        out.append(Trajectory(0.1 * np.arange(T), y, u, w))
    return out


def _shuffled(P: SnapshotPairs, rows: np.ndarray) -> SnapshotPairs:
    return SnapshotPairs(P.x[rows], P.u[rows], P.x_next[rows], P.w[rows], P.Ts, P.n_outputs, P.n_delays)


def _orders(K: int) -> dict:
    rng = np.random.default_rng(3)
    swapped = np.arange(K)
    for i in rng.choice(K - 1, 6, replace=False):     # a few pairs out of order: corrections of R
        swapped[[i, i + 1]] = swapped[[i + 1, i]]
    return {"consecutive": np.arange(K), "few out of order": swapped, "shuffled": rng.permutation(K)}


def _dense_model(model: LoadedLinearKoopman, P: SnapshotPairs) -> tuple[np.ndarray, np.ndarray]:
    """``(A_w (p + 1, N, N), B (N, m))`` by numpy lstsq on the dense regressor [gamma(x, w); u]."""
    g = model.lift_
    N, p = g.n_features, P.w.shape[1]
    Phi = np.hstack([load_lift(g(P.x), P.w), P.u])
    coef = np.linalg.lstsq(Phi, g(P.x_next), rcond=None)[0]
    assert np.linalg.cond(Phi) < 1e3          # well posed: the coefficients are determined to ~1e-13
    return np.stack([coef[i * N:(i + 1) * N].T for i in range(p + 1)]), coef[N * (p + 1):].T


@pytest.mark.parametrize("varying", [False, True], ids=["constant load", "load varies every sample"])
@pytest.mark.parametrize("order", ["consecutive", "few out of order", "shuffled"])
@pytest.mark.parametrize("chunk_size", [None, 37])
def test_fit_equals_dense_lstsq(order, varying, chunk_size):
    P0 = snapshot_pairs(_trajectories(varying=varying), DELAYS)
    P = _shuffled(P0, _orders(len(P0))[order])
    model = LoadedLinearKoopman(sk.Monomials(2), n_delays=DELAYS, chunk_size=chunk_size).fit_pairs(P)
    A_w, B = _dense_model(model, P)
    assert model.n_basis_ == A_w.shape[1] * 3 + N_IN and model.rank_ == model.n_basis_
    np.testing.assert_allclose(model.A_w_, A_w, rtol=0, atol=1e-10 * np.abs(A_w).max())
    np.testing.assert_allclose(model.B_, B, rtol=0, atol=1e-10 * np.abs(B).max())


def test_fit_with_an_svd_reduced_lift_equals_dense_lstsq():
    P = snapshot_pairs(_trajectories(p=1, n_traj=4, T=120, seed=5), DELAYS)
    base = sk.Monomials(2).bind(P.x.shape[1], data=P.x)
    lift = sk.koopman.reduction.svd_reduce(base, P.x, rank=8)
    model = LoadedLinearKoopman(lift, n_delays=DELAYS, chunk_size=50).fit_pairs(P)
    A_w, B = _dense_model(model, P)
    assert model.lift_.n_features == P.x.shape[1] + 8
    np.testing.assert_allclose(model.A_w_, A_w, rtol=0, atol=1e-10 * np.abs(A_w).max())
    np.testing.assert_allclose(model.B_, B, rtol=0, atol=1e-10 * np.abs(B).max())


@pytest.mark.parametrize("chunk", [1, 2, 23, 64, 10_000])
@pytest.mark.parametrize("varying", [False, True])
@pytest.mark.parametrize("order", ["consecutive", "few out of order", "shuffled"])
def test_accumulator_equals_the_generic_one(order, varying, chunk):
    P0 = snapshot_pairs(_trajectories(p=3, varying=varying, seed=2), DELAYS)
    P = _shuffled(P0, _orders(len(P0))[order])
    g = sk.Monomials(2).bind(P.x.shape[1], data=P.x)
    n_feat = 4 * g.n_features + N_IN
    ref = accumulate_pairs(P, lambda x, u, w: np.hstack([load_lift(g(x), w), u]), lambda xn, u, w: g(xn),
                           n_feat, g.n_features, chunk)
    for overlap in (True, False):
        acc = accumulate_load_lifted(P, g, chunk, overlap=overlap)
        assert acc.shape == ref.shape and acc.count == ref.count == len(P) and acc.weight == len(P)
        np.testing.assert_allclose(acc.G, ref.G, rtol=0, atol=1e-12 * np.abs(ref.G).max())
        np.testing.assert_allclose(acc.R, ref.R, rtol=0, atol=1e-12 * np.abs(ref.R).max())
        np.testing.assert_array_equal(acc.G, acc.G.T)


class _Counting:
    """A lift that counts the rows it lifts."""

    def __init__(self, lift):
        self.lift, self.rows, self.n_features = lift, 0, lift.n_features

    def __call__(self, X):
        self.rows += X.shape[0]
        return self.lift(X)


@pytest.mark.parametrize("order,lifted", [("consecutive", lambda K, c: K + c), ("shuffled", lambda K, c: 2 * K)])
def test_each_state_is_lifted_once_where_pairs_follow_each_other(order, lifted, monkeypatch):
    P0 = snapshot_pairs(_trajectories(), DELAYS)
    P = _shuffled(P0, _orders(len(P0))[order])
    g = _Counting(sk.Monomials(2).bind(P.x.shape[1], data=P.x))
    accumulate_load_lifted(P, g, 100)
    # consecutive: every x once, plus the last x_next of each chunk (8 trajectories: 7 breaks, lifted apart)
    chunks = -(-len(P) // 100)
    assert g.rows == lifted(len(P), chunks) + (7 if order == "consecutive" else 0)

    def generic(*args, **kw):
        raise AssertionError("the load-aware fit went through the generic accumulate_pairs")

    monkeypatch.setattr("softkoop.koopman.regression.accumulate_pairs", generic)
    LoadedLinearKoopman(sk.Monomials(2), n_delays=DELAYS).fit_pairs(P)


def test_accumulator_names_bad_arguments():
    P = snapshot_pairs(_trajectories(n_traj=1, T=10), DELAYS)
    g = sk.Monomials(1).bind(P.x.shape[1])
    with pytest.raises(ValueError, match="chunk: expected an integer >= 1, received 0"):
        accumulate_load_lifted(P, g, 0)
    bare = SnapshotPairs(P.x, P.u, P.x_next, None, P.Ts, P.n_outputs, P.n_delays)
    with pytest.raises(ValueError, match="pairs.w: expected the load"):
        accumulate_load_lifted(bare, g, 10)

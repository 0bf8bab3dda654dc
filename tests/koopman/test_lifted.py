"""Tests of the chunked lifted fit (softkoop.koopman.lifted.accumulate_lifted): each state lifted once,
the regressor written into reused chunk buffers, the next chunk lifted in a helper thread. It must give
the normal equations of the dense regressor, whatever the chunking and however the pairs are ordered."""
from dataclasses import replace

import numpy as np
import pytest

from softkoop import BilinearKoopman, LinearKoopman, Trajectory
from softkoop.data.snapshots import snapshot_pairs
from softkoop.koopman.lifted import accumulate_lifted
from softkoop.koopman.lifting import Monomials
from softkoop.koopman.regression import accumulate_pairs


def _trajectories(n_traj=3, T=(61, 40, 87), n=2, m=2, seed=0):
    """Several trajectories of a mildly nonlinear system with ``m`` inputs (different lengths)."""
    rng = np.random.default_rng(seed)
    A = np.array([[0.9, 0.2], [-0.1, 0.8]])[:n, :n]
    out = []
    for i in range(n_traj):
        u = rng.uniform(-1, 1, (T[i], m))
        y = np.zeros((T[i], n))
        y[0] = rng.uniform(-0.5, 0.5, n)
        for k in range(T[i] - 1):
            y[k + 1] = A @ y[k] + 0.3 * u[k].sum() + 0.2 * np.tanh(y[k]) * u[k, 0]
        out.append(Trajectory(0.05 * np.arange(T[i]), y, u))
    return out


def _regressor(g, x, u, products):
    G = g(x)
    return np.hstack([G, u] + ([G * u[:, [j]] for j in range(u.shape[1])] if products else []))


def _dense(P, g, products):
    return _regressor(g, P.x, P.u, products), g(P.x_next)


def _lift(P):
    lo, hi = P.x.min(0), P.x.max(0)
    return Monomials(2).bind(P.x.shape[1], None, (hi + lo) / 2, (hi - lo) / 2)


def _shuffled(P, rows):
    return replace(P, x=P.x[rows], u=P.u[rows], x_next=P.x_next[rows])


@pytest.mark.parametrize("products", [False, True])
@pytest.mark.parametrize("chunk", [1, 7, 64, 10**6])
@pytest.mark.parametrize("order", ["consecutive", "some swapped", "shuffled"])
def test_accumulated_normal_equations_equal_the_dense_regressor(products, chunk, order):
    P = snapshot_pairs(_trajectories(), n_delays=2)
    rows = np.arange(len(P))
    if order == "some swapped":          # a few breaks inside chunks: those targets lifted on their own
        rows[[3, 50, 120]], rows[[40, 90, 10]] = rows[[40, 90, 10]], rows[[3, 50, 120]]
    elif order == "shuffled":            # mostly non-consecutive: every target lifted on its own
        rows = np.random.default_rng(1).permutation(len(P))
    P = _shuffled(P, rows)
    g = _lift(P)
    Phi, Y = _dense(P, g, products)
    acc = accumulate_lifted(P, g, chunk, products=products)
    assert acc.count == len(P) and acc.shape == (Phi.shape[1], Y.shape[1])
    np.testing.assert_allclose(acc.G, Phi.T @ Phi, rtol=1e-12, atol=1e-12 * np.abs(Phi.T @ Phi).max())
    np.testing.assert_allclose(acc.R, Phi.T @ Y, rtol=1e-12, atol=1e-12 * np.abs(Phi.T @ Y).max())
    # and the generic chunked accumulation of the same regressor and target agrees
    ref = accumulate_pairs(P, lambda x, u, w: _regressor(g, x, u, products),
                           lambda xn, u, w: g(xn), Phi.shape[1], Y.shape[1], chunk)
    np.testing.assert_allclose(acc.G, ref.G, rtol=1e-12, atol=1e-12 * np.abs(ref.G).max())
    np.testing.assert_allclose(acc.R, ref.R, rtol=1e-12, atol=1e-12 * np.abs(ref.R).max())


class _PlainLift:
    """A lift with no ``features_into``: the fast path falls back to ``lift(X).T``."""

    def __init__(self, g):
        self.g, self.n_features = g, g.n_features

    def __call__(self, X):
        return self.g(X)


@pytest.mark.parametrize("products", [False, True])
@pytest.mark.parametrize("chunk", [7, 64, 10**6])
@pytest.mark.parametrize("plain", [False, True], ids=["features_into", "plain lift"])
def test_many_short_trajectories_and_a_lift_without_features_into(products, chunk, plain):
    """40 trajectories of 5 pairs: a run of consecutive pairs ends every 5 pairs (39 ends in one chunk
    of 200, below the 64 above which a chunk's targets are lifted on their own), so the cross term is
    the sum of many products of shifted views, plus each run's last target."""
    P = snapshot_pairs(_trajectories(n_traj=40, T=(8,) * 40), n_delays=2)
    assert len(P) == 200
    g = _lift(P)
    Phi, Y = _dense(P, g, products)
    acc = accumulate_lifted(P, _PlainLift(g) if plain else g, chunk, products=products)
    np.testing.assert_allclose(acc.G, Phi.T @ Phi, rtol=1e-12, atol=1e-12 * np.abs(Phi.T @ Phi).max())
    np.testing.assert_allclose(acc.R, Phi.T @ Y, rtol=1e-12, atol=1e-12 * np.abs(Phi.T @ Y).max())


def test_overlap_off_gives_the_same_sums():
    P = snapshot_pairs(_trajectories(), n_delays=1)
    g = _lift(P)
    a = accumulate_lifted(P, g, 9, products=True, overlap=True)
    b = accumulate_lifted(P, g, 9, products=True, overlap=False)
    np.testing.assert_array_equal(a.G, b.G)
    np.testing.assert_array_equal(a.R, b.R)


@pytest.mark.parametrize("cls", [LinearKoopman, BilinearKoopman])
@pytest.mark.parametrize("chunk", [5, None])
def test_fit_equals_dense_lstsq(cls, chunk):
    """Delays, three trajectories (their boundaries break the pair sequence), linear and bilinear: the
    fitted one-step map equals numpy's dense least squares on the same regressor to 1e-10."""
    trajs = _trajectories(T=(300, 200, 250))
    model = cls(Monomials(2), n_delays=1, chunk_size=chunk).fit(trajs)
    P = snapshot_pairs(trajs, n_delays=1)
    Phi, Y = _dense(P, model.lift_, cls is BilinearKoopman)
    K, *_ = np.linalg.lstsq(Phi, Y, rcond=None)
    N, m = model.lift_.n_features, P.u.shape[1]
    coef = np.vstack([model.A_.T, model.B_.T] + ([h.T for h in model.H_] if cls is BilinearKoopman else []))
    assert coef.shape == (Phi.shape[1], N) and m == 2
    fit, ref = Phi @ coef, Phi @ K
    np.testing.assert_allclose(fit, ref, rtol=0, atol=1e-10 * np.abs(ref).max())


@pytest.mark.parametrize("cls", [LinearKoopman, BilinearKoopman])
def test_fit_equals_the_generic_accumulation(cls, monkeypatch):
    """The fast path and the generic regressor/target accumulation give the same model (1e-9) on a
    full-rank regression (rounding alone differs)."""
    trajs = _trajectories(T=(300, 200, 250), seed=3)
    fast = cls(Monomials(2), n_delays=2, chunk_size=11).fit(trajs)
    assert fast.null_dim_ == 0
    products = cls is BilinearKoopman

    def generic(self, pairs, chunk):            # the realization hook as plain regressor/target functions
        g = self.lift_
        nf = g.n_features + pairs.u.shape[1] + (g.n_features * pairs.u.shape[1] if products else 0)
        return accumulate_pairs(pairs, lambda x, u, w: _regressor(g, x, u, products), lambda xn, u, w: g(xn),
                                nf, g.n_features, chunk)

    monkeypatch.setattr(cls, "_accumulate", generic)
    slow = cls(Monomials(2), n_delays=2, chunk_size=11).fit(trajs)
    for a in cls._array_attrs:
        if getattr(slow, a) is not None:
            ref = getattr(slow, a)
            np.testing.assert_allclose(getattr(fast, a), ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_non_finite_state_is_refused():
    P = snapshot_pairs(_trajectories(), n_delays=0)
    g = _lift(P)
    x = P.x.copy()
    x[5, 0] = np.nan
    with pytest.raises(ValueError):
        accumulate_lifted(replace(P, x=x), g, 8, products=True)


@pytest.mark.parametrize("chunk", [0, 2.5, True])
def test_bad_chunk_is_refused(chunk):
    P = snapshot_pairs(_trajectories(), n_delays=0)
    with pytest.raises(ValueError, match="chunk"):
        accumulate_lifted(P, _lift(P), chunk)


def test_every_realization_implements_the_hook_and_fits_through_it(tmp_path, monkeypatch):
    """Each realization (the load-aware ones too) defines its own ``_accumulate``; the single fit calls
    it once on all pairs, a sharded fit once per file (on the workers), and no pairs wrapper stands
    between the two."""
    from softkoop import ContinuousKoopman, NonlinearKoopman
    from softkoop.koopman import distributed as dist
    from softkoop.loads import LoadedBilinearKoopman, LoadedLinearKoopman, LoadedNonlinearKoopman

    for cls in (LinearKoopman, BilinearKoopman, NonlinearKoopman, ContinuousKoopman, LoadedLinearKoopman,
                LoadedBilinearKoopman, LoadedNonlinearKoopman):
        assert "_accumulate" in vars(cls), cls.__name__
    import softkoop.koopman.lifted as lifted
    import softkoop.loads.lifting as load_lifting
    assert not {"_fast", "_LiftedPairs"} & set(vars(lifted)) and "_LoadLiftedPairs" not in vars(load_lifting)
    calls = []
    hook = LinearKoopman._accumulate
    monkeypatch.setattr(LinearKoopman, "_accumulate",
                        lambda self, pairs, chunk: calls.append(len(pairs)) or hook(self, pairs, chunk))
    trajs = _trajectories(T=(300, 200, 250))
    ref = LinearKoopman(Monomials(2), n_delays=1).fit(trajs)
    assert calls == [744]
    files = [dist.save_trajectory(tmp_path / f"t{i}.npz", t) for i, t in enumerate(trajs)]
    got = dist.fit(files, LinearKoopman(Monomials(2), n_delays=1), None)
    assert calls == [744, 298, 198, 248]
    np.testing.assert_allclose(got.A_, ref.A_, rtol=0, atol=1e-9 * np.abs(ref.A_).max())

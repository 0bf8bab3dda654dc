"""Tests of softkoop.koopman.regression: chunked normal equations (3.17), minimum-norm solutions (3.13),
LASSO (3.48) and the removal of duplicate lifted columns."""
import numpy as np
import pytest
from sklearn.linear_model import Lasso

from softkoop.koopman.regression import (GramAccumulator, accumulate, duplicate_columns, lasso_gap, lasso_gram,
                                         solve_normal)


def _problem(K=200, p=6, t=3, seed=0, noise=0.1):
    rng = np.random.default_rng(seed)
    Phi = rng.normal(size=(K, p)) * rng.uniform(0.1, 10.0, p)    # columns of very different scale
    W = rng.normal(size=(p, t))
    W[rng.random((p, t)) < 0.4] = 0.0
    Y = Phi @ W + noise * rng.normal(size=(K, t))
    return Phi, Y


def _chunks(Phi, Y, size):
    return ((Phi[s:s + size], Y[s:s + size]) for s in range(0, Phi.shape[0], size))


# -- accumulation ----------------------------------------------------------------------------
def test_accumulated_gram_equals_full_products():
    Phi, Y = _problem()
    acc = accumulate(_chunks(Phi, Y, 7), Phi.shape[1], Y.shape[1])
    assert acc.count == Phi.shape[0]
    np.testing.assert_allclose(acc.G, Phi.T @ Phi, rtol=1e-12)
    np.testing.assert_allclose(acc.R, Phi.T @ Y, rtol=1e-12, atol=1e-9)


def test_chunk_size_does_not_change_the_solution():
    Phi, Y = _problem(K=301)
    K7, _ = solve_normal(accumulate(_chunks(Phi, Y, 7), 6, 3))
    Kall, _ = solve_normal(accumulate(_chunks(Phi, Y, 10**6), 6, 3))
    np.testing.assert_allclose(K7, Kall, rtol=1e-10, atol=1e-10)


def test_scaled_gram_has_unit_rms_columns():
    Phi, Y = _problem()
    acc = accumulate([(Phi, Y)], 6, 3)
    Gs, Rs, scale = acc.scaled()
    np.testing.assert_allclose(np.diag(Gs) / acc.count, 1.0, rtol=1e-12)
    np.testing.assert_allclose(Gs, np.diag(scale) @ acc.G @ np.diag(scale), rtol=1e-12)
    np.testing.assert_allclose(Rs, np.diag(scale) @ acc.R, rtol=1e-12)


def test_feature_major_chunks_give_the_same_normal_equations():
    Phi, Y = _problem()
    ref = accumulate([(Phi, Y)], 6, 3)
    acc = GramAccumulator(6, 3)
    for s in range(0, len(Phi), 17):     # Phi^T chunks, C-ordered and (a column slice) not contiguous
        Pt = np.ascontiguousarray(Phi[s:s + 17].T) if s % 2 else np.ascontiguousarray(Phi.T)[:, s:s + 17]
        acc.add_feature_major(Pt, Pt @ Y[s:s + 17])
    assert acc.count == ref.count == len(Phi)
    np.testing.assert_allclose(acc.G, ref.G, rtol=1e-12)
    np.testing.assert_allclose(acc.R, ref.R, rtol=1e-12)
    with pytest.raises(ValueError, match=r"Phit/cross: expected \(6, k\) and \(6, 3\), received \(5, 4\)"):
        acc.add_feature_major(np.ones((5, 4)), np.ones((6, 3)))
    bad = np.ones((6, 4))
    bad[2, 1] = np.inf
    with pytest.raises(ValueError, match="Phit/cross: expected finite lifted data"):
        GramAccumulator(6, 3).add_feature_major(bad, np.ones((6, 3)))


def test_accumulator_rejects_bad_chunks():
    acc = GramAccumulator(2, 1)
    with pytest.raises(ValueError, match="Y: expected 5 rows like Phi, received 4"):
        acc.add(np.ones((5, 2)), np.ones((4, 1)))
    bad = np.ones((3, 2))
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="Phi/Y: expected finite lifted data"):
        acc.add(bad, np.ones((3, 1)))
    with pytest.raises(ValueError, match="acc: expected finite accumulated data"):
        solve_normal(acc)
    with pytest.raises(ValueError, match="Phi/Y: expected finite lifted data"):
        GramAccumulator(2, 1).add(np.ones((3, 2)), np.array([[1.0], [np.inf], [0.0]]))
    with pytest.raises(ValueError, match=r"Phi/Y: expected \(k, 2\) and \(k, 1\) chunks, received \(3, 3\)"):
        GramAccumulator(2, 1).add(np.ones((3, 3)), np.ones((3, 1)))
    with pytest.raises(ValueError, match="acc: expected accumulated snapshots, received none"):
        solve_normal(GramAccumulator(2, 1))


# -- least squares (3.17) and minimum norm (3.13) -----------------------------------------------
def test_least_squares_equals_lstsq():
    Phi, Y = _problem()
    K, info = solve_normal(accumulate([(Phi, Y)], 6, 3))
    assert not info.dropped.any()
    np.testing.assert_allclose(K, np.linalg.lstsq(Phi, Y, rcond=None)[0], rtol=1e-9, atol=1e-10)


def test_rank_deficient_gram_gives_the_least_squares_fit():
    Phi, Y = _problem()
    Phi = np.hstack([Phi, Phi[:, :1] + 2.0 * Phi[:, 1:2]])        # a dependent (not duplicate) column
    K, info = solve_normal(accumulate([(Phi, Y)], 7, 3))
    assert not info.dropped.any() and np.all(np.isfinite(K))
    # the fitted values of every least-squares solution agree with the pseudo-inverse's (3.13)
    np.testing.assert_allclose(Phi @ K, Phi @ np.linalg.pinv(Phi) @ Y, rtol=1e-8, atol=1e-8)


# -- duplicate columns --------------------------------------------------------------------------
def test_duplicate_columns_on_a_hand_made_gram():
    a = np.array([1.0, 2.0, -1.0, 0.5])
    b = np.array([0.0, 1.0, 3.0, -2.0])
    Phi = np.column_stack([a, b, a, np.zeros(4), 2 * a, b, a + 1e-3])
    drop = duplicate_columns(Phi.T @ Phi)
    # the later copies of a and b, and the zero column; a scaled copy (2a) or a perturbed one is kept
    np.testing.assert_array_equal(drop, [False, False, True, True, False, True, False])


def test_solve_normal_drops_duplicates_and_zeroes_their_coefficients():
    Phi, Y = _problem()
    Phi_dup = np.hstack([Phi, Phi[:, [2, 4]]])
    K, info = solve_normal(accumulate([(Phi_dup, Y)], 8, 3))
    np.testing.assert_array_equal(info.dropped, [False] * 6 + [True, True])
    np.testing.assert_array_equal(K[6:], 0.0)
    np.testing.assert_allclose(K[:6], np.linalg.lstsq(Phi, Y, rcond=None)[0], rtol=1e-9, atol=1e-10)


# -- LASSO (3.48) -------------------------------------------------------------------------------
def test_lasso_at_zero_is_least_squares():
    Phi, Y = _problem()
    K = lasso_gram(Phi.T @ Phi, Phi.T @ Y, 0.0)
    np.testing.assert_allclose(K, np.linalg.lstsq(Phi, Y, rcond=None)[0], rtol=1e-9, atol=1e-10)
    acc = accumulate([(Phi, Y)], 6, 3)
    np.testing.assert_allclose(solve_normal(acc, lam=0.0)[0], K, rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("lam", [1.0, 50.0, 500.0])
def test_lasso_matches_sklearn_on_the_raw_data(lam):
    # (3.48): ||Phi K - Y||^2 + lam ||K||_1, i.e. sklearn's (1/(2K))||.||^2 + alpha|.|_1 with alpha = lam/(2K)
    Phi, Y = _problem(K=150)
    ref = Lasso(alpha=lam / (2 * Phi.shape[0]), fit_intercept=False, tol=1e-12, max_iter=100_000)
    ref.fit(Phi, Y)
    K = lasso_gram(Phi.T @ Phi, Phi.T @ Y, lam)
    np.testing.assert_allclose(K, ref.coef_.T, rtol=1e-5, atol=1e-6)
    # through the chunked solver (which solves in unscaled coordinates)
    Kc, _ = solve_normal(accumulate(_chunks(Phi, Y, 7), 6, 3), lam=lam)
    np.testing.assert_allclose(Kc, ref.coef_.T, rtol=1e-5, atol=1e-6)


def test_lasso_is_sparser_as_lambda_grows():
    Phi, Y = _problem(K=150, noise=1.0)
    G, R = Phi.T @ Phi, Phi.T @ Y
    zeros = [int(np.sum(lasso_gram(G, R, lam) == 0.0)) for lam in (0.0, 1.0, 1e2, 1e4, 1e5)]
    assert zeros[0] == 0                                        # least squares: dense
    assert zeros[1] >= 1                                        # lambda > 0: exact zeros appear
    assert zeros == sorted(zeros) and zeros[-1] > zeros[2] > zeros[1]
    assert zeros[-1] == G.shape[0] * R.shape[1]                 # a huge lambda zeroes everything


def test_lasso_rejects_negative_lambda():
    Phi, Y = _problem()
    with pytest.raises(ValueError, match="lam: expected a finite number >= 0"):
        lasso_gram(Phi.T @ Phi, Phi.T @ Y, -1.0)


def test_solve_normal_reports_rank_and_null_space():
    rng = np.random.default_rng(3)
    Phi = rng.standard_normal((200, 4))
    Phi = np.hstack([Phi, Phi[:, :2] @ np.array([[1.0], [2.0]])])  # column 5 = c1 + 2 c2: rank 4 of 5
    Y = rng.standard_normal((200, 2))
    K, info = solve_normal(accumulate([(Phi, Y)], 5, 2))
    assert (info.rank, info.null_dim) == (4, 1)
    K, info = solve_normal(accumulate([(Phi[:, :4], Y)], 4, 2))
    assert (info.rank, info.null_dim) == (4, 0)


# -- merge, scale, copy --------------------------------------------------------------------------
def test_merged_accumulators_equal_one_accumulator():
    Phi, Y = _problem(K=301)
    whole = accumulate(_chunks(Phi, Y, 50), 6, 3)
    a = accumulate(_chunks(Phi[:120], Y[:120], 7), 6, 3)
    b = accumulate(_chunks(Phi[120:], Y[120:], 11), 6, 3)
    assert a.merge(b) is a
    assert a.count == whole.count == 301 and a.weight == 301.0
    np.testing.assert_allclose(a.G, whole.G, rtol=1e-12)
    np.testing.assert_allclose(a.R, whole.R, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(solve_normal(a)[0], solve_normal(whole)[0], rtol=1e-10, atol=1e-10)


def test_merge_of_symmetrized_and_triangular_parts():
    Phi, Y = _problem(K=100)
    a = accumulate([(Phi[:40], Y[:40])], 6, 3)
    _ = a.G                                       # a now holds the full symmetric matrix
    b = accumulate([(Phi[40:], Y[40:])], 6, 3)    # b only its upper triangle
    np.testing.assert_allclose(a.merge(b).G, Phi.T @ Phi, rtol=1e-12)
    c = accumulate([(Phi[:40], Y[:40])], 6, 3)
    np.testing.assert_allclose(b.copy().merge(c).G, Phi.T @ Phi, rtol=1e-12)


def test_merge_rejects_other_shapes():
    with pytest.raises(ValueError, match=r"other: expected an accumulator of shape .* \(6, 3\), received \(5, 3\)"):
        GramAccumulator(6, 3).merge(GramAccumulator(5, 3))
    with pytest.raises(TypeError, match="other: expected a GramAccumulator, received ndarray"):
        GramAccumulator(6, 3).merge(np.zeros((6, 6)))


def test_copy_is_independent():
    Phi, Y = _problem()
    a = accumulate([(Phi, Y)], 6, 3)
    b = a.copy()
    b.add(Phi, Y)
    np.testing.assert_allclose(a.G, Phi.T @ Phi, rtol=1e-12)
    np.testing.assert_allclose(b.G, 2 * Phi.T @ Phi, rtol=1e-12)
    assert (a.count, b.count) == (200, 400)


def test_scale_is_exponential_forgetting():
    Phi, Y = _problem(K=90)
    f = 0.5
    acc = GramAccumulator(6, 3)
    for s in range(0, 90, 30):
        acc.scale(f)
        acc.add(Phi[s:s + 30], Y[s:s + 30])
    w = np.repeat([f ** 2, f, 1.0], 30)             # a chunk k steps old weighs f**k
    np.testing.assert_allclose(acc.G, (Phi * w[:, None]).T @ Phi, rtol=1e-12)
    np.testing.assert_allclose(acc.R, (Phi * w[:, None]).T @ Y, rtol=1e-12, atol=1e-9)
    assert acc.count == 90 and acc.weight == pytest.approx(30 * (1 + f + f ** 2))
    # weighted least squares: the solution is that of the rows scaled by sqrt(w)
    sw = np.sqrt(w)[:, None]
    np.testing.assert_allclose(solve_normal(acc)[0], np.linalg.lstsq(Phi * sw, Y * sw, rcond=None)[0],
                               rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("factor", [0.0, -0.1, 1.5, np.nan])
def test_scale_rejects_factors_outside_0_1(factor):
    with pytest.raises(ValueError, match="factor"):
        GramAccumulator(2, 1).scale(factor)


# -- LASSO convergence (issue 12.4) ----------------------------------------------------------------
def _orthogonal_design(K=120, p=5, t=3, seed=1):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((K, p)))
    d = rng.uniform(0.5, 20.0, p)
    Phi = Q * np.sqrt(d)                                # Phi^T Phi = diag(d)
    Y = rng.standard_normal((K, t)) * 3.0
    return Phi, Y, d


@pytest.mark.parametrize("lam", [0.5, 8.0, 20.0])
def test_lasso_on_an_orthogonal_design_is_soft_thresholding(lam):
    # (3.48) with Phi^T Phi = D separates per coefficient: k = sign(r) max(|r| - lam/2, 0) / d, r = Phi^T y
    Phi, Y, d = _orthogonal_design()
    G, R = Phi.T @ Phi, Phi.T @ Y
    exact = np.sign(R) * np.maximum(np.abs(R) - lam / 2, 0.0) / d[:, None]
    assert np.sum(exact == 0) < exact.size and (lam == 0.5 or np.sum(exact == 0) > 0)
    K, gap = lasso_gram(G, R, lam, return_gap=True)
    np.testing.assert_allclose(K, exact, rtol=1e-10, atol=1e-12)
    assert gap <= 1e-10


def test_lasso_gap_is_zero_at_the_solution_and_positive_away_from_it():
    Phi, Y, d = _orthogonal_design()
    G, R = Phi.T @ Phi, Phi.T @ Y
    exact = np.sign(R) * np.maximum(np.abs(R) - 5.0 / 2, 0.0) / d[:, None]
    assert np.all(lasso_gap(G, R, exact, 5.0) < 1e-12)
    assert np.all(lasso_gap(G, R, exact * 1.1, 5.0) > 1e-4)
    assert np.all(lasso_gap(G, R, np.zeros_like(exact), 5.0) > 1e-2)


def test_lasso_converges_on_an_ill_conditioned_monomial_gram_without_warnings():
    # monomials up to degree 4 of correlated signals: cond(G) ~ 1e9, where coordinate descent at
    # max_iter 5000 stops with a relative gap of ~1e-2 (the Fig. 4.5 symptom of issue 12)
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.standard_normal((3000, 2)), axis=0) / 30
    Phi = np.column_stack([x[:, 0] ** i * x[:, 1] ** j for i in range(5) for j in range(5 - i)])
    Y = np.column_stack([np.sin(x[:, 0]) * x[:, 1], np.cos(x[:, 1])]) + 0.01 * rng.standard_normal((3000, 2))
    G, R = Phi.T @ Phi, Phi.T @ Y
    assert np.linalg.cond(G) > 1e7
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        K, info = solve_normal(accumulate([(Phi, Y)], Phi.shape[1], 2), lam=2.0)
    assert info.lasso_gap is not None and info.lasso_gap <= 1e-10
    assert 0 < np.sum(K == 0) < K.size
    # plain coordinate descent with the former settings is far from converged on this problem
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cd = Lasso(alpha=2.0 / (2 * 3000), fit_intercept=False, tol=1e-8, max_iter=5000).fit(Phi, Y)
    assert lasso_gap(G, R, cd.coef_.T, 2.0).max() > 1e3 * info.lasso_gap


def test_solve_normal_reports_no_gap_for_least_squares():
    Phi, Y = _problem()
    assert solve_normal(accumulate([(Phi, Y)], 6, 3))[1].lasso_gap is None


def test_lasso_warns_with_the_gap_when_the_tolerance_is_not_reached(caplog):
    Phi, Y = _problem(K=150)
    with caplog.at_level("WARNING", logger="softkoop.koopman.regression"):
        K, gap = lasso_gram(Phi.T @ Phi, Phi.T @ Y, 5.0, tol=0.0, max_iter=50, return_gap=True)
    assert "relative duality gap" in caplog.text and gap < 1e-8     # polished, still accurate


# -- rank-revealing solve ----------------------------------------------------------------------------
def test_pivoted_cholesky_solve_is_the_minimum_norm_solution():
    from softkoop.koopman.regression import _min_norm_solve
    rng = np.random.default_rng(7)
    A = rng.standard_normal((400, 120)) @ rng.standard_normal((120, 300))    # rank 120 of 300
    G, R = A.T @ A, A.T @ rng.standard_normal((400, 4))
    K, rank = _min_norm_solve(G, R, 1e-12)
    assert rank == 120
    # (3.13): the Moore-Penrose solution, not merely one with the same fitted values
    np.testing.assert_allclose(K, np.linalg.pinv(G, rcond=1e-10, hermitian=True) @ R, rtol=1e-6, atol=1e-8)


def test_gram_lower_triangle_is_rebuilt_after_every_update():
    Phi, Y = _problem(K=60, p=700)          # wider than one mirroring block
    acc = GramAccumulator(700, 3)
    for s in range(0, 60, 20):
        acc.add(Phi[s:s + 20], Y[s:s + 20])
        G = acc.G
        np.testing.assert_allclose(G, Phi[:s + 20].T @ Phi[:s + 20], rtol=1e-12, atol=1e-9)
        assert np.array_equal(G, G.T)


def test_accumulate_pairs_with_and_without_overlap_equals_one_pass():
    from softkoop.koopman.regression import accumulate_pairs
    rng = np.random.default_rng(5)
    x, u = rng.standard_normal((1000, 3)), rng.standard_normal((1000, 2))
    pairs = type("P", (), {"x": x, "u": u, "x_next": np.roll(x, -1, axis=0), "w": None,
                           "__len__": lambda self: 1000})()
    reg = lambda x, u, w: np.hstack([x, u, x ** 2])
    tgt = lambda xn, u, w: xn
    Phi, Y = reg(x, u, None), pairs.x_next
    for overlap in (False, True):
        acc = accumulate_pairs(pairs, reg, tgt, 8, 3, 97, overlap=overlap)
        assert acc.count == 1000
        np.testing.assert_allclose(acc.G, Phi.T @ Phi, rtol=1e-12)
        np.testing.assert_allclose(acc.R, Phi.T @ Y, rtol=1e-12, atol=1e-10)
    bad = lambda x, u, w: (_ for _ in ()).throw(RuntimeError("lift failed"))
    with pytest.raises(RuntimeError, match="lift failed"):
        accumulate_pairs(pairs, bad, tgt, 8, 3, 97)


def test_duplicate_columns_of_a_scaled_gram_across_blocks():
    # unit-RMS scaling makes every diagonal entry equal: only the off-diagonal entries tell copies apart
    rng = np.random.default_rng(8)
    A = rng.standard_normal((900, 600))
    A[:, 590] = A[:, 3]                  # a copy 2 blocks of 256 columns later
    A[:, 300] = 2.5 * A[:, 299]          # collinear with a positive factor: the same unit-RMS column
    A[:, 10] = -A[:, 9]                  # opposite sign: not a copy
    d = np.sqrt((A ** 2).mean(axis=0))
    Gs = (A / d).T @ (A / d)
    assert np.flatnonzero(duplicate_columns(Gs)).tolist() == [300, 590]


def test_projected_lasso_model_reports_a_converged_gap_without_warnings():
    # the Fig. 4.5 setting in miniature: linear Koopman, Monomials(2), one delay, LASSO with the projection
    import warnings

    import softkoop as sk
    from softkoop.data.trajectory import Trajectory
    rng = np.random.default_rng(2)
    u = rng.uniform(0, 1, (1500, 2))
    y = np.zeros((1500, 2))
    for k in range(1499):
        y[k + 1] = 0.8 * y[k] + 0.2 * np.tanh(u[k]) + 0.1 * y[k, ::-1] ** 2
    tr = Trajectory(np.arange(1500) * 0.083, y + 1e-3 * rng.standard_normal(y.shape), u)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = sk.LinearKoopman(sk.Monomials(2), n_delays=1, lam=0.05, projection=True).fit(tr)
    assert m.lasso_gap_ is not None and m.lasso_gap_ <= 1e-10
    assert sk.LinearKoopman(sk.Monomials(2), n_delays=1).fit(tr).lasso_gap_ is None


def test_add_gram_takes_sums_formed_elsewhere():
    """The load-aware fit builds its Gram matrix by blocks and hands it over through add_gram (upper
    triangle only, as dsyrk fills it): the same accumulator as adding the rows."""
    Phi, Y = _problem()
    ref = accumulate([(Phi, Y)], 6, 3)
    acc = GramAccumulator(6, 3)
    acc.add_gram(np.triu(Phi.T @ Phi) + np.tril(np.full((6, 6), 7.0), -1), Phi.T @ Y, len(Phi), upper=True)
    assert acc.count == ref.count and acc.weight == ref.weight == len(Phi)
    np.testing.assert_allclose(acc.G, ref.G, rtol=1e-12)
    np.testing.assert_allclose(acc.R, ref.R, rtol=1e-12)
    full = GramAccumulator(6, 3)
    full.add_gram(Phi.T @ Phi, Phi.T @ Y, len(Phi))
    np.testing.assert_allclose(solve_normal(full)[0], solve_normal(ref)[0], rtol=1e-10)
    with pytest.raises(ValueError, match=r"G/R: expected \(6, 6\) and \(6, 3\), received \(5, 5\) and \(6, 3\)"):
        acc.add_gram(np.eye(5), np.ones((6, 3)), 1)
    with pytest.raises(ValueError, match="count: expected an integer >= 0, received -1"):
        acc.add_gram(np.eye(6), np.ones((6, 3)), -1)
    bad = np.eye(6)
    bad[3, 3] = np.nan
    with pytest.raises(ValueError, match="G/R: expected finite lifted data"):
        GramAccumulator(6, 3).add_gram(bad, np.ones((6, 3)), 2)

"""Tests of softkoop.koopman.lifting: monomial bases (3.26, 3.63, Table 3.1 counts), Jacobians, CasADi
evaluation, serialization and the truncated-SVD reduction (3.56-3.58)."""
import json
from pathlib import Path
from math import comb

import casadi as ca
import numpy as np
import pytest

from softkoop.koopman.lifting import Monomials, lift_from_dict, n_monomials
from softkoop.koopman.reduction import ReducedLift, svd_reduce


def _samples(k, n, seed=0):
    return np.random.default_rng(seed).uniform(-1.5, 1.5, (k, n))


def _direct_products(X, exponents):
    """x^e evaluated by brute force: prod_i x_i^(e_i) for every exponent row."""
    return np.prod(X[:, None, :] ** exponents[None, :, :], axis=2)


def _central_difference(f, x, h=1e-6):
    cols = []
    for v in range(x.size):
        e = np.zeros_like(x)
        e[v] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


# -- counts (Table 3.1) -------------------------------------------------------------------------
@pytest.mark.parametrize("n_vars, degree", [(6, 1), (6, 3), (6, 6), (9, 4), (2, 5), (1, 3)])
def test_n_features_equals_binomial_count(n_vars, degree):
    # (n + rho)! / (n! rho!) monomials of total degree <= rho, constant included (3.63)
    assert n_monomials(n_vars, degree) == comb(n_vars + degree, degree)
    assert Monomials(degree, n_vars).n_features == comb(n_vars + degree, degree)
    assert Monomials(degree, n_vars, constant=False).n_features == comb(n_vars + degree, degree) - 1


@pytest.mark.parametrize("rho, expected", [(1, 10), (2, 31), (3, 87), (4, 213), (5, 465), (6, 927)])
def test_table_3_1_linear_counts_from_the_basis(rho, expected):
    # Table 3.1, linear column: dim psi = N + m with N monomials of the n = 6 outputs and m = 3 inputs
    assert Monomials(rho, 6).n_features + 3 == expected
    assert n_monomials(6, rho) + 3 == expected


@pytest.mark.parametrize("rho, expected", [(1, 10), (2, 55), (3, 220), (4, 715)])
def test_table_3_1_nonlinear_counts_from_the_basis(rho, expected):
    # Table 3.1, nonlinear column: monomials over the 9 variables (y, u)
    assert Monomials(rho, 9).n_features == expected == n_monomials(9, rho)


@pytest.mark.parametrize("rho, expected", [(1, 28), (2, 112), (3, 336)])
def test_table_3_1_bilinear_counts_from_the_basis(rho, expected):
    # Table 3.1, bilinear column: N (m + 1) with N monomials of the 6 outputs
    assert Monomials(rho, 6).n_features * (3 + 1) == expected


# -- values and ordering -------------------------------------------------------------------------
def test_exponent_table_is_complete_ordered_and_unique():
    lift = Monomials(4, 3)
    E = lift.exponents
    assert E.shape == (comb(7, 4), 3)
    assert np.array_equal(E[:3], np.eye(3, dtype=int))          # identity first (3.26)
    assert np.array_equal(E[3], [0, 0, 0])                        # then the constant
    assert len({tuple(e) for e in E}) == E.shape[0]               # no repeats
    degrees = E.sum(axis=1)
    assert np.all(np.diff(degrees[4:]) >= 0)                      # graded order after the constant
    assert degrees.max() == 4 and np.all(E >= 0)


@pytest.mark.parametrize("constant", [True, False])
def test_values_equal_direct_products_of_powers(constant):
    X = _samples(50, 4)
    lift = Monomials(3, 4, constant=constant)
    Z = lift(X)
    assert Z.shape == (50, lift.n_features)
    np.testing.assert_allclose(Z, _direct_products(X, lift.exponents), rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(Z[:, :4], X)                   # C = [I 0] reads x back (3.27)


def test_single_sample_in_single_sample_out():
    X = _samples(3, 2)
    lift = Monomials(2, 2)
    np.testing.assert_allclose(lift(X[1]), lift(X)[1], rtol=0, atol=0)
    assert lift(X[1]).shape == (lift.n_features,)


def test_center_scale_normalizes_higher_degrees_and_keeps_identity_raw():
    X = _samples(40, 3, seed=1)
    center, scale = np.array([0.5, -1.0, 2.0]), np.array([2.0, 0.5, 3.0])
    lift = Monomials(3, 3, center=center, scale=scale)
    Z = lift(X)
    Xn = (X - center) / scale
    expected = _direct_products(Xn, lift.exponents)
    np.testing.assert_array_equal(Z[:, :3], X)
    np.testing.assert_allclose(Z[:, 3:], expected[:, 3:], rtol=1e-12, atol=1e-12)


def test_feature_names():
    lift = Monomials(3, 2, names=["a", "b"])
    assert lift.feature_names == ["a", "b", "1", "a^2", "a*b", "b^2", "a^3", "a^2*b", "a*b^2", "b^3"]
    assert Monomials(2, 2, constant=False).feature_names == ["x1", "x2", "x1^2", "x1*x2", "x2^2"]


# -- Jacobian -----------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs", [{}, {"constant": False},
                                    {"center": [0.3, -0.2, 0.1], "scale": [1.5, 0.7, 2.0]}])
def test_jacobian_equals_central_differences(kwargs):
    lift = Monomials(4, 3, **kwargs)
    X = _samples(5, 3, seed=2)
    J = lift.jacobian(X)
    assert J.shape == (5, lift.n_features, 3)
    for k in range(5):
        fd = _central_difference(lift, X[k])
        np.testing.assert_allclose(J[k], fd, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(lift.jacobian(X[k]), J[k], rtol=0, atol=0)


# -- CasADi ------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs", [{}, {"constant": False}, {"center": [0.3, -0.2], "scale": [1.5, 0.7]}])
def test_symbolic_equals_numeric(kwargs):
    lift = Monomials(3, 2, **kwargs)
    x = ca.SX.sym("x", 2)
    f = ca.Function("g", [x], [lift.symbolic(x)])
    X = _samples(6, 2, seed=3)
    for row in X:
        np.testing.assert_allclose(np.array(f(row)).ravel(), lift(row), rtol=1e-13, atol=1e-13)


# -- construction, binding and serialization -----------------------------------------------------
def test_bind_fills_n_vars_and_checks_it():
    lift = Monomials(2)
    with pytest.raises(RuntimeError, match="n_vars is not set"):
        lift.n_features
    bound = lift.bind(3, names=["p", "q", "r"])
    assert bound.n_features == 10 and bound.feature_names[:3] == ["p", "q", "r"]
    with pytest.raises(ValueError, match="n_vars: this lift was built for 3 variables, received 4"):
        bound.bind(4)


def test_constructor_errors_name_the_argument():
    with pytest.raises(ValueError, match="degree: expected an integer >= 1, received 0"):
        Monomials(0, 2)
    with pytest.raises(ValueError, match="names: expected 2 names, received 3"):
        Monomials(2, 2, names=["a", "b", "c"])
    with pytest.raises(ValueError, match="scale: expected positive entries"):
        Monomials(2, 2, scale=[1.0, 0.0])
    with pytest.raises(ValueError, match="center/scale: expected n_vars"):
        Monomials(2, center=[0.0, 0.0])
    with pytest.raises(ValueError, match=r"X: expected shape \(\?, 3\), received \(4, 2\)"):
        Monomials(2, 3)(np.zeros((4, 2)))


@pytest.mark.parametrize("kwargs", [{}, {"names": ["a", "b", "c"], "constant": False},
                                    {"center": [1.0, 2.0, 3.0], "scale": [0.5, 0.25, 4.0]}])
def test_to_dict_round_trip(kwargs):
    lift = Monomials(3, 3, **kwargs)
    d = json.loads(json.dumps(lift.to_dict()))                    # JSON-able, no pickle
    back = lift_from_dict(d)
    X = _samples(20, 3, seed=4)
    np.testing.assert_array_equal(back(X), lift(X))
    np.testing.assert_array_equal(back.jacobian(X), lift.jacobian(X))
    assert back.feature_names == lift.feature_names


def test_lift_from_dict_rejects_unknown_type():
    with pytest.raises(ValueError, match=r"d\['type'\]: expected one of \[.*'Monomials'.*'ReducedLift'.*\], received 'Fourier'"):
        lift_from_dict({"type": "Fourier"})


# -- SVD reduction (3.56-3.58) ------------------------------------------------------------------
def _reduction_data():
    X = _samples(300, 3, seed=5)
    return Monomials(3, 3), X


def test_svd_reduce_by_rank_spans_the_leading_right_singular_vectors():
    base, X = _reduction_data()
    red = svd_reduce(base, X, rank=5)
    assert isinstance(red, ReducedLift)
    assert red.n_features == 3 + 5 and red.n_keep == 3
    Ups = base(X)[:, 3:]                                          # Upsilon (3.56) beyond the identity
    _, s, Vt = np.linalg.svd(Ups, full_matrices=False)           # (3.57)
    # same subspace as the first 5 right singular vectors: projector equality
    P_red = red.V @ red.V.T
    P_svd = Vt[:5].T @ Vt[:5]
    np.testing.assert_allclose(P_red, P_svd, atol=1e-8)
    H = red(X)
    np.testing.assert_array_equal(H[:, :3], X)                   # identity kept: C = [I 0]
    np.testing.assert_allclose(H[:, 3:], Ups @ red.V, rtol=1e-12, atol=1e-12)   # h_i = sum v_j g_j (3.58)


def test_svd_reduce_by_threshold_counts_singular_values():
    base, X = _reduction_data()
    s = np.linalg.svd(base(X)[:, 3:], compute_uv=False)
    for thr in (0.5, 0.1, 0.01):
        red = svd_reduce(base, X, threshold=thr)
        assert red.n_features == 3 + int(np.sum(s > thr * s[0]))
    assert svd_reduce(base, X, threshold=0.01).n_features > svd_reduce(base, X, threshold=0.5).n_features


def test_svd_reduce_argument_errors():
    base, X = _reduction_data()
    with pytest.raises(ValueError, match="rank/threshold: expected exactly one"):
        svd_reduce(base, X)
    with pytest.raises(ValueError, match="rank/threshold: expected exactly one"):
        svd_reduce(base, X, rank=2, threshold=0.1)
    with pytest.raises(ValueError, match="rank: expected at most 17"):
        svd_reduce(base, X, rank=18)
    with pytest.raises(ValueError, match=r"threshold: expected a relative singular value in \(0, 1\)"):
        svd_reduce(base, X, threshold=1.5)


def test_reduced_lift_jacobian_symbolic_and_round_trip():
    base, X = _reduction_data()
    red = svd_reduce(base, X, rank=4)
    J = red.jacobian(X[:3])
    assert J.shape == (3, 7, 3)
    for k in range(3):
        np.testing.assert_allclose(J[k], _central_difference(red, X[k]), rtol=1e-6, atol=1e-6)
    x = ca.SX.sym("x", 3)
    f = ca.Function("h", [x], [red.symbolic(x)])
    np.testing.assert_allclose(np.array(f(X[7])).ravel(), red(X[7]), rtol=1e-12, atol=1e-12)
    back = lift_from_dict(json.loads(json.dumps(red.to_dict())))
    np.testing.assert_allclose(back(X), red(X), rtol=0, atol=0)
    assert back.feature_names == ["x1", "x2", "x3", "h1", "h2", "h3", "h4"]


def test_one_sample_path_equals_the_batch_path():
    """A controller lifts one sample per step through the table-of-powers path; it must agree."""
    import numpy as np

    from softkoop.koopman.lifting import Monomials

    for lift in (Monomials(3, n_vars=4, center=[0.1, -0.2, 0.0, 0.3], scale=[1.0, 2.0, 0.5, 1.5]),
                 Monomials(4, n_vars=3), Monomials(2, n_vars=5, constant=False)):
        X = np.random.default_rng(6).uniform(-1, 1, (5, lift.n_vars))
        batch = lift(X)
        for k in range(5):
            np.testing.assert_allclose(lift(X[k]), batch[k], rtol=1e-13, atol=1e-14)


def test_features_into_writes_the_transpose_into_a_row_slice_of_a_buffer():
    import numpy as np

    from softkoop.koopman.lifting import Monomials

    lift = Monomials(3, n_vars=4, center=[0.1, -0.2, 0.0, 0.3], scale=[1.0, 2.0, 0.5, 1.5])
    X = np.random.default_rng(7).uniform(-1, 1, (9, 4))
    buf = np.full((lift.n_features + 3, 12), -7.0)
    out = lift.features_into(X, buf[2:2 + lift.n_features, 1:10])   # unit-stride rows, row stride 12
    np.testing.assert_array_equal(out, lift(X).T)
    assert np.all(buf[:2] == -7.0) and np.all(buf[:, 0] == -7.0) and np.all(buf[:, 10:] == -7.0)
    with pytest.raises(ValueError, match=r"out: expected a float array of shape \(35, 9\) with unit-stride rows"):
        lift.features_into(X, np.empty((9, 35)).T)
    with pytest.raises(ValueError, match=r"out: expected a float array of shape \(35, 9\)"):
        lift.features_into(X, np.empty((35, 8)))


# -- the Lift protocol, input checks and the size limit (issue 10 sec. 3, issue 13 rows 14 and 19) --
def test_every_lift_satisfies_the_protocol_with_one_bind_signature():
    import inspect

    from softkoop.koopman.lifting import Lift
    from softkoop.koopman.reduction import ProjectedLift, pca_projection
    from softkoop.loads.lifting import LoadLift

    X = _samples(50, 3, seed=8)
    center, P, _ = pca_projection(X, 2)
    lifts = [Monomials(2), svd_reduce(Monomials(2, 3), X, rank=3),
             ProjectedLift(Monomials(2, 2), center, P), LoadLift(Monomials(2), 1)]
    for lift in lifts:
        params = inspect.signature(lift.bind).parameters
        assert list(params)[:2] == ["n_vars", "names"] and params["data"].kind is inspect.Parameter.KEYWORD_ONLY
        bound = lift.bind(3, data=X)
        assert isinstance(bound, Lift) and bound.n_vars == 3
        Z = bound(X)
        assert Z.shape == (50, bound.n_features)
        if not isinstance(lift, LoadLift):                       # identity first: C = [I 0]
            np.testing.assert_array_equal(Z[:, :3], X)
        np.testing.assert_allclose(bound.jacobian(X[4]), _central_difference(bound, X[4]), rtol=1e-6, atol=1e-6)
        back = lift_from_dict(json.loads(json.dumps(bound.to_dict())))
        np.testing.assert_array_equal(back(X), Z)


def test_bind_with_data_normalizes_to_the_data_range():
    X = _samples(40, 2, seed=9) * [1.0, 100.0] + [0.0, 5.0]
    bound = Monomials(3).bind(2, data=X)
    np.testing.assert_allclose(bound.center, (X.max(0) + X.min(0)) / 2)
    np.testing.assert_allclose(bound.scale, (X.max(0) - X.min(0)) / 2)
    explicit = Monomials(3, 2, center=[0.0, 0.0], scale=[1.0, 1.0]).bind(2, data=X)   # a set normalization wins
    np.testing.assert_array_equal(explicit.center, [0.0, 0.0])
    np.testing.assert_array_equal(explicit.scale, [1.0, 1.0])
    same = Monomials(3, 2, center=bound.center, scale=bound.scale)          # the constructor form of bind(data=)
    np.testing.assert_array_equal(same(X), bound(X))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_samples_are_refused(bad):
    lift = Monomials(2, 3)
    x = np.array([0.1, bad, 0.3])
    with pytest.raises(ValueError, match="X: expected finite values, received 1 NaN or infinite entries"):
        lift(x)                                                  # the one-sample (controller) path
    with pytest.raises(ValueError, match="X: expected finite values, received 1 NaN or infinite entries"):
        lift(np.vstack([np.zeros(3), x]))                        # the batch path
    with pytest.raises(ValueError, match="X: expected finite values"):
        lift.jacobian(x)


def test_complex_samples_are_refused():
    with pytest.raises(TypeError, match="X: expected real values, received a complex array"):
        Monomials(2, 2)(np.array([1.0 + 1j, 0.0]))


def test_lift_size_is_checked_before_the_tables_are_built():
    from softkoop.koopman.lifting import MAX_FEATURES, LiftSizeError

    with pytest.raises(LiftSizeError, match=r"lift: expected at most MAX_FEATURES=200,000 features, received "
                                            r"Monomials\(degree=12, n_vars=40\) with 206,379,406,870 features"):
        Monomials(12, 40)
    with pytest.raises(LiftSizeError, match="Monomials\\(degree=12, n_vars=40\\)"):
        Monomials(12).bind(40)
    assert n_monomials(40, 3) <= MAX_FEATURES and Monomials(3, 40).n_features == n_monomials(40, 3)


def test_pca_projection_keeps_the_stated_variance():
    from softkoop.koopman.reduction import pca_projection

    rng = np.random.default_rng(10)
    latent = rng.normal(size=(500, 2))
    X = latent @ rng.normal(size=(2, 4)) + 1e-3 * rng.normal(size=(500, 4))   # ~2-dimensional
    center, P, frac = pca_projection(X, 0.99)
    assert P.shape == (4, 2) and frac >= 0.99
    center3, P3, frac3 = pca_projection(X, 3, pass_through=2)
    assert P3.shape == (6, 5) and center3.shape == (6,) and frac3 > frac
    np.testing.assert_array_equal(P3[4:, 3:], np.eye(2))          # passed-through variables unchanged
    np.testing.assert_array_equal(center3[4:], 0.0)
    with pytest.raises(ValueError, match="reduce: expected a rank of at most n_x=4, received 5"):
        pca_projection(X, 5)
    with pytest.raises(ValueError, match=r"reduce: expected a variance fraction in \(0, 1\), an integer rank or None, received 1.5"):
        pca_projection(X, 1.5)


def test_lifting_and_reduction_form_no_circle():
    """reduction builds on lifting, never the reverse: lifting neither imports nor re-exports the reduced
    bases, and neither module imports a private name of the other."""
    import ast

    import softkoop.koopman.lifting as lifting
    import softkoop.koopman.reduction as reduction

    def imports(mod):
        tree = ast.parse(Path(mod.__file__).read_text())
        return [(n.module, a.name) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names]

    assert not [i for i in imports(lifting) if "reduction" in (i[0] or "")]
    assert not [i for i in imports(reduction) if "lifting" in (i[0] or "") and i[1].startswith("_")]
    assert not {"svd_reduce", "ReducedLift", "ProjectedLift", "pca_projection"} & set(lifting.__all__)
    assert "svd_reduce" not in vars(lifting)

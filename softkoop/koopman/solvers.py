"""Dense solvers for the normal equations of :mod:`.regression`: the rank-revealing (pivoted Cholesky)
minimum-norm solve of (3.13)/(3.17) and the LASSO (3.48) on the Gram matrix with its duality gap."""
from __future__ import annotations

import contextlib
import contextvars
import logging
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack

from .._validation import check_positive

__all__ = ["lasso_gram", "lasso_gap", "lasso_options", "LassoOptions"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LassoOptions:
    """Defaults of :func:`lasso_gram` inside a :func:`lasso_options` block."""

    tol: float = 1e-10
    max_iter: int = 1_000_000
    progress: bool = False


_OPTIONS: contextvars.ContextVar[LassoOptions] = contextvars.ContextVar("lasso_options", default=LassoOptions())


@contextlib.contextmanager
def lasso_options(*, tol: float = 1e-10, max_iter: int = 1_000_000, progress: bool = False):
    """Within the block, every :func:`lasso_gram` call that does not pass ``tol``/``max_iter`` uses these,
    and shows a progress bar over the output columns when ``progress`` (how ``softkoop fit --tol
    --max-iter`` reaches the L1 fit of any realization)."""
    token = _OPTIONS.set(LassoOptions(check_positive("tol", tol), int(max_iter), bool(progress)))
    try:
        yield
    finally:
        _OPTIONS.reset(token)


def _min_norm_solve(G: np.ndarray, R: np.ndarray, rcond: float) -> tuple[np.ndarray, int]:
    """Solution of ``G K = R`` (minimum norm when ``G`` is singular) and the rank of ``G``.

    One rank-revealing (pivoted) Cholesky factorization, LAPACK ``dpstrf``, about ``n^2 r / 3`` flops
    (an eigendecomposition costs ``~9 n^3``): ``P^T G P = L L^T`` with ``L = [L11; L21]`` of rank ``r``,
    pivots below ``rcond`` times the largest diagonal entry cut off. With ``S = L21 L11^-1`` and
    ``C = I + S^T S``, ``G^+ = P [I; S] C^-1 L11^-T L11^-1 C^-1 [I, S^T] P^T`` (from ``G^+ = M (M^T M)^-2 M^T``,
    ``M = P L``); ``C^-1`` is applied through the ``(n - r)``-square system ``I + S S^T`` (Woodbury).
    Every factor is triangular or well conditioned (``cond(L11) <= cond(G)^(1/2)``).
    """
    n = G.shape[0]
    c, piv, r = _pivoted_cholesky(G, rcond)
    p = piv - 1
    K = np.zeros((n, R.shape[1]))
    if r == 0:
        return K, 0
    B = R[p]
    L11 = c[:r, :r]                     # lower triangle holds the factor; the rest is ignored
    tri = lambda A, V, trans="N": sla.solve_triangular(A, V, lower=True, trans=trans, check_finite=False)
    if r == n:
        K[p] = tri(L11, tri(L11, B), "T")
        return K, n
    S = tri(L11, c[r:, :r].T, "T").T    # (n - r, r)
    small = np.eye(n - r) + S @ S.T

    def c_inv(V: np.ndarray) -> np.ndarray:
        return V - S.T @ sla.solve(small, S @ V, assume_a="pos", check_finite=False)

    X = tri(L11, c_inv(B[:r] + S.T @ B[r:]))
    Z = c_inv(tri(L11, X, "T"))
    K[p] = np.vstack([Z, S @ Z])
    return K, r


def _pivoted_cholesky(G: np.ndarray, rcond: float) -> tuple[np.ndarray, np.ndarray, int]:
    """LAPACK ``dpstrf`` (lower): the factor array, the 1-based pivots and the rank at ``rcond``."""
    n = G.shape[0]
    if n == 0:
        return np.zeros((0, 0)), np.zeros(0, dtype=int), 0
    dmax = float(np.max(np.diag(G)))
    if not dmax > 0:
        return np.zeros((n, n)), np.arange(1, n + 1), 0
    c, piv, r, info = lapack.dpstrf(G, tol=rcond * dmax, lower=1)
    if info < 0:
        raise np.linalg.LinAlgError(f"dpstrf: illegal argument {-info}")
    return c, piv, (n if info == 0 else int(r))


def _rank(G: np.ndarray, rcond: float) -> int:
    """Numerical rank of the symmetric positive semi-definite ``G`` (as :func:`_min_norm_solve` judges it)."""
    return _pivoted_cholesky(G, rcond)[2]


def lasso_gap(G: np.ndarray, R: np.ndarray, K: np.ndarray, lam: float) -> np.ndarray:
    """Relative duality gap of ``K`` for the LASSO (3.48) given by ``G``, ``R``, per target column.

    The objective ``||Phi k - y||^2 + lam ||k||_1`` needs ``||y||^2``, which the Gram matrix does not
    hold; the equivalent square problem with ``||y||^2 = r^T G^+ r`` (the explained sum of squares)
    differs from it by a constant, so its gap bounds the true suboptimality. The dual point is the
    scaled residual ``s (y - Phi k)`` with ``s = min(1, (lam/2) / ||r - G k||_inf)``. The gap is divided
    by ``r^T G^+ r`` (as scikit-learn's ``tol`` is by ``||y||^2``, but stricter).

    Returns
    -------
    ndarray, shape (t,)
        Gap over ``||y||^2`` for each column of ``R`` (0 for an all-zero column).
    """
    yy = np.einsum("ij,ij->j", R, _min_norm_solve(G, R, 1e-13)[0])
    qw = np.einsum("ij,ij->j", R, K)
    r2 = np.maximum(yy - 2 * qw + np.einsum("ij,ij->j", K, G @ K), 0.0)
    a = lam / 2
    corr = np.abs(R - G @ K).max(axis=0)
    sc = np.minimum(1.0, a / np.where(corr > 0, corr, np.inf)) if a > 0 else np.ones_like(corr)
    gap = 0.5 * r2 + a * np.abs(K).sum(axis=0) - sc * (yy - qw) + 0.5 * sc ** 2 * r2
    return np.where(yy > 0, 2 * np.maximum(gap, 0.0) / np.where(yy > 0, yy, 1.0), 0.0)


def lasso_gram(G: np.ndarray, R: np.ndarray, lam: float, *, tol: float | None = None, max_iter: int | None = None,
               return_gap: bool = False) -> np.ndarray | tuple[np.ndarray, float]:
    """LASSO (3.48) from the Gram matrix: ``min_K tr(K^T G K) - 2 tr(R^T K) + lam ||K||_1``.

    The objective equals ``||Phi K - Y||^2 + lam ||K||_1`` up to a constant; each column of ``K`` is
    an independent problem. Each is solved exactly by the LARS-LASSO homotopy on the Gram matrix
    (:func:`sklearn.linear_model.lars_path_gram`), which reaches ``lambda`` in finitely many steps
    and does not stall on the ill-conditioned Gram matrices of monomial lifts, where coordinate
    descent needs 10^4-10^5 sweeps. The result is checked with the duality gap (:func:`lasso_gap`);
    a column whose gap exceeds ``tol`` (LARS loses accuracy on degenerate active sets) is polished by
    scikit-learn's coordinate descent, warm-started, until the gap is below ``tol``. If that fails
    within ``max_iter`` sweeps a WARNING gives the gap (no ConvergenceWarning is raised).

    Parameters
    ----------
    G : ndarray, shape (p, p)
    R : ndarray, shape (p, t)
    lam : float
        L1 weight lambda >= 0 on the unnormalized squared error, as in (3.48).
    tol : float, default 1e-10 (or that of :func:`lasso_options`)
        Relative duality gap (see :func:`lasso_gap`) to reach.
    max_iter : int, default 10^6 (or that of :func:`lasso_options`)
        Coordinate-descent sweeps of the polish.
    return_gap : bool, default False
        Also return the largest relative gap over the columns.

    Returns
    -------
    K : ndarray, shape (p, t)
    gap : float
        Only with ``return_gap``.
    """
    lam = check_positive("lam", lam, strict=False)
    opts = _OPTIONS.get()
    tol = opts.tol if tol is None else tol
    max_iter = opts.max_iter if max_iter is None else max_iter
    if lam == 0:
        K = _min_norm_solve(G, R, 1e-13)[0]
        return (K, 0.0) if return_gap else K
    import warnings

    from sklearn.exceptions import ConvergenceWarning
    from sklearn.linear_model import Lasso, lars_path_gram

    p, t = R.shape
    K = np.zeros((p, t))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)   # degenerate active sets: judged by the gap
        from tqdm.auto import tqdm

        for j in tqdm(range(t), disable=not opts.progress, desc="L1 fit", unit="output", leave=False):
            if np.abs(R[:, j]).max() <= lam / 2:                  # zero already satisfies optimality
                continue
            # lars_path_gram minimizes (1/(2 n))||y - X w||^2 + alpha ||w||_1; n = 1, alpha = lam / 2
            K[:, j] = lars_path_gram(Xy=R[:, j], Gram=G, n_samples=1, alpha_min=lam / 2, method="lasso")[2][:, -1]
    gaps = lasso_gap(G, R, K, lam)
    bad = np.flatnonzero(~(gaps <= tol))
    if bad.size:
        log.debug("LASSO: polishing %d of %d LARS columns by coordinate descent (gap up to %.2g)",
                  bad.size, t, float(np.max(gaps[bad])))
        s, V = np.linalg.eigh(G)
        keep = s > 1e-13 * s.max()
        Xs = np.sqrt(s[keep])[:, None] * V[:, keep].T          # X^T X = G, X^T Ys = R
        Ys = (V[:, keep].T @ R[:, bad]) / np.sqrt(s[keep])[:, None]
        n = Xs.shape[0]
        cd = Lasso(alpha=lam / (2 * n), fit_intercept=False, max_iter=max_iter, tol=tol / 2, precompute=True,
                   warm_start=True)
        start = K[:, bad].T
        cd.coef_ = start[0] if bad.size == 1 else start.copy()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            cd.fit(Xs, Ys[:, 0] if bad.size == 1 else Ys)
        polished = np.atleast_2d(cd.coef_).reshape(bad.size, p).T
        better = lasso_gap(G, R[:, bad], polished, lam) < gaps[bad]
        K[:, bad[better]] = polished[:, better]
        gaps = lasso_gap(G, R, K, lam)
    gap = float(gaps.max()) if t else 0.0
    if not gap <= tol:
        log.warning("LASSO: relative duality gap %.3g above tol %.3g after %d coordinate-descent sweeps",
                    gap, tol, max_iter)
    return (K, gap) if return_gap else K

"""Reduced bases: truncated SVD of the lifted data (3.56-3.58) and PCA of the state before lifting.

* :class:`ReducedLift` / :func:`svd_reduce`: keep the identity features, replace the rest of a
  basis by its leading right singular directions on the data (3.56-3.58).
* :class:`ProjectedLift` / :func:`pca_projection`: build the nonlinear features on the principal
  coordinates ``r = (x - center) @ P`` of the snapshot state (the thesis code's PCA step, 99 % of
  the variance in its scripts), keeping ``x`` itself as the first features. On data confined to a
  curved set (the 3-link arm's link ends lie on circles) the monomials of the full state satisfy
  exact polynomial identities and the regression has a null space; monomials of the principal
  coordinates that carry the variance do not.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .._validation import as_array, as_matrix, as_samples, check_int
from .lifting import chunk_rows, lift_from_dict, register_lift

__all__ = ["ReducedLift", "svd_reduce", "ProjectedLift", "pca_projection"]


@register_lift
class ReducedLift:
    """A lift whose first ``n_keep`` features are kept and the rest replaced by ``V.T @ rest``.

    Implements the truncated-SVD basis of (3.56-3.58): ``h_i = sum_j V[j, i] g_j``. Keeping the
    identity coordinates (``n_keep = n_vars``) preserves ``C = [I 0]``.

    Parameters
    ----------
    base : lift
        The initial basis g (e.g. :class:`Monomials`).
    V : array_like, shape (base.n_features - n_keep, r)
        Right singular vectors spanning the retained subspace.
    n_keep : int
        Leading features of ``base`` passed through unchanged.
    """

    def __init__(self, base: Any, V: Any, n_keep: int) -> None:
        self.base = base
        self.n_keep = check_int("n_keep", n_keep, 0)
        if self.n_keep > base.n_features:
            raise ValueError(f"n_keep: expected at most base.n_features={base.n_features}, received {self.n_keep}")
        self.V = np.ascontiguousarray(as_matrix("V", V, rows=base.n_features - self.n_keep))
        self.n_vars = base.n_vars

    @classmethod
    def from_dict(cls, d: dict) -> "ReducedLift":
        """Rebuild from :meth:`to_dict` output."""
        return cls(lift_from_dict(d["base"]), np.array(d["V"], dtype=float), d["n_keep"])

    @property
    def n_features(self) -> int:
        """``n_keep + r``."""
        return self.n_keep + self.V.shape[1]

    @property
    def feature_names(self) -> list[str]:
        """The kept features' names, then ``h1 .. hr``."""
        return self.base.feature_names[: self.n_keep] + [f"h{i + 1}" for i in range(self.V.shape[1])]

    def bind(self, n_vars: int, names: Sequence[str] | None = None, *, data: Any = None) -> "ReducedLift":
        """Itself (already bound); ``names`` and ``data`` are not used."""
        if n_vars != self.n_vars:
            raise ValueError(f"n_vars: this lift was built for {self.n_vars} variables, received {n_vars}")
        return self

    def __call__(self, X: Any) -> np.ndarray:
        """Features ``[g_keep; V^T g_rest]``: ``(k, n_vars) -> (k, n_keep + r)``."""
        G = self.base(X)  # checks X (shape, finite)
        return np.concatenate([G[..., : self.n_keep], G[..., self.n_keep:] @ self.V], axis=-1)

    def jacobian(self, X: Any) -> np.ndarray:
        """Analytic Jacobian through the base's: ``(n_vars,) -> (n_features, n_vars)`` or batched."""
        J = self.base.jacobian(X)
        keep, rest = J[..., : self.n_keep, :], J[..., self.n_keep:, :]
        return np.concatenate([keep, np.einsum("...jv,jr->...rv", rest, self.V)], axis=-2)

    def symbolic(self, x: Any) -> Any:
        """The features as a CasADi column for a CasADi column ``x``."""
        import casadi as ca

        g = self.base.symbolic(x)
        return ca.vertcat(g[: self.n_keep], ca.mtimes(ca.DM(self.V.T), g[self.n_keep:]))

    def to_dict(self) -> dict:
        """A JSON-able definition (the base's, n_keep, V)."""
        return {"type": "ReducedLift", "base": self.base.to_dict(), "n_keep": self.n_keep,
                "V": self.V.tolist()}

    def __repr__(self) -> str:
        return f"ReducedLift({self.base!r}, n_keep={self.n_keep}, rank={self.V.shape[1]})"


def svd_reduce(base: Any, X: Any, *, rank: int | None = None, threshold: float | None = None,
               n_keep: int | None = None) -> ReducedLift:
    """Truncated-SVD basis reduction (3.56-3.58) from lifted data.

    Parameters
    ----------
    base : lift
        Initial basis, bound to ``X.shape[1]`` variables.
    X : array_like, shape (K, n_vars)
        Snapshots used to build the data matrix Upsilon (3.56).
    rank : int, optional
        Number of singular directions kept.
    threshold : float, optional
        Keep directions whose singular value exceeds ``threshold * sigma_max``.
    n_keep : int, optional
        Leading features kept exactly (default ``n_vars``: the identity coordinates).

    Returns
    -------
    ReducedLift
    """
    if (rank is None) == (threshold is None):
        raise ValueError("rank/threshold: expected exactly one of them, received "
                         f"rank={rank!r}, threshold={threshold!r}")
    X = as_matrix("X", X, cols=base.n_vars)
    n_keep = base.n_vars if n_keep is None else check_int("n_keep", n_keep, 0)
    # The right singular vectors of Upsilon are the eigenvectors of Upsilon^T Upsilon, accumulated
    # chunk by chunk so that memory does not grow with the number of snapshots.
    n_rest = base.n_features - n_keep
    gram = np.zeros((n_rest, n_rest))
    chunk = chunk_rows(base.n_features)
    for s0 in range(0, X.shape[0], chunk):
        rest = base(X[s0:s0 + chunk])[:, n_keep:]
        gram += rest.T @ rest
    s2, V = np.linalg.eigh(gram)
    order = np.argsort(s2)[::-1]
    s = np.sqrt(np.clip(s2[order], 0.0, None))
    V = V[:, order]
    if rank is not None:
        r = check_int("rank", rank, 1)
        if r > V.shape[1]:
            raise ValueError(f"rank: expected at most {V.shape[1]} (features beyond n_keep), received {r}")
    else:
        if not 0 < threshold < 1:
            raise ValueError(f"threshold: expected a relative singular value in (0, 1), received {threshold}")
        r = int(np.sum(s > threshold * s[0]))
    return ReducedLift(base, V[:, :r], n_keep)


@register_lift
class ProjectedLift:
    """``[x; h((x - center) @ P)]``: the variables themselves, then the higher features of a lift
    ``h`` of their affine projection (the PCA step of ``reduce=``).

    Parameters
    ----------
    base : lift
        Bound to ``P.shape[1]`` variables (the projected coordinates), identity features first;
        those identity features are replaced by ``x`` itself.
    center : array_like, shape (n_vars,)
    P : array_like, shape (n_vars, r)
        Projection (see :func:`pca_projection`; identity columns pass variables through unchanged).

    Notes
    -----
    Keeping ``x`` as the first features keeps ``C = [I 0]`` (3.27) exact and the re-lift
    ``g(C_x z)`` defined; only the nonlinear features are built on the ``r`` principal coordinates,
    which removes the exact polynomial identities of data confined to a curved set.
    """

    def __init__(self, base: Any, center: Any, P: Any) -> None:
        self.P = np.ascontiguousarray(as_matrix("P", P))  # one memory layout: identical results after a reload
        self.n_vars = self.P.shape[0]
        self.center = as_array("center", center, (self.n_vars,))
        if base.n_vars != self.P.shape[1]:
            raise ValueError(f"base: expected a lift of the {self.P.shape[1]} projected coordinates, "
                             f"received one of {base.n_vars} variables")
        self.base = base

    @property
    def n_features(self) -> int:
        """``n_vars`` identity features plus the base's features beyond its identity."""
        return self.n_vars + self.base.n_features - self.base.n_vars

    @property
    def n_reduced(self) -> int:
        """Number of projected coordinates r (passed-through variables included)."""
        return self.P.shape[1]

    @property
    def feature_names(self) -> list[str]:
        """``x1 .. xn`` then the base's higher features (in the principal coordinates)."""
        return [f"x{i + 1}" for i in range(self.n_vars)] + self.base.feature_names[self.base.n_vars:]

    @classmethod
    def from_dict(cls, d: dict) -> "ProjectedLift":
        """Rebuild from :meth:`to_dict` output (shapes and finite values checked)."""
        return cls(lift_from_dict(d["base"]), np.array(d["center"], dtype=float), np.array(d["P"], dtype=float))

    def bind(self, n_vars: int, names: Sequence[str] | None = None, *, data: Any = None) -> "ProjectedLift":
        """Itself (already bound); ``names`` and ``data`` are not used."""
        if n_vars != self.n_vars:
            raise ValueError(f"n_vars: this lift was built for {self.n_vars} variables, received {n_vars}")
        return self

    def project(self, X: Any) -> np.ndarray:
        """``(X - center) @ P``: ``(k, n_vars) -> (k, r)`` (1-D in, 1-D out)."""
        X, single = as_samples("X", X, self.n_vars)
        R = (X - self.center) @ self.P
        return R[0] if single else R

    def __call__(self, X: Any) -> np.ndarray:
        """Features ``[x; h((x - center) P)]``: ``(k, n_vars) -> (k, n_features)``."""
        X2, single = as_samples("X", X, self.n_vars)
        H = self.base((X2 - self.center) @ self.P)[:, self.base.n_vars:]
        out = np.concatenate([X2, H], axis=1)
        return out[0] if single else out

    def jacobian(self, X: Any) -> np.ndarray:
        """``[I; d h / d r @ P^T]``: ``(n_vars,) -> (n_features, n_vars)`` or batched."""
        J = self.base.jacobian(self.project(X))[..., self.base.n_vars:, :] @ self.P.T
        eye = np.broadcast_to(np.eye(self.n_vars), J.shape[:-2] + (self.n_vars, self.n_vars))
        return np.concatenate([eye, J], axis=-2)

    def symbolic(self, x: Any) -> Any:
        """The features as a CasADi column for a CasADi column ``x``."""
        import casadi as ca

        h = self.base.symbolic(ca.mtimes(ca.DM(self.P.T), x - ca.DM(self.center)))
        return ca.vertcat(x, h[self.base.n_vars:])

    def to_dict(self) -> dict:
        """A JSON-able definition (the base's, center, P)."""
        return {"type": "ProjectedLift", "base": self.base.to_dict(), "center": self.center.tolist(),
                "P": self.P.tolist()}

    def __repr__(self) -> str:
        return f"ProjectedLift({self.base!r}, n_vars={self.n_vars}, r={self.n_reduced})"


def pca_projection(X: Any, reduce: float | int, pass_through: int = 0) -> tuple[np.ndarray, np.ndarray, float]:
    """Principal-component projection of samples ``X (k, n_x)`` after scaling each column to [-1, 1].

    Parameters
    ----------
    X : array_like, shape (k, n_x)
        Snapshot states (training data).
    reduce : float in (0, 1) or int
        Variance fraction to keep (the fewest components reaching it) or the number of components.
    pass_through : int, default 0
        Extra trailing variables (e.g. the inputs of a nonlinear realization) passed unchanged.

    Returns
    -------
    center : ndarray, shape (n_x + pass_through,)
    P : ndarray, shape (n_x + pass_through, r + pass_through)
        ``r = (x - center) @ P``; the columns for the passed-through variables are unit vectors.
    explained : float
        Fraction of the (scaled) variance the r components keep.
    """
    X = as_matrix("X", X)
    n_x = X.shape[1]
    lo, hi = X.min(axis=0), X.max(axis=0)
    scale = np.where(hi > lo, (hi - lo) / 2, 1.0)
    Xs = (X - (hi + lo) / 2) / scale
    mean = Xs.mean(axis=0)
    Xc = Xs - mean
    s2, V = np.linalg.eigh(Xc.T @ Xc)
    order = np.argsort(s2)[::-1]
    s2, V = np.clip(s2[order], 0.0, None), V[:, order]
    total = float(s2.sum())
    frac = np.cumsum(s2) / total if total > 0 else np.ones(n_x)
    if isinstance(reduce, (bool, np.bool_)):
        raise TypeError(f"reduce: expected a variance fraction in (0, 1), an integer rank or None, received {reduce!r}")
    if isinstance(reduce, (int, np.integer)):
        r = check_int("reduce", reduce, 1)
        if r > n_x:
            raise ValueError(f"reduce: expected a rank of at most n_x={n_x}, received {r}")
    elif isinstance(reduce, (float, np.floating)) and 0.0 < reduce < 1.0:
        r = int(np.searchsorted(frac, reduce - 1e-12) + 1)
    else:
        raise ValueError(f"reduce: expected a variance fraction in (0, 1), an integer rank or None, received {reduce!r}")
    Pm = V[:, :r] / scale[:, None]
    center = (hi + lo) / 2 + scale * mean
    if pass_through:
        q = check_int("pass_through", pass_through, 0)
        Pm = np.block([[Pm, np.zeros((n_x, q))], [np.zeros((q, r)), np.eye(q)]])
        center = np.concatenate([center, np.zeros(q)])
    return center, Pm, float(frac[r - 1])

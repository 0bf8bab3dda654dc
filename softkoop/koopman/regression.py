"""Least squares for EDMD: chunked normal equations (3.17), LASSO (3.48), duplicate-column removal.

The regression ``min_K ||Phi K - Y||^2`` is solved from the Gram matrix ``G = Phi^T Phi`` and
``R = Phi^T Y`` accumulated chunk by chunk (:class:`GramAccumulator`), so memory depends on the
number of features, not on the number of snapshots. Columns are scaled to unit RMS before the solve,
which keeps the squared conditioning of the normal equations in check. A rank-deficient Gram matrix
gets the minimum-norm solution *in those scaled coordinates*: its fitted values equal the Moore-Penrose
solution's (3.13), its coefficients may differ from ``pinv(Phi) @ Y`` in directions the data cannot see.
"""
from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np
from scipy.linalg import blas

from .._validation import check_positive
from .solvers import _min_norm_solve, _rank, lasso_gap, lasso_gram

__all__ = ["GramAccumulator", "SolveInfo", "solve_normal", "lasso_gram", "lasso_gap", "duplicate_columns", "accumulate",
           "accumulate_pairs", "pipelined"]

log = logging.getLogger(__name__)


class GramAccumulator:
    """Accumulates ``G = sum Phi_c^T Phi_c`` and ``R = sum Phi_c^T Y_c`` over chunks.

    Parameters
    ----------
    n_features : int
        Columns of Phi.
    n_targets : int
        Columns of Y.

    Attributes
    ----------
    count : int
        Rows (snapshot pairs) added so far, over all merged accumulators.
    weight : float
        Effective number of rows: equals ``count`` until :meth:`scale` discounts the past (exponential
        forgetting), after which it is the sum of the rows' weights. The unit-RMS column scaling of
        :meth:`scaled` divides by it.

    Notes
    -----
    Accumulators of disjoint row sets :meth:`merge` exactly (up to floating-point summation order),
    which is what a distributed fit does: each worker accumulates its own files, the parts are summed.
    """

    def __init__(self, n_features: int, n_targets: int) -> None:
        self._G = np.zeros((n_features, n_features), order="F")  # upper triangle accumulated by dsyrk
        self.R = np.zeros((n_features, n_targets))
        self.count = 0
        self.weight = 0.0
        self.corrupt = False  # set when an add() met NaN/inf
        self._sym = True

    @property
    def shape(self) -> tuple[int, int]:
        """``(n_features, n_targets)``."""
        return self.R.shape

    def copy(self) -> "GramAccumulator":
        """An independent copy (arrays copied)."""
        new = GramAccumulator.__new__(GramAccumulator)
        new._G, new.R, new._sym = self._G.copy(order="F"), self.R.copy(), self._sym
        new.count, new.weight, new.corrupt = self.count, self.weight, self.corrupt
        return new

    def merge(self, other: "GramAccumulator") -> "GramAccumulator":
        """Add the rows accumulated in ``other`` (in place) and return ``self``.

        Parameters
        ----------
        other : GramAccumulator
            Accumulated over rows disjoint from this one's, with the same ``(n_features, n_targets)``.
        """
        if not isinstance(other, GramAccumulator):
            raise TypeError(f"other: expected a GramAccumulator, received {type(other).__name__}")
        if other.shape != self.shape:
            raise ValueError(f"other: expected an accumulator of shape (n_features, n_targets) = "
                             f"{self.shape}, received {other.shape}")
        # the upper triangles are always valid; the sum's lower triangle is rebuilt on access if stale
        self._G += other._G
        self._sym = self._sym and other._sym
        self.R += other.R
        self.count += other.count
        self.weight += other.weight
        self.corrupt = self.corrupt or other.corrupt
        return self

    def scale(self, factor: float) -> "GramAccumulator":
        """Multiply the accumulated ``G``, ``R`` and ``weight`` by ``factor`` in (0, 1]; return ``self``.

        Calling ``acc.scale(f)`` before adding each new chunk weights a chunk ``k`` steps old by
        ``f**k`` (exponential forgetting, e.g. for recursive re-fits on a drifting robot). ``count``
        keeps counting rows; ``weight`` becomes the effective count.
        """
        factor = check_positive("factor", factor)
        if factor > 1:
            raise ValueError(f"factor: expected a value in (0, 1], received {factor}")
        self._G *= factor
        self.R *= factor
        self.weight *= factor
        return self

    @property
    def G(self) -> np.ndarray:
        """The Gram matrix ``Phi^T Phi`` (full, symmetric)."""
        if not self._sym:
            _mirror_upper(self._G)
            self._sym = True
        return self._G

    @G.setter
    def G(self, value: np.ndarray) -> None:
        self._G = np.asfortranarray(value, dtype=float)
        self._sym = True

    def add(self, Phi: np.ndarray, Y: np.ndarray) -> None:
        """Add one chunk of rows ``Phi (k, n_features)``, ``Y (k, n_targets)``.

        Non-finite values are found after the update, from the diagonal of ``G`` and from ``R``
        (a NaN or inf anywhere in ``Phi`` reaches ``G``'s diagonal, one in ``Y`` reaches ``R``), which
        spares a pass over the chunk; the accumulator is then unusable and a ``ValueError`` is raised.
        """
        if Phi.shape[0] != Y.shape[0]:
            raise ValueError(f"Y: expected {Phi.shape[0]} rows like Phi, received {Y.shape[0]}")
        if Phi.shape[1:] != (self.R.shape[0],) or Y.shape[1:] != (self.R.shape[1],):
            raise ValueError(f"Phi/Y: expected (k, {self.R.shape[0]}) and (k, {self.R.shape[1]}) chunks, "
                             f"received {Phi.shape} and {Y.shape}")
        self._syrk(Phi)
        self.R += Phi.T @ Y
        self._counted(Phi.shape[0], "Phi/Y")

    def _syrk(self, Phi: np.ndarray) -> None:
        """``G += Phi^T Phi`` for ``Phi (k, n_features)``: a symmetric rank-k update (half the flops of a
        general product), in place, no copy of a contiguous Phi: a C-ordered Phi is passed transposed (a
        Fortran-ordered (n_features, k) array), an F-ordered one as is."""
        if Phi.flags.c_contiguous:
            blas.dsyrk(1.0, Phi.T, beta=1.0, c=self._G, trans=0, overwrite_c=1)
        else:
            blas.dsyrk(1.0, np.asfortranarray(Phi), beta=1.0, c=self._G, trans=1, overwrite_c=1)
        self._sym = False

    def _counted(self, k: int, what: str) -> None:
        """Count ``k`` added rows; a NaN or inf anywhere in them has reached ``G``'s diagonal or ``R``."""
        self.count += k
        self.weight += k
        if not (np.isfinite(np.diagonal(self._G)).all() and np.isfinite(self.R).all()):
            self.corrupt = True
            raise ValueError(f"{what}: expected finite lifted data, received NaN or inf "
                             "(check the snapshots, or lower the degree of the lift)")

    def add_feature_major(self, Phit: np.ndarray, cross: np.ndarray) -> None:
        """Add one chunk of ``k`` rows given feature-major: ``Phit = Phi^T (n_features, k)`` and the
        caller's ``cross = Phi^T Y (n_features, n_targets)`` (for a caller that forms it without a
        target array, e.g. from shifted views of ``Phit``). A C-contiguous ``Phit`` goes to ``dsyrk``
        with no copy. Non-finite values are found as in :meth:`add`."""
        nf, nt = self.R.shape
        if Phit.ndim != 2 or Phit.shape[0] != nf or cross.shape != (nf, nt):
            raise ValueError(f"Phit/cross: expected ({nf}, k) and ({nf}, {nt}), received {Phit.shape} and "
                             f"{cross.shape}")
        self._syrk(Phit.T)                       # a C-ordered Phit is the Fortran-ordered Phi: no copy
        self.R += cross
        self._counted(Phit.shape[1], "Phit/cross")

    def add_gram(self, G: np.ndarray, R: np.ndarray, count: int, *, upper: bool = False) -> None:
        """Add sums formed elsewhere: ``G = Phi^T Phi (n_features, n_features)`` and ``R = Phi^T Y
        (n_features, n_targets)`` of ``count`` rows (for a caller that builds them by blocks, e.g. the
        load-aware fit's Kronecker-structured sums). With ``upper`` only the upper triangle of ``G`` is
        read (what ``dsyrk`` fills). Non-finite values are found as in :meth:`add`."""
        nf, nt = self.R.shape
        if G.shape != (nf, nf) or R.shape != (nf, nt):
            raise ValueError(f"G/R: expected ({nf}, {nf}) and ({nf}, {nt}), received {G.shape} and {R.shape}")
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
            raise ValueError(f"count: expected an integer >= 0, received {count!r}")
        if upper:
            G = np.triu(G)
            self._sym = False                    # the lower triangle is rebuilt from the upper on access
        self._G += G
        self.R += R
        self._counted(int(count), "G/R")

    def scaled(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(G_s, R_s, scale)`` with unit-RMS columns: ``G_s = D G D``, ``R_s = D R``."""
        n = self.weight if self.weight > 0 else max(self.count, 1)
        d = np.sqrt(np.diag(self.G) / n)
        scale = np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), 1.0)
        Gs = self.G * scale[:, None]
        Gs *= scale[None, :]
        return Gs, self.R * scale[:, None], scale


def _mirror_upper(G: np.ndarray, block: int = 512) -> None:
    """Copy the upper triangle of the square ``G`` onto its lower one, in place, block by block (no
    temporaries of the size of ``G``)."""
    n = G.shape[0]
    for j0 in range(0, n, block):
        j1 = min(n, j0 + block)
        G[j0:j1, :j0] = G[:j0, j0:j1].T
        D = G[j0:j1, j0:j1]
        low = np.tril_indices(j1 - j0, -1)
        D[low] = D.T[low]


def duplicate_columns(G: np.ndarray, rtol: float = 1e-10) -> np.ndarray:
    """Mask of columns that repeat an earlier column exactly (judged from the Gram matrix).

    Two columns ``i < j`` are identical when ``G_ii = G_jj = G_ij``; e.g. a bilinear lift with a
    constant repeats each input (``1 * u_j = u_j``). Zero columns count as duplicates too.

    Returns
    -------
    ndarray of bool, shape (n,)
        True for each column to drop (the later copy).
    """
    d = np.diag(G).copy()
    n = d.size
    drop = d <= 0
    # column blocks: memory stays O(n * block), no n x n temporaries
    for j0 in range(0, n, 256):
        j1 = min(n, j0 + 256)
        Gb, dj = G[:j1, j0:j1], d[j0:j1]
        tol = rtol * np.maximum(d[:j1, None], dj[None, :])
        same = (np.abs(Gb - d[:j1, None]) <= tol) & (np.abs(Gb - dj[None, :]) <= tol)
        same &= np.arange(j1)[:, None] < np.arange(j0, j1)[None, :]       # i < j only
        drop[j0:j1] |= same.any(axis=0)
    return drop


@dataclass(frozen=True)
class SolveInfo:
    """What :func:`solve_normal` found out about the regression.

    Attributes
    ----------
    dropped : ndarray of bool, shape (n_features,)
        Exactly repeated columns removed before solving (their coefficients are zero).
    rank : int
        Numerical rank of the Gram matrix of the kept columns (at the solve's ``rcond``).
    null_dim : int
        Dimension of its null space among the kept columns: ``n_kept - rank``. Nonzero means the
        least-squares solution is not unique and the minimum-norm one was returned.
    lasso_gap : float or None
        Relative duality gap of the LASSO solution (:func:`lasso_gap`, the largest over the target
        columns), ``None`` for plain least squares.
    """

    dropped: np.ndarray
    rank: int
    null_dim: int
    lasso_gap: float | None = None


def solve_normal(acc: GramAccumulator, *, lam: float = 0.0, rcond: float = 1e-13,
                 drop_duplicates: bool = True) -> tuple[np.ndarray, SolveInfo]:
    """Solve the accumulated least-squares (or LASSO) problem.

    Parameters
    ----------
    acc : GramAccumulator
    lam : float, default 0
        L1 weight of (3.48); 0 gives the least-squares solution (3.17).
    rcond : float
        Relative eigenvalue cut-off of the (scaled) Gram matrix for the minimum-norm solution.
    drop_duplicates : bool, default True
        Remove exactly repeated columns before solving; their coefficients are zero.

    Returns
    -------
    K : ndarray, shape (n_features, n_targets)
    info : SolveInfo
        Dropped columns, rank, null-space dimension and (with ``lam > 0``) the LASSO's duality gap.
    """
    if acc.count == 0:
        raise ValueError("acc: expected accumulated snapshots, received none")
    if acc.corrupt:
        raise ValueError("acc: expected finite accumulated data, received an accumulator an add() of NaN/inf "
                         "went into")
    G, R, scale = acc.scaled()
    dropped = duplicate_columns(G) if drop_duplicates else np.zeros(G.shape[0], dtype=bool)
    if dropped.any():
        log.info("dropping %d duplicate lifted columns", int(dropped.sum()))
    keep = ~dropped
    K = np.zeros((G.shape[0], R.shape[1]))
    if lam > 0:
        # the L1 weight applies to the unscaled coefficients: K = D K_s, so |K| = D |K_s| per row;
        # solve in unscaled coordinates for exactness
        K[keep], gap = lasso_gram(acc.G[np.ix_(keep, keep)], acc.R[keep], lam, return_gap=True)
        rank = _rank(G[np.ix_(keep, keep)], rcond)
        return K, SolveInfo(dropped, rank, int(keep.sum()) - rank, gap)
    # a dropped column becomes a unit column with no right-hand side (its coefficient is 0, the others'
    # are those of the reduced problem), in place in our scaled copy instead of a copy of the kept block
    idx = np.flatnonzero(dropped)
    if idx.size:
        G[idx, :] = 0.0
        G[:, idx] = 0.0
        G[idx, idx] = float(np.max(np.diag(G)))
        R[idx] = 0.0
    Ks, rank = _min_norm_solve(G, R, rcond)
    rank -= idx.size
    K[keep] = (Ks * scale[:, None])[keep]
    return K, SolveInfo(dropped, rank, int(keep.sum()) - rank)


def accumulate_pairs(pairs: Any, regressor: Callable, target: Callable, n_features: int, n_targets: int,
                     chunk: int, *, overlap: bool = True) -> GramAccumulator:
    """Accumulate ``regressor(x, u, w)`` against ``target(x_next, u, w)`` over snapshot pairs, ``chunk``
    rows at a time.

    With ``overlap`` the next chunk is lifted in a helper thread while BLAS (which releases the GIL)
    accumulates the current one; at most two chunks are alive at a time.

    Parameters
    ----------
    pairs : SnapshotPairs
        Rows ``x (K, n_x)``, ``u (K, m)``, ``x_next (K, n_x)``, ``w (K, p)`` or None.
    regressor, target : callable
        ``(x, u, w) -> (k, n_features)`` and ``(x_next, u, w) -> (k, n_targets)``.
    chunk : int
        Rows per chunk.
    """
    acc = GramAccumulator(n_features, n_targets)
    K = len(pairs)

    def make(s: int, slot: int) -> tuple[np.ndarray, np.ndarray]:
        sl = slice(s, min(K, s + chunk))
        w = None if pairs.w is None else pairs.w[sl]
        return regressor(pairs.x[sl], pairs.u[sl], w), target(pairs.x_next[sl], pairs.u[sl], w)

    pipelined(range(0, K, chunk), make, lambda data, slot: acc.add(*data), overlap)
    return acc


def pipelined(starts: Sequence[int], make: Callable[[int, int], Any], consume: Callable[[Any, int], None],
              overlap: bool) -> None:
    """``consume(make(s, slot), slot)`` for each chunk start ``s``, in order: the loop of every chunked
    accumulation. With ``overlap`` (and two or more chunks) ``make`` (the lifting) runs one chunk ahead
    in a helper thread, alternating between slots 0 and 1 (two buffers), while ``consume`` (the BLAS
    accumulation, which releases the GIL) works on the other slot; at most two chunks are alive."""
    starts = list(starts)
    if not overlap or len(starts) < 2:
        for s in starts:
            consume(make(s, 0), 0)
        return
    with ThreadPoolExecutor(1, thread_name_prefix="softkoop-lift") as ex:
        nxt = ex.submit(make, starts[0], 0)
        for i, s in enumerate(starts[1:], 1):
            cur, nxt = nxt.result(), ex.submit(make, s, i % 2)
            consume(cur, (i - 1) % 2)
        consume(nxt.result(), (len(starts) - 1) % 2)


def accumulate(chunks: Iterable[tuple[np.ndarray, np.ndarray]], n_features: int, n_targets: int) -> GramAccumulator:
    """Accumulate ``(Phi, Y)`` chunks into a :class:`GramAccumulator`."""
    acc = GramAccumulator(n_features, n_targets)
    for Phi, Y in chunks:
        acc.add(Phi, Y)
    return acc

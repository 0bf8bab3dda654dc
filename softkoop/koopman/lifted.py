"""Lifted-state realizations: linear (Algorithm 1, 3.19-3.27) and bilinear (Algorithm 2, 3.28-3.35).

Both lift the snapshot state ``x`` (the output, plus delays) to ``z = g(x)`` with the identity
coordinates first, so ``y = C z`` with ``C = [I 0]`` (3.27). Both offer the projection operator
of (3.49-3.55) (``projection=True``) and two ways to predict several steps:

* ``relift=False`` — propagate the lifted state, ``z+ = A z + B u`` (the thesis's model);
* ``relift=True`` — re-lift every step, ``z+ = g(C_x (A z + B u))``, the exact projection onto the
  image of the lift that the projection operator approximates.
"""
from __future__ import annotations

import logging
from typing import Any

import numpy as np

from .._validation import as_vector
from .regression import GramAccumulator, pipelined, solve_normal
from ..data.snapshots import SnapshotPairs
from .base import KoopmanModel

__all__ = ["LinearKoopman", "BilinearKoopman", "accumulate_lifted"]

log = logging.getLogger(__name__)


def accumulate_lifted(pairs: SnapshotPairs, lift: Any, chunk: int, *, products: bool = False,
                      overlap: bool = True) -> GramAccumulator:
    """Normal equations of the target ``g(x_next)`` on the regressor ``[g(x), u]`` (3.20-3.21) or, with
    ``products``, ``[g(x), u, g(x) u_1, ..., g(x) u_m]`` (3.29), ``chunk`` pairs at a time.

    The accumulator :func:`~softkoop.koopman.regression.accumulate_pairs` builds from these regressor and
    target functions (equal up to the rounding of the BLAS sums), for less work:

    * the regressor is written feature-major (``Phi^T``, one contiguous row per feature) into a
      preallocated chunk buffer: a :class:`~softkoop.koopman.lifting.Monomials` lift writes its
      features there directly (``features_into``), the products ``g(x) u_j`` go straight into row
      slices, and the buffer goes to ``dsyrk`` as is (no transpose, no temporaries, no concatenation);
    * each state is lifted once: where pair k + 1 starts at the state pair k ends in (consecutive
      pairs of a trajectory; exact equality of the rows), the target of pair k *is* the lifted
      regressor column of pair k + 1, so ``Phi^T Y`` is formed from two shifted views of the same
      buffer, one product per run of consecutive pairs; only the targets at the end of a run (a
      trajectory's last pair, the chunk's last pair) are lifted on their own. A chunk whose pairs are
      mostly not consecutive has all its targets lifted into a buffer of their own;
    * with ``overlap`` the next chunk is lifted in a helper thread (into the other of two buffers)
      while BLAS accumulates the current one.

    Parameters
    ----------
    pairs : SnapshotPairs
        ``x, x_next (K, n_x)``, ``u (K, m)``.
    lift : lift
        The basis g, bound to ``n_x`` variables, ``N`` features; each row's features depend on that
        row alone.
    chunk : int
        Pairs per chunk (>= 1).
    products : bool, default False
        The bilinear regressor (``N (m + 1) + m`` columns) instead of the linear one (``N + m``).
    overlap : bool, default True
        Lift the next chunk in a helper thread.

    Returns
    -------
    GramAccumulator
        ``N + m`` (or ``N (m + 1) + m``) features, ``N`` targets, ``count = K``.
    """
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk: expected an integer >= 1, received {chunk!r}")
    x, xn, u, K = pairs.x, pairs.x_next, pairs.u, len(pairs)
    if K == 0:
        raise ValueError("pairs: expected at least one snapshot pair, received none")
    N, m = lift.n_features, u.shape[1]
    nf = N + m + (N * m if products else 0)
    chunk = max(1, min(int(chunk), K))
    slots = 2 if overlap and K > chunk else 1
    bufs = [np.empty((nf, chunk)) for _ in range(slots)]       # Phi^T of a chunk
    ybufs: list[np.ndarray | None] = [None] * slots             # targets of non-consecutive chunks
    into = getattr(lift, "features_into", None)

    def lift_t(X: np.ndarray, out: np.ndarray) -> None:
        if into is not None:
            into(X, out)
        else:
            out[:] = lift(X).T

    def make(s: int, slot: int):
        e = min(K, s + chunk)
        n = e - s
        Zt = bufs[slot] if n == chunk else np.empty((nf, n))    # contiguous for dsyrk
        us = u[s:e]
        lift_t(x[s:e], Zt[:N])
        Zt[N:N + m] = us.T
        if products:
            G, ut = Zt[:N], Zt[N:N + m]
            for j in range(m):
                np.multiply(G, ut[j], out=Zt[N + m + j * N:N + m + (j + 1) * N])
        ends = np.flatnonzero(np.any(xn[s:e - 1] != x[s + 1:e], axis=1))
        if ends.size > min(64, n // 2):       # mostly not consecutive: every target lifted on its own
            if ybufs[slot] is None:
                ybufs[slot] = np.empty((N, chunk))
            Yt = ybufs[slot][:, :n]
            lift_t(xn[s:e], Yt)
            return Zt, Yt, None, None
        ends = np.append(ends, n - 1)         # runs of consecutive pairs end here
        return Zt, None, ends, lift(xn[s + ends])

    def consume(data, slot: int) -> None:
        Zt, Yt, ends, Yends = data
        if Yt is not None:
            cross = Zt @ Yt.T
        else:
            cross = Zt[:, ends] @ Yends       # the targets of the runs' last pairs
            a = 0
            for b in ends:                    # pairs a..b-1: their targets are the columns a+1..b
                if b > a:
                    cross += Zt[:, a:b] @ Zt[:N, a + 1:b + 1].T
                a = b + 1
        acc.add_feature_major(Zt, cross)

    acc = GramAccumulator(nf, N)
    pipelined(range(0, K, chunk), make, consume, slots == 2)
    return acc


class _Lifted(KoopmanModel):
    def __init__(self, lift: Any = None, n_delays: int = 0, lam: float = 0.0, projection: bool = False,
                 normalize: bool = True, chunk_size: int | None = None, rcond: float = 1e-13, *,
                 reduce: float | int | None = None, divergence_factor: float | None = 10.0) -> None:
        super().__init__(lift, n_delays, lam, normalize, chunk_size, rcond, reduce=reduce,
                         divergence_factor=divergence_factor)
        self.projection = projection

    def _config(self) -> dict:
        return {**super()._config(), "projection": self.projection}

    def _lift_vars(self) -> int:
        return self.n_state_vars_

    def _lift_data(self, pairs: SnapshotPairs) -> np.ndarray:
        return pairs.x

    def _after_load(self) -> None:
        self._finish()

    def _array_shapes(self) -> dict[str, tuple]:
        N, m = self.lift_.n_features, self.n_inputs_
        shapes = {"A_": ((N, N), "float", False), "B_": ((N, m), "float", False),
                  "P_": ((N, N), "float", True)}
        if "H_" in self._array_attrs:
            shapes["H_"] = ((m, N, N), "float", False)
        return shapes

    def _finish(self) -> None:
        """Set ``state_dim_`` and ``C_ = [I 0]`` (3.27; the identity features come first, with or
        without ``reduce``)."""
        N, n = self.A_.shape[0], self.n_outputs_
        self.state_dim_ = N
        self.C_ = np.hstack([np.eye(n), np.zeros((n, N - n))])

    def lift_state(self, x: Any) -> np.ndarray:
        """Lifted state ``z = g(x)``: ``(n_x,) -> (N,)`` or ``(k, n_x) -> (k, N)``."""
        self._check_fitted()
        return self.lift_(x)

    def _project(self, coef: np.ndarray, acc: GramAccumulator) -> np.ndarray:
        """Projection operator P (3.51) from the Gram matrix: Omega = Phi coef, P^T = Omega^+ g(b)."""
        proj = GramAccumulator(coef.shape[1], coef.shape[1])
        proj.add_gram(coef.T @ acc.G @ coef, coef.T @ acc.R, acc.count)
        Pt, _ = solve_normal(proj, rcond=self.rcond, drop_duplicates=False)
        return Pt.T

    def simulate(self, y0: Any, u: Any, history: tuple[Any, Any] | None = None,
                 relift: bool = False) -> np.ndarray:
        """Simulate from ``y0`` under inputs ``u (T, m)``; returns ``y (T + 1, n)`` (row 0 is y0).

        With delays, ``history=(y_past (h, n), u_past (h, m))``, ``h >= n_delays``, is required.
        ``y[k] = C z[k]`` (the first n features). A rollout that diverges (its output non-finite or outside
        ``divergence_factor`` times the training range) is cut at that step: the rows from there
        on are ``inf`` and a WARNING names the step (:meth:`divergence_step` returns it).
        """
        x0 = self.initial_state(y0, history)
        u = self._check_inputs(u)
        n = self.n_outputs_
        nx = self.n_state_vars_
        lo, hi = self._bounds()
        z = self.lift_(x0)
        Y = np.full((u.shape[0] + 1, n), np.inf)
        Y[0] = x0[:n]
        with np.errstate(over="ignore", invalid="ignore"):
            for k in range(u.shape[0]):
                z = self.step(z, u[k])
                if not np.all(np.isfinite(z)):
                    break
                if relift:
                    z = self.lift_(z[:nx])
                y = z[:n]
                Y[k + 1] = y
                if not (np.isfinite(y).all() and (y >= lo).all() and (y <= hi).all()):
                    break
        return self._mark_divergence(Y)


class LinearKoopman(_Lifted):
    """Linear Koopman realization ``z+ = A z + B u, y = C z`` (Algorithm 1).

    Parameters
    ----------
    lift : lift, optional
        Basis g of the snapshot state (default ``Monomials(2)``); bound to ``n_x`` variables in fit.
        The lifted regressor is ``[g(x); u]`` (3.20-3.21), so ``dim psi = N + m`` (Table 3.1).
    n_delays : int, default 0
        Delays d of (3.18).
    lam : float, default 0
        LASSO weight lambda of (3.48); 0 is least squares (3.17).
    projection : bool, default False
        Compose A, B with the projection operator P of (3.51): ``A_ = P A``, ``B_ = P B``.
    normalize : bool, default True
        Form a :class:`~softkoop.koopman.lifting.Monomials` lift's higher-degree terms from variables scaled
        to [-1, 1] over the training data (conditioning; the span is unchanged).
    chunk_size : int, optional
        Snapshot pairs lifted at a time (default: about 32 MB of lifted rows); memory is independent
        of the number of pairs.
    rcond : float
        Relative eigenvalue cut-off for a rank-deficient Gram matrix.
    reduce : float in (0, 1), int or None, keyword-only
        PCA of the snapshot state before lifting (variance fraction or rank); see
        :class:`~softkoop.koopman.KoopmanModel`.
    divergence_factor : float or None, keyword-only, default 10
        Rollouts are cut where the output leaves this multiple of the training range; inputs
        beyond it are refused (see :class:`~softkoop.koopman.KoopmanModel`).

    Attributes
    ----------
    A_ : ndarray, shape (N, N)
        State matrix (``P A`` with the projection).
    B_ : ndarray, shape (N, m)
        Input matrix.
    C_ : ndarray, shape (n, N)
        Output matrix ``[I 0]`` (3.27), also with ``reduce`` (the state stays the first features).
    P_ : ndarray, shape (N, N), or None
        Projection operator of (3.51) when ``projection=True``.
    lift_ : lift
        The lift bound to the snapshot state (a :class:`~softkoop.koopman.reduction.ProjectedLift`
        with ``reduce``): ``z = lift_(x)`` is what the MPC lifts.
    Ts_ : float
        Sampling period in s (``Ts`` is a read-only alias).
    rank_, null_dim_ : int
        Rank and null-space dimension of the regression (a WARNING is logged when > 0).
    reduce_center_, reduce_basis_ : ndarray (n_x,), (n_x, r), or None
        The PCA projection ``r = (x - reduce_center_) @ reduce_basis_`` (``reduce`` set).
    y_range_, u_range_ : ndarray (2, n), (2, m)
        Min and max of the training outputs and inputs (divergence and input-range checks).
    state_dim_ : int
        Lifted dimension N.
    """

    _array_attrs = ("A_", "B_", "P_")

    @property
    def n_basis_(self) -> int:
        """``dim psi`` as counted in Table 3.1: N + m."""
        return self.state_dim_ + self.n_inputs_

    def _accumulate(self, pairs: SnapshotPairs, chunk: int) -> GramAccumulator:
        """Target ``g(x_next)`` on the regressor ``[g(x); u]`` (3.20-3.21), by :func:`accumulate_lifted`."""
        return accumulate_lifted(pairs, self.lift_, chunk)

    def _fit_pairs(self, pairs: SnapshotPairs) -> None:
        N, m = self.lift_.n_features, self.n_inputs_
        coef, acc, _ = self._regress(pairs, N + m)
        A, B = coef[:N].T, coef[N:].T
        self.P_ = None
        if self.projection:
            self.P_ = self._project(coef, acc)
            A, B = self.P_ @ A, self.P_ @ B
        self.A_, self.B_ = A, B
        self._finish()

    def step(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One step of the lifted model: ``A z + B u``."""
        return self.A_ @ z + self.B_ @ u

    def to_statespace(self):
        """The model as a discrete ``control.StateSpace`` with ``dt = Ts``."""
        import control

        self._check_fitted()
        return control.ss(self.A_, self.B_, self.C_, np.zeros((self.n_outputs_, self.n_inputs_)), dt=self.Ts_)


class BilinearKoopman(_Lifted):
    """Bilinear Koopman realization ``z+ = A z + B u + sum_j H_j z u_j, y = C z`` (Algorithm 2).

    The regressor is ``[g(x); u; g(x) u_1; ...; g(x) u_m]`` (3.29). With a constant in g, the
    products ``1 * u_j`` repeat ``u_j``; these duplicate columns are removed before the solve, so
    ``dim psi = N (m + 1)`` as counted in Table 3.1, and ``u_j``'s coefficient lives in ``B``.
    Parameters as :class:`LinearKoopman`.

    Attributes
    ----------
    A_ : ndarray, shape (N, N)
    B_ : ndarray, shape (N, m)
    H_ : ndarray, shape (m, N, N)
        ``H_[j]`` multiplies ``z u_j``.
    C_ : ndarray, shape (n, N)
    P_ : ndarray, shape (N, N), or None
    """

    _array_attrs = ("A_", "B_", "H_", "P_")
    _input_products = True

    @property
    def n_basis_(self) -> int:
        """``dim psi`` after removing duplicate columns (Table 3.1): N (m + 1) with a constant."""
        return self.state_dim_ * (self.n_inputs_ + 1) + self.n_inputs_ - self.n_dropped_

    def _accumulate(self, pairs: SnapshotPairs, chunk: int) -> GramAccumulator:
        """Target ``g(x_next)`` on the regressor ``[g(x); u; g(x) u_1; ...; g(x) u_m]`` (3.29), by
        :func:`accumulate_lifted`."""
        return accumulate_lifted(pairs, self.lift_, chunk, products=True)

    def _fit_pairs(self, pairs: SnapshotPairs) -> None:
        N, m = self.lift_.n_features, self.n_inputs_
        coef, acc, _ = self._regress(pairs, N + m + N * m)
        A, B = coef[:N].T, coef[N:N + m].T
        H = np.stack([coef[N + m + j * N: N + m + (j + 1) * N].T for j in range(m)])
        self.P_ = None
        if self.projection:
            self.P_ = self._project(coef, acc)
            A, B, H = self.P_ @ A, self.P_ @ B, np.einsum("ik,jkl->jil", self.P_, H)
        self.A_, self.B_, self.H_ = A, B, H
        self._finish()

    def step(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One step: ``A z + B u + sum_j H_j z u_j``."""
        return self.A_ @ z + self.B_ @ u + np.einsum("j,jik,k->i", u, self.H_, z)

    def input_matrix(self, z: Any) -> np.ndarray:
        """The state-dependent input matrix ``B + [H_1 z ... H_m z]`` at ``z`` (4.8), shape (N, m)."""
        z = as_vector("z", z, self.state_dim_)
        return self.B_ + np.einsum("jik,k->ij", self.H_, z)

"""Load-aware lifting (thesis 5.1 and 5.13): the lifted state is affine in the load.

With a base basis ``g`` (or ``psi`` for nonlinear realizations) of dimension ``N`` and a load
``w`` in R^p, the load-aware lift stacks ``g`` and its products with every load component::

    gamma(x, w) = [g(x); g(x) w_1; ...; g(x) w_p] = Gamma(x) [1; w]          (5.1, 5.13)

where ``Gamma(x)`` is the ``(N (p + 1), p + 1)`` block-diagonal matrix with ``g(x)`` repeated
``p + 1`` times. Any load dimension ``p >= 1`` is allowed.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy.linalg import blas

from .._validation import as_matrix, check_int
from ..koopman.lifting import lift_from_dict, register_lift
from ..koopman.reduction import ReducedLift
from ..koopman.regression import GramAccumulator, pipelined

__all__ = ["LoadDimensionError", "LoadLift", "augment_load", "check_load", "load_lift", "gamma_matrix",
           "accumulate_load_lifted"]

_LIFT_ROWS = 2048  # rows lifted per call: the lift's temporaries stay small and are reused (no fresh pages)
_MIN_RUN = 64      # mean rows per constant-load run below which a chunk builds the full regressor
_MAX_PARTS = 64    # per-load partial Gram matrices held before they are added to the full one


class LoadDimensionError(ValueError):
    """A load ``w`` whose length differs from the load dimension ``p`` a model was built for."""


def check_load(name: str, w: Any, p: int | None = None, rows: int | None = None) -> np.ndarray:
    """Validate loads as a ``(k, p)`` array (a 1-D ``w`` of length p is one row).

    Raises
    ------
    LoadDimensionError
        When the number of load components is not ``p``.
    ValueError
        On non-finite values or a wrong number of rows.
    """
    arr = np.asarray(w, dtype=float)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise LoadDimensionError(f"{name}: expected a load of shape (p,) or (k, p), received shape {arr.shape}")
    if p is not None and arr.shape[1] != p:
        raise LoadDimensionError(f"{name}: expected a load with p={p} components, received {arr.shape[1]} "
                                 f"(shape {np.shape(w)})")
    if rows is not None and arr.shape[0] != rows:
        raise ValueError(f"{name}: expected {rows} rows, received {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, received NaN or infinite entries")
    return arr


def augment_load(w: np.ndarray) -> np.ndarray:
    """``[1, w]`` row by row: ``(k, p) -> (k, p + 1)``."""
    return np.hstack([np.ones((w.shape[0], 1)), w])


def load_lift(features: Any, w: Any) -> np.ndarray:
    """``gamma = [g; g w_1; ...; g w_p]`` row by row (5.1, 5.13).

    Parameters
    ----------
    features : array_like, shape (k, N)
        Base lifted rows ``g(x)`` (or ``psi(x, u)``).
    w : array_like, shape (k, p) or (p,)
        Load per row (a single load applies to every row).

    Returns
    -------
    ndarray, shape (k, N (p + 1))
    """
    G = as_matrix("features", features)
    W = check_load("w", w)
    if W.shape[0] == 1 and G.shape[0] != 1:
        W = np.broadcast_to(W, (G.shape[0], W.shape[1]))
    if W.shape[0] != G.shape[0]:
        raise ValueError(f"w: expected {G.shape[0]} rows (one per feature row) or one load, "
                         f"received {W.shape[0]}")
    Wt = augment_load(W)
    return (Wt[:, :, None] * G[:, None, :]).reshape(G.shape[0], -1)


def gamma_matrix(features: Any, p: int) -> np.ndarray:
    """The block-diagonal ``Gamma (N (p + 1), p + 1)`` of (5.1) for one feature vector ``g (N,)``,
    so that ``Gamma @ [1; w] == load_lift(g, w)``."""
    g = np.asarray(features, dtype=float).ravel()
    N = g.size
    out = np.zeros((N * (p + 1), p + 1))
    for i in range(p + 1):
        out[i * N:(i + 1) * N, i] = g
    return out


@register_lift
class LoadLift:
    """The load-aware lift ``gamma([x; w]) = [g(x); g(x) w_1; ...; g(x) w_p]`` (5.1, 5.13) as a
    :class:`~softkoop.koopman.lifting.Lift` over ``n_vars = n_x + p`` variables (the load last).

    Parameters
    ----------
    base : lift
        The base basis g (bound or not; :meth:`bind` binds it to ``n_vars - p`` variables).
    n_loads : int
        Load dimension p >= 1.
    """

    def __init__(self, base: Any, n_loads: int) -> None:
        self.base = base
        self.n_loads = check_int("n_loads", n_loads, 1)
        nb = getattr(base, "n_vars", None)
        self.n_vars = None if nb is None else nb + self.n_loads

    @classmethod
    def from_dict(cls, d: dict) -> "LoadLift":
        """Rebuild from :meth:`to_dict` output."""
        return cls(lift_from_dict(d["base"]), d["n_loads"])

    def bind(self, n_vars: int, names: Sequence[str] | None = None, *, data: Any = None) -> "LoadLift":
        """Bind the base lift to the ``n_vars - p`` state variables (``data``'s state columns)."""
        p = self.n_loads
        if check_int("n_vars", n_vars, p + 1) != self.n_vars and self.n_vars is not None:
            raise ValueError(f"n_vars: this lift was built for {self.n_vars} variables, received {n_vars}")
        X = None if data is None else as_matrix("data", data, cols=n_vars)[:, : n_vars - p]
        return LoadLift(self.base.bind(n_vars - p, None if names is None else list(names)[: n_vars - p],
                                       data=X), p)

    @property
    def n_features(self) -> int:
        """``N (p + 1)``."""
        return self.base.n_features * (self.n_loads + 1)

    def _split(self, X: Any) -> tuple[np.ndarray, np.ndarray, bool]:
        if self.n_vars is None:
            raise RuntimeError("LoadLift: n_vars is not set; call bind(n_vars)")
        V = np.asarray(X, dtype=float)
        single = V.ndim == 1
        V = as_matrix("X", V[None, :] if single else V, cols=self.n_vars)
        return V[:, : -self.n_loads], V[:, -self.n_loads:], single

    def __call__(self, X: Any) -> np.ndarray:
        """``(k, n_x + p) -> (k, N (p + 1))`` (1-D in, 1-D out)."""
        x, w, single = self._split(X)
        out = load_lift(self.base(x), w)
        return out[0] if single else out

    def jacobian(self, X: Any) -> np.ndarray:
        """d gamma / d [x; w]: ``(n_vars,) -> (N (p + 1), n_vars)`` or batched."""
        x, w, single = self._split(X)
        G, J = self.base(x), self.base.jacobian(x)
        if J.ndim == 2:
            J = J[None]
        k, N, p = x.shape[0], G.shape[1], self.n_loads
        out = np.zeros((k, N * (p + 1), self.n_vars))
        Wt = augment_load(w)
        for i in range(p + 1):
            out[:, i * N:(i + 1) * N, : -p] = Wt[:, i, None, None] * J
            if i:
                out[:, i * N:(i + 1) * N, self.n_vars - p + i - 1] = G
        return out[0] if single else out

    def to_dict(self) -> dict:
        """A JSON-able definition (the base's and p)."""
        return {"type": "LoadLift", "base": self.base.to_dict(), "n_loads": self.n_loads}


def _lift_into(lift: Any, X: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = lift(X)``, ``_LIFT_ROWS`` rows at a time; a :class:`ReducedLift` projects straight
    into ``out`` (no concatenated copy)."""
    for s in range(0, X.shape[0], _LIFT_ROWS):
        o, Xs = out[s:s + _LIFT_ROWS], X[s:s + _LIFT_ROWS]
        if isinstance(lift, ReducedLift):
            k, Gb = lift.n_keep, lift.base(Xs)
            o[:, :k] = Gb[:, :k]
            np.matmul(Gb[:, k:], lift.V, out=o[:, k:])
        else:
            o[:] = lift(Xs)


def accumulate_load_lifted(pairs: Any, lift: Any, chunk: int, *, overlap: bool = True) -> GramAccumulator:
    """Normal equations of the target ``g(x_next)`` on the load-aware regressor ``[gamma(x, w); u]``
    (5.1-5.3), ``chunk`` pairs at a time.

    The accumulator :func:`~softkoop.koopman.regression.accumulate_pairs` builds from these regressor
    and target functions (equal up to the order of floating-point sums), for less work:

    * each state is lifted once: where pair k + 1 starts at the state pair k ends in (consecutive
      pairs of a trajectory; exact equality of the rows), the target of pair k is the lifted
      regressor row of pair k + 1 (a view); the other targets are lifted on their own and correct ``R``
      (a chunk of mostly non-consecutive pairs lifts all its targets on their own);
    * the rows of a run of one load ``w`` add ``(a a^T) kron (B^T B)`` and ``a kron (B^T Y)``, with
      ``a = [1; w]`` and ``B = [g u]`` of the run, to the Gram matrix and ``R``: ``(N + m)^2`` instead of
      ``(N (p + 1) + m)^2`` per row. A chunk whose runs are under ``_MIN_RUN`` rows on average builds
      the full regressor;
    * the lifted rows go into two preallocated chunk buffers; with ``overlap`` the next chunk is lifted
      in a helper thread while BLAS accumulates the current one.

    Parameters
    ----------
    pairs : SnapshotPairs
        ``x, x_next (K, n_x)``, ``u (K, m)``, ``w (K, p)``.
    lift : lift
        Base basis g, bound to ``n_x`` variables, ``N`` features.
    chunk : int
        Pairs per chunk (>= 1).
    overlap : bool, default True
        Lift the next chunk in a helper thread.

    Returns
    -------
    GramAccumulator
        ``N (p + 1) + m`` features, ``N`` targets, ``count = K``.
    """
    x, xn, u, W, K = pairs.x, pairs.x_next, pairs.u, pairs.w, len(pairs)
    if W is None:
        raise LoadDimensionError("pairs.w: expected the load of every snapshot pair, received None")
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk: expected an integer >= 1, received {chunk!r}")
    N, m, p = lift.n_features, u.shape[1], W.shape[1]
    L, nb, chunk = N * (p + 1), N + m, max(1, min(int(chunk), K))
    G, R = np.zeros((L + m, L + m), order="F"), np.zeros((L + m, N))   # of G only the upper triangle
    parts: dict[bytes, tuple] = {}      # per load w: (a, upper Gram of [g u], [g u]^T Y)
    bufs = [np.empty((chunk + 1, nb)) for _ in range(2 if overlap and K > chunk else 1)]
    targets: dict[int, np.ndarray] = {}   # chunk buffers made when needed: targets lifted on their own,
    full: dict[int, np.ndarray] = {}      # the full regressor of a chunk whose load varies

    def make(s: int, slot: int) -> tuple:
        e = min(K, s + chunk)
        n, Z = e - s, bufs[slot]
        brk = np.flatnonzero(~np.all(xn[s:e - 1] == x[s + 1:e], axis=1))
        _lift_into(lift, x[s:e], Z[:n, :N])
        Z[:n, N:] = u[s:e]
        if brk.size > n // 2:                   # mostly not consecutive: the targets on their own
            Y = targets.setdefault(slot, np.empty((chunk, N)))[:n]
            _lift_into(lift, xn[s:e], Y)
            return s, n, Y, None
        Z[n, :N] = lift(xn[e - 1:e])[0]
        fix = (brk, lift(xn[s + brk]) - Z[brk + 1, :N]) if brk.size else None
        return s, n, Z[1:n + 1, :N], fix

    def flush() -> None:
        for a, Sp, Rp in parts.values():
            Sg = np.triu(Sp[:N, :N])
            Sg += np.triu(Sg, 1).T
            G[:L, :L] += np.kron(np.outer(a, a), Sg)
            G[:L, L:] += np.kron(a[:, None], Sp[:N, N:])
            G[L:, L:] += Sp[N:, N:]
            R[:L] += np.kron(a[:, None], Rp[:N])
            R[L:] += Rp[N:]
        parts.clear()

    def add(s: int, n: int, Y: np.ndarray, fix: tuple | None, slot: int) -> None:
        B, w = bufs[slot][:n], W[s:s + n]
        cuts = np.flatnonzero(np.any(w[1:] != w[:-1], axis=1)) + 1
        if (cuts.size + 1) * _MIN_RUN > n:      # the load varies within the chunk: the full regressor
            Phi = full.setdefault(0, np.empty((chunk, L + m)))[:n]
            Phi[:, :N], Phi[:, L:] = B[:, :N], B[:, N:]
            for i in range(p):
                np.multiply(B[:, :N], w[:, i:i + 1], out=Phi[:, (i + 1) * N:(i + 2) * N])
            blas.dsyrk(1.0, Phi.T, beta=1.0, c=G, trans=0, overwrite_c=1)
            R[:] += Phi.T @ Y
        else:
            for a0, a1 in zip(np.r_[0, cuts], np.r_[cuts, n]):
                key = w[a0].tobytes()
                if key not in parts:
                    if len(parts) == _MAX_PARTS:
                        flush()
                    parts[key] = (np.r_[1.0, w[a0]], np.zeros((nb, nb), order="F"), np.zeros((nb, N)))
                _, Sp, Rp = parts[key]
                blas.dsyrk(1.0, B[a0:a1].T, beta=1.0, c=Sp, trans=0, overwrite_c=1)
                Rp += B[a0:a1].T @ Y[a0:a1]
        if fix is not None:
            i, dY = fix
            R[:] += np.hstack([load_lift(B[i, :N], w[i]), B[i, N:]]).T @ dY

    pipelined(range(0, K, chunk), make, lambda chunk_data, slot: add(*chunk_data, slot), len(bufs) == 2)
    flush()
    acc = GramAccumulator(L + m, N)
    acc.add_gram(G, R, K, upper=True)
    return acc

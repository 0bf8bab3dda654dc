"""Load-aware Koopman realizations (thesis 5.1-5.3, 5.8-5.9, 5.13-5.16), for any load dimension p.

Each regresses on the load-aware lift ``gamma = Gamma(x) [1; w]`` (5.1/5.13). Because the load is
held constant across a snapshot pair, the target need only be the base lift ``g(x+)`` (the rows of
the thesis's ``z+`` that (5.3) and (5.9) use; least squares solves each target column on its own,
so these rows are the same as in the full model). The fitted model is therefore
*parameter-varying*: at a load w it is an ordinary linear / bilinear / nonlinear Koopman model

* linear:    ``z+ = A(w) z + B u``,  ``A(w) = A_0 + sum_i w_i A_i``             (``A_w_ (p+1, N, N)``)
* bilinear:  ``z+ = A(w) z + B u + sum_j H_j(w) z u_j``, ``H_j(w) = sum_i [1; w]_i H_ji``
* nonlinear: ``y+ = psi(x, u) W(w)``, ``W(w) = sum_i [1; w]_i W_i``              (5.14)

with ``z = g(x)`` of the base dimension N. :meth:`at_load` returns that model as a plain
:class:`~softkoop.LinearKoopman` (etc.), so the controllers of :mod:`softkoop.mpc` take it as is.
:meth:`load_response` gives ``y+ = M(x, u) [1; w] + b(x, u)``, the linear-in-load map every
estimator of :mod:`softkoop.loads.estimation` solves.
"""
from __future__ import annotations

import logging
from typing import Any

import numpy as np

from .._model import ModelFileError
from .._validation import as_matrix
from ..koopman import BilinearKoopman, LinearKoopman, NonlinearKoopman
from ..data.snapshots import SnapshotPairs
from ..data.trajectory import Trajectory
from ..koopman.regression import GramAccumulator, accumulate_pairs
from .lifting import LoadDimensionError, accumulate_load_lifted, augment_load, check_load, load_lift

__all__ = ["LoadedLinearKoopman", "LoadedBilinearKoopman", "LoadedNonlinearKoopman"]

log = logging.getLogger(__name__)

_COPY = ("lift", "n_delays", "normalize", "chunk_size", "rcond", "reduce", "divergence_factor")
_FITTED = ("lift_", "Ts_", "n_outputs_", "n_inputs_", "n_snapshots_", "n_dropped_", "n_state_vars_", "rank_",
           "null_dim_", "y_range_", "u_range_", "reduce_center_", "reduce_basis_", "reduce_explained_")


class _Loaded:
    """Shared load handling; mixed in before the Koopman class it extends."""

    _base: type

    def _init_loads(self, n_loads: int | None) -> None:
        self.n_loads = n_loads

    _file_scalars = ("n_snapshots_", "n_dropped_", "rank_", "null_dim_", "n_loads_")

    def _config(self) -> dict:
        return {**super()._config(), "n_loads": self.n_loads}

    def _pair_loads(self, pairs: SnapshotPairs) -> int:
        if pairs.w is None:
            raise LoadDimensionError("pairs.w: expected the load of every snapshot pair (Trajectory.w), "
                                     "received None")
        p = pairs.w.shape[1]
        if self.n_loads is not None and p != self.n_loads:
            raise LoadDimensionError(f"pairs.w: expected loads with n_loads={self.n_loads} components, "
                                     f"received {p}")
        self.n_loads_ = p
        return p

    def check_load(self, w: Any) -> np.ndarray:
        """``w`` as a vector of length p (raises :class:`LoadDimensionError` otherwise)."""
        self._check_fitted()
        return check_load("w", w, self.n_loads_, rows=1)[0]

    def _file_loads(self) -> int:
        """``n_loads_`` as read from a model file (an integer >= 1)."""
        p = getattr(self, "n_loads_", None)
        if isinstance(p, bool) or not isinstance(p, int) or p < 1:
            raise ModelFileError(f"n_loads_: expected an integer >= 1, received {p!r}")
        return p

    def _weights(self, w: Any) -> np.ndarray:
        return augment_load(self.check_load(w)[None, :])[0]

    def at_load(self, w: Any):
        """The ordinary Koopman model at the fixed load ``w (p,)`` (a fitted base-class instance)."""
        wt = self._weights(w)
        out = self._base(**{k: getattr(self, k) for k in _COPY})
        for k in _FITTED:
            setattr(out, k, getattr(self, k, None))
        self._fill(out, wt)
        return out

    def simulate(self, y0: Any, u: Any, history: tuple[Any, Any] | None = None, *, w: Any = None,
                 **kw: Any) -> np.ndarray:
        """Simulate at the constant load ``w (p,)`` (required); other arguments as the base class."""
        if w is None:
            raise LoadDimensionError(f"w: expected the load (p={self.n_loads_},) to simulate at, received None")
        return self.at_load(w).simulate(y0, u, history=history, **kw)

    def predict_trajectory(self, traj: Trajectory, **kw: Any) -> np.ndarray:
        """Free-run prediction at the trajectory's own load ``traj.w[n_delays]`` (held constant)."""
        if traj.w is None:
            raise LoadDimensionError("traj.w: expected a trajectory that carries its load, received None")
        w = traj.w[self.n_delays]
        if not np.allclose(traj.w, w):
            log.warning("predict_trajectory: the load varies along the trajectory; using w[%d]", self.n_delays)
        return super().predict_trajectory(traj, w=w, **kw)

    def load_response(self, x: Any, u: Any) -> tuple[np.ndarray, np.ndarray]:
        """``M (k, n, p + 1)`` and ``b (k, n)`` with ``y+ = M [1; w] + b`` for states ``x (k, n_x)``
        and inputs ``u (k, m)`` (the rows of 5.3, 5.9 and 5.16)."""
        self._check_fitted()
        x = as_matrix("x", x, cols=self.n_state_vars_)
        u = as_matrix("u", u, cols=self.n_inputs_, rows=x.shape[0])
        return self._response(x, u)


class _LoadedLifted(_Loaded):
    def __init__(self, lift: Any = None, n_delays: int = 0, lam: float = 0.0, normalize: bool = True,
                 chunk_size: int | None = None, rcond: float = 1e-13, n_loads: int | None = None, *,
                 reduce: float | int | None = None, divergence_factor: float | None = 10.0) -> None:
        super().__init__(lift, n_delays, lam, False, normalize, chunk_size, rcond, reduce=reduce,
                         divergence_factor=divergence_factor)
        self._init_loads(n_loads)

    def _config(self) -> dict:
        cfg = super()._config()
        cfg.pop("projection", None)
        return cfg

    def _array_shapes(self) -> dict[str, tuple]:
        N, m, p1 = self.lift_.n_features, self.n_inputs_, self._file_loads() + 1
        shapes = {"A_w_": ((p1, N, N), "float", False), "B_": ((N, m), "float", False)}
        if "H_w_" in self._array_attrs:
            shapes["H_w_"] = ((m, p1, N, N), "float", False)
        return shapes

    def _after_load(self) -> None:
        self.A_ = self.A_w_[0]
        self._finish()

    def lift_state(self, x: Any) -> np.ndarray:
        """Base lifted state ``z = g(x)`` (the load enters through the matrices)."""
        return super().lift_state(x)

    def matrices(self, w: Any) -> tuple[np.ndarray, ...]:
        """``(A(w), B)`` for a linear, ``(A(w), B, H(w))`` for a bilinear model."""
        m = self.at_load(w)
        return (m.A_, m.B_) if not hasattr(m, "H_") else (m.A_, m.B_, m.H_)

    def _fill(self, out: Any, wt: np.ndarray) -> None:
        out.A_ = np.tensordot(wt, self.A_w_, axes=1)
        out.B_ = self.B_
        if hasattr(self, "H_w_"):
            out.H_ = np.einsum("i,jikl->jkl", wt, self.H_w_)
        out.P_ = None
        out._finish()

    def _response(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.n_outputs_
        G = self.lift_(x)
        M = np.einsum("kj,inj->kni", G, self.A_w_[:, :n, :])
        if hasattr(self, "H_w_"):
            M += np.einsum("kq,kj,qinj->kni", u, G, self.H_w_[:, :, :n, :])
        return M, u @ self.B_[:n].T

    @property
    def A_full_(self) -> np.ndarray:
        """``[A_0 A_1 ... A_p]`` (N, N (p + 1)): the thesis's A acting on ``gamma = Gamma(x) [1; w]``."""
        return np.concatenate(list(self.A_w_), axis=1)


class LoadedLinearKoopman(_LoadedLifted, LinearKoopman):
    """Linear Koopman model with loading (5.1-5.3): regressor ``[gamma(x, w); u]``.

    Parameters
    ----------
    lift, n_delays, lam, normalize, chunk_size, rcond
        As :class:`softkoop.LinearKoopman` (the projection operator is not offered here).
    n_loads : int, optional
        Expected load dimension p; default: whatever the training data's ``Trajectory.w`` has.

    Attributes
    ----------
    A_w_ : ndarray (p + 1, N, N)
        ``A(w) = sum_i [1; w]_i A_w_[i]``.
    A_ : ndarray (N, N)
        ``A(0)``.
    B_ : ndarray (N, m)
    C_ : ndarray (n, N)
    n_loads_ : int
        Load dimension p.
    state_dim_ : int
        Lifted dimension N.

    Notes
    -----
    The fit accumulates the normal equations with
    :func:`~softkoop.loads.lifting.accumulate_load_lifted`: each state is lifted once (the target of a
    pair is the lifted regressor of the next pair of its trajectory), and the rows of one constant load
    update the Gram matrix of ``[g; u]`` only (``(N + m)^2`` per row instead of ``(2 N + m)^2`` at
    ``p = 1``); the model equals that of the dense least squares on ``[gamma; u]``.
    """

    _array_attrs = ("A_w_", "B_")
    _base = LinearKoopman

    @property
    def n_basis_(self) -> int:
        """``dim psi = N (p + 1) + m`` (5.24: 2 * 111 + 9 = 231)."""
        return self.state_dim_ * (self.n_loads_ + 1) + self.n_inputs_

    def _accumulate(self, pairs: SnapshotPairs, chunk: int) -> GramAccumulator:
        """Target ``g(x_next)`` on the regressor ``[gamma(x, w); u]`` (5.1-5.3), by
        :func:`~softkoop.loads.lifting.accumulate_load_lifted` (each state lifted once, the rows of one
        load grouped)."""
        return accumulate_load_lifted(pairs, self.lift_, chunk)

    def _fit_pairs(self, pairs: SnapshotPairs) -> None:
        p = self._pair_loads(pairs)
        N, m = self.lift_.n_features, self.n_inputs_
        coef, _, _ = self._regress(pairs, N * (p + 1) + m)
        self.A_w_ = np.stack([coef[i * N:(i + 1) * N].T for i in range(p + 1)])
        self.B_ = coef[N * (p + 1):].T
        self.P_ = None
        self.A_ = self.A_w_[0]
        self._finish()



class LoadedBilinearKoopman(_LoadedLifted, BilinearKoopman):
    """Bilinear Koopman model with loading (5.8-5.9, 5.21): regressor
    ``[gamma; u; gamma u_1; ...; gamma u_m]`` with ``gamma = gamma(x, w)``.

    Parameters as :class:`LoadedLinearKoopman`.

    Attributes
    ----------
    A_w_ : ndarray (p + 1, N, N)
    H_w_ : ndarray (m, p + 1, N, N)
    B_ : ndarray (N, m)
    A_ : ndarray (N, N)
        ``A(0)``.
    H_ : ndarray (m, N, N)
        ``H(0)``.
    """

    _array_attrs = ("A_w_", "B_", "H_w_")
    _base = BilinearKoopman

    @property
    def n_basis_(self) -> int:
        """``dim psi = N (p + 1)(m + 1) + m`` minus duplicate columns (5.21: 84 * 3 * 4 = 1008)."""
        return self.state_dim_ * (self.n_loads_ + 1) * (self.n_inputs_ + 1) + self.n_inputs_ - self.n_dropped_

    def _after_load(self) -> None:
        super()._after_load()
        self.H_ = self.H_w_[:, 0]

    def _accumulate(self, pairs: SnapshotPairs, chunk: int) -> GramAccumulator:
        """Target ``g(x_next)`` on the regressor ``[gamma; u; gamma u_1; ...; gamma u_m]`` (5.8-5.9)."""
        g, m, N = self.lift_, self.n_inputs_, self.lift_.n_features
        L = N * (pairs.w.shape[1] + 1)

        def regressor(x, u, w):
            Gam = load_lift(g(x), w)
            return np.hstack([Gam, u] + [Gam * u[:, [j]] for j in range(m)])

        return accumulate_pairs(pairs, regressor, lambda xn, u, w: g(xn), L * (m + 1) + m, N, chunk)

    def _fit_pairs(self, pairs: SnapshotPairs) -> None:
        p = self._pair_loads(pairs)
        N, m = self.lift_.n_features, self.n_inputs_
        L = N * (p + 1)
        coef, _, _ = self._regress(pairs, L * (m + 1) + m)
        self.A_w_ = np.stack([coef[i * N:(i + 1) * N].T for i in range(p + 1)])
        self.B_ = coef[L:L + m].T
        off = L + m
        self.H_w_ = np.stack([np.stack([coef[off + j * L + i * N: off + j * L + (i + 1) * N].T
                                        for i in range(p + 1)]) for j in range(m)])
        self.P_ = None
        self.A_, self.H_ = self.A_w_[0], self.H_w_[:, 0]
        self._finish()



class LoadedNonlinearKoopman(_Loaded, NonlinearKoopman):
    """Discrete nonlinear Koopman model with loading (5.13-5.16): ``y+ = gamma(x, u, w) W``.

    Parameters as :class:`softkoop.NonlinearKoopman`, plus ``n_loads`` (as
    :class:`LoadedLinearKoopman`).

    Attributes
    ----------
    W_w_ : ndarray (p + 1, dim psi, n)
        ``W(w) = sum_i [1; w]_i W_w_[i]``;  ``W_ = W(0)``.
    """

    _array_attrs = ("W_w_",)
    _base = NonlinearKoopman

    def __init__(self, lift: Any = None, n_delays: int = 0, lam: float = 0.0, normalize: bool = True,
                 chunk_size: int | None = None, rcond: float = 1e-13, n_loads: int | None = None, *,
                 reduce: float | int | None = None, divergence_factor: float | None = 10.0) -> None:
        super().__init__(lift, n_delays, lam, normalize, chunk_size, rcond, reduce=reduce,
                         divergence_factor=divergence_factor)
        self._init_loads(n_loads)

    @property
    def n_basis_(self) -> int:
        """``dim gamma = dim psi (p + 1)`` (5.13)."""
        return self.lift_.n_features * (self.n_loads_ + 1)

    def _array_shapes(self) -> dict[str, tuple]:
        return {"W_w_": ((self._file_loads() + 1, self.lift_.n_features, self.n_outputs_), "float", False)}

    def _after_load(self) -> None:
        super()._after_load()
        self.W_ = self.W_w_[0]

    def _accumulate(self, pairs: SnapshotPairs, chunk: int) -> GramAccumulator:
        """Target ``y+`` on the regressor ``gamma(x, u, w) = load_lift(psi(x, u), w)`` (5.13-5.16)."""
        n, Np = self.n_outputs_, self.lift_.n_features
        return accumulate_pairs(pairs, lambda x, u, w: load_lift(self._psi(x, u), w), lambda xn, u, w: xn[:, :n],
                                Np * (pairs.w.shape[1] + 1), n, chunk)

    def _fit_pairs(self, pairs: SnapshotPairs) -> None:
        p = self._pair_loads(pairs)
        Np = self.lift_.n_features
        coef, _, _ = self._regress(pairs, Np * (p + 1))
        self.W_w_ = np.stack([coef[i * Np:(i + 1) * Np] for i in range(p + 1)])
        self.W_ = self.W_w_[0]
        self.state_dim_ = self.n_state_vars_

    def _fill(self, out: NonlinearKoopman, wt: np.ndarray) -> None:
        out.W_ = np.tensordot(wt, self.W_w_, axes=1)
        out.state_dim_ = self.n_state_vars_

    def _response(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Psi = self._psi(x, u)
        M = np.einsum("kj,ijn->kni", Psi, self.W_w_)
        return M, np.zeros((x.shape[0], self.n_outputs_))

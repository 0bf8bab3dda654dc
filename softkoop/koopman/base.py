"""Shared machinery of the Koopman realizations: fitting from trajectories, the PCA reduction of the
snapshot state, histories, divergence checks and model files (on :class:`softkoop._model.DynamicalModel`)."""
from __future__ import annotations

import logging
from typing import Any, Sequence

import numpy as np

from .._model import DynamicalModel, FileHeader, ModelFileError, _range_bounds, file_array, load_model
from .._validation import as_matrix, as_vector, check_int, check_positive
from .lifting import Monomials, chunk_rows, lift_from_dict
from .reduction import ProjectedLift, pca_projection
from .regression import GramAccumulator, solve_normal
from ..data.snapshots import SnapshotPairs, embed, snapshot_pairs, state_dim, state_names
from ..data.trajectory import Trajectory

__all__ = ["KoopmanModel", "load_model", "ModelFileError", "LiftedOverflowError"]

log = logging.getLogger(__name__)

# Gram entries are sums of K products of two lifted values: refuse data whose bound exceeds this.
_GRAM_LIMIT = np.finfo(float).max / 1e6


class LiftedOverflowError(ValueError):
    """Training data whose lifted values would overflow the regression's Gram matrix."""


class KoopmanModel(DynamicalModel):
    """Base class of the four realizations; see :class:`softkoop.LinearKoopman` for the parameters.

    Subclasses define ``_lift_vars`` (how many variables the lift takes), ``_lift_data`` (those
    variables on the training pairs), ``_accumulate`` (the realization hook: the normal equations of
    their regression), ``_fit_pairs`` (the solve through :meth:`_regress`, and the fitted arrays),
    ``simulate`` and ``_array_shapes`` (the shapes of their fitted arrays, for model files).

    Parameters common to every realization: ``lift``, ``n_delays``, ``lam``, ``normalize``,
    ``chunk_size``, ``rcond`` (see :class:`~softkoop.LinearKoopman`) and

    reduce : float in (0, 1), int or None, default None
        PCA of the snapshot state before lifting: the features beyond the identity are built on the
        principal coordinates ``r = (x - reduce_center_) @ reduce_basis_`` of ``x`` (columns scaled
        to [-1, 1] first) that keep this fraction of the variance (a float, e.g. 0.99) or this many
        of them (an int); ``x`` itself stays the first features, so ``y = [I 0] z`` is exact.
        Inputs lifted by the nonlinear realizations pass through unchanged.
    divergence_factor : float or None, default 10
        A rollout whose output leaves the training output range widened to ``divergence_factor``
        times its span (about the range's centre) is cut there (rows ``inf``, a WARNING naming the
        step; :meth:`divergence_step` finds it), and ``simulate`` refuses inputs beyond the same
        multiple of the training input range (:class:`~softkoop._model.ExtrapolationError`).
        ``None``: only non-finite values count, and any input is accepted.
    """

    _array_attrs: tuple[str, ...] = ()
    _input_products = False  # regressors with lifted-state x input products (bilinear)

    def __init__(self, lift: Any = None, n_delays: int = 0, lam: float = 0.0, normalize: bool = True,
                 chunk_size: int | None = None, rcond: float = 1e-13, *, reduce: float | int | None = None,
                 divergence_factor: float | None = 10.0) -> None:
        self.lift = lift
        self.normalize = normalize
        self.n_delays = n_delays
        self.lam = lam
        self.chunk_size = chunk_size
        self.rcond = rcond
        self.reduce = reduce
        self.divergence_factor = divergence_factor

    @property
    def Ts(self) -> float:
        """Sampling period in s: a read-only alias of ``Ts_`` kept for 0.2 callers (new code reads
        ``Ts_``). Unfitted: ``AttributeError``, so ``getattr(model, "Ts", None)`` still gives None."""
        try:
            return self.Ts_
        except AttributeError:
            raise AttributeError(f"{type(self).__name__}: Ts is learned by fit(...); call fit first") from None

    # -- fitting ------------------------------------------------------------------------------
    def fit(self, data: Trajectory | Sequence[Trajectory]) -> "KoopmanModel":
        """Identify the model from one trajectory or a list of them (all with the same Ts).

        Returns
        -------
        self
        """
        check_int("n_delays", self.n_delays, 0)
        return self.fit_pairs(snapshot_pairs(data, self.n_delays))

    def fit_pairs(self, pairs: SnapshotPairs) -> "KoopmanModel":
        """Identify the model from prepared snapshot pairs."""
        if self.chunk_size is not None:
            check_int("chunk_size", self.chunk_size, 1)
        check_positive("lam", self.lam, strict=False)
        if self.divergence_factor is not None:
            check_positive("divergence_factor", self.divergence_factor)
        if pairs.n_delays != self.n_delays:
            raise ValueError(f"pairs: expected snapshots with n_delays={self.n_delays}, "
                             f"received n_delays={pairs.n_delays}")
        self.Ts_ = pairs.Ts
        self.n_outputs_ = n = pairs.n_outputs
        self.n_inputs_ = pairs.n_inputs
        self.n_snapshots_ = len(pairs)
        self.n_state_vars_ = state_dim(self.n_outputs_, self.n_inputs_, self.n_delays)
        V = self._lift_data(pairs)
        self._check_scale("data", V, len(pairs))
        self._record_range(np.vstack([pairs.x[:, :n], pairs.x_next[-1:, :n]]), pairs.u)
        self.lift_ = self._bind_lift(V)
        gain = max(1.0, float(np.max(np.abs(pairs.u)))) ** 2 if self._input_products and pairs.u.size else 1.0
        self._check_scale("lifted data", self.lift_(V[self._extreme_rows(V)]), len(pairs), gain)
        self._fit_pairs(pairs)
        for a in self._array_attrs:  # one memory layout, so a reloaded model computes bit for bit the same
            if isinstance(getattr(self, a, None), np.ndarray):
                setattr(self, a, np.ascontiguousarray(getattr(self, a)))
        return self

    def _bind_lift(self, V: np.ndarray) -> Any:
        """The lift bound to the training variables ``V``, through the PCA projection if ``reduce``."""
        lift = Monomials(2) if self.lift is None else self.lift
        names = self._var_names()
        self.reduce_center_ = self.reduce_basis_ = self.reduce_explained_ = None
        if self.reduce is None:
            return lift.bind(V.shape[1], names, data=V if self.normalize else None)
        nx = self.n_state_vars_
        center, P, frac = pca_projection(V[:, :nx], self.reduce, pass_through=V.shape[1] - nx)
        r = P.shape[1] - (V.shape[1] - nx)
        self.reduce_center_, self.reduce_basis_, self.reduce_explained_ = center[:nx], P[:nx, :r], frac
        R = (V - center) @ P
        red_names = [f"pc{i + 1}" for i in range(r)] + names[nx:]
        log.info("%s.fit: PCA keeps %d of %d snapshot-state coordinates (%.4g of the scaled variance)",
                 type(self).__name__, r, nx, frac)
        return ProjectedLift(lift.bind(R.shape[1], red_names, data=R if self.normalize else None), center, P)

    @staticmethod
    def _extreme_rows(V: np.ndarray) -> np.ndarray:
        """Rows holding each column's largest magnitude (where monomials take their largest values)."""
        return np.unique(np.abs(V).argmax(axis=0))

    def _check_scale(self, what: str, V: np.ndarray, K: int, gain: float = 1.0) -> None:
        """Refuse (before any linear algebra) values whose Gram entries, ``K max|v|^2`` (times the
        largest input squared for bilinear regressors), would overflow."""
        with np.errstate(over="ignore", invalid="ignore"):
            big = float(np.max(np.abs(V))) if V.size else 0.0
            bound = big * big * max(K, 1) * gain
        if not np.isfinite(bound) or bound > _GRAM_LIMIT:
            raise LiftedOverflowError(
                f"{what}: expected values whose regression sums stay finite (K max|v|^2 <= {_GRAM_LIMIT:.3g}), "
                f"received max|v| = {big:.4g} over K = {K} pairs; rescale the data (e.g. to SI units) "
                "or lower the degree of the lift")

    def _var_names(self) -> list[str]:
        return state_names(self.n_outputs_, self.n_inputs_, self.n_delays)

    @property
    def reduced_(self) -> bool:
        """Whether the nonlinear features are built on PCA coordinates (``reduce`` was set)."""
        return getattr(self, "reduce_basis_", None) is not None

    def _accumulate(self, pairs: SnapshotPairs, chunk: int) -> GramAccumulator:  # pragma: no cover - abstract
        """The realization hook: the normal equations of this realization's regression (its regressor
        and target on ``pairs``), accumulated ``chunk`` pairs at a time. Every realization implements
        it; :meth:`_regress` calls it (on every worker's files in a distributed fit) and solves."""
        raise NotImplementedError

    def _regress(self, pairs: SnapshotPairs, n_feat: int) -> tuple[np.ndarray, GramAccumulator, np.ndarray]:
        """Least squares of the realization's target on its regressor (``n_feat`` columns, which set
        the default chunk size) through the :meth:`_accumulate` hook. Pairs held elsewhere (the sharded
        pairs of :func:`softkoop.koopman.distributed.fit`) run the hook where their data live and merge
        the parts (their ``accumulate(hook, chunk)``)."""
        chunk = self.chunk_size or chunk_rows(n_feat)
        remote = getattr(pairs, "accumulate", None)
        acc = remote(self._accumulate, chunk) if remote is not None else self._accumulate(pairs, chunk)
        coef, info = solve_normal(acc, lam=self.lam, rcond=self.rcond)
        dropped = info.dropped
        self.n_dropped_ = int(dropped.sum())
        self.rank_, self.null_dim_ = info.rank, info.null_dim
        self.lasso_gap_ = info.lasso_gap  # relative duality gap of the LASSO (None for least squares)
        if info.null_dim:
            log.warning("%s.fit: rank-deficient regression, rank %d with a null space of dimension %d "
                        "(the minimum-norm solution is used; consider reduce= or fewer basis functions)",
                        type(self).__name__, info.rank, info.null_dim)
        if not np.all(np.isfinite(coef)):
            raise FloatingPointError("fit: the regression produced non-finite coefficients; "
                                     "scale the data or lower the degree of the lift")
        return coef, acc, dropped

    # -- histories ----------------------------------------------------------------------------
    def initial_state(self, y0: Any, history: tuple[Any, Any] | None = None) -> np.ndarray:
        """The snapshot state x[0] from ``y0`` and, with delays, the past ``(y_past, u_past)``.

        Parameters
        ----------
        y0 : array_like, shape (n,)
        history : tuple (y_past (h, n), u_past (h, m)), oldest row first
            Required when ``n_delays = d > 0``: at least the d outputs before ``y0`` and the d
            inputs applied before it (the last d rows are used). Never zero-filled silently.
        """
        self._check_fitted()
        d = self.n_delays
        y0 = as_vector("y0", y0, self.n_outputs_)
        if d == 0:
            return y0.copy()
        y_past, u_past = self._history_arrays(history, d)
        return embed(np.vstack([y_past, y0]), u_past, d)

    def _check_inputs(self, u: Any) -> np.ndarray:
        if np.iscomplexobj(u):
            raise TypeError("u: expected real inputs, received a complex array")
        u = as_matrix("u", u, cols=self.n_inputs_)
        self._check_input_range(u)
        return u

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Output bounds of the divergence check (infinite when ``divergence_factor`` is None)."""
        rng = getattr(self, "y_range_", None)
        if self.divergence_factor is None or rng is None:
            return np.full(self.n_outputs_, -np.inf), np.full(self.n_outputs_, np.inf)
        return _range_bounds(rng, self.divergence_factor)

    # -- model files (npz + JSON, never pickle; see softkoop._model) ----------------------------
    def _config(self) -> dict:
        return {"n_delays": self.n_delays, "lam": self.lam, "normalize": self.normalize,
                "chunk_size": self.chunk_size, "rcond": self.rcond, "reduce": self.reduce,
                "divergence_factor": self.divergence_factor}

    _file_scalars: tuple[str, ...] = ("n_snapshots_", "n_dropped_", "rank_", "null_dim_")

    def _file_state(self) -> tuple[dict, dict, dict]:
        fitted = {**{k: getattr(self, k, None) for k in self._file_scalars}, "lift_": self.lift_.to_dict(),
                  "lift_arg": None if self.lift is None else self.lift.to_dict()}
        arrays = {a: getattr(self, a) for a in self._array_attrs}
        return self._config(), fitted, arrays

    def _array_shapes(self) -> dict[str, tuple]:  # pragma: no cover - abstract
        """``name -> (shape, dtype, optional)`` of the fitted arrays, with the lift already loaded."""
        raise NotImplementedError

    @classmethod
    def _from_file(cls, header: FileHeader, arrays: dict) -> "KoopmanModel":
        fitted = header.fitted
        arg = fitted.get("lift_arg")
        model = cls(lift=None if arg is None else lift_from_dict(arg), **header.config)
        model.Ts_, model.n_outputs_, model.n_inputs_ = header.Ts, header.n_outputs, header.n_inputs
        model.n_state_vars_ = state_dim(header.n_outputs, header.n_inputs, header.n_delays)
        for k in cls._file_scalars:
            v = fitted[k]
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
                raise ModelFileError(f"{k}: expected an integer >= 0, received {v!r}")
            setattr(model, k, v)
        model.lift_ = lift_from_dict(fitted["lift_"])
        if model.lift_.n_vars != model._lift_vars():
            raise ModelFileError(f"lift_: expected a lift of {model._lift_vars()} variables (n={header.n_outputs}, "
                                 f"m={header.n_inputs}, n_delays={header.n_delays}), received {model.lift_.n_vars}")
        reduced = isinstance(model.lift_, ProjectedLift)
        if reduced != (model.reduce is not None):
            raise ModelFileError(f"lift_: expected {'a' if model.reduce is not None else 'no'} PCA projection "
                                 f"with reduce={model.reduce!r}, received lift type {type(model.lift_).__name__}")
        model.reduce_center_ = model.reduce_basis_ = model.reduce_explained_ = None
        if reduced:
            nx = model.n_state_vars_
            model.reduce_center_ = model.lift_.center[:nx]
            model.reduce_basis_ = model.lift_.P[:nx, :model.lift_.n_reduced - (model._lift_vars() - nx)]
        for name, (shape, dtype, optional) in model._array_shapes().items():
            setattr(model, name, file_array(arrays, name, shape, dtype=dtype, optional=optional))
        model._after_load()
        return model

"""Nonlinear realizations: discrete (Algorithm 3, 3.36-3.40) and continuous (Algorithm 4, 3.41-3.47).

Both lift the output *and* the input, ``psi(x, u)``, with the identity coordinates of ``x`` first
(3.37-3.38); e.g. ``Monomials(rho)`` over ``n_x + m`` variables gives (n + m + rho)!/((n + m)! rho!)
basis functions (Table 3.1). They advance the output itself, so no projection is needed.
"""
from __future__ import annotations

import logging
from typing import Any

import numpy as np
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from .._model import ModelFileError
from .._validation import as_vector
from ..data.snapshots import SnapshotPairs, shift_state, state_names
from .base import KoopmanModel
from .regression import GramAccumulator, accumulate_pairs

__all__ = ["NonlinearKoopman", "ContinuousKoopman", "LogarithmError", "generator"]

log = logging.getLogger(__name__)


class LogarithmError(ValueError):
    """The Koopman matrix has no real principal logarithm (eigenvalues on the closed negative real axis)."""


class _OutputInputLift(KoopmanModel):
    def _lift_vars(self) -> int:
        return self.n_state_vars_ + self.n_inputs_

    def _var_names(self) -> list[str]:
        return state_names(self.n_outputs_, self.n_inputs_, self.n_delays) + \
            [f"u{j + 1}" for j in range(self.n_inputs_)]

    def _after_load(self) -> None:
        self.state_dim_ = self.n_state_vars_

    def _array_shapes(self) -> dict[str, tuple]:
        Np, n = self.lift_.n_features, self.n_outputs_
        return {"W_": ((Np, n), "float", False)}

    def _lift_data(self, pairs: SnapshotPairs) -> np.ndarray:
        return np.hstack([pairs.x, pairs.u])

    @property
    def n_basis_(self) -> int:
        """``dim psi`` (Table 3.1)."""
        return self.lift_.n_features

    def _psi(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.lift_(np.concatenate([x, u], axis=-1))


class NonlinearKoopman(_OutputInputLift):
    """Discrete nonlinear realization ``y+ = T(x, u) = W^T psi(x, u)`` (3.40).

    Parameters
    ----------
    lift : lift, optional
        Basis psi over ``[x; u]`` (default ``Monomials(2)``).
    n_delays, lam, normalize, chunk_size, rcond
        As :class:`LinearKoopman`.

    Attributes
    ----------
    W_ : ndarray, shape (dim psi, n)
        The first n columns of the Koopman matrix: ``y+ = psi(x, u) @ W_``.
    """

    _array_attrs = ("W_",)

    def _accumulate(self, pairs: SnapshotPairs, chunk: int) -> GramAccumulator:
        """Target ``y+`` (the first n columns of ``x_next``) on the regressor ``psi(x, u)``."""
        n = self.n_outputs_
        return accumulate_pairs(pairs, lambda x, u, w: self._psi(x, u), lambda xn, u, w: xn[:, :n],
                                self.lift_.n_features, n, chunk)

    def _fit_pairs(self, pairs: SnapshotPairs) -> None:
        self.W_, _, _ = self._regress(pairs, self.lift_.n_features)
        self.state_dim_ = self.n_state_vars_

    def step_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Advance the snapshot state one step (the delay shift included)."""
        y_next = self._psi(x, u) @ self.W_
        return shift_state(x, y_next, u, self.n_outputs_, self.n_inputs_, self.n_delays)

    def casadi_step(self):
        """A ``casadi.Function`` ``(x (n_x,), u (m,)) -> x+ (n_x,)``."""
        import casadi as ca

        self._check_fitted()
        nx, m, n, d = self.n_state_vars_, self.n_inputs_, self.n_outputs_, self.n_delays
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", m)
        y_next = ca.mtimes(ca.DM(self.W_.T), self.lift_.symbolic(ca.vertcat(x, u)))
        if d == 0:
            xn = y_next
        else:
            xn = ca.vertcat(y_next, x[: n * d], u, x[n * (d + 1): n * (d + 1) + m * (d - 1)])
        return ca.Function("koopman_step", [x, u], [xn], ["x", "u"], ["x_next"])

    def simulate(self, y0: Any, u: Any, history: tuple[Any, Any] | None = None) -> np.ndarray:
        """Simulate from ``y0`` under ``u (T, m)``; returns ``y (T + 1, n)`` (row 0 is y0).

        Divergence (non-finite, or outside ``divergence_factor`` times the training output range)
        cuts the rollout at that step: rows from there are ``inf``, a WARNING names the step.
        """
        x = self.initial_state(y0, history)
        u = self._check_inputs(u)
        n = self.n_outputs_
        lo, hi = self._bounds()
        Y = np.full((u.shape[0] + 1, n), np.inf)
        Y[0] = x[:n]
        with np.errstate(over="ignore", invalid="ignore"):
            for k in range(u.shape[0]):
                x = self.step_state(x, u[k])
                y = x[:n]
                Y[k + 1] = y
                if not (np.isfinite(y).all() and (y >= lo).all() and (y <= hi).all()):
                    break
        return self._mark_divergence(Y)


class ContinuousKoopman(_OutputInputLift):
    """Continuous nonlinear realization ``ydot = F(y, u)`` from the Koopman generator (Algorithm 4).

    The Koopman matrix K over ``psi(y, u)`` (inputs held constant across a step) gives the
    generator ``G = log(K) / Ts`` (3.44) with the principal matrix logarithm, and the vector field
    is the pointwise least-squares solution of ``dpsi/dy F = G^T psi`` (3.45-3.47).

    Parameters
    ----------
    lift : lift, optional
        Basis psi over ``[y; u]`` (default ``Monomials(2)``).
    vector_field : {"lstsq", "output"}, default "lstsq"
        ``"lstsq"`` solves (3.47) with the Jacobian of every basis function; ``"output"`` reads F off
        the identity rows, ``F = (G^T psi)[:n]``.
    lam, normalize, chunk_size, rcond
        As :class:`LinearKoopman`. Delays are not defined for a continuous model.

    Attributes
    ----------
    K_ : ndarray (N', N')
        Koopman matrix over the basis functions kept, ``psi(b, u) ~ K_^T psi(a, u)``.
    G_ : ndarray (N', N')
        Generator of (3.44).
    keep_ : ndarray of bool, shape (N,)
        Basis functions kept: one that repeats another on the data (a duplicate column, e.g. a
        constant input times the constant) would give K a zero row and eigenvalue, and no logarithm.

    Raises
    ------
    LogarithmError
        When K has an eigenvalue on the closed negative real axis, so no real principal logarithm
        exists (the thesis's caveat after 3.44): collect more data or change the basis.
    """

    _array_attrs = ("K_", "G_", "keep_")

    def __init__(self, lift: Any = None, vector_field: str = "lstsq", lam: float = 0.0,
                 normalize: bool = True, chunk_size: int | None = None, rcond: float = 1e-13, *,
                 reduce: float | int | None = None, divergence_factor: float | None = 10.0) -> None:
        super().__init__(lift, 0, lam, normalize, chunk_size, rcond, reduce=reduce,
                         divergence_factor=divergence_factor)
        self.vector_field = vector_field

    def _after_load(self) -> None:
        super()._after_load()
        if self.keep_ is None:
            self.keep_ = np.ones(self.lift_.n_features, dtype=bool)
        self._check_loaded()

    def _array_shapes(self) -> dict[str, tuple]:
        N = self.lift_.n_features
        return {"keep_": ((N,), "bool", True), "K_": ((None, None), "float", False),
                "G_": ((None, None), "float", False)}

    def _check_loaded(self) -> None:
        Nk = int(self.keep_.sum())
        for name in ("K_", "G_"):
            if getattr(self, name).shape != (Nk, Nk):
                raise ModelFileError(f"{name}: expected shape ({Nk}, {Nk}) (the basis functions kept), "
                                     f"received {getattr(self, name).shape}")
        if not self.keep_[: self.n_outputs_].all():
            raise ModelFileError("keep_: expected every output's identity feature to be kept")

    def _config(self) -> dict:
        cfg = super()._config()
        cfg.pop("n_delays")
        return {**cfg, "vector_field": self.vector_field}

    def _accumulate(self, pairs: SnapshotPairs, chunk: int) -> GramAccumulator:
        """Target ``psi(x_next, u)`` on the regressor ``psi(x, u)`` (the discrete Koopman matrix whose
        logarithm gives the generator)."""
        N = self.lift_.n_features
        return accumulate_pairs(pairs, lambda x, u, w: self._psi(x, u), lambda xn, u, w: self._psi(xn, u),
                                N, N, chunk)

    def _fit_pairs(self, pairs: SnapshotPairs) -> None:
        if self.vector_field not in ("lstsq", "output"):
            raise ValueError(f"vector_field: expected 'lstsq' or 'output', received {self.vector_field!r}")
        N, n = self.lift_.n_features, self.n_outputs_
        K, _, dropped = self._regress(pairs, N)
        if dropped[:n].any():
            raise ValueError(f"data: expected every output to vary independently, received outputs "
                             f"{np.flatnonzero(dropped[:n]).tolist()} constant or repeating another")
        self.keep_ = ~dropped
        self.K_ = K[np.ix_(self.keep_, self.keep_)]
        self.G_ = generator(self.K_, self.Ts_)
        self.state_dim_ = self.n_state_vars_

    def vector_field_at(self, y: Any, u: Any) -> np.ndarray:
        """``F(y, u)``, shape (n,)."""
        self._check_fitted()
        y, u = as_vector("y", y, self.n_outputs_), as_vector("u", u, self.n_inputs_)
        return self._field(y, u)

    def _field(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``F(y, u)`` without argument checks; ``inf`` where the model has overflowed."""
        v = np.concatenate([y, u])
        n = self.n_outputs_
        if not np.all(np.isfinite(v)):
            return np.full(n, np.inf)
        with np.errstate(over="ignore", invalid="ignore"):
            rhs = self.G_.T @ self.lift_(v)[self.keep_]
            if self.vector_field == "output":
                return rhs[:n]
            J = self.lift_.jacobian(v)[self.keep_, :n]
        if not (np.all(np.isfinite(rhs)) and np.all(np.isfinite(J))):
            return np.full(n, np.inf)
        return np.linalg.lstsq(J, rhs, rcond=None)[0]

    def casadi_vector_field(self):
        """A ``casadi.Function`` ``(y (n,), u (m,)) -> ydot (n,)``."""
        import casadi as ca

        self._check_fitted()
        n, m = self.n_outputs_, self.n_inputs_
        y, u = ca.SX.sym("y", n), ca.SX.sym("u", m)
        v = ca.vertcat(y, u)
        psi = self.lift_.symbolic(v)[np.flatnonzero(self.keep_).tolist()]
        rhs = ca.mtimes(ca.DM(self.G_.T), psi)
        if self.vector_field == "output":
            f = rhs[:n]
        else:
            J = ca.jacobian(psi, y)
            f = ca.solve(ca.mtimes(J.T, J), ca.mtimes(J.T, rhs))
        return ca.Function("koopman_vector_field", [y, u], [f], ["y", "u"], ["ydot"])

    def step_state(self, y: np.ndarray, u: np.ndarray, rtol: float = 1e-6, atol: float = 1e-9) -> np.ndarray:
        """Integrate ``F`` over one period Ts with u held (RK45, the given tolerances)."""
        with np.errstate(over="ignore", invalid="ignore"):
            sol = solve_ivp(lambda t, yy: self._field(yy, u), (0.0, self.Ts_), y, rtol=rtol, atol=atol)
        if not sol.success:
            raise FloatingPointError(f"step_state: integration failed: {sol.message}")
        if not np.all(np.isfinite(sol.y[:, -1])):
            raise FloatingPointError("step_state: the state overflowed to inf or NaN")
        return sol.y[:, -1]

    def simulate(self, y0: Any, u: Any, history: None = None) -> np.ndarray:
        """Simulate from ``y0`` under ``u (T, m)`` held for Ts each; returns ``y (T + 1, n)``."""
        y = self.initial_state(y0, history)
        u = self._check_inputs(u)
        lo, hi = self._bounds()
        Y = np.full((u.shape[0] + 1, self.n_outputs_), np.inf)
        Y[0] = y
        for k in range(u.shape[0]):
            try:
                y = self.step_state(y, u[k])
            except FloatingPointError as exc:
                log.debug("ContinuousKoopman: integration stopped at step %d: %s", k + 1, exc)
                break
            Y[k + 1] = y
            if not (np.isfinite(y).all() and (y >= lo).all() and (y <= hi).all()):
                break
        return self._mark_divergence(Y)


def generator(K: np.ndarray, Ts: float) -> np.ndarray:
    """Principal logarithm ``log(K) / Ts`` (3.44), or :class:`LogarithmError` where none is real."""
    ev = np.linalg.eigvals(K)
    tol = 1e-9 * max(1.0, np.abs(ev).max())
    bad = ev[(np.abs(ev.imag) <= tol) & (ev.real <= tol)]
    if bad.size:
        raise LogarithmError(
            f"K: expected no eigenvalue on the closed negative real axis for a real principal logarithm "
            f"(3.44), received {bad.size} such eigenvalue(s), e.g. {bad.real.min():.3g}; "
            "collect more data or use a smaller basis")
    L = sla.logm(K)
    if np.iscomplexobj(L):
        if np.abs(L.imag).max() > 1e-8 * max(1.0, np.abs(L.real).max()):
            raise LogarithmError("K: the principal logarithm came out complex; the Koopman matrix is "
                                 "too ill-conditioned for a continuous realization")
        L = L.real
    return L / Ts

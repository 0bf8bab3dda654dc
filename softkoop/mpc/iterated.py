"""Iterated K-BMPC: the bilinear MPC problem solved by successive condensed QPs (thesis Sec. 6.2.1).

K-BMPC (4.8-4.10) freezes the bilinear term at the current lifted state for the whole horizon, a
convexification that is not the optimum of the bilinear MPC problem. :class:`IteratedKBMPC`
re-linearizes along the previous plan's predicted lifted states ``z_bar[0..Nh]`` and re-solves the
condensed QP, up to ``max_iter`` times per step or until the plan changes by less than ``tol``
(max-norm, input units):

* ``linearization="newton"`` (default): Gauss-Newton on the exact bilinear dynamics. The deviation
  from the nominal rollout obeys ``dz[i+1] = (A + sum_j H_j u_bar_j[i]) dz[i] + (B + [H_1 z_bar[i]
  ... H_m z_bar[i]]) du[i]``; the QP in ``U`` has the time-varying Markov parameters of
  :func:`~softkoop.mpc.condensed.ltv_prediction` and ``y_free = Y_bar - Gamma U_bar``. A step that
  does not lower the exact cost is halved (up to ``max_backtrack`` times), so the cost decreases
  monotonically and a converged plan satisfies the first-order conditions of the bilinear problem
  (a local optimum; compare with an NLP solve of the same problem, e.g. :class:`~softkoop.mpc.KNMPC`
  on the lifted bilinear step).
* ``linearization="frozen"``: the time-varying input matrices ``B + sum_j H_j z_bar[i]`` with ``A``
  unchanged (the issue's fixed-point form; one iteration from the held input is close to K-BMPC).

With ``relift=True`` the nominal rollout re-lifts every predicted state, ``z[i+1] = g(C_x (A z[i] +
B u[i] + ...))``, and the Newton linearization uses the lift's Jacobian; a bilinear model whose
lifted propagation is unstable can then still be used. The first iterate of a step is the previous
plan shifted by one step (the warm start), and the DAQP workspace is reused across iterations and
steps.

A step that ends at the iteration cap before the convergence test holds returns
``SolveStatus.NOT_CONVERGED`` (a valid plan, applied as is); every result carries the number of QPs
it used (``MPCResult.iterations``). :mod:`softkoop.mpc.nlp_gap` compares its plans with the
bilinear NLP.
"""
from __future__ import annotations

import logging
import time
import warnings
from typing import Any

import numpy as np

from .._validation import check_int, check_positive
from .condensed import ltv_prediction
from .cost import MPCWeights, reference_window
from .kbmpc import KBMPC
from .result import MPCResult, SolveStatus, UnstableModelWarning

__all__ = ["IteratedKBMPC"]

log = logging.getLogger(__name__)


class IteratedKBMPC(KBMPC):
    """Bilinear Koopman MPC by successive linearization (see the module docstring).

    Parameters
    ----------
    model : BilinearKoopman-like
        As :class:`KBMPC`; with ``relift=True`` also ``lift_`` with ``jacobian`` and ``n_state_vars_``.
    horizon, weights, output_selection, u_bounds, solver_settings
        As :class:`KBMPC` (polyhedral ``constraints`` are not supported).
    max_iter : int, default 5
        QP solves per step (>= 1).
    tol : float, default 1e-6
        Stop when the plan changes by less than this (max-norm, input units); the Newton form also
        stops when an iteration lowers the exact cost by less than 1e-12 relative.
    linearization : {"newton", "frozen"}
    relift : bool, optional
        Re-lift the predicted states (needs the model's lift with ``jacobian``). Default: on when
        the lifted model is unstable (spectral radius of ``A`` above 1, where the lifted
        predictions diverge; logged), off otherwise; ``relift=False`` on such a model warns
        (:class:`~softkoop.mpc.UnstableModelWarning`).
    max_backtrack : int, default 4
        Step halvings when a Newton step raises the exact cost (0: full steps only).

    Attributes
    ----------
    iterations_ : list of int
        QP solves used at each step.
    costs_ : list of list of float
        Exact bilinear cost after each iteration of each step.
    """

    def __init__(self, model: Any, horizon: int, weights: MPCWeights = MPCWeights(), *,
                 output_selection: Any = None, u_bounds: Any = None, solver_settings: dict | None = None,
                 max_iter: int = 5, tol: float = 1e-6, linearization: str = "newton", relift: bool | None = None,
                 max_backtrack: int = 4, Ts: float | None = None) -> None:
        self._configure(max_iter, tol, linearization, relift, max_backtrack, model)
        super().__init__(model, horizon, weights, output_selection=output_selection, u_bounds=u_bounds,
                         solver_settings=solver_settings, Ts=Ts)

    @classmethod
    def from_matrices(cls, A: Any, B: Any, C: Any, horizon: int, weights: MPCWeights = MPCWeights(), *,
                      H: Any = None, max_iter: int = 5, tol: float = 1e-6, linearization: str = "newton",
                      max_backtrack: int = 4, **kw: Any) -> "IteratedKBMPC":
        """Build from ``A (N, N)``, ``B (N, m)``, ``C (n, N)``, ``H (m, N, N)``; :meth:`step` then takes
        the lifted state ``z`` unless ``lift`` is given (no re-lifting)."""
        if kw.get("constraints") is not None:
            raise ValueError("constraints: IteratedKBMPC supports input bounds only, received constraints")
        obj = super().from_matrices.__func__(cls, A, B, C, horizon, weights, H=H, **kw)
        obj._configure(max_iter, tol, linearization, False, max_backtrack, None)
        return obj

    def _configure(self, max_iter, tol, linearization, relift, max_backtrack, model) -> None:
        self.max_iter = check_int("max_iter", max_iter, 1)
        self.tol = check_positive("tol", tol)
        if linearization not in ("newton", "frozen"):
            raise ValueError(f"linearization: expected 'newton' or 'frozen', received {linearization!r}")
        self.linearization = linearization
        self.max_backtrack = check_int("max_backtrack", max_backtrack, 0)
        self._relift_request = relift if relift is None else bool(relift)
        self._relift_model = model
        self.relift, self._relift_fn = False, None
        if relift:
            self._enable_relift(model)
        self.iterations_: list[int] = []
        self.costs_: list[list[float]] = []

    @staticmethod
    def _can_relift(model: Any) -> bool:
        return hasattr(getattr(model, "lift_", None), "jacobian") and hasattr(model, "n_state_vars_")

    def _enable_relift(self, model: Any) -> None:
        if not self._can_relift(model):
            raise ValueError("relift: expected a model with a bound lift_ offering jacobian(x), received "
                             f"{type(model).__name__} without one")
        self.relift, self._relift_fn, self._n_x = True, model.lift_, int(model.n_state_vars_)

    def _on_unstable(self) -> None:
        request, model = getattr(self, "_relift_request", False), getattr(self, "_relift_model", None)
        if request is None and self._can_relift(model):
            self._enable_relift(model)
            log.info("IteratedKBMPC: the lifted model is unstable (spectral radius of A = %.4g > 1); re-lifting "
                     "the predictions (relift=True)", self.spectral_radius_)
        elif not getattr(self, "relift", False):   # re-lifted predictions do not propagate the unstable lifted state
            warnings.warn(f"IteratedKBMPC: the bilinear model's lifted rollout is unstable (spectral radius of A = "
                          f"{self.spectral_radius_:.4g} > 1); its lifted predictions diverge; re-lift them: "
                          f"IteratedKBMPC(model, relift=True) on a model with a lift", UnstableModelWarning,
                          stacklevel=6)

    # -- the nominal rollout and its linearization ------------------------------------------------
    def _rollout(self, z0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, list, list]:
        """Predicted lifted states (Nh + 1, N) of plan ``U (Nh, m)`` and the LTV matrices along it.

        When the rollout stops being finite (a lifted propagation that diverges), the remaining rows
        are ``inf`` and the remaining matrices are frozen at the last finite state."""
        Nh = self.horizon
        Z = np.full((Nh + 1, z0.size), np.inf)
        Z[0] = z0
        A_seq, B_seq = [], []
        Hb = self._Hbil
        zi, ok = z0, True
        for i in range(Nh):
            Fu = self.B + (Hb @ zi).T                            # B + [H_1 z ... H_m z]
            Fz = self.A + np.tensordot(U[i], Hb, axes=1) if (self.linearization == "newton" and ok) else self.A
            if ok:
                with np.errstate(over="ignore", invalid="ignore"):
                    z = self.A @ zi + Fu @ U[i]
                if self._relift_fn is not None and np.all(np.isfinite(z)):
                    x = z[:self._n_x]
                    z = np.asarray(self._relift_fn(x), dtype=float)
                    if self.linearization == "newton":
                        J = np.asarray(self._relift_fn.jacobian(x), dtype=float)   # (N, n_x)
                        Fz, Fu = J @ Fz[:self._n_x], J @ Fu[:self._n_x]
                ok = bool(np.all(np.isfinite(z)) and np.all(np.isfinite(Fz)) and np.all(np.isfinite(Fu)))
                if ok:
                    Z[i + 1] = zi = z
                else:
                    Fu, Fz = self.B + (Hb @ zi).T, self.A
            A_seq.append(Fz)
            B_seq.append(Fu)
        return Z, A_seq, B_seq

    def _exact_cost(self, Z: np.ndarray, U: np.ndarray, r: np.ndarray) -> float:
        if not np.all(np.isfinite(Z)):
            return float("inf")
        Yr = (Z[1:] @ self.Cr.T).ravel()
        return self.qp.cost(U.ravel(), Yr, r, self._u_prev)

    def _solve_qp(self, z0: np.ndarray, U: np.ndarray, Z: np.ndarray, A_seq: list, B_seq: list,
                  r: np.ndarray) -> np.ndarray | None:
        Phi, Gamma = ltv_prediction(A_seq, B_seq, self.Cr)
        if self.linearization == "newton" and np.all(np.isfinite(Z)):
            y_free = (Z[1:] @ self.Cr.T).ravel() - Gamma @ U.ravel()
        else:
            y_free = Phi @ z0
        GtQ2 = Gamma.T @ (2.0 * self.qp.Qbar)
        H = self.qp.hessian(GtQ2, Gamma)
        f = GtQ2 @ (y_free - r)
        if self.qp.has_rate:
            f = f - self.qp.L_prev @ self._u_prev
        if not np.all(np.isfinite(f)) or not np.all(np.isfinite(H)):
            return None
        qp = self.qp
        bu, bl = (qp.hi, qp.lo) if qp.has_box else (np.zeros(0), np.zeros(0))
        out = self._solver.solve(H, f, np.zeros((0, U.size)), bu, bl)
        return None if out[0] is None else np.asarray(out[0]).reshape(self.horizon, self.n_inputs)

    def _clip(self, U: np.ndarray) -> np.ndarray:
        return U if self.u_bounds is None else np.clip(U, self.u_bounds[0], self.u_bounds[1])

    # -- the loop -----------------------------------------------------------------------------
    def step(self, x: Any, reference: Any) -> MPCResult:
        """One step: up to ``max_iter`` re-linearized QPs from the shifted previous plan.

        Parameters and result as :meth:`KBMPC.step`; ``y_pred`` is the exact (nonlinear, re-lifted
        with ``relift=True``) prediction of the returned plan and ``cost`` its exact cost.
        """
        t0 = time.perf_counter()
        z0 = self._z_last = self.lifted_state(x)
        if not np.all(np.isfinite(z0)):
            raise ValueError("x: expected finite values (and a finite lifted state), received NaN or inf")
        r = reference_window(reference, self.horizon, self.n_ref).ravel()
        if self._u_plan is None:
            U = self._clip(np.tile(self._u_prev, (self.horizon, 1)))
        else:
            U = np.vstack([self._u_plan[1:], self._u_plan[-1:]])
        Z, A_seq, B_seq = self._rollout(z0, U)
        J = self._exact_cost(Z, U, r)
        costs, it, status, msg, converged, change = [], 0, SolveStatus.OPTIMAL, "", False, np.inf
        for it in range(1, self.max_iter + 1):
            U_qp = self._solve_qp(z0, U, Z, A_seq, B_seq, r)
            if U_qp is None:
                if it == 1:
                    status, msg = SolveStatus.FALLBACK, "DAQP failed on the first iteration"
                    U = self._fallback_plan(msg)
                    Z, _, _ = self._rollout(z0, U)
                    J = self._exact_cost(Z, U, r)
                    converged = True                             # (FALLBACK, not a cap)
                else:
                    msg = f"DAQP failed at iteration {it}; the previous iterate is used"
                break
            step = U_qp - U
            alpha = 1.0
            for _ in range(self.max_backtrack + 1):
                U_try = self._clip(U + alpha * step)
                Z_try, A_try, B_try = self._rollout(z0, U_try)
                J_try = self._exact_cost(Z_try, U_try, r)
                if self.linearization == "frozen" or J_try <= J:
                    break
                alpha *= 0.5
            if not np.isfinite(J_try) or (self.linearization == "newton" and J_try > J):
                if np.isfinite(J) or it > 1:
                    costs.append(J)
                    if np.isfinite(J_try):
                        converged = True                         # no descent along the QP step: stationary
                    else:                                        # to the line search's resolution
                        msg = f"the QP step of iteration {it} made the prediction diverge; the previous iterate is used"
                    break                                        # keep the current plan
                U, Z, A_seq, B_seq, J = U_try, Z_try, A_try, B_try, J_try  # diverged guess: take the QP plan
                costs.append(J)
                continue
            change = float(np.max(np.abs(U_try - U)))
            stalled = self.linearization == "newton" and J - J_try <= 1e-12 * max(abs(J), 1e-300)
            U, Z, A_seq, B_seq, J = U_try, Z_try, A_try, B_try, J_try
            costs.append(J)
            if change < self.tol or stalled:
                converged = True
                break
        if not converged:
            status = SolveStatus.NOT_CONVERGED
            msg = msg or (f"iteration cap max_iter={self.max_iter} reached; the last iteration changed the plan "
                          f"by {change:.3g} (tol={self.tol:g})")
        self.iterations_.append(it)
        self.costs_.append(costs)
        y_pred = Z @ self.Cr.T
        return self._finish(U, y_pred, float(J), status, t0, msg, iterations=it)

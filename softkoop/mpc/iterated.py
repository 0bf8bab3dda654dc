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
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from .._validation import check_int, check_positive
from .condensed import ltv_prediction
from .cost import MPCWeights, reference_window
from ._history import StateHistory
from .kbmpc import KBMPC
from .protocol import ControllerWrapper
from .result import MPCResult, SolveStatus

__all__ = ["IteratedKBMPC", "bilinear_cost", "bilinear_nlp", "PlanRecorder", "nlp_cost_gaps", "run_with_nlp_gaps"]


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
    relift : bool, default False
        Re-lift the predicted states (needs the model's lift).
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
                 max_iter: int = 5, tol: float = 1e-6, linearization: str = "newton", relift: bool = False,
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
        self.relift = bool(relift)
        self._relift_fn = None
        if self.relift:
            lift = getattr(model, "lift_", None)
            if lift is None or not hasattr(lift, "jacobian"):
                raise ValueError("relift: expected a model with a bound lift_ offering jacobian(x), received "
                                 f"{type(model).__name__} without one")
            self._relift_fn, self._n_x = lift, int(model.n_state_vars_)
        self.iterations_: list[int] = []
        self.costs_: list[list[float]] = []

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
        z0 = self.lifted_state(x)
        if not np.all(np.isfinite(z0)):
            raise ValueError("x: expected finite values (and a finite lifted state), received NaN or inf")
        r = reference_window(reference, self.horizon, self.n_ref).ravel()
        if self._u_plan is None:
            U = self._clip(np.tile(self._u_prev, (self.horizon, 1)))
        else:
            U = np.vstack([self._u_plan[1:], self._u_plan[-1:]])
        Z, A_seq, B_seq = self._rollout(z0, U)
        J = self._exact_cost(Z, U, r)
        costs, it, status, msg = [], 0, SolveStatus.OPTIMAL, ""
        for it in range(1, self.max_iter + 1):
            U_qp = self._solve_qp(z0, U, Z, A_seq, B_seq, r)
            if U_qp is None:
                if it == 1:
                    status, msg = SolveStatus.FALLBACK, "DAQP failed on the first iteration"
                    U = self._fallback_plan(msg)
                    Z, _, _ = self._rollout(z0, U)
                    J = self._exact_cost(Z, U, r)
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
                    break                                        # no descent: keep the current plan
                U, Z, A_seq, B_seq, J = U_try, Z_try, A_try, B_try, J_try  # diverged guess: take the QP plan
                costs.append(J)
                continue
            change = float(np.max(np.abs(U_try - U)))
            stalled = self.linearization == "newton" and J - J_try <= 1e-12 * max(abs(J), 1e-300)
            U, Z, A_seq, B_seq, J = U_try, Z_try, A_try, B_try, J_try
            costs.append(J)
            if change < self.tol or stalled:
                break
        self.iterations_.append(it)
        self.costs_.append(costs)
        y_pred = Z @ self.Cr.T
        return self._finish(U, y_pred, float(J), status, t0, msg)


def bilinear_cost(controller: Any, z0: Any, U: Any, reference: Any, u_prev: Any) -> float:
    """Exact cost of plan ``U (Nh, m)`` under the bilinear model of a K-BMPC-like ``controller``
    (its ``A``, ``B``, bilinear terms, ``Cr`` and weights), from lifted state ``z0 (N,)`` with the
    previous input ``u_prev (m,)``; no re-lifting."""
    U = np.asarray(U, dtype=float).reshape(controller.horizon, controller.n_inputs)
    z = np.asarray(z0, dtype=float)
    Y = []
    for u in U:
        z = controller.A @ z + controller.B @ u + np.tensordot(u, controller._Hbil, axes=1) @ z
        Y.append(controller.Cr @ z)
    r = reference_window(reference, controller.horizon, controller.n_ref).ravel()
    return controller.qp.cost(U.ravel(), np.ravel(Y), r, np.asarray(u_prev, dtype=float))


def bilinear_nlp(controller: Any, **knmpc_kw: Any) -> Any:
    """A :class:`~softkoop.mpc.KNMPC` (CasADi, default IPOPT) solving the exact bilinear MPC problem
    of a K-BMPC-like ``controller``: same model, horizon, weights, tracked outputs and input bounds;
    its ``step`` takes the lifted state ``z0``."""
    import casadi as ca

    from .knmpc import KNMPC

    N, m = controller.B.shape
    z, u = ca.SX.sym("z", N), ca.SX.sym("u", m)
    zn = ca.mtimes(ca.DM(controller.A), z) + ca.mtimes(ca.DM(controller.B), u)
    for j in range(m):
        zn += u[j] * ca.mtimes(ca.DM(controller._Hbil[j]), z)
    F = ca.Function("bilinear_step", [z, u], [zn])
    kw = {"solver": "ipopt", "max_iter": 200, **knmpc_kw}
    return KNMPC.from_function(F, N, controller.horizon, controller.weights, output_selection=controller.Cr,
                               u_bounds=controller.u_bounds, **kw)


class PlanRecorder(ControllerWrapper):
    """Controller wrapper (of ``inner``) that records, at every step, the lifted state, the previous input, the
    reference window and the returned plan (to compare plans with an NLP on the same steps).

    Parameters
    ----------
    controller : KMPC-like
        With ``lifted_state``-compatible ``_lift`` (or none), ``n_delays`` and ``n_inputs``.

    Attributes
    ----------
    records : list of (z0 (N,), u_prev (m,), reference (Nh, n_ref), u_plan (Nh, m))
    """

    def __init__(self, controller: Any) -> None:
        super().__init__(controller)
        self._lift = getattr(controller, "_lift", None)
        self._hist = StateHistory(controller.n_outputs, controller.n_inputs, controller.n_delays)
        self.records: list[tuple] = []

    def reset(self, u_init: Any = None) -> None:
        self.inner.reset(u_init)
        u0 = np.zeros(self.n_inputs) if u_init is None else np.asarray(u_init, dtype=float)
        self._hist.reset(u0)
        self._u_prev = u0.copy()

    def step(self, y: Any, reference: Any) -> MPCResult:
        x = self._hist.state(np.asarray(y, dtype=float))
        z0 = x if self._lift is None else np.asarray(self._lift(x), dtype=float)
        res = self.inner.step(y, reference)
        self.records.append((z0, self._u_prev.copy(), np.array(reference, dtype=float), np.array(res.u_plan)))
        self._hist.record_input(res.u)
        self._u_prev = np.array(res.u, dtype=float)
        return res

    def observe_applied(self, u: Any) -> None:
        self.inner.observe_applied(u)
        self._hist.replace_last_input(np.asarray(u, dtype=float))
        self._u_prev = np.asarray(u, dtype=float).copy()


def nlp_cost_gaps(recorder: PlanRecorder, nlp: Any, steps: Any) -> np.ndarray:
    """Relative gap ``(J_plan - J_nlp) / J_nlp`` of the exact bilinear cost of the recorded plans at
    ``steps`` (indices into ``recorder.records``) over the NLP's optimum from the same lifted state,
    previous input and reference (the NLP is reset at each, so it is cold-started); shape (k,)."""
    ctrl = recorder.inner
    gaps = []
    for k in steps:
        z0, u_prev, r, U = recorder.records[k]
        nlp.reset(u_prev)
        plan = nlp.step(z0, r).u_plan
        J_nlp = bilinear_cost(ctrl, z0, plan, r, u_prev)
        gaps.append((bilinear_cost(ctrl, z0, U, r, u_prev) - J_nlp) / max(J_nlp, 1e-300))
    return np.array(gaps)


def run_with_nlp_gaps(plant: Any, controllers: dict, reference: Any, nlp: Any, steps: Any,
                      **run_kw: Any) -> tuple[dict, dict]:
    """Run each controller in closed loop (:func:`~softkoop.mpc.run_closed_loop`); for K-BMPC-like
    controllers without re-lifting also the gaps of their plans to ``nlp`` at ``steps``
    (:func:`nlp_cost_gaps`). Returns ``(results by name, gaps by name or None)``."""
    from .closed_loop import run_closed_loop

    runs, gaps = {}, {}
    for name, ctrl in controllers.items():
        bilinear = isinstance(ctrl, KBMPC) and not getattr(ctrl, "relift", False)
        loop = PlanRecorder(ctrl) if bilinear else ctrl
        runs[name] = run_closed_loop(plant, loop, reference, progress=False, **run_kw)
        gaps[name] = nlp_cost_gaps(loop, nlp, steps) if bilinear else None
    return runs, gaps

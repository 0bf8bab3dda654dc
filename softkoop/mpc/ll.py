"""K-NMPC+LL (4.3-4.5): an open-loop plan plus feedback from the local linearization along it.

The plan ``(x_bar, u_bar)`` is computed offline (e.g. :meth:`softkoop.mpc.KNMPC.plan`, K-NMPC run on
its own model). Online, at step ``k``, the nonlinear step ``x+ = T(x, u)`` is linearized along the
plan window, ``A_i = dT/dx``, ``B_i = dT/du`` at ``(x_bar[k+i], u_bar[k+i])`` (4.4), giving the
time-varying error dynamics ``dx[i+1] = A_i dx[i] + B_i du[i]`` (4.3) from the measured deviation
``dx[0] = x - x_bar[k]``. The correction ``du`` solves a condensed linear MPC (as in 4.1) on these
error dynamics, and the applied input is ``u = u_bar[k] + du[0]`` (4.5), kept in the input box.

``track="plan"`` (default, the thesis's choice) drives the linearized error to zero: the cost
weighs ``C_ref dx[i]`` and the correction ``du`` (and its rate), so with no deviation there is no
correction. ``track="reference"`` instead weighs the predicted tracking error
``C_ref (x_bar[k+i] + dx[i]) - r[i]`` and the total input ``u_bar + du``; it also corrects a plan
that does not follow the reference, but trusts the linearization far from the plan. Past the end of
the plan its last state and input are held.
"""
from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from ._base import RecedingHorizon
from .condensed import CondensedQP, DaqpQP, ltv_prediction
from .cost import MPCWeights, output_selection_matrix, reference_window
from .result import MPCResult, OpenLoopPlan, SolveStatus

__all__ = ["KNMPCLL"]


class KNMPCLL(RecedingHorizon):
    """Open-loop plan + local-linearization feedback, solved by DAQP each step.

    Parameters
    ----------
    step : casadi.Function
        The model's discrete map ``(x (n_x,), u (m,)) -> x+ (n_x,)`` (``KNMPC.F``,
        ``NonlinearKoopman.casadi_step()``).
    n_outputs : int
        ``n``: the first ``n`` entries of ``x`` are the outputs.
    plan : OpenLoopPlan
        ``x (T, n_x)``, ``u (T - 1, m)``; step ``k`` of the loop uses rows ``k ..``.
    horizon : int
        Horizon of the feedback QP.
    weights : MPCWeights
    output_selection, u_bounds
        As :class:`softkoop.mpc.KMPC`.
    n_delays : int
        Delays of the model (for the output history, see :meth:`step`).
    Ts : float, optional
    track : {"plan", "reference"}
        What the feedback QP tracks (module docstring).
    solver_settings : dict, optional
        DAQP settings.
    """

    def __init__(self, step: ca.Function, n_outputs: int, plan: OpenLoopPlan, horizon: int,
                 weights: MPCWeights = MPCWeights(), *, output_selection: Any = None, u_bounds: Any = None,
                 n_delays: int = 0, Ts: float | None = None, track: str = "plan",
                 solver_settings: dict | None = None) -> None:
        if track not in ("plan", "reference"):
            raise ValueError(f"track: expected 'plan' or 'reference', received {track!r}")
        self.track = track
        if not isinstance(step, ca.Function):
            raise TypeError(f"step: expected a casadi.Function, received {type(step).__name__}")
        if not isinstance(plan, OpenLoopPlan):
            raise TypeError(f"plan: expected an OpenLoopPlan, received {type(plan).__name__}")
        n_x, m = step.size1_in(0), step.size1_in(1)
        if plan.x.ndim != 2 or plan.x.shape[1] != n_x or plan.u.shape != (plan.x.shape[0] - 1, m):
            raise ValueError(f"plan: expected x (T, {n_x}) and u (T - 1, {m}), received x {plan.x.shape} "
                             f"and u {plan.u.shape}")
        self._init_common(horizon, n_outputs, m, n_delays, None, Ts, weights, u_bounds)
        self.plan = plan
        self.state_dim = n_x
        self.output_selection = output_selection_matrix(output_selection, n_outputs)
        self.n_ref = p = self.output_selection.shape[0]
        self._Cr = np.hstack([self.output_selection, np.zeros((p, n_x - n_outputs))])
        x, u = ca.SX.sym("x", n_x), ca.SX.sym("u", m)
        xn = step(x, u)
        jac = ca.Function("step_jacobians", [x, u], [ca.jacobian(xn, x), ca.jacobian(xn, u)])
        self._jac = jac.map(self.horizon)
        self.qp = CondensedQP(self.horizon, p, m, weights, self.u_bounds)
        self._Qbar2 = 2.0 * self.qp.Qbar
        self._solver = DaqpQP(solver_settings)
        self._A0 = np.zeros((0, self.horizon * m))

    @classmethod
    def from_knmpc(cls, controller: Any, plan: OpenLoopPlan, horizon: int | None = None,
                   weights: MPCWeights | None = None, **kwargs: Any) -> "KNMPCLL":
        """Feedback for a plan of ``controller`` (a :class:`KNMPC`), with its model, horizon, weights,
        tracked outputs and input bounds unless given."""
        kwargs.setdefault("output_selection", controller.output_selection)
        kwargs.setdefault("u_bounds", controller.u_bounds)
        return cls(controller.F, controller.n_outputs, plan, controller.horizon if horizon is None else horizon,
                   controller.weights if weights is None else weights, n_delays=controller.n_delays,
                   Ts=controller.Ts, **kwargs)

    def reset(self, u_init=None) -> None:
        """Restart at step 0 of the plan; see :meth:`RecedingHorizon.reset`."""
        self._k = 0
        self._du_prev = np.zeros(self.n_inputs)
        super().reset(u_init)

    def _reset_solver(self) -> None:
        if hasattr(self, "_solver"):
            self._solver.reset()

    def step(self, x: Any, reference: Any = None, k: int | None = None) -> MPCResult:
        """Plan input at step ``k`` plus the feedback correction.

        Parameters
        ----------
        x
            As :meth:`softkoop.mpc.KMPC.step`.
        reference : array_like, optional
            As :meth:`softkoop.mpc.KMPC.step`; required with ``track="reference"``, ignored with
            ``track="plan"`` (the reported ``cost`` then weighs the deviation from the plan's
            outputs and the total input).
        k : int, optional
            Index into the plan; default the number of steps taken since :meth:`reset`.
        """
        t0 = time.perf_counter()
        x0 = self._history.state(x)
        k = self._k if k is None else int(k)
        Nh, m, p, n_x = self.horizon, self.n_inputs, self.n_ref, self.state_dim
        T = self.plan.x.shape[0]
        ix = np.minimum(np.arange(k, k + Nh + 1), T - 1)
        iu = np.minimum(np.arange(k, k + Nh), T - 2)
        xb, ub = self.plan.x[ix], self.plan.u[iu]
        y_plan = (xb[1:] @ self._Cr.T).ravel()
        if self.track == "plan":
            r = y_plan                       # the cost is that of the deviation from the plan
        elif reference is None:
            raise ValueError("reference: track='reference' needs the reference window, received None")
        else:
            r = reference_window(reference, Nh, p).ravel()
        Aj, Bj = self._jac(xb[:-1].T, ub.T)
        A_seq = np.asarray(Aj).reshape(n_x, Nh, n_x).transpose(1, 0, 2)
        B_seq = np.asarray(Bj).reshape(n_x, Nh, m).transpose(1, 0, 2)
        Phi, Gamma = ltv_prediction(A_seq, B_seq, self._Cr)
        dy_free = Phi @ (x0 - xb[0])
        u_off = ub.ravel()
        GtQ2 = Gamma.T @ self._Qbar2
        H = self.qp.hessian(GtQ2, Gamma)
        if self.track == "plan":
            f = GtQ2 @ dy_free - self.qp.L_prev @ self._du_prev
        else:
            f = GtQ2 @ (y_plan + dy_free - r) + self.qp.H_u @ u_off - self.qp.L_prev @ self._u_prev
        if self.qp.has_box:
            bu, bl = self.qp.hi - u_off, self.qp.lo - u_off
        else:
            bu = bl = np.zeros(0)
        dU, flag, _ = self._solver.solve(H, f, self._A0, bu, bl)
        self._k = k + 1
        if dU is None:
            msg = f"DAQP exitflag {flag}"
            U = self._fallback_plan(msg).ravel()
            status = SolveStatus.FALLBACK
        else:
            U, status, msg = u_off + dU, SolveStatus.OPTIMAL, ""
        self._du_prev = (U - u_off)[:m]
        Yr = y_plan + dy_free + Gamma @ (U - u_off)
        y_pred = np.concatenate([self._Cr @ x0, Yr]).reshape(Nh + 1, p)
        cost = self.qp.cost(U, Yr, r, self._u_prev)
        return self._finish(U.reshape(Nh, m), y_pred, cost, status, t0, msg)

"""K-NMPC (Algorithm 6, problems 4.2 and 4.6): nonlinear MPC of a nonlinear Koopman model in CasADi.

The NLP is built once by direct multiple shooting: decision variables are the (snapshot) states
``X[0..Nh]`` and inputs ``U[0..Nh-1]``; ``X[0] = x`` and ``X[i+1] = T(X[i], U[i])`` are equality
constraints, the cost and constraints are those of :mod:`softkoop.mpc.cost` with
``y[i] = X[i][:n]``. Parameters (current state, reference window, previous input) change from step
to step; the previous solution and its multipliers, shifted by one step, warm-start the next solve.
Derivatives, including the exact Hessian of the Lagrangian, come from CasADi's algorithmic
differentiation of the expanded (SX) graph.

With input bounds use ``solver="rti"`` (:mod:`softkoop.mpc.rti`): one condensed Gauss-Newton
SQP iteration per step, solved by DAQP. On the Ch. 4.2 task (3-link arm, fast-mode rho = 3 model,
block M, ``u_bounds=arm.u_bounds``, ``benchmarks/bench_mpc.py``) it took 0.72 ms median and 1.2 ms
p95 of CPU time a step (all 300 steps optimal, mean error 0.062), where ``sqpmethod`` took 3.4 ms
median and 650 ms p95 of CPU time (it reaches ``max_iter`` once the bounds are active and hands the
step to IPOPT; mean error 0.064). Without bounds the rollouts of RTI's shifted plans diverged on 78
of 300 steps of that task (fallbacks, mean error 0.28): unbounded, keep ``sqpmethod``.

The default solver is CasADi's ``sqpmethod`` with its ``qrqp`` active-set QP solver and the exact
Hessian (about 3 iterations a step on the 3-link arm task). When it fails (its line search stalls or
it reaches ``max_iter``), the same warm-started problem is handed to IPOPT (``retry_solver``), which
converged on every step we tried; only if that fails too does the controller fall back to the
shifted previous plan. On a badly conditioned model (the arm's monomial model fitted on noise-free
outputs, which lie on a manifold) sqpmethod failed on 10-50 % of the steps; with the 1 mm output
noise of Chapter 3.2 on 1 step in 300. ``solver="ipopt"`` uses IPOPT throughout.
``solver_options={"jit": True, "compiler": "shell"}`` compiles the NLP's functions with the system C
compiler: on the arm task that cut the median step from 2.5 ms to 1.6 ms, after 75 s of compilation.

For a continuous-time model ``ydot = F(y, u)`` (4.6) the inputs are held over each period ``Ts``
(zero-order hold, the way the plant receives them) and each shooting interval is integrated with
an explicit Runge-Kutta scheme (``casadi.simpleRK``); the running cost is sampled at the shooting
nodes.
"""
from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np
from tqdm.auto import tqdm

from .._validation import check_int, check_positive
from ._base import RecedingHorizon
from ._models import check_model, model_sample_time
from .rti import GaussNewtonRTI
from .cost import MPCWeights, check_constraints, output_selection_matrix, reference_window
from .result import MPCResult, OpenLoopPlan, SolveStatus

__all__ = ["KNMPC", "discretize"]

_SQP_DEFAULTS = {
    "qpsol": "qrqp",
    "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                      "error_on_fail": False},
    "hessian_approximation": "exact",
    "print_header": False, "print_iteration": False, "print_status": False, "print_time": False,
}
_IPOPT_DEFAULTS = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                   "ipopt.warm_start_init_point": "yes"}


def discretize(vector_field: ca.Function, Ts: float, rk_steps: int = 4) -> ca.Function:
    """Zero-order-hold discretization ``x+ = Phi_Ts(x, u)`` of ``xdot = F(x, u)`` by ``rk_steps``
    steps of the classical 4th-order Runge-Kutta scheme (``casadi.simpleRK``)."""
    Ts = check_positive("Ts", Ts)
    rk_steps = check_int("rk_steps", rk_steps, 1)
    n, m = vector_field.size1_in(0), vector_field.size1_in(1)
    rk = ca.simpleRK(vector_field, rk_steps, 4)
    x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)
    return ca.Function("zoh_step", [x, u], [rk(x, u, Ts)], ["x", "u"], ["x_next"])


class KNMPC(RecedingHorizon):
    """Koopman nonlinear MPC (Algorithm 6) with CasADi, multiple shooting and warm starts.

    Parameters
    ----------
    model : NonlinearKoopman- or ContinuousKoopman-like
        Discrete: ``casadi_step()`` -> Function ``(x (n_x,), u (m,)) -> x+ (n_x,)``, plus
        ``n_outputs_``, ``n_inputs_``, ``n_delays``, ``Ts``. Continuous: ``casadi_vector_field()``
        -> Function ``(y, u) -> ydot`` and ``Ts`` (discretized with :func:`discretize`). Fitted;
        a lifted (linear or bilinear) model is refused with a TypeError, an unfitted one with a
        ValueError.
    horizon : int
        ``Nh`` >= 1.
    weights : MPCWeights
    output_selection, u_bounds, constraints
        As :class:`softkoop.mpc.KMPC` (constraints act on ``y = x[:n]``).
    solver : {"sqpmethod", "ipopt", "rti"}
        CasADi NLP solver (see the module docstring), or ``"rti"``: condensed Gauss-Newton
        real-time iterations solved by DAQP (:mod:`softkoop.mpc.rti`), the choice with input
        bounds (no polyhedral ``constraints``).
    max_iter : int or None
        Iteration cap of ``solver`` per step; for ``"rti"`` the number of Gauss-Newton iterations
        per step. Default 20, and 1 for ``"rti"``.
    retry_solver : {"ipopt", "sqpmethod", None}
        Solver tried on the same problem when ``solver`` fails (100 iterations at most); not used
        with ``"rti"``.
    solver_options : dict or None
        Extra options merged into the CasADi solver options; DAQP settings for ``"rti"``.
    rk_steps : int
        Runge-Kutta steps per period for a continuous model.
    Ts : float, optional
        Sampling period in s; default the model's ``Ts_`` (a given one must match it within 1 %,
        else :class:`softkoop.data.SampleTimeError`).
    """

    def __init__(self, model: Any, horizon: int, weights: MPCWeights = MPCWeights(), *,
                 output_selection: Any = None, u_bounds: Any = None, constraints: Any = None,
                 solver: str = "sqpmethod", max_iter: int | None = None, retry_solver: str | None = "ipopt",
                 solver_options: dict | None = None, rk_steps: int = 4, Ts: float | None = None) -> None:
        check_model(model, type(self).__name__, "nonlinear")
        Ts = model_sample_time(model, Ts, type(self).__name__)
        if hasattr(model, "casadi_step"):
            F, d = model.casadi_step(), int(getattr(model, "n_delays", 0))
            self.continuous = False
        elif hasattr(model, "casadi_vector_field"):
            F, d = discretize(model.casadi_vector_field(), model.Ts_, rk_steps), 0
            self.continuous = True
        else:
            raise TypeError(f"model: expected a model with casadi_step() or casadi_vector_field(), "
                            f"received {type(model).__name__}")
        self._setup(F, model.n_outputs_, horizon, weights, n_delays=d, Ts=Ts,
                    output_selection=output_selection, u_bounds=u_bounds, constraints=constraints,
                    solver=solver, max_iter=max_iter, retry_solver=retry_solver,
                    solver_options=solver_options)

    @classmethod
    def from_function(cls, step: ca.Function, n_outputs: int, horizon: int,
                      weights: MPCWeights = MPCWeights(), *, n_delays: int = 0, Ts: float | None = None,
                      continuous: bool = False, rk_steps: int = 4, **kwargs: Any) -> "KNMPC":
        """Build from a CasADi Function: a discrete map ``(x, u) -> x+`` (the first ``n_outputs``
        entries of ``x`` are the outputs) or, with ``continuous=True``, a vector field
        ``(y, u) -> ydot`` discretized over ``Ts``. ``kwargs`` as in the constructor."""
        if not isinstance(step, ca.Function):
            raise TypeError(f"step: expected a casadi.Function, received {type(step).__name__}")
        obj = cls.__new__(cls)
        obj.continuous = bool(continuous)
        if continuous:
            if Ts is None:
                raise ValueError("Ts: a continuous model needs the sampling period, received None")
            step = discretize(step, Ts, rk_steps)
        obj._setup(step, n_outputs, horizon, weights, n_delays=n_delays, Ts=Ts, **kwargs)
        return obj

    # -- construction -------------------------------------------------------------------------
    def _setup(self, F: ca.Function, n: int, horizon: int, weights: MPCWeights, *, n_delays: int,
               Ts, output_selection=None, u_bounds=None, constraints=None, solver="sqpmethod",
               max_iter=None, retry_solver="ipopt", solver_options=None) -> None:
        n_x, m = F.size1_in(0), F.size1_in(1)
        if F.n_in() != 2 or F.n_out() != 1 or F.size1_out(0) != n_x:
            raise ValueError(f"step: expected a Function (x ({n_x},), u ({m},)) -> x+ ({n_x},), received "
                             f"{F.n_in()} inputs / {F.n_out()} outputs of size {F.size1_out(0)}")
        n = check_int("n_outputs", n, 1)
        if n + (n + m) * n_delays != n_x:
            raise ValueError(f"n_delays: expected n + (n + m) d = {n_x} (the step's state size) with n={n}, "
                             f"m={m}, received d={n_delays}")
        if solver not in ("sqpmethod", "ipopt", "rti"):
            raise ValueError(f"solver: expected 'sqpmethod', 'ipopt' or 'rti', received {solver!r}")
        if solver == "rti" and constraints is not None:
            raise ValueError("constraints: solver='rti' takes input bounds only, received polyhedral constraints; "
                             "use solver='sqpmethod' or 'ipopt'")
        max_iter = check_int("max_iter", (1 if solver == "rti" else 20) if max_iter is None else max_iter, 1)
        self.F = F
        self.state_dim = n_x
        self._init_common(horizon, n, m, n_delays, None, Ts, weights, u_bounds)
        self.output_selection = output_selection_matrix(output_selection, n)
        self.n_ref = p = self.output_selection.shape[0]
        self.constraints = check_constraints(constraints, n, m)
        self.solver_name = solver
        Nh = self.horizon
        Q, Qf, R, S = weights.matrices(p, m)
        Cr = np.hstack([self.output_selection, np.zeros((p, n_x - n))])
        self._Cr = Cr
        self._rollout = F.mapaccum(Nh)
        if solver == "rti":
            self._rti = GaussNewtonRTI(F, Cr, Nh, weights, self.u_bounds, max_iter, solver_options)
            self._nlp = self._retry = self.retry_solver = None
            self._reset_solver()
            return
        self._rti = None

        X = ca.MX.sym("X", n_x, Nh + 1)
        U = ca.MX.sym("U", m, Nh)
        x0 = ca.MX.sym("x0", n_x)
        Ref = ca.MX.sym("ref", p, Nh)
        u_prev = ca.MX.sym("u_prev", m)
        Yr = ca.mtimes(ca.DM(Cr), X[:, 1:])
        E = Yr - Ref
        J = 0
        for i in range(Nh):
            W = Qf if i == Nh - 1 else Q
            J += ca.bilin(ca.DM(W), E[:, i], E[:, i])
        dU = U - ca.horzcat(u_prev, U[:, :-1])
        J += ca.sumsqr(ca.mtimes(ca.DM(_psd_root(R)), U))
        J += ca.sumsqr(ca.mtimes(ca.DM(_psd_root(S)), dU))
        Xnext = F.map(Nh)(X[:, :-1], U)
        g = [X[:, 0] - x0, ca.vec(X[:, 1:] - Xnext)]
        lbg = [np.zeros(n_x * (Nh + 1))]
        ubg = [np.zeros(n_x * (Nh + 1))]
        if self.constraints is not None:
            Ec, Fc, bc = self.constraints
            g.append(ca.vec(ca.mtimes(ca.DM(Ec), X[:n, :-1]) + ca.mtimes(ca.DM(Fc), U)))
            lbg.append(np.full(bc.size * Nh, -np.inf))
            ubg.append(np.tile(bc, Nh))
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        P = ca.vertcat(x0, ca.vec(Ref), u_prev)
        nlp = {"x": w, "p": P, "f": J, "g": ca.vertcat(*g)}
        self._nlp = _make_nlpsol(nlp, solver, max_iter, solver_options)
        self._retry = None
        if retry_solver is not None and retry_solver != solver:
            if retry_solver not in ("sqpmethod", "ipopt"):
                raise ValueError(f"retry_solver: expected 'ipopt', 'sqpmethod' or None, received {retry_solver!r}")
            self._retry = _make_nlpsol(nlp, retry_solver, 100, None)
        self.retry_solver = None if self._retry is None else retry_solver
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        nX, nU = n_x * (Nh + 1), m * Nh
        self._nX, self._nU = nX, nU
        lo, hi = (np.full(m, -np.inf), np.full(m, np.inf)) if self.u_bounds is None else self.u_bounds
        self._lbx = np.concatenate([np.full(nX, -np.inf), np.tile(lo, Nh)])
        self._ubx = np.concatenate([np.full(nX, np.inf), np.tile(hi, Nh)])
        self._cost_fn = ca.Function("cost", [w, P], [J]).expand()
        self._reset_solver()

    def _reset_solver(self) -> None:
        self._w0 = None
        self._lam_x0 = None
        self._lam_g0 = None
        if getattr(self, "_rti", None) is not None:
            self._rti.reset()

    def _step_rti(self, x0: np.ndarray, r: np.ndarray, t0: float) -> MPCResult:
        """One real-time iteration (:mod:`softkoop.mpc.rti`) from the shifted previous plan."""
        Nh, p = self.horizon, self.n_ref
        if self._u_plan is None:
            guess = np.tile(self._u_prev, (Nh, 1))
        else:
            guess = np.vstack([self._u_plan[1:], self._u_plan[-1:]])
        U, Yr, msg = self._rti.solve(x0, r.ravel(), self._u_prev, guess)
        if U is None and self._u_plan is not None:       # e.g. the shifted plan's rollout diverged
            U, Yr, msg2 = self._rti.solve(x0, r.ravel(), self._u_prev, np.tile(self._u_prev, (Nh, 1)))
            msg = "" if U is not None else f"{msg}; from the held input: {msg2}"
        status = SolveStatus.OPTIMAL
        if U is None:
            U, status = self._fallback_plan(msg), SolveStatus.FALLBACK
            with np.errstate(over="ignore", invalid="ignore"):     # the model may diverge under it
                Yr = (self._rti.rollout(x0, U) @ self._Cr.T).ravel()
        elif self.u_bounds is not None:
            np.clip(U, self.u_bounds[0], self.u_bounds[1], out=U)    # DAQP's tolerance on the box
        y_pred = np.vstack([self._Cr @ x0, Yr.reshape(Nh, p)])
        with np.errstate(over="ignore", invalid="ignore"):
            cost = self._rti.qp.cost(U.ravel(), Yr, r.ravel(), self._u_prev)
        return self._finish(U, y_pred, cost, status, t0, msg)

    # -- the loop -----------------------------------------------------------------------------
    def _initial_guess(self, x0: np.ndarray) -> np.ndarray:
        Nh, n_x, m = self.horizon, self.state_dim, self.n_inputs
        if self._w0 is None:
            U = np.tile(self._u_prev, (Nh, 1)).T
            X = np.asarray(self._rollout(x0, U)).reshape(n_x, Nh)
            if not np.all(np.isfinite(X)):
                X = np.tile(x0, (Nh, 1)).T
            return np.concatenate([x0, X.ravel(order="F"), U.ravel(order="F")])
        X = self._w0[:self._nX].reshape(n_x, Nh + 1, order="F")
        U = self._w0[self._nX:].reshape(m, Nh, order="F")
        X = np.hstack([X[:, 1:], X[:, -1:]])
        U = np.hstack([U[:, 1:], U[:, -1:]])
        X[:, 0] = x0
        return np.concatenate([X.ravel(order="F"), U.ravel(order="F")])

    def _shifted_multipliers(self) -> tuple[np.ndarray, np.ndarray]:
        """The previous multipliers moved one node ahead, like the primal warm start."""
        n_x, m, Nh = self.state_dim, self.n_inputs, self.horizon
        lg = self._lam_g0.copy()
        nd = n_x * (Nh + 1)                        # initial-state + dynamics rows
        lg[:nd - n_x] = self._lam_g0[n_x:nd]       # costate of node i+1 -> node i
        if lg.size > nd:                           # polyhedral rows, one block per node
            c = (lg.size - nd) // Nh
            poly = self._lam_g0[nd:].reshape(Nh, c)
            lg[nd:] = np.vstack([poly[1:], poly[-1:]]).ravel()
        lx = self._lam_x0
        X = lx[:self._nX].reshape(Nh + 1, n_x)
        U = lx[self._nX:].reshape(Nh, m)
        lx = np.concatenate([np.vstack([X[1:], X[-1:]]).ravel(), np.vstack([U[1:], U[-1:]]).ravel()])
        return lx, lg

    def step(self, x: Any, reference: Any) -> MPCResult:
        """One K-NMPC step from state (or newest output) ``x`` towards ``reference``.

        Parameters and result as :meth:`softkoop.mpc.KMPC.step`. A solver that stops at its
        iteration limit with a feasible iterate gives status ``INACCURATE``; any other failure warns
        and falls back to the shifted previous plan.
        """
        t0 = time.perf_counter()
        x0 = self._history.state(x)
        Nh, n_x, m, p = self.horizon, self.state_dim, self.n_inputs, self.n_ref
        r = reference_window(reference, Nh, p)
        if self._rti is not None:
            return self._step_rti(x0, r, t0)
        P = np.concatenate([x0, r.ravel(), self._u_prev])
        args = dict(x0=self._initial_guess(x0), p=P, lbx=self._lbx, ubx=self._ubx,
                    lbg=self._lbg, ubg=self._ubg)
        if self._lam_g0 is not None:
            args["lam_x0"], args["lam_g0"] = self._shifted_multipliers()
        sol = self._nlp(**args)
        stats = self._nlp.stats()
        msg = ""
        if not stats["success"] and self._retry is not None:
            msg = f"{self.solver_name}: {stats.get('return_status', 'failed')}; retried with {self.retry_solver}"
            sol = self._retry(**args)
            stats = self._retry.stats()
        w = np.asarray(sol["x"]).ravel()
        status = SolveStatus.OPTIMAL
        if not stats["success"]:
            msg = (msg + ": " if msg else "") + str(stats.get("return_status", "failed"))
            g = np.asarray(sol["g"]).ravel()
            viol = max(np.max(self._lbg - g, initial=0.0), np.max(g - self._ubg, initial=0.0))
            if np.all(np.isfinite(w)) and viol < 1e-6 and "iter" in msg.lower():
                status = SolveStatus.INACCURATE
            else:
                status = SolveStatus.FALLBACK
        if status is SolveStatus.FALLBACK:
            U = self._fallback_plan(msg)
            X = np.asarray(self._rollout(x0, U.T)).reshape(n_x, Nh)
            w = np.concatenate([x0, X.ravel(order="F"), U.ravel()])
            self._reset_solver()
        else:
            self._w0 = w
            self._lam_x0 = np.asarray(sol["lam_x"]).ravel()
            self._lam_g0 = np.asarray(sol["lam_g"]).ravel()
        X = w[:self._nX].reshape(n_x, Nh + 1, order="F")
        u_plan = w[self._nX:].reshape(m, Nh, order="F").T.copy()
        if self.u_bounds is not None:
            # interior-point iterates may sit a hair outside their bounds (IPOPT's bound relaxation)
            np.clip(u_plan, self.u_bounds[0], self.u_bounds[1], out=u_plan)
        y_pred = (self._Cr @ X).T
        cost = float(sol["f"]) if status is not SolveStatus.FALLBACK else float(self._cost_fn(w, P))
        return self._finish(u_plan, y_pred, cost, status, t0, msg)

    def plan(self, x0: Any, reference: Any, *, progress: bool = True) -> OpenLoopPlan:
        """Run this controller on its own model over a whole reference (offline planning).

        Parameters
        ----------
        x0 : array_like, shape (n_x,)
            Initial model state.
        reference : Reference or array_like, shape (T, n_ref)
            Row ``k`` is the target of step ``k``; the plan has ``T - 1`` inputs.
        progress : bool
            Show a tqdm progress bar.

        Returns
        -------
        OpenLoopPlan
            States ``x (T, n_x)`` and inputs ``u (T - 1, m)``.
        """
        ref = np.asarray(getattr(reference, "y", reference), dtype=float)
        if ref.ndim != 2 or ref.shape[1] != self.n_ref or ref.shape[0] < 2:
            raise ValueError(f"reference: expected shape (T >= 2, {self.n_ref}), received {ref.shape}")
        x = np.asarray(x0, dtype=float).reshape(-1)
        if x.shape != (self.state_dim,):
            raise ValueError(f"x0: expected shape ({self.state_dim},), received {x.shape}")
        self.reset()
        T = ref.shape[0]
        X = np.empty((T, self.state_dim))
        Uk = np.empty((T - 1, self.n_inputs))
        X[0] = x
        total = 0.0
        for k in tqdm(range(T - 1), disable=not progress, desc="K-NMPC plan"):
            idx = np.minimum(np.arange(k + 1, k + 1 + self.horizon), T - 1)
            res = self.step(X[k], ref[idx])
            total += res.solve_time
            Uk[k] = res.u
            X[k + 1] = np.asarray(self.F(X[k], res.u)).ravel()
        self.reset()
        return OpenLoopPlan(X, Uk, total)


def _make_nlpsol(nlp: dict, solver: str, max_iter: int, extra: dict | None) -> ca.Function:
    """A CasADi NLP solver object, quiet, on the expanded (SX) graph, never raising on failure."""
    opts = dict(_SQP_DEFAULTS if solver == "sqpmethod" else _IPOPT_DEFAULTS)
    opts.update({"expand": True, "error_on_fail": False})
    opts["max_iter" if solver == "sqpmethod" else "ipopt.max_iter"] = max_iter
    opts.update(extra or {})
    return ca.nlpsol("knmpc", solver, nlp, opts)


def _psd_root(W: np.ndarray) -> np.ndarray:
    """``L`` with ``L^T L = W`` for a symmetric PSD ``W`` (eigen-decomposition)."""
    lam, V = np.linalg.eigh(W)
    return (V * np.sqrt(np.clip(lam, 0.0, None))).T

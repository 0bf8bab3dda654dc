"""K-MPC (Algorithm 5, problem 4.1): linear MPC of a linear Koopman model in condensed form."""
from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np

from .._validation import as_matrix
from ._base import RecedingHorizon
from ._models import check_model, model_sample_time
from .condensed import (CondensedQP, DaqpQP, block_toeplitz, check_conditioning, check_gains, output_power_stack,
                        toeplitz_index)
from .cost import MPCWeights, check_constraints, output_selection_matrix, reference_window
from .result import MPCResult, SolveStatus

__all__ = ["KMPC"]


class KMPC(RecedingHorizon):
    """Koopman linear MPC (Algorithm 5) on ``z+ = A z + B u``, ``y = C z``.

    The tracked outputs are ``C_ref y``; the cost and constraints are those of
    :mod:`softkoop.mpc.cost`. The lifted states are eliminated (condensed form, see
    :mod:`softkoop.mpc.condensed`), so the QP has ``m Nh`` variables. Everything but the linear term
    and the constraint bounds is built once here; each :meth:`step` is one warm-started DAQP solve.

    Parameters
    ----------
    model : LinearKoopman-like
        A fitted linear model: ``A_ (N, N)``, ``B_ (N, m)``, ``C_ (n, N)``, ``lift_state(x) -> z``,
        ``n_delays``, ``embed`` and ``Ts``. A bilinear or nonlinear model is refused (TypeError, see
        :mod:`softkoop.mpc._models`: K-MPC does not drop a bilinear model's ``H_`` silently), and
        so is an unfitted one (ValueError).
    horizon : int
        Prediction horizon ``Nh`` >= 1 (steps).
    weights : MPCWeights
        Cost weights.
    output_selection : array_like (n_ref, n), sequence of int or None
        ``C_ref`` of (4.12); default all outputs.
    u_bounds : (array_like (m,), array_like (m,)) or None
        Input box ``lo <= u <= hi``.
    constraints : (E (c, n), F (c, m), b (c,)) or None
        Polyhedral constraints ``E y[i] + F u[i] <= b``, ``i = 0..Nh-1``.
    solver_settings : dict or None
        DAQP settings.
    Ts : float, optional
        Sampling period in s; default the model's ``Ts_`` (a given one must match it within 1 %).

    Raises
    ------
    TypeError
        When the model is of another kind (bilinear, nonlinear).
    ValueError
        On an unfitted model, bad shapes, horizon, weights or input bounds, or a singular
        condensed Hessian.
    softkoop.data.SampleTimeError
        When ``Ts`` and the model's ``Ts_`` differ by more than 1 %.
    """

    _model_kind = "linear"
    #: :meth:`set_model` refuses a model whose condensed prediction matrices (the stacks
    #: ``Cr A^i``, the Markov parameters and the constraint maps) exceed this in magnitude ...
    max_prediction_gain = 1e12
    #: ... or whose condensed Hessian has a condition number above this (K-BMPC: at the latest
    #: lifted state); 1e14 is two digits short of a numerically singular matrix.
    max_condition = 1e14

    def __init__(self, model: Any, horizon: int, weights: MPCWeights = MPCWeights(), *,
                 output_selection: Any = None, u_bounds: Any = None, constraints: Any = None,
                 solver_settings: dict | None = None, Ts: float | None = None) -> None:
        check_model(model, type(self).__name__, self._model_kind)
        # the bound lift itself: Monomials evaluates one sample from a table of powers
        lift = model.lift_ if hasattr(model, "lift_") else model.lift_state
        self._setup(model.A_, model.B_, model.C_, horizon, weights, lift=lift,
                    n_delays=getattr(model, "n_delays", 0), embed=getattr(model, "embed", None),
                    Ts=model_sample_time(model, Ts, type(self).__name__), output_selection=output_selection, u_bounds=u_bounds,
                    constraints=constraints, solver_settings=solver_settings)

    @classmethod
    def from_matrices(cls, A: Any, B: Any, C: Any, horizon: int, weights: MPCWeights = MPCWeights(), *,
                      lift: Callable | None = None, n_delays: int = 0, embed: Callable | None = None,
                      Ts: float | None = None, output_selection: Any = None, u_bounds: Any = None,
                      constraints: Any = None, solver_settings: dict | None = None) -> "KMPC":
        """Build from plain matrices ``A (N, N)``, ``B (N, m)``, ``C (n, N)``.

        ``lift(x) -> z (N,)`` maps the (snapshot) state given to :meth:`step` to the lifted state;
        ``None`` means :meth:`step` receives ``z`` itself. Other parameters as in the constructor.
        """
        obj = cls.__new__(cls)
        obj._setup(A, B, C, horizon, weights, lift=lift, n_delays=n_delays, embed=embed, Ts=Ts,
                   output_selection=output_selection, u_bounds=u_bounds, constraints=constraints,
                   solver_settings=solver_settings)
        return obj

    # -- construction -------------------------------------------------------------------------
    def _setup(self, A, B, C, horizon, weights, *, lift, n_delays, embed, Ts, output_selection,
               u_bounds, constraints, solver_settings) -> None:
        A = as_matrix("A", A)
        N = A.shape[0]
        A = as_matrix("A", A, N, N)
        B = as_matrix("B", B, None, N)
        C = as_matrix("C", C, N)
        m, n = B.shape[1], C.shape[0]
        self.A, self.B, self.C = A, B, C
        self.state_dim = N
        self._lift = lift
        n_hist = n if lift is not None else N
        self._init_common(horizon, n_hist, m, n_delays if lift is not None else 0, embed, Ts,
                          weights, u_bounds)
        self.output_selection = output_selection_matrix(output_selection, n)
        self.n_ref = p = self.output_selection.shape[0]
        Nh = self.horizon
        self.Cr = self.output_selection @ C
        self.qp = CondensedQP(Nh, p, m, weights, self.u_bounds)
        self._solver = DaqpQP(solver_settings)
        self._empty = np.zeros(0)
        self._z_shape = (N,)
        self._ref_shape = (self.horizon, p)
        self._idx = toeplitz_index(Nh, p, m)
        qp = self.qp
        # per-step constants of the fast path in step()
        self._L_prev = qp.L_prev if qp.has_rate else None
        self._box = (qp.lo, qp.hi) if qp.has_box else None
        self._fixed_bounds = (qp.hi, qp.lo) if qp.has_box else (self._empty, self._empty)
        self._Qbar2 = 2.0 * self.qp.Qbar
        cons = check_constraints(constraints, n, m)
        self.constraints = cons
        if cons is not None:
            E, F, b = cons
            c = E.shape[0]
            self._EC = E @ C
            self._idxE = toeplitz_index(Nh, c, m)
            self._b_stack = np.tile(b, Nh)
            self._c = c
        if p * Nh < m * Nh:
            self.qp.check_hessian(self.qp.H_u)
        self._power_stacks()
        self._build_fixed()
        if self._H is not None:                    # (K-BMPC builds its Hessian per step)
            self.qp.check_hessian(self._H)
        self._H_changed = False

    def _power_stacks(self) -> None:
        """The output (and constraint) power stacks of ``self.A``."""
        p, Nh = self.n_ref, self.horizon
        self._S = output_power_stack(self.A, self.Cr, Nh)            # [Cr; Cr A; ...; Cr A^Nh]
        self._Phi = self._S[p:]
        if self.constraints is not None:
            self._SE = output_power_stack(self.A, self._EC, Nh - 1)  # [E C; E C A; ...]

    def set_model(self, A: Any, B: Any, H: Any = None) -> None:
        """Replace the model matrices ``A (N, N)``, ``B (N, m)`` and update the condensed QP in place.

        The output matrix, lift, weights, bounds, constraints and horizon stay; so do the DAQP
        workspace (its structure and its active set, the warm start) and the previous input. Only
        the prediction matrices, the Hessian and the constraint matrix are recomputed; the next
        :meth:`step` passes them to ``daqp.Model.update`` (setup/update/solve, as in OSQP). A step
        after ``set_model`` gives the plan of a controller freshly built on the new model.

        The swap is transactional: the new QP is built aside and checked first (finite, prediction
        matrices within :attr:`max_prediction_gain`, Hessian positive definite with a condition
        number within :attr:`max_condition`); when a check fails nothing changes and the previous
        model stays in use.

        Parameters
        ----------
        A : array_like, shape (N, N)
        B : array_like, shape (N, m)
        H : None
            Only for the bilinear :class:`~softkoop.mpc.KBMPC`; K-MPC's model is linear.

        Raises
        ------
        TypeError
            When ``H`` is given to K-MPC.
        ValueError
            On wrong shapes or non-finite entries, or when the new QP fails a check (the message
            names it; the previous model stays in use).
        """
        if H is not None:
            raise TypeError(f"H: {type(self).__name__} controls a linear model (z+ = A z + B u), received "
                            f"bilinear matrices; use softkoop.mpc.KBMPC")
        self._set_AB(A, B)

    def _set_AB(self, A: Any, B: Any, **more: np.ndarray) -> None:
        """Swap in ``A``, ``B`` (and a subclass's ``more`` attributes) only if the new QP passes
        :meth:`_check_qp`; otherwise restore every attribute and raise."""
        N, m = self.state_dim, self.n_inputs
        A, B = as_matrix("A", A, N, N), as_matrix("B", B, m, N)
        saved = dict(vars(self))          # the build replaces attributes, it never changes them in place
        try:
            vars(self).update(A=A, B=B, **more)
            with np.errstate(over="ignore", invalid="ignore"):
                self._power_stacks()
                check_gains(self.max_prediction_gain, output_stack=self._S)     # before the Hessian's own check
                self._build_fixed()
                self._check_qp()
        except (ValueError, np.linalg.LinAlgError) as exc:
            vars(self).clear()
            vars(self).update(saved)
            raise ValueError(f"set_model: the new model was refused ({exc}); the previous model stays in use") from exc
        self._H_changed = True

    def _check_qp(self) -> None:
        """Raise ValueError unless the built QP is finite, within the gain bound and well conditioned."""
        check_gains(self.max_prediction_gain, markov=self._Gamma,
                    constraint_map=self._A_qp, constraint_stack=getattr(self, "_SE", None))
        check_conditioning(self._H, self.max_condition)

    def _gamma(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Condensed input maps of the tracked outputs and of the constraints for input matrix B."""
        p, Nh = self.n_ref, self.horizon
        Gamma = block_toeplitz(self._S[:Nh * p] @ B, p, self._idx)
        GammaE = None
        if self.constraints is not None:
            c = self._c
            markovE = np.concatenate([self.constraints[1], self._SE[:(Nh - 1) * c] @ B])
            GammaE = block_toeplitz(markovE, c, self._idxE)
        return Gamma, GammaE

    def _build_fixed(self) -> None:
        Gamma, GammaE = self._gamma(self.B)
        Nh, m, p = self.horizon, self.n_inputs, self.n_ref
        self._Gamma = Gamma
        GtQ2 = Gamma.T @ self._Qbar2
        self._H = self.qp.hessian(GtQ2, Gamma)
        # f = Mf @ [z0; r] (f = 2 Gamma^T Qbar (Phi z0 - r), before the rate term); y_free - r = Me @ [z0; r]
        self._Mf = np.hstack([GtQ2 @ self._Phi, -GtQ2])
        self._Me = np.hstack([self._Phi, -np.eye(Nh * p)])
        # y_pred = Psi @ [z0; U]
        self._Psi = np.block([[self.Cr, np.zeros((p, Nh * m))], [self._Phi, Gamma]])
        self._A_qp = GammaE if GammaE is not None else np.zeros((0, Nh * m))
        self._eval_consts = (self._Me, self._Psi, self.qp, self.state_dim, (Nh + 1, p))

    def _qp_data(self, zr: np.ndarray):
        """``(f without the rate term, H or None if unchanged, A_qp)`` for ``zr = [z0; r]``."""
        return self._Mf @ zr, None, self._A_qp

    def _evaluator(self, zr: np.ndarray, U: np.ndarray, fval: float, u_prev: np.ndarray):
        """``(evaluate, args)`` with ``evaluate(*args) -> (y_pred, cost)`` of this step's plan, from this
        step's data only (``_build_fixed`` replaces, never changes, the matrices in ``_eval_consts``)."""
        return _evaluate_linear, (self._eval_consts, zr, U, fval, u_prev)

    def _predict(self, z0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Tracked outputs ``C_ref y[0..Nh]`` (Nh + 1, n_ref) of plan ``U`` from ``z0``."""
        return (self._Psi @ np.concatenate((z0, U))).reshape(self.horizon + 1, self.n_ref)

    def _reset_solver(self) -> None:
        if hasattr(self, "_solver"):
            self._solver.reset()

    # -- the loop -----------------------------------------------------------------------------
    def lifted_state(self, x_or_y: Any) -> np.ndarray:
        """``z0`` for a state or output (see :meth:`step`), updating the delay history."""
        x = self._history.state(x_or_y)
        return x if self._lift is None else np.asarray(self._lift(x), dtype=float)

    def _bounds(self, z0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qp = self.qp
        if self.constraints is None:
            return (qp.hi, qp.lo) if qp.has_box else (self._empty, self._empty)
        parts_hi, parts_lo = [], []
        if qp.has_box:
            parts_hi.append(qp.hi)
            parts_lo.append(qp.lo)
        if self.constraints is not None:
            parts_hi.append(self._b_stack - self._SE @ z0)
            parts_lo.append(np.full(self._b_stack.shape, -np.inf))
        if not parts_hi:
            return np.zeros(0), np.zeros(0)
        if len(parts_hi) == 1:
            return parts_hi[0], parts_lo[0]
        return np.concatenate(parts_hi), np.concatenate(parts_lo)

    def step(self, x: Any, reference: Any) -> MPCResult:
        """One K-MPC step: lift, solve (4.1) in condensed form, return the first input.

        Parameters
        ----------
        x : array_like, shape (n_x,) or (n,)
            The model's snapshot state, or just the newest output (the delay history is then kept
            here). With ``from_matrices(lift=None)`` the lifted state ``z`` (N,).
        reference : array_like, shape (Nh, n_ref), (Nh + 1, n_ref) or (n_ref,)
            Targets of ``C_ref y[1..Nh]`` (see :func:`softkoop.mpc.cost.reference_window`).

        Returns
        -------
        MPCResult
            ``status`` is ``FALLBACK`` (with a warning) when DAQP fails. After a successful solve
            it is a :class:`~softkoop.mpc.result.LazyMPCResult`: ``y_pred`` and ``cost`` are
            computed when first read, so a loop that only applies ``u`` does not pay for them.

        Raises
        ------
        ValueError
            On a wrong shape or non-finite ``x``, ``reference`` or lifted state (the rig is never
            driven from NaN data).
        TypeError
            On complex or non-numeric ``x`` or ``reference``.
        """
        t0 = time.perf_counter()
        # fast paths for float arrays of the expected shapes; finiteness is checked once, on f
        if self._lift is None and type(x) is np.ndarray and x.shape == self._z_shape and x.dtype == np.float64:
            z0 = x
        else:
            z0 = self.lifted_state(x)
        if type(reference) is np.ndarray and reference.shape == self._ref_shape and reference.dtype == np.float64:
            r = reference.ravel()
        else:
            r = reference_window(reference, self.horizon, self.n_ref).ravel()
        zr = np.concatenate((z0, r))                 # a copy: the lazy result may read it later
        f, H, A_qp = self._qp_data(zr)
        u_prev = self._u_prev
        if self._L_prev is not None:
            f -= self._L_prev @ u_prev
        if not math.isfinite(f.dot(f)) and not np.isfinite(f).all():   # (the dot may overflow)
            raise ValueError("x or reference: expected finite values (and a finite lifted state), "
                             "received NaN or infinite entries")
        bu, bl = self._fixed_bounds if self.constraints is None else self._bounds(z0)
        if H is None and (self._H_changed or self._solver.needs_setup):
            H, self._H_changed = self._H, False
        U, flag, fval = self._solver.solve(H, f, A_qp, bu, bl)
        if U is not None:
            return self._finish_lazy(U, *self._evaluator(zr, U, fval, u_prev), t0, self._box)
        msg = f"DAQP exitflag {flag}"
        U = self._fallback_plan(msg).ravel()
        y_pred = self._predict(z0, U)
        cost = self.qp.cost(U, y_pred[1:].ravel(), r, u_prev)
        return self._finish(U.reshape(self.horizon, self.n_inputs), y_pred, cost, SolveStatus.FALLBACK, t0, msg)


def _evaluate_linear(consts, zr: np.ndarray, U: np.ndarray, fval: float, u_prev: np.ndarray):
    """``(y_pred, cost)`` of K-MPC plan ``U`` from ``zr = [z0; r]`` (see ``KMPC._evaluator``)."""
    Me, Psi, qp, N, shape = consts
    y_pred = (Psi @ np.concatenate((zr[:N], U))).reshape(shape)
    return y_pred, qp.cost_from_fval(fval, Me @ zr, u_prev)

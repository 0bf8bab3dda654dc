"""Bookkeeping shared by the receding-horizon controllers: previous input and plan, the delay
history, the fallback to the shifted previous plan, and the assembly of an :class:`MPCResult`."""
from __future__ import annotations

import logging
import time
import warnings

import numpy as np

from .._validation import as_vector, check_int, check_positive
from ._history import StateHistory
from .protocol import ControllerBase
from .cost import MPCWeights, check_u_bounds
from .result import LazyMPCResult, MPCFallbackWarning, MPCResult, SolveStatus

__all__ = ["RecedingHorizon"]

log = logging.getLogger("softkoop.mpc")


class RecedingHorizon(ControllerBase):
    """Base class; subclasses call :meth:`_init_common` and implement ``step``."""

    horizon: int
    n_inputs: int
    n_outputs: int
    n_delays: int
    Ts: float | None
    u_bounds: tuple[np.ndarray, np.ndarray] | None
    last_result: MPCResult | None

    def _init_common(self, horizon: int, n_outputs: int, m: int, n_delays: int, embed, Ts,
                     weights: MPCWeights, u_bounds) -> None:
        self.horizon = check_int("horizon", horizon, 1)
        if not isinstance(weights, MPCWeights):
            raise TypeError(f"weights: expected softkoop.mpc.MPCWeights, received {type(weights).__name__}")
        self.weights = weights
        self.n_outputs, self.n_inputs = n_outputs, m
        self.n_delays = check_int("n_delays", n_delays, 0)
        self.Ts = None if Ts is None else check_positive("Ts", Ts)
        self.u_bounds = check_u_bounds(u_bounds, m)
        self._history = StateHistory(n_outputs, m, self.n_delays, embed)
        self.reset()

    def reset(self, u_init=None) -> None:
        """Forget the previous plan, the warm start and the delay history.

        Parameters
        ----------
        u_init : array_like, shape (m,), optional
            The input applied before the first step (for the rate penalty and the delay history);
            default zeros.
        """
        u0 = np.zeros(self.n_inputs) if u_init is None else np.asarray(u_init, float).reshape(self.n_inputs)
        self._u_prev = u0.copy()
        self._u_plan: np.ndarray | None = None
        self._history.reset(u0)
        self.last_result = None
        self._reset_solver()

    def _reset_solver(self) -> None:
        """Subclasses drop their warm start here."""

    @property
    def u(self) -> np.ndarray | None:
        """Input of the latest step (m,), or ``None`` before the first."""
        return None if self.last_result is None else self.last_result.u

    @property
    def u_plan(self) -> np.ndarray | None:
        """Plan of the latest step (Nh, m), or ``None`` before the first."""
        return None if self.last_result is None else self.last_result.u_plan

    @property
    def status(self) -> SolveStatus | None:
        """Status of the latest step, or ``None`` before the first."""
        return None if self.last_result is None else self.last_result.status

    def _fallback_plan(self, message: str) -> np.ndarray:
        """The previous plan shifted by one step (last input repeated), clipped into the bounds;
        before any plan exists, the previous input held. Warns with :class:`MPCFallbackWarning`."""
        warnings.warn(f"{type(self).__name__}: solver failed ({message}); using the shifted previous plan",
                      MPCFallbackWarning, stacklevel=3)
        log.warning("%s: solver failed (%s); falling back", type(self).__name__, message)
        if self._u_plan is None:
            plan = np.tile(self._u_prev, (self.horizon, 1))
        else:
            plan = np.vstack([self._u_plan[1:], self._u_plan[-1:]])
        if self.u_bounds is not None:
            plan = np.clip(plan, self.u_bounds[0], self.u_bounds[1])
        return plan

    def observe_applied(self, u) -> None:
        """Record the input actually applied after the latest step.

        A hardware loop calls this when its safety filter clamped the command or it applied a
        fallback, so that the rate penalty and the delay history use what the plant received.

        Parameters
        ----------
        u : array_like, shape (m,)
        """
        u = as_vector("u", u, self.n_inputs)
        self._u_prev = u.copy()
        self._history.replace_last_input(u)

    def _finish(self, u_plan: np.ndarray, y_pred: np.ndarray, cost: float, status: SolveStatus,
                t0: float, message: str = "", iterations: int | None = None) -> MPCResult:
        u = u_plan[0].copy()
        self._u_prev = u
        self._u_plan = u_plan
        self._history.record_input(u)
        res = MPCResult(u, u_plan, y_pred, cost, status, time.perf_counter() - t0, message, iterations)
        self.last_result = res
        return res

    def _finish_lazy(self, U: np.ndarray, evaluate, args: tuple, t0: float,
                     box: tuple[np.ndarray, np.ndarray] | None) -> MPCResult:
        """As :meth:`_finish` for an optimal plan ``U`` (Nh m,) whose predictions and cost
        ``evaluate(*args)`` computes on access (:class:`LazyMPCResult`). The solver meets the box bounds only to its
        tolerance (DAQP: about 1e-6 beyond them), so ``U`` is projected in place onto ``box``, the
        stacked ``(lo, hi)`` of the horizon (or ``None`` without bounds), before use."""
        if box is not None:
            np.minimum(U, box[1], out=U)
            np.maximum(U, box[0], out=U)
        m = self.n_inputs
        u = U[:m].copy()
        u_plan = U.reshape(self.horizon, m)
        self._u_prev = u
        self._u_plan = u_plan
        self._history.record_input(u)
        res = LazyMPCResult(u, u_plan, evaluate, args, SolveStatus.OPTIMAL, time.perf_counter() - t0)
        self.last_result = res
        return res

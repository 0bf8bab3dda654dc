"""What one MPC step returns: the input to apply, the plan behind it and how it was obtained."""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

__all__ = ["SolveStatus", "MPCResult", "LazyMPCResult", "MPCFallbackWarning", "UnstableModelWarning",
           "OpenLoopPlan"]


class SolveStatus(enum.Enum):
    """Outcome of one controller step.

    ``OPTIMAL``
        The solver reported convergence; ``u`` is the first input of its solution.
    ``INACCURATE``
        The solver stopped at its iteration limit but its iterate satisfies the model's dynamics
        and the constraints to tolerance; it is used as is.
    ``NOT_CONVERGED``
        An iterative controller (:class:`~softkoop.mpc.IteratedKBMPC`) reached its iteration cap
        before its convergence test held. ``u_plan`` is its last iterate: it meets the input
        bounds and its exact cost is not above the warm start's, so it is a valid plan and is
        applied as is (a loop treats it like ``OPTIMAL``); ``message`` says how far it was from
        converging and ``MPCResult.iterations`` how many iterations it used.
    ``FALLBACK``
        The solver failed; ``u_plan`` is the previous plan shifted by one step (the last input
        repeated), clipped into the input bounds. A :class:`MPCFallbackWarning` was issued.

    Every status but ``FALLBACK`` is a plan the controller computed for this step.
    """

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"
    NOT_CONVERGED = "not_converged"
    FALLBACK = "fallback"


class MPCFallbackWarning(RuntimeWarning):
    """Issued when a solver fails and a controller falls back to its shifted previous plan."""


class UnstableModelWarning(UserWarning):
    """Issued when a controller is built on a model whose lifted rollout is unstable (spectral
    radius of ``A`` above 1): its multi-step predictions diverge, so a controller that predicts in
    the lifted state (K-BMPC) may track far worse than the model's one-step accuracy suggests."""


@dataclass(frozen=True)
class MPCResult:
    """One step of a receding-horizon controller.

    Parameters
    ----------
    u : ndarray, shape (m,)
        Input to apply now (``u_plan[0]``), in the plant's input units.
    u_plan : ndarray, shape (Nh, m)
        Planned inputs over the horizon.
    y_pred : ndarray, shape (Nh + 1, n_ref)
        Predicted tracked outputs ``C_ref y[i]`` for ``i = 0..Nh`` under ``u_plan``; row 0 is the
        current (measured) one.
    cost : float
        Value of the MPC cost of ``u_plan`` over predictions ``1..Nh`` (the constant term of the
        current output is left out).
    status : SolveStatus
        How the plan was obtained.
    solve_time : float
        Wall time of the whole step in s (lifting, building the QP/NLP data and solving).
    message : str
        The solver's own status text when it did not report success, else ``""``.
    iterations : int or None
        Iterations the controller used at this step (IteratedKBMPC: condensed QPs solved), or
        None when it does not report them.
    """

    u: np.ndarray
    u_plan: np.ndarray
    y_pred: np.ndarray
    cost: float
    status: SolveStatus
    solve_time: float
    message: str = ""
    iterations: int | None = None


class LazyMPCResult(MPCResult):
    """An :class:`MPCResult` whose ``y_pred`` and ``cost`` are computed on first access.

    The condensed controllers (K-MPC, K-BMPC) return it, so that a loop that only applies ``u``
    does not pay for the predictions: ``evaluate(*args) -> (y_pred, cost)`` runs once, on that
    step's data ``args`` (copies, or arrays that later steps and :meth:`~softkoop.mpc.KMPC.set_model`
    replace rather than change). In every other respect it is the frozen :class:`MPCResult` (equality, repr, fields).
    """

    def __init__(self, u: np.ndarray, u_plan: np.ndarray, evaluate, args: tuple, status: SolveStatus,
                 solve_time: float, message: str = "") -> None:
        d = self.__dict__
        d["u"], d["u_plan"], d["status"], d["solve_time"], d["message"] = u, u_plan, status, solve_time, message
        d["iterations"] = None
        d["_evaluate"], d["_args"] = evaluate, args

    def _value(self, i: int):
        d = self.__dict__
        if "_values" not in d:
            y_pred, cost = d["_evaluate"](*d["_args"])
            d["_values"] = (y_pred, float(cost))
        return d["_values"][i]

    @property
    def y_pred(self) -> np.ndarray:
        """Predicted tracked outputs (Nh + 1, n_ref), computed on first access."""
        return self._value(0)

    @property
    def cost(self) -> float:
        """Cost of ``u_plan``, computed on first access."""
        return self._value(1)


@dataclass(frozen=True)
class OpenLoopPlan:
    """An input sequence computed offline on a model, and the model's trajectory under it.

    Parameters
    ----------
    x : ndarray, shape (T + 1, n_x)
        Model (snapshot) states; ``x[0]`` is the initial state.
    u : ndarray, shape (T, m)
        Inputs; ``u[k]`` is held from step ``k`` to ``k + 1``.
    solve_time : float
        Total wall time spent computing the plan, s.
    """

    x: np.ndarray
    u: np.ndarray
    solve_time: float = 0.0

    def __len__(self) -> int:
        return self.u.shape[0]

"""What the baseline models share: the model base, argument checks, the history error, the validation split."""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .._validation import as_matrix, as_vector, check_int
from .._model import DynamicalModel
from ..data.timing import sample_time
from ..data.trajectory import Trajectory, as_trajectories

__all__ = ["MissingHistoryError", "BaselineModel", "validation_split"]


def validation_split(data: Trajectory | Sequence[Trajectory], fraction: float = 0.2, *,
                     min_samples: int = 10) -> tuple[list[Trajectory], list[Trajectory]]:
    """Carve a validation split out of TRAINING data: the last ``fraction`` of every trajectory.

    The split is by time (no sample of a validation piece lies inside a fitting piece), so one-step
    or free-run errors on it are not inflated by neighbouring training rows. Trajectories whose tail
    would be shorter than ``min_samples`` stay whole in the fitting part.

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        Training data only (never the test windows).
    fraction : float, default 0.2
        Share of each trajectory held out, in (0, 1).
    min_samples : int, default 10
        Shortest validation piece kept.

    Returns
    -------
    fit, val : list of Trajectory
        ``val`` may be empty when every trajectory is too short.
    """
    trajs = as_trajectories("data", data)
    f = float(fraction)
    if not 0.0 < f < 1.0:
        raise ValueError(f"fraction: expected a number in (0, 1), received {fraction!r}")
    min_samples = check_int("min_samples", min_samples, 2)
    fit, val = [], []
    for tr in trajs:
        n_val = int(round(f * len(tr)))
        if n_val < min_samples or len(tr) - n_val < min_samples:
            fit.append(tr)
            continue
        fit.append(tr.slice(0, len(tr) - n_val))
        val.append(tr.slice(len(tr) - n_val, len(tr)))
    return fit, val


class MissingHistoryError(ValueError):
    """``simulate`` of a model with delays was called without ``history=(y_past, u_past)``."""


class BaselineModel(DynamicalModel):
    """Shape bookkeeping of the baselines on the shared :class:`~softkoop._model.DynamicalModel`.

    ``fit`` stores the dimensions, ``Ts_`` and the training ranges; ``simulate`` checks its arguments,
    refuses inputs far outside the training range and marks a diverging rollout (rows ``inf`` from the
    step it leaves ``divergence_factor`` times the training output range). ``predict_trajectory`` is
    the base's. Subclasses implement ``_fit(trajs)`` and ``_simulate(y0, u, history)``; ``n_delays``
    is the number of past samples ``simulate`` needs (0 when ``history`` is optional). ``history`` may
    hold more rows than that: a model uses the last ``n_delays`` of them, and the state-space models
    estimate their initial state from all of them.
    """

    n_delays: int = 0

    def fit(self, data: Trajectory | Sequence[Trajectory]) -> "BaselineModel":
        """Identify the model from one trajectory or a list of them (rows are samples).

        Returns
        -------
        self
        """
        trajs = as_trajectories("data", data)
        self.n_outputs_ = trajs[0].n_outputs
        self.n_inputs_ = trajs[0].n_inputs
        self.Ts_ = sample_time([tr.t for tr in trajs], name="data")
        self._record_range(np.vstack([tr.y for tr in trajs]), np.vstack([tr.u for tr in trajs]))
        self._fit(trajs)
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "n_outputs_"):
            raise RuntimeError(f"{type(self).__name__}: call fit(...) before simulate(...)")

    def _check_history(self, history: Any, required: int, *, optional: bool) -> tuple | None:
        n, m = self.n_outputs_, self.n_inputs_
        if history is None:
            if optional or required == 0:
                return None
            raise MissingHistoryError(
                f"history: this {type(self).__name__} uses {required} past sample(s); pass "
                f"history=(y_past ({required}, {n}), u_past ({required}, {m})), oldest row first")
        if not isinstance(history, (tuple, list)) or len(history) != 2:
            raise TypeError(f"history: expected a pair (y_past, u_past), received {type(history).__name__}")
        if not optional:
            return self._history_arrays(history, required)
        y_past = as_matrix("history[0] (y_past)", history[0], cols=n)
        u_past = as_matrix("history[1] (u_past)", history[1], cols=m, rows=y_past.shape[0])
        return y_past, u_past

    def simulate(self, y0: Any, u: Any, history: tuple[Any, Any] | None = None) -> np.ndarray:
        """Free-run simulation from ``y0`` under inputs ``u``.

        Parameters
        ----------
        y0 : array_like, shape (n,)
            Output at step 0.
        u : array_like, shape (T, m)
            Inputs ``u[0..T-1]``, ``u[k]`` held from step k to k+1.
        history : tuple (y_past (h, n), u_past (h, m)), optional
            The h samples before ``y0``, oldest first; required (``h >= n_delays``) for models with delays.

        Returns
        -------
        ndarray, shape (T + 1, n)
            Row 0 is ``y0``; rows from a divergence step on are ``inf``.
        """
        self._check_fitted()
        y0 = as_vector("y0", y0, self.n_outputs_)
        u = as_matrix("u", u, cols=self.n_inputs_)
        self._check_input_range(u)
        return self._mark_divergence(np.asarray(self._simulate(y0, u, history), dtype=float))

    def _fit(self, trajs: list[Trajectory]) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _simulate(self, y0: np.ndarray, u: np.ndarray, history: Any) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

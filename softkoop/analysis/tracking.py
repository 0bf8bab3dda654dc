"""Short-horizon prediction errors and settling times used by the Ch. 5 pages.

* :func:`tip_error`: the mean error of ``horizon``-step free-run predictions started from the
  recorded states of a trajectory (Sec. 5.2's check of a load-aware model at a given load).
* :func:`settle_time`: the time after which a signal stays within a tolerance of its target
  (Fig. 5.6: "the payload estimate stays within 25 g after about 15 s").
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .._validation import as_vector, check_int, check_positive
from ..data.trajectory import Trajectory

__all__ = ["tip_error", "settle_time"]


def tip_error(model: Any, traj: Trajectory, horizon: int = 10, *, stride: int = 5,
              columns: Sequence[int] | None = None, history: int | None = None, **simulate_kwargs: Any) -> float:
    """Mean Euclidean error of ``horizon``-step predictions from recorded states of ``traj``.

    From every ``stride``-th sample ``s >= history`` (with ``s + horizon`` inside the trajectory) the model is
    simulated freely for ``horizon`` steps under the recorded inputs ``u[s:s + horizon]``; the
    error is ``|y_hat[s + horizon] - y[s + horizon]|`` over ``columns``.

    Parameters
    ----------
    model : fitted model with ``simulate(y0, u, history=..., **simulate_kwargs)``
        Koopman models, baselines and the load-aware models (pass the load as ``w=...``).
    traj : Trajectory
        Recorded outputs ``y (T, n)`` and inputs ``u (T, m)``.
    horizon : int, default 10
        Prediction steps (10 steps of 0.05 s = 0.5 s in Sec. 5.2).
    stride : int, default 5
        Samples between prediction starts.
    columns : sequence of int, optional
        Output columns compared (default all; the tip of the 3-link arm is ``[4, 5]``).
    history : int, optional
        Past samples before the first prediction start. Pass the same value for every model compared
        (e.g. :func:`~softkoop.analysis.evaluation.history_length` of all of them) so that every model is
        scored on the same windows; default: what ``model`` itself needs (its ``n_delays``).
    **simulate_kwargs
        Passed to ``model.simulate``.

    Returns
    -------
    float
        Mean error in output units; ``inf`` if a prediction diverged.
    """
    if not isinstance(traj, Trajectory):
        raise TypeError(f"traj: expected a Trajectory, received {type(traj).__name__}")
    H = check_int("horizon", horizon, 1)
    stride = check_int("stride", stride, 1)
    d = int(getattr(model, "n_delays", 0) or 0)
    cols = np.arange(traj.y.shape[1]) if columns is None else np.asarray(columns, dtype=int).ravel()
    if cols.size == 0 or cols.min() < 0 or cols.max() >= traj.y.shape[1]:
        raise ValueError(f"columns: expected indices in 0..{traj.y.shape[1] - 1}, received {cols.tolist()}")
    h = d if history is None else check_int("history", history, 0)
    if h < d:
        raise ValueError(f"history: expected at least the model's {d} delays, received {h}")
    starts = range(h, len(traj) - H, stride)
    if len(starts) == 0:
        raise ValueError(f"traj: expected more than {h + H} samples for horizon {H}, received {len(traj)}")
    errors = []
    for s in starts:
        hist = (traj.y[s - d:s], traj.u[s - d:s]) if d else None
        y_hat = model.simulate(traj.y[s], traj.u[s:s + H], history=hist, **simulate_kwargs)
        errors.append(np.linalg.norm(y_hat[-1, cols] - traj.y[s + H, cols]))
    return float(np.mean(errors))


def settle_time(t: Any, x: Any, target: float, tol: float) -> float:
    """First time after which ``|x - target| <= tol`` for good.

    Parameters
    ----------
    t : array_like, shape (T,)
        Time stamps in s.
    x : array_like, shape (T,)
        The signal (e.g. a payload estimate in kg).
    target, tol : float
        Target value and tolerance, in the units of ``x``.

    Returns
    -------
    float
        ``t[0]`` if the signal is always within tolerance, ``inf`` if it leaves it at the last
        sample, otherwise the time stamp after its last excursion.
    """
    t = as_vector("t", t)
    x = as_vector("x", x, t.size)
    tol = check_positive("tol", tol, strict=False)
    bad = np.nonzero(np.abs(x - float(target)) > tol)[0]
    if bad.size == 0:
        return float(t[0])
    return float(t[bad[-1] + 1]) if bad[-1] + 1 < t.size else float("inf")

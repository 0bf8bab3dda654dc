"""Error measures used by the thesis: RMSE / NRMSE (3.67-3.68), tracking error (4.18), and the
zero-response-normalized prediction error of Fig. 3.4.

NRMSE follows (3.68) exactly: each output's RMSE is divided by that output's range "observed over all
trials", so the caller passes that range (:func:`output_range` of every trial, training and
validation) or the trials themselves. The older variant that normalizes by the range of the scored
data only is kept under an explicit label, ``range_from="scored"``. The "Std. Dev." column of Table
3.3 is the sample standard deviation (``ddof = 1``) of the per-output NRMSEs, :func:`nrmse_summary`.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .._validation import as_matrix, as_vector
from ..data.tracking import tracking_error

__all__ = ["rmse", "nrmse", "nrmse_summary", "output_range", "mean_euclidean_error", "normalized_error"]


def _pair(y: Any, y_hat: Any, name: str = "y_hat") -> tuple[np.ndarray, np.ndarray]:
    y = as_matrix("y", y)
    y_hat = as_matrix(name, y_hat, cols=y.shape[1], rows=y.shape[0], finite=False)
    return y, y_hat


def rmse(y: Any, y_hat: Any) -> np.ndarray:
    """Root-mean-square error per output (3.67), shape (n,)."""
    y, y_hat = _pair(y, y_hat)
    return np.sqrt(np.mean((y - y_hat) ** 2, axis=0))


def output_range(trials: Sequence[Any]) -> np.ndarray:
    """``y_max - y_min`` per output over all ``trials`` (Trajectory objects or ``(T, n)`` arrays), shape (n,)."""
    if isinstance(trials, np.ndarray) or not isinstance(trials, (list, tuple)) or not trials:
        raise TypeError("trials: expected a non-empty list of Trajectory or (T, n) arrays, "
                        f"received {type(trials).__name__}")
    ys = [as_matrix(f"trials[{i}]", getattr(t, "y", t)) for i, t in enumerate(trials)]
    n = ys[0].shape[1]
    for i, y in enumerate(ys):
        if y.shape[1] != n:
            raise ValueError(f"trials[{i}]: expected {n} output columns, received {y.shape[1]}")
    Y = np.vstack(ys)
    return Y.max(axis=0) - Y.min(axis=0)


def nrmse(y: Any, y_hat: Any, *, y_range: Any = None, trials: Sequence[Any] | None = None,
          range_from: str | None = None) -> np.ndarray:
    """RMSE per output (3.67) over the output's range, in percent (3.68), shape (n,).

    Exactly one normalization must be chosen:

    Parameters
    ----------
    y, y_hat : array_like, shape (N, n)
        Measured and predicted outputs (all scored samples, pooled).
    y_range : array_like, shape (n,), optional
        ``y_max - y_min`` per output over all trials, as (3.68) (see :func:`output_range`).
    trials : list of Trajectory or (T, n) arrays, optional
        All trials; the range is taken over them.
    range_from : {"scored"}, optional
        The older, labelled variant: the range of ``y`` itself (e.g. the validation data only).
    """
    y, y_hat = _pair(y, y_hat)
    given = [v is not None for v in (y_range, trials, range_from)]
    if sum(given) != 1:
        raise ValueError("nrmse: expected exactly one of y_range=, trials= or range_from='scored' (3.68 "
                         f"normalizes by the range over all trials), received {sum(given)}")
    if range_from is not None:
        if range_from != "scored":
            raise ValueError(f"range_from: expected 'scored', received {range_from!r}")
        span = y.max(axis=0) - y.min(axis=0)
    elif trials is not None:
        span = output_range(trials)
    else:
        span = as_vector("y_range", y_range, y.shape[1])
    if span.shape != (y.shape[1],):
        raise ValueError(f"trials: expected {y.shape[1]} output columns, received {span.shape[0]}")
    if np.any(span <= 0):
        raise ValueError("y_range: expected every output to vary over the data to normalize by its range, "
                         f"received constant columns {np.flatnonzero(span <= 0).tolist()}")
    return 100.0 * rmse(y, y_hat) / span


def nrmse_summary(per_output: Any) -> tuple[float, float]:
    """``(mean, sample standard deviation with ddof = 1)`` of per-output NRMSEs (Table 3.3 "Avg.", "Std. Dev.")."""
    v = as_vector("per_output", per_output, finite=False)
    if v.size < 2:
        raise ValueError(f"per_output: expected at least 2 outputs for a sample standard deviation, received {v.size}")
    if not np.all(np.isfinite(v)):
        return float("inf"), float("inf")
    return float(np.mean(v)), float(np.std(v, ddof=1))


def mean_euclidean_error(y: Any, y_ref: Any) -> float:
    """Mean Euclidean distance between rows (4.18, :func:`softkoop.data.tracking.tracking_error`);
    same units as y. A non-finite ``y_ref`` (a diverged prediction) gives ``inf``."""
    y, y_ref = _pair(y, y_ref, "y_ref")
    return float(np.mean(tracking_error(y, y_ref, finite=False)))


def normalized_error(y: Any, y_hat: Any, y_zero: Any) -> float:
    """Mean Euclidean prediction error divided by that of the zero-input response ``y_zero`` (Fig. 3.4)."""
    _pair(y, y_hat)
    _pair(y, y_zero, "y_zero")
    return mean_euclidean_error(y, y_hat) / mean_euclidean_error(y, y_zero)

"""What a tracking controller sees of a reference, and how far the tracked outputs are from it.

:func:`window` is the one reference window of the package: :func:`softkoop.mpc.run_closed_loop`,
the hardware :class:`~softkoop.hardware.ControlLoop` and :class:`~softkoop.hardware.Playback` (whose
"reference" is its input table) all take their rows through it. :func:`tracking_error` is the
tracking error (4.18), the Euclidean distance per step between the tracked outputs ``C_ref y[k]``
and the reference ``ref[k]``; :func:`softkoop.analysis.metrics.mean_euclidean_error` is its mean.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import as_array, check_int

__all__ = ["window", "tracking_error"]


def window(ref: Any, k: int, horizon: int, *, lead: int = 1) -> np.ndarray:
    """The rows a controller needs at step ``k``: ``k + lead .. k + lead + horizon - 1``.

    Parameters
    ----------
    ref : Reference or array_like, shape (T, d)
        A :class:`~softkoop.data.references.Reference` (its ``y``) or the rows themselves.
    k : int
        Current step (>= 0).
    horizon : int
        Number of rows (>= 1).
    lead : int, default 1
        Offset of the first row: 1 for an MPC (the targets of the next ``horizon`` instants), 0 for
        an input table played from the current step.

    Returns
    -------
    ndarray, shape (horizon, d)
        A copy; rows past the end of the reference repeat its last row.
    """
    y = as_array("ref", getattr(ref, "y", ref), (None, None))
    if y.shape[0] == 0:
        raise ValueError("ref: expected at least 1 row, received 0")
    k, horizon = check_int("k", k, 0), check_int("horizon", horizon, 1)
    first = k + check_int("lead", lead, 0)
    return y[np.minimum(np.arange(first, first + horizon), y.shape[0] - 1)]


def tracking_error(y_tracked: Any, reference: Any, *, finite: bool = True) -> np.ndarray:
    """Euclidean distance per step between tracked outputs and reference, both (T, n_ref) (4.18).

    Parameters
    ----------
    y_tracked, reference : array_like, shape (T, n_ref)
        Same units (m in the thesis's tasks).
    finite : bool, default True
        Refuse NaN or infinite entries; ``False`` lets a diverged prediction give ``inf``.

    Returns
    -------
    ndarray, shape (T,)
    """
    a = as_array("y_tracked", y_tracked, (None, None), finite=finite)
    b = as_array("reference", reference, a.shape, finite=finite)
    return np.linalg.norm(a - b, axis=1)

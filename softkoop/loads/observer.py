"""The online load observer of Algorithm 8 (thesis Ch. 5.1.4).

At every step the observer records the newest output and the input applied before it. Every
``N_e`` steps (``k mod N_e == 0``) it estimates the load from the last ``N_w`` one-step pairs
(5.7, :func:`~softkoop.loads.estimation.estimate_load`) and sets the current estimate to the mean
of that new estimate and the previous ``N_r`` estimates (fewer at the start); between updates the
estimate is held. Until the first estimate, the estimate is ``w0``.

The thesis's text ("the average of the new load estimate and the previous N_r load estimates")
and its Algorithm 8 (``mean(w'[j], w_bar[k-1], ..., w_bar[k-N_r])``, the previous *per-step*
estimates) differ; both are offered: ``average="estimates"`` (default) is the mean over the raw
window estimates ``w'[j - N_r] .. w'[j]``, ``average="steps"`` is Algorithm 8 as printed (the
values held between updates count once per step; fewer at the start).
"""
from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from .._validation import as_vector, check_int
from .estimation import LoadEstimate, check_bounds, estimate_load
from .lifting import check_load

__all__ = ["LoadObserver"]


class LoadObserver:
    """Receding-window load observer (Algorithm 8).

    Parameters
    ----------
    model : load-aware Koopman model (:mod:`softkoop.loads.models`)
    n_window : int
        ``N_w``: one-step pairs per estimate (5.5-5.6).
    n_update : int
        ``N_e``: steps between estimates.
    n_average : int
        ``N_r``: previous estimates averaged with the new one (0 = no averaging).
    w0 : array_like (p,), optional
        Estimate before the first update (default zeros).
    bounds : (lo, hi), optional
        Box on each estimate (:func:`scipy.optimize.lsq_linear`).
    min_pairs : int, default 1
        Fewest one-step pairs an estimate may use while the window fills.
    pin_constant : bool, default True
        See :mod:`softkoop.loads.estimation`.
    average : {"estimates", "steps"}, default "estimates"
        What the new estimate is averaged with (see the module docstring).

    Attributes
    ----------
    w : ndarray (p,)
        Current estimate ``w_bar[k]``.
    k : int
        Steps taken since :meth:`reset`.
    update_steps : list of int
        The steps k at which an estimate was made.
    estimates : list of LoadEstimate
        The raw window estimates ``w'[j]``.
    """

    def __init__(self, model: Any, n_window: int, n_update: int, n_average: int = 0, *, w0: Any = None,
                 bounds: Any = None, min_pairs: int = 1, pin_constant: bool = True,
                 average: str = "estimates") -> None:
        if average not in ("estimates", "steps"):
            raise ValueError(f"average: expected 'estimates' or 'steps', received {average!r}")
        self.average = average
        self.model = model
        self.n_window = check_int("n_window", n_window, 1)
        self.n_update = check_int("n_update", n_update, 1)
        self.n_average = check_int("n_average", n_average, 0)
        self.min_pairs = check_int("min_pairs", min_pairs, 1)
        self.p = int(model.n_loads_)
        self.bounds = check_bounds(bounds, self.p)
        self.pin_constant = pin_constant
        self._w0 = np.zeros(self.p) if w0 is None else check_load("w0", w0, self.p, rows=1)[0]
        self.reset()

    def reset(self, w0: Any = None) -> None:
        """Forget all measurements and estimates; the estimate becomes ``w0`` (default the constructor's)."""
        if w0 is not None:
            self._w0 = check_load("w0", w0, self.p, rows=1)[0]
        L = self.n_window + self.model.n_delays + 1
        self._y: deque = deque(maxlen=L)
        self._u: deque = deque(maxlen=L - 1)
        self.w = self._w0.copy()
        self._w_steps: deque = deque(maxlen=max(self.n_average, 1))
        self.k = 0
        self.update_steps: list[int] = []
        self.estimates: list[LoadEstimate] = []

    def step(self, y: Any, u_prev: Any = None) -> np.ndarray:
        """Record ``y[k]`` and ``u[k-1]`` (``None`` at the first step); return ``w_bar[k]`` (p,)."""
        y = as_vector("y", y, self.model.n_outputs_)
        if self._y and u_prev is None:
            raise ValueError("u_prev: expected the input applied since the previous step, received None")
        if self._y:
            self._u.append(as_vector("u_prev", u_prev, self.model.n_inputs_))
        self._y.append(y)
        n_pairs = len(self._y) - self.model.n_delays - 1
        if self.k % self.n_update == 0 and n_pairs >= self.min_pairs:
            est = estimate_load(self.model, np.array(self._y), np.array(self._u), bounds=self.bounds,
                                pin_constant=self.pin_constant)
            self.estimates.append(est)
            self.update_steps.append(self.k)
            if self.average == "estimates":
                recent = [e.w for e in self.estimates[-(self.n_average + 1):]]
            else:
                recent = [est.w] + (list(self._w_steps) if self.n_average else [])
            self.w = np.mean(recent, axis=0)
        self._w_steps.append(self.w.copy())
        self.k += 1
        return self.w.copy()

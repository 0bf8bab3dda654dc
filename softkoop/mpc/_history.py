"""Delay embedding inside a controller: measured outputs -> the model's snapshot state.

A model with ``d`` delays steps the snapshot state
``x = [y_k, y_{k-1}, ..., y_{k-d}, u_{k-1}, ..., u_{k-d}]`` (3.18, 4.15) of dimension
``n + (n + m) d``. A controller's ``step`` accepts either that ``x`` or just the newest output ``y_k``;
in the second case this helper keeps the last ``d + 1`` outputs and the last ``d`` applied inputs.
Before ``d`` steps have passed the history is filled with the first output and the initial input
(the plant at rest).

This is the one history convention of the package: K-MPC, K-BMPC and K-NMPC keep one through their
common base, KL-MPC through its inner controller, and the adaptive controller
(:class:`softkoop.mpc.AdaptiveKoopman`) forms its snapshot pairs from one. Its length is what the model
answers to :meth:`~softkoop.DynamicalModel.history_needed` (:meth:`StateHistory.for_model`).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["StateHistory"]


class StateHistory:
    """Keeps output/input history for a model with ``n_delays`` delays.

    Parameters
    ----------
    n, m : int
        Output and input dimensions.
    n_delays : int
        Number of delays ``d``.
    embed : callable or None
        ``embed(y_hist (d+1, n) newest last, u_hist (d, m) newest last) -> x (n_x,)``; ``None``
        uses the layout of the module docstring.
    """

    def __init__(self, n: int, m: int, n_delays: int, embed: Callable | None = None) -> None:
        self.n, self.m, self.d = n, m, n_delays
        self.n_x = n + (n + m) * n_delays
        self._embed = embed
        self._y: np.ndarray | None = None
        self._u = np.zeros((n_delays, m))

    @classmethod
    def for_model(cls, model, embed: Callable | None = None) -> "StateHistory":
        """The history a fitted ``model`` needs: ``n_outputs_``, ``n_inputs_`` and ``history_needed()`` delays."""
        return cls(int(model.n_outputs_), int(model.n_inputs_), int(model.history_needed()), embed)

    def reset(self, u_init: np.ndarray | None = None) -> None:
        """Forget the output history; the input history becomes ``u_init`` (default zeros)."""
        self._y = None
        self._u = np.zeros((self.d, self.m)) if u_init is None else np.tile(u_init, (self.d, 1))

    def state(self, x_or_y: np.ndarray) -> np.ndarray:
        """The snapshot state (n_x,) from ``x`` (n_x,) itself or the newest output ``y`` (n,)."""
        if type(x_or_y) is np.ndarray and x_or_y.dtype == np.float64:
            v = x_or_y
        elif x_or_y is None or np.iscomplexobj(x_or_y):
            raise TypeError(f"x: expected real values of shape ({self.n_x},) or ({self.n},), received "
                            f"{'None' if x_or_y is None else 'complex'}")
        else:
            try:
                v = np.asarray(x_or_y, float)
            except (TypeError, ValueError) as exc:
                raise TypeError(f"x: expected a numeric array, received {type(x_or_y).__name__}") from exc
        if v.shape == (self.n_x,):
            if not np.isfinite(v.sum()):
                raise ValueError("x: expected finite values, received NaN or infinite entries")
            return v
        if v.shape != (self.n,):
            raise ValueError(f"x: expected the snapshot state of shape ({self.n_x},) or the output of shape "
                             f"({self.n},), received {v.shape}")
        if not np.isfinite(v).all():
            raise ValueError("x: expected finite values, received NaN or infinite entries")
        if self._y is None:
            self._y = np.tile(v, (self.d + 1, 1))
        else:
            self._y = np.vstack([self._y[1:], v])
        if self._embed is not None:
            return np.asarray(self._embed(self._y, self._u), dtype=float)
        return np.concatenate([self._y[::-1].ravel(), self._u[::-1].ravel()])

    def record_input(self, u: np.ndarray) -> None:
        """Store the input applied after the latest output."""
        if self.d:
            self._u = np.vstack([self._u[1:], u])

    def replace_last_input(self, u: np.ndarray) -> None:
        """Overwrite the newest stored input (the command was changed before it was applied)."""
        if self.d:
            self._u[-1] = u

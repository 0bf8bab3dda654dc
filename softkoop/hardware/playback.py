"""An open-loop "controller" that plays an input table, for data collection through the control loop.

Use it with the loop's callable reference so that row ``k`` of the table is applied at tick ``k``
even when ticks are skipped::

    player = Playback(u)                       # u (T, m), e.g. softkoop.data.inputs.ramp_and_hold(...)
    ControlLoop(rate, out, src, player, reference=player.window, ...)
"""
from __future__ import annotations

import numpy as np

from .._moved import moved_names
from .._validation import as_matrix, check_int
from ..data.tracking import window
from ..mpc.protocol import ControllerBase
from ..mpc.result import MPCResult, SolveStatus

__all__ = ["Playback"]
__getattr__ = moved_names(__name__)                 # PlaybackResult, PlaybackStatus: softkoop._moved.MOVED

_NO_PREDICTION = np.zeros((0, 0))
_NO_PREDICTION.flags.writeable = False


class Playback(ControllerBase):
    """Apply ``u[k]`` at tick ``k`` (the last row is held after the end); a :class:`softkoop.mpc.Controller`.

    Parameters
    ----------
    u : array_like, shape (T, m)
        Input table in V.
    horizon : int, default 10
        Rows handed out as the plan (used if a tick falls back to the shifted plan).
    """

    def __init__(self, u, horizon: int = 10):
        self.u = as_matrix("u", u)
        self.horizon = check_int("horizon", horizon, 1)
        self.n_inputs = int(self.u.shape[1])
        self.last_applied: np.ndarray | None = None

    def reset(self, u_init=None) -> None:
        """Forget the last applied command (the table itself is fixed)."""
        self.last_applied = None if u_init is None else np.asarray(u_init, float).copy()

    def observe_applied(self, u) -> None:
        """Keep the command the rig last received, ``(m,)`` V (the recording has them all)."""
        self.last_applied = np.asarray(u, float).copy()

    def window(self, k: int, horizon: int | None = None) -> np.ndarray:
        """Rows ``k .. k + horizon - 1`` of the table (the last row repeats; :func:`softkoop.data.tracking.window`
        with ``lead=0``)."""
        return window(self.u, k, horizon or self.horizon, lead=0)

    def step(self, y, window) -> MPCResult:
        """Hand out the table rows ``window`` (see :meth:`window`); ``y`` is ignored.

        Parameters
        ----------
        y : ndarray, shape (n,)
            The latest measured output (unused: playback is open loop).
        window : array_like, shape (Nh, m)
            Table rows for this tick and the next ones, V.

        Returns
        -------
        MPCResult
            ``u = window[0]`` (m,) and ``u_plan = window`` (Nh, m), status ``SolveStatus.OPTIMAL``,
            ``solve_time`` 0; no prediction (``y_pred`` of shape (0, 0), ``cost`` 0).
        """
        w = np.asarray(window, float)
        return MPCResult(w[0].copy(), w.copy(), _NO_PREDICTION, 0.0, SolveStatus.OPTIMAL, 0.0)

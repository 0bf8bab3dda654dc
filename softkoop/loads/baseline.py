"""L-MPC, the Ch. 5.3 baseline: linear MPC of a subspace state-space model (``softkoop.baselines``).

The model ``x+ = A x + B (u - ubar), y = C x + ybar`` is written as a lifted linear model on
``z = [x; 1]``::

    z+ = [[A, -B ubar], [0, 1]] z + [B; 0] u,      y = [C, ybar] z

and handed to :class:`softkoop.mpc.KMPC`. The state is not measured: at each step it is the
least-squares state that explains the last ``n_window + 1`` outputs given the inputs between them
(:meth:`softkoop.baselines.SubspaceModel.initial_state` with a history), a moving-window observer.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import check_int
from ..mpc import KMPC, MPCWeights

__all__ = ["subspace_mpc"]


def subspace_mpc(model: Any, horizon: int, weights: MPCWeights = MPCWeights(), *, n_window: int = 10,
                 output_selection: Any = None, u_bounds: Any = None, constraints: Any = None,
                 solver_settings: dict | None = None) -> KMPC:
    """A :class:`softkoop.mpc.KMPC` on a fitted :class:`softkoop.baselines.SubspaceModel` (L-MPC).

    Parameters
    ----------
    model : SubspaceModel (fitted)
        Needs ``A_``, ``B_``, ``C_``, ``u_offset_``, ``y_offset_``, ``Ts_`` and ``initial_state``.
    horizon : int
        ``N_h`` (steps).
    weights : MPCWeights
    n_window : int, default 10
        Past steps used to estimate the state (``n_window * n_outputs >= order`` for observability).
    output_selection, u_bounds, constraints, solver_settings
        As :class:`softkoop.mpc.KMPC`.
    """
    L = check_int("n_window", n_window, 1)
    A, B, C = model.A_, model.B_, model.C_
    nx, m = B.shape
    n = C.shape[0]
    Az = np.block([[A, -(B @ model.u_offset_)[:, None]], [np.zeros((1, nx)), np.ones((1, 1))]])
    Bz = np.vstack([B, np.zeros((1, m))])
    Cz = np.hstack([C, model.y_offset_[:, None]])

    def lift(x: np.ndarray) -> np.ndarray:
        # x = [y_k, y_{k-1}, ..., y_{k-L}, u_{k-1}, ..., u_{k-L}] (newest first)
        ys = x[:n * (L + 1)].reshape(L + 1, n)[::-1]
        us = x[n * (L + 1):].reshape(L, m)[::-1]
        xk = model.initial_state(ys[-1], us[-1], history=(ys[:-1], us))
        return np.append(xk, 1.0)

    return KMPC.from_matrices(Az, Bz, Cz, horizon, weights, lift=lift, n_delays=L, Ts=model.Ts_,
                              output_selection=output_selection, u_bounds=u_bounds, constraints=constraints,
                              solver_settings=solver_settings)

"""L-MPC of thesis Ch. 4.3.5 and Ch. 5.3: linear MPC on a subspace-identified state-space model.

This is the package's one L-MPC: Ch. 4.3 and Ch. 5.3 both use :func:`subspace_mpc` (Ch. 5.3's
10-sample estimator window is ``n_past=10``).

The thesis's L-MPC is K-MPC with the linear state-space model in place of the lifted model. Two
things differ from a Koopman model and are handled here, so that :class:`softkoop.mpc.KMPC` can be
reused unchanged:

* **Offsets.** :class:`softkoop.baselines.SubspaceModel` works on deviations,
  ``x+ = A x + B (u - ubar)``, ``y = C x + ybar``. Augmenting the state with a constant 1,
  ``xa = [x; 1]``, gives the equivalent model without offsets::

      xa+ = [[A, -B ubar], [0, 1]] xa + [B; 0] u,     y = [C, ybar] xa.

* **The state is not measured.** At every step it is estimated from the last ``n_past + 1``
  measured outputs and ``n_past`` applied inputs by least squares
  (:meth:`SubspaceModel.initial_state` with a history), a moving-window observer. KMPC keeps that
  history itself (its delay embedding), and the estimator is passed as its ``lift``.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import check_int
from .cost import MPCWeights
from .kmpc import KMPC

__all__ = ["augmented_matrices", "WindowStateEstimator", "subspace_mpc"]


def augmented_matrices(model: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Aa (nx+1, nx+1), Ba (nx+1, m), Ca (n, nx+1))`` of the offset-free augmented model.

    Parameters
    ----------
    model : SubspaceModel
        Fitted, with ``A_, B_, C_, y_offset_, u_offset_``.
    """
    missing = [a for a in ("A_", "B_", "C_", "u_offset_", "y_offset_") if not hasattr(model, a)]
    if missing and hasattr(model, "fit"):
        raise ValueError(f"model: L-MPC needs a fitted model, received an unfitted {type(model).__name__} "
                         f"(call fit(...) first)")
    if missing or not hasattr(model, "initial_state"):
        raise TypeError(f"model: L-MPC expects a fitted softkoop.baselines.SubspaceModel, received "
                        f"{type(model).__name__}")
    A, B, C = model.A_, model.B_, model.C_
    nx, m = B.shape
    Aa = np.zeros((nx + 1, nx + 1))
    Aa[:nx, :nx] = A
    Aa[:nx, nx] = -B @ model.u_offset_
    Aa[nx, nx] = 1.0
    Ba = np.vstack([B, np.zeros((1, m))])
    Ca = np.hstack([C, model.y_offset_[:, None]])
    return Aa, Ba, Ca


class WindowStateEstimator:
    """Least-squares state of a :class:`SubspaceModel` from a window of past outputs and inputs.

    Parameters
    ----------
    model : SubspaceModel
        Fitted model.
    n_past : int
        ``L``: past samples used besides the newest output (``(L + 1) n >= nx`` for observability).

    Notes
    -----
    Called with the snapshot state of KMPC's delay embedding,
    ``x = [y_k, y_{k-1}, ..., y_{k-L}, u_{k-1}, ..., u_{k-L}]`` (newest first), it returns the
    augmented state ``[x_hat_k; 1]``.
    """

    def __init__(self, model: Any, n_past: int) -> None:
        self.model = model
        self.n_past = check_int("n_past", n_past, 1)
        self.n, self.m = model.C_.shape[0], model.B_.shape[1]

    def __call__(self, x: Any) -> np.ndarray:
        n, m, L = self.n, self.m, self.n_past
        x = np.asarray(x, dtype=float).ravel()
        if x.shape != (n * (L + 1) + m * L,):
            raise ValueError(f"x: expected the snapshot state of shape ({n * (L + 1) + m * L},), "
                             f"received {x.shape}")
        ys = x[:n * (L + 1)].reshape(L + 1, n)[::-1]          # oldest first, y_k last
        us = x[n * (L + 1):].reshape(L, m)[::-1]
        xk = self.model.initial_state(ys[-1], us[-1], history=(ys[:-1], us))
        return np.append(xk, 1.0)


def subspace_mpc(model: Any, horizon: int, weights: MPCWeights = MPCWeights(), *, n_past: int | None = None,
                 u_bounds: Any = None, output_selection: Any = None, constraints: Any = None,
                 solver_settings: dict | None = None) -> KMPC:
    """The L-MPC controller: :class:`softkoop.mpc.KMPC` on the augmented subspace model.

    Parameters
    ----------
    model : SubspaceModel
        Fitted linear state-space model (needs ``A_, B_, C_, u_offset_, y_offset_, Ts_`` and
        ``initial_state``).
    horizon : int
        ``Nh`` (thesis: 24 at 12 Hz in Ch. 4.3, 12 in Ch. 5.3).
    weights : MPCWeights, default ``MPCWeights()``
        Cost weights as for K-MPC (default: unit output weight, no input or rate weight).
    n_past : int or None, default None
        Past samples ``L`` of the state estimator (``(L + 1) n >= nx`` for observability).
        ``None`` means ``L = horizon``, so the estimate averages noise over as many samples as the
        plan looks ahead. A short window passes measurement noise into the state estimate (on the
        simulated laser arm, L = 3 made L-MPC oscillate, L = 20 tracked well).
    u_bounds : (lo, hi) or None, default None
        Input box, as :class:`softkoop.mpc.KMPC` (default unbounded).
    output_selection : default None
        Tracked outputs, as :class:`softkoop.mpc.KMPC` (default all outputs).
    constraints : (E, F, b) or None, default None
        ``E y + F u <= b`` on the model outputs, as :class:`softkoop.mpc.KMPC`.
    solver_settings : dict or None, default None
        DAQP settings.

    Returns
    -------
    KMPC
        Its ``step(y, reference)`` takes the newest measured output.
    """
    Aa, Ba, Ca = augmented_matrices(model)
    n, nx = Ca.shape[0], Aa.shape[0] - 1
    L = check_int("horizon", horizon, 1) if n_past is None else check_int("n_past", n_past, 1)
    if (L + 1) * n < nx:
        raise ValueError(f"n_past: expected (n_past + 1) * n_outputs >= {nx} states for an observable "
                         f"window, received n_past={L} with n_outputs={n}")
    return KMPC.from_matrices(Aa, Ba, Ca, horizon, weights, lift=WindowStateEstimator(model, L), n_delays=L,
                              Ts=getattr(model, "Ts_", None), output_selection=output_selection,
                              u_bounds=u_bounds, constraints=constraints, solver_settings=solver_settings)

"""KL-MPC and KL-BMPC: Koopman MPC with a load observer in the loop (Algorithm 8, thesis Ch. 5.1).

Each is a receding-horizon controller (a :class:`softkoop.mpc.Controller`) around one inner
:class:`softkoop.mpc.KMPC` / :class:`softkoop.mpc.KBMPC` built once on the load-aware model at the
initial load, ``A(w), B`` (and ``H(w)``), and a :class:`softkoop.mpc.ControllerWrapper` of it (every
member it does not set is the inner controller's). The inner controller keeps the delay history
(:class:`softkoop.mpc.StateHistory`) and lifts the state with the base lift ``g``. When
the observer's estimate changes (every ``N_e`` steps at most) the new matrices go to the inner
controller's :meth:`~softkoop.mpc.KMPC.set_model`, which updates the condensed QP and keeps the
DAQP workspace and warm start (earlier versions rebuilt the inner controller, 1-15 ms).

The observer regresses on the inputs the plant actually received: a loop that clamps or replaces
the command reports it through :meth:`KLMPC.observe_applied` (``run_closed_loop`` and
``softkoop.hardware`` do), and that input is what the next observer step sees.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from .._validation import as_vector
from ..mpc import KBMPC, KMPC, ControllerWrapper, MPCResult, MPCWeights
from .observer import LoadObserver

__all__ = ["KLMPC", "KLBMPC"]


class KLMPC(ControllerWrapper):
    """Koopman MPC with loading (Algorithm 8 on a :class:`~softkoop.loads.LoadedLinearKoopman`).

    Parameters
    ----------
    model : LoadedLinearKoopman
        Fitted. A bilinear load-aware model is refused (use :class:`KLBMPC`).
    horizon : int
        ``N_h`` (steps).
    weights : softkoop.mpc.MPCWeights
    observer : LoadObserver, optional
        Estimates the load online; without one the load is fixed at ``w`` (a known payload).
    w : array_like (p,), optional
        Load used until the observer's first estimate (default the observer's ``w0``), or the
        known load without an observer.
    output_selection, u_bounds, constraints, solver_settings
        Passed to the inner controller (see :class:`softkoop.mpc.KMPC`).

    Attributes
    ----------
    inner : KMPC or KBMPC
        The inner controller (its ``A``, ``B`` are the matrices at the current load).
    w : ndarray (p,)
        Load the inner controller's model is at.
    estimating : bool
        Step the observer (set False to freeze the estimate, as Ch. 5.3.6 does before drop-off).
    n_updates : int
        Number of model updates since construction (the inner controller's ``set_model`` after a load
        change).
    update_time : float
        Total wall time of those updates, s (matrices at the new load plus ``set_model``).
    """

    _inner = KMPC
    _bilinear = False

    def __init__(self, model: Any, horizon: int, weights: MPCWeights = MPCWeights(), *,
                 observer: LoadObserver | None = None, w: Any = None, output_selection: Any = None,
                 u_bounds: Any = None, constraints: Any = None, solver_settings: dict | None = None) -> None:
        name = type(self).__name__
        if not (hasattr(model, "matrices") and hasattr(model, "check_load")):
            raise TypeError(f"model: {name} expects a fitted load-aware Koopman model (softkoop.loads), "
                            f"received {type(model).__name__}")
        if not hasattr(model, "A_w_"):
            raise ValueError(f"model: {name} needs a fitted model, received an unfitted {type(model).__name__} "
                             f"(call fit(...) first)")
        if hasattr(model, "H_w_") != self._bilinear:
            other = "KLMPC" if self._bilinear else "KLBMPC"
            raise TypeError(f"model: {name} expects a {'bilinear' if self._bilinear else 'linear'} load-aware "
                            f"model, received {type(model).__name__}; use softkoop.loads.{other}")
        if observer is None and w is None:
            raise ValueError("w: expected the known load when no observer is given, received None")
        if observer is not None and not isinstance(observer, LoadObserver):
            raise TypeError(f"observer: expected a softkoop.loads.LoadObserver, received {type(observer).__name__}")
        self.model = model
        self.weights = weights
        self.observer = observer
        self._w_init = model.check_load(w) if w is not None else observer.w.copy()
        self.estimating = observer is not None
        mats = model.matrices(self._w_init)
        extra = {"H": mats[2]} if self._bilinear else {}
        super().__init__(self._inner.from_matrices(
            mats[0], mats[1], model.C_, horizon, weights, **extra, lift=model.lift_, n_delays=model.history_needed(),
            embed=getattr(model, "embed", None), Ts=model.Ts_, output_selection=output_selection,
            u_bounds=u_bounds, constraints=constraints, solver_settings=solver_settings))
        self.w = np.array(self._w_init, dtype=float)
        self.n_updates, self.update_time = 0, 0.0
        self.reset()

    # -- the load -----------------------------------------------------------------------------
    def _use_load(self, w: np.ndarray) -> None:
        t0 = time.perf_counter()
        mats = self.model.matrices(w)
        self.inner.set_model(mats[0], mats[1], mats[2] if self._bilinear else None)
        self.w = np.array(w, dtype=float)
        self.n_updates += 1
        self.update_time += time.perf_counter() - t0

    def set_load(self, w: Any) -> None:
        """Use the load ``w (p,)`` from now on (the inner controller's model is updated in place)."""
        self._use_load(self.model.check_load(w))

    # -- the Controller contract --------------------------------------------------------------
    def reset(self, u_init: Any = None) -> None:
        """Forget history, plan and estimates; ``u_init (m,)`` is the input applied before the run.

        The load returns to ``w`` (or the observer's ``w0``).
        """
        self._u_applied = np.zeros(self.n_inputs) if u_init is None else as_vector("u_init", u_init, self.n_inputs)
        self._first = True
        if self.observer is not None:
            self.observer.reset()
        if not np.array_equal(self.w, self._w_init):
            self._use_load(self._w_init)
        self.inner.reset(self._u_applied)

    def step(self, y: Any, reference: Any) -> MPCResult:
        """Observer update (Algorithm 8), then one MPC step at the current estimate.

        Parameters
        ----------
        y : array_like, shape (n,)
            Newest measured output.
        reference : array_like
            As :meth:`softkoop.mpc.KMPC.step`.

        Returns
        -------
        MPCResult
            The inner controller's result.
        """
        y = as_vector("y", y, self.n_outputs)
        if self.observer is not None and self.estimating:
            w = self.observer.step(y, None if self._first else self._u_applied)
            if not np.array_equal(w, self.w):
                self._use_load(w)
        self._first = False
        res = self.inner.step(y, reference)
        self._u_applied = res.u.copy()
        return res

    def observe_applied(self, u: Any) -> None:
        """Record the input the plant received after the latest step, shape (m,).

        It replaces the command in the inner controller's delay history and rate penalty and is
        the input the observer's next one-step pair uses.
        """
        u = as_vector("u", u, self.n_inputs)
        self.inner.observe_applied(u)
        self._u_applied = u.copy()


class KLBMPC(KLMPC):
    """Koopman bilinear MPC with loading (KL-BMPC, Ch. 5.2) on a
    :class:`~softkoop.loads.LoadedBilinearKoopman`; parameters as :class:`KLMPC`."""

    _inner = KBMPC
    _bilinear = True

"""Adaptive Koopman control: a receding-horizon controller whose model is re-fitted online (Sec. 6.2.2).

:class:`AdaptiveKoopman` wraps a K-MPC / K-BMPC (anything with ``set_model(A, B, H=None)``) and a
:class:`~softkoop.koopman.recursive.RecursiveEDMD` (the recursive fit, which stays in ``koopman``). It is a
:class:`~softkoop.mpc.ControllerWrapper` (every member it does not set is the wrapped controller's) and
keeps the snapshot state with the controllers' own :class:`~softkoop.mpc.StateHistory`, so
:func:`softkoop.mpc.run_closed_loop` and :class:`softkoop.hardware.ControlLoop` drive it unchanged. At each step it forms the snapshot pair ending at the new output (with the input the
plant actually received, reported through ``observe_applied``) and, every ``update_every`` pairs,
offers the block of new pairs to the recursive fit behind two guards:

* **persistent excitation**: the condition number of the Gram matrix of the last ``pe_window``
  rows of ``[x, u]`` (snapshot state and input, columns scaled to unit RMS) must stay below
  ``max_condition``; otherwise the block carries no new information (e.g. the robot holds still)
  and is discarded, so forgetting does not erase what the model knows (no estimator wind-up) and
  the model is held. The Gram matrix of the *lifted* regressor is not used: along a tracked path
  the lifted states lie on a low-dimensional manifold and it is numerically singular even when
  the state and input are well excited (on the Ch. 4.3 laser arm: about 1e17-1e300 along a
  circle, 4e8 under random inputs, against 2e7-5e7 and 4e5 for ``[x, u]``). Measurement noise
  excites ``[x, u]`` too, so a noisy robot at rest can look excited: tune ``max_condition``.
* **no worse on recent data**: the re-solved model replaces the running one only if its RMS
  one-step output prediction error over the last ``guard_window`` pairs is not larger.

An accepted model goes into the running controller through ``set_model`` (the condensed QP is
updated in place, its warm start kept). An optional seeded dither (Gaussian, ``dither`` V std,
clipped into the controller's input bounds) adds excitation.
"""
from __future__ import annotations

import copy
import enum
import logging
import time
from collections import deque
from typing import Any

import numpy as np

from .._validation import as_vector, check_int
from ..koopman.recursive import RecursiveEDMD
from ._history import StateHistory
from .protocol import ControllerWrapper
from .result import MPCResult

__all__ = ["AdaptiveKoopman", "UpdateDecision"]

log = logging.getLogger(__name__)


class UpdateDecision(enum.Enum):
    """What happened to a block of new snapshot pairs."""

    ACCEPTED = "accepted"            #: re-solved model swapped into the controller
    REJECTED = "rejected"            #: re-solved model predicted the recent window worse, or the fit or the controller refused it; model held
    NOT_EXCITED = "not_excited"      #: recent Gram ill-conditioned (or fewer than pe_window pairs yet); data discarded, model held


class AdaptiveKoopman(ControllerWrapper):
    """A controller wrapper that adapts its Koopman model online.

    Parameters
    ----------
    controller : KMPC or KBMPC
        Built on ``recursive.model``; must offer ``set_model(A, B, H=None)``. Kept as ``inner``.
    recursive : RecursiveEDMD
        Holds the accumulated data (e.g. after ``partial_fit(training_data)``) and the forgetting.
    update_every : int, default 20
        Snapshot pairs per offered block (and per re-solve).
    guard_window : int, default 100
        Recent pairs on which a candidate must not predict worse (0 disables the guard).
    pe_window : int, optional
        Recent pairs of the excitation monitor (default ``5 (n_x + m)``).
    max_condition : float, default 1e9
        Largest accepted condition number of the recent (scaled) Gram matrix of ``[x, u]``
        (``inf`` disables the monitor).
    dither : float or array_like (m,), default 0
        Standard deviation of a Gaussian dither added to the controller's input (input units).
    seed : int or Generator, optional
        Seed of the dither.

    Attributes
    ----------
    decisions_ : list of (int, UpdateDecision)
        Step index and decision for each offered block.
    n_swaps_ : int
        Models swapped into the controller.
    update_time_ : float
        Seconds spent in updates, monitors and swaps (excluded from ``MPCResult.solve_time``).
    """

    def __init__(self, controller: Any, recursive: RecursiveEDMD, *, update_every: int = 20,
                 guard_window: int = 100, pe_window: int | None = None, max_condition: float = 1e9,
                 dither: Any = 0.0, seed: int | np.random.Generator | None = None) -> None:
        if not hasattr(controller, "set_model"):
            raise TypeError(f"controller: expected a receding-horizon controller with set_model(A, B, H=None), "
                            f"received {type(controller).__name__}")
        if not isinstance(recursive, RecursiveEDMD):
            raise TypeError(f"recursive: expected a RecursiveEDMD, received {type(recursive).__name__}")
        if recursive.acc_.count == 0:
            raise ValueError("recursive: expected accumulated data (call partial_fit on the training data first), "
                             "received an empty accumulator")
        super().__init__(controller)
        self.recursive = recursive
        self.update_every = check_int("update_every", update_every, 1)
        self.guard_window = check_int("guard_window", guard_window, 0)
        n_base = recursive.model.n_state_vars_ + recursive.model.n_inputs_
        self.pe_window = (5 * n_base if pe_window is None else check_int("pe_window", pe_window, 1))
        self.max_condition = float(max_condition)
        if not self.max_condition > 1:
            raise ValueError(f"max_condition: expected a number > 1 (inf disables the monitor), received {max_condition!r}")
        m = int(controller.n_inputs)
        self.dither = np.broadcast_to(np.asarray(dither, dtype=float), (m,)).copy()
        if np.any(self.dither < 0) or not np.all(np.isfinite(self.dither)):
            raise ValueError(f"dither: expected finite standard deviations >= 0, received {self.dither.tolist()}")
        self._rng = np.random.default_rng(seed)
        model = recursive.model
        self._n = model.n_outputs_
        self._history = StateHistory.for_model(model)      # the controllers' history convention
        keep = max(self.guard_window, self.pe_window, self.update_every)
        self._Phi: deque = deque(maxlen=keep)
        self._Y: deque = deque(maxlen=keep)
        self._base: deque = deque(maxlen=keep)
        self._pending = 0
        self.decisions_: list[tuple[int, UpdateDecision]] = []
        self.n_swaps_ = 0
        self.update_time_ = 0.0
        self._k = 0
        self.reset()

    # -- contract (every other member is the inner controller's, see ControllerWrapper) ------------
    @property
    def model_(self) -> Any:
        """The model the controller currently runs on (the last accepted one)."""
        return self._model

    def reset(self, u_init: Any = None) -> None:
        """Reset the controller and start a new data segment; the adapted model is kept."""
        self.inner.reset(u_init)
        self.last_result: MPCResult | None = None
        u0 = None if u_init is None else as_vector("u_init", u_init, self.n_inputs)
        self._history.reset(u0)
        self._x: np.ndarray | None = None
        self._u_applied: np.ndarray | None = None
        if not hasattr(self, "_model"):
            self._model = copy.deepcopy(self.recursive.model_)
            self._mats = tuple(np.array(a, copy=True) for a in self.recursive.matrices())

    def observe_applied(self, u: Any) -> None:
        """Record the input the plant received after the latest step (m,)."""
        u = as_vector("u", u, self.n_inputs)
        self.inner.observe_applied(u)
        self._u_applied = u.copy()

    def step(self, y: Any, reference: Any) -> Any:
        """Adapt on the pair ending at ``y`` (n,), then one step of the wrapped controller."""
        y = as_vector("y", y, self._n)
        t0 = time.perf_counter()
        x_prev = self._x
        if x_prev is not None:
            self._history.record_input(self._u_applied)
        self._x = self._history.state(y).copy()
        if x_prev is not None:
            self._record(x_prev, self._u_applied, self._x)
        self.update_time_ += time.perf_counter() - t0
        res = self.inner.step(y, reference)
        self._u_applied = res.u.copy()                  # until observe_applied says otherwise
        self._k += 1
        if np.any(self.dither):
            u = res.u + self.dither * self._rng.standard_normal(self.n_inputs)
            if self.u_bounds is not None:
                u = np.clip(u, self.u_bounds[0], self.u_bounds[1])
            self._u_applied = u
            self.inner.observe_applied(u)
            res = MPCResult(u, res.u_plan, res.y_pred, res.cost, res.status, res.solve_time, res.message,
                            getattr(res, "iterations", None))
        self.last_result = res
        return res

    # -- adaptation ---------------------------------------------------------------------------
    def _record(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray) -> None:
        """Keep the snapshot pair ``(x[k], u[k], x[k+1])`` (snapshot states of the model's delay embedding)."""
        rec = self.recursive
        self._Phi.append(rec.regressor(x[None], u[None])[0])
        self._Y.append(rec.model.lift_(x_next[None])[0])
        self._base.append(np.concatenate([x, u]))
        self._pending += 1
        if self._pending >= self.update_every:
            self._offer()

    def recent_condition(self) -> float:
        """Condition number of the Gram matrix of the last ``pe_window`` rows of ``[x, u]``, columns
        scaled to unit RMS (``inf`` when singular, e.g. when a column is identically zero)."""
        P = np.array(self._base)[-self.pe_window:]
        d = np.sqrt(np.mean(P ** 2, axis=0))
        if np.any(d == 0):
            return float("inf")
        G = (P / d).T @ (P / d)
        ev = np.linalg.eigvalsh(G)
        return float(ev[-1] / ev[0]) if ev[0] > 1e-300 * max(ev[-1], 1e-300) else float("inf")

    def _err(self, mats: tuple, Phi: np.ndarray, Y: np.ndarray) -> float:
        n = self._n
        K = [mats[0].T, mats[1].T] + ([h.T for h in mats[2]] if len(mats) == 3 else [])
        K = np.vstack(K)[:, :n]
        return float(np.sqrt(np.mean((Phi @ K - Y[:, :n]) ** 2)))

    def _offer(self) -> None:
        t0 = time.perf_counter()
        k, self._pending = self.update_every, 0
        Phi_all, Y_all = np.array(self._Phi), np.array(self._Y)
        if len(Phi_all) < min(self.pe_window, self._Phi.maxlen) or self.recent_condition() > self.max_condition:
            self.decisions_.append((self._k, UpdateDecision.NOT_EXCITED))
            self.update_time_ += time.perf_counter() - t0
            return
        rec = self.recursive
        rec.add_rows(Phi_all[-k:], Y_all[-k:])
        decision = UpdateDecision.ACCEPTED
        try:
            rec.refit()
        except FloatingPointError as exc:           # the fit is unchanged; the controller keeps its model
            log.warning("AdaptiveKoopman: update refused at step %d: %s", self._k, exc)
            decision = UpdateDecision.REJECTED
        cand = rec.matrices()
        if self.guard_window and decision is UpdateDecision.ACCEPTED:
            P, Y = Phi_all[-self.guard_window:], Y_all[-self.guard_window:]
            if self._err(cand, P, Y) > self._err(self._mats, P, Y):
                decision = UpdateDecision.REJECTED
        if decision is UpdateDecision.ACCEPTED:
            try:
                self.inner.set_model(*cand)
            except ValueError as exc:               # the controller refused the QP; its old model stays in use
                log.warning("AdaptiveKoopman: model refused at step %d: %s", self._k, exc)
                decision = UpdateDecision.REJECTED
        if decision is UpdateDecision.ACCEPTED:
            self._mats = tuple(np.array(a, copy=True) for a in cand)
            self._model = copy.deepcopy(rec.model_)
            self.n_swaps_ += 1
        self.decisions_.append((self._k, decision))
        self.update_time_ += time.perf_counter() - t0

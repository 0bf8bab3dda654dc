"""The outlier gate of online Koopman updates: a new snapshot pair is judged by its one-step residual
against a robust scale of the recent residuals before it may enter the fit.

A residual is the output part of the one-step prediction error of the running fit on the pair,
``e = C (K^T phi) - C y_next`` (output units, e.g. m). The scale is the median absolute deviation
(MAD) of the residuals of the last :attr:`OutlierGate.window` judged pairs under the same fit, times
1.4826 (the standard deviation of Gaussian residuals), per output, floored at
:attr:`OutlierGate.min_scale`. A pair is an outlier when any output's residual is more than
:attr:`OutlierGate.threshold` scales from the median.

Every judged pair within the magnitude bound enters the history, the rejected ones too: a median
ignores isolated outliers, while a lasting change of the robot (a drift the model should follow)
moves the median and the scale once it fills about half the window, and from then on is accepted.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import check_int, check_positive

__all__ = ["OutlierGate", "ResidualScale", "within_bound", "MAX_ABS"]

#: largest accepted magnitude of a regressor entry or lifted target of an online pair (its square,
#: summed over many pairs, stays finite); the lift of a glitch such as ``y = 1e200`` is beyond it
MAX_ABS = 1e100

_MAD_TO_STD = 1.4826          # 1 / Phi^-1(3/4): the MAD of Gaussian residuals times this is their std


@dataclass(frozen=True)
class OutlierGate:
    """Settings of the outlier gate of :class:`~softkoop.koopman.RecursiveEDMD`.

    Parameters
    ----------
    threshold : float, default 10
        A pair is rejected when an output's one-step residual is more than this many robust
        standard deviations (1.4826 MAD) from the median of the recent residuals.
    window : int, default 200
        Number of recent residuals (snapshot pairs) the median and the MAD are taken over.
    warmup : int, default 20
        Residuals needed before the gate rejects anything (a fit seeded by ``partial_fit`` starts
        warm: the residuals of its batch fill the history).
    min_scale : float, default 1e-6
        Floor of the robust standard deviation, in output units (m for positions, rad for
        angles), so that a model that is exact on its data does not reject every later change.
    min_fit_pairs : int, optional
        Pairs the running fit must rest on before the gate rejects anything (default 10 times
        the regressor's columns): a fit on few pairs extrapolates poorly and would reject good
        data that leaves the region it has seen.
    """

    threshold: float = 10.0
    window: int = 200
    warmup: int = 20
    min_scale: float = 1e-6
    min_fit_pairs: int | None = None

    def __post_init__(self) -> None:
        check_positive("threshold", self.threshold)
        check_int("window", self.window, 1)
        check_int("warmup", self.warmup, 1)
        if self.warmup > self.window:
            raise ValueError(f"warmup: expected at most window = {self.window} residuals, received {self.warmup}")
        check_positive("min_scale", self.min_scale)
        if self.min_fit_pairs is not None:
            check_int("min_fit_pairs", self.min_fit_pairs, 0)


def within_bound(Phi: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """True for each pair ``Phi (k, F)``, ``Y (k, N)`` whose entries are finite and at most
    :data:`MAX_ABS` in magnitude, shape (k,)."""
    with np.errstate(invalid="ignore"):
        return (np.abs(Phi) <= MAX_ABS).all(axis=1) & (np.abs(Y) <= MAX_ABS).all(axis=1)   # NaN: False


class ResidualScale:
    """The recent snapshot pairs an :class:`OutlierGate` judges against (a ring buffer).

    The pairs are kept, not their residuals: after each re-solve the history's residuals are those
    of the new fit, so a new pair is always compared with residuals of the same model.

    Parameters
    ----------
    gate : OutlierGate
    n_features, n_outputs : int
        Columns of the regressor rows and of the output targets.
    """

    def __init__(self, gate: OutlierGate, n_features: int, n_outputs: int) -> None:
        self.gate = gate
        self._Phi = np.zeros((gate.window, n_features))
        self._Yo = np.zeros((gate.window, n_outputs))
        self._count = 0           # pairs recorded so far (the buffer holds min(count, window))
        self._cache: tuple | None = None

    def __len__(self) -> int:
        return min(self._count, self.gate.window)

    def _center_scale(self, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._cache is None or self._cache[0] is not K:
            k = len(self)
            with np.errstate(over="ignore", invalid="ignore"):
                E = np.nan_to_num(self._Phi[:k] @ K - self._Yo[:k], nan=np.inf)
            med = np.median(E, axis=0)
            with np.errstate(invalid="ignore"):
                mad = np.median(np.abs(E - med), axis=0)
            scale = np.maximum(np.nan_to_num(_MAD_TO_STD * mad, nan=np.inf), self.gate.min_scale)
            self._cache = (K, med, scale)
        return self._cache[1], self._cache[2]

    def scores(self, Phi: np.ndarray, Yo: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Robust z-scores ``|e - median| / scale`` (the largest over the outputs, shape (k,)) of the
        residuals ``e = Phi K - Yo`` of pairs ``Phi (k, n_features)``, ``Yo (k, n_outputs)`` under the
        output coefficients ``K (n_features, n_outputs)``, against the recorded pairs' residuals under
        the same ``K``; zeros while fewer than ``warmup`` pairs are recorded."""
        if len(self) < self.gate.warmup:
            return np.zeros(Phi.shape[0])
        med, scale = self._center_scale(K)
        with np.errstate(over="ignore", invalid="ignore"):
            z = np.abs(Phi @ K - Yo - med) / scale
        return np.where(np.isfinite(z), z, np.inf).max(axis=1)

    def is_outlier(self, Phi: np.ndarray, Yo: np.ndarray, K: np.ndarray) -> np.ndarray:
        """True for each pair beyond the threshold (see :meth:`scores`), shape (k,)."""
        return self.scores(Phi, Yo, K) > self.gate.threshold

    def record(self, Phi: np.ndarray, Yo: np.ndarray) -> None:
        """Add pairs ``Phi (k, n_features)``, ``Yo (k, n_outputs)`` (finite, oldest first)."""
        W = self.gate.window
        Phi, Yo = Phi[-W:], Yo[-W:]
        idx = (self._count + np.arange(Phi.shape[0])) % W
        self._Phi[idx], self._Yo[idx] = Phi, Yo
        self._count += Phi.shape[0]
        self._cache = None

    def state(self) -> tuple:
        """A copy of the history, for :meth:`restore`."""
        return self._Phi.copy(), self._Yo.copy(), self._count

    def restore(self, state: tuple) -> None:
        """Return to a :meth:`state`."""
        self._Phi, self._Yo, self._count = state[0].copy(), state[1].copy(), state[2]
        self._cache = None

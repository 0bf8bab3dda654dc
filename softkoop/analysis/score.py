"""The one score type of :mod:`softkoop.analysis.evaluation`'s protocol, and its summary over seeds.

A :class:`Score` is what :func:`~softkoop.analysis.evaluation.score_models` and
:func:`~softkoop.analysis.evaluation.compare_models` return for every candidate; :func:`mean_over_seeds`
summarises one model's scores over seeds.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

__all__ = ["Score", "mean_over_seeds"]


@dataclass(frozen=True, kw_only=True)
class Score:
    """Fair-protocol score of one model (one rollout mode), from :func:`score_models` or :func:`compare_models`.

    Attributes
    ----------
    name, mode : str
        Label, and the rollout mode (``"lifted"``, ``"re-lifted"`` or ``""``).
    history : int
        Past samples every model was given (``h``).
    n_windows : int
    error : float
        Mean Euclidean prediction error (4.18) over every predicted sample of every window, in output
        units; ``inf`` if a rollout diverged or the fit failed.
    window_errors : ndarray, shape (n_windows,)
        The same per window.
    nrmse : ndarray, shape (n,)
        NRMSE (3.68) per output in percent, range over all trials.
    nrmse_mean, nrmse_std : float
        Mean and sample standard deviation (``ddof = 1``) of ``nrmse`` over the outputs (Table 3.3).
    diverged : bool
    predictions : list of ndarray
        One ``(history + length + 1, n)`` array per window: the ``history`` given samples and the start
        sample (measured), then the predicted ones (for :func:`compare_models`, whose windows are whole
        validation trials, each array lines up with its trial).
    model : fitted estimator or None
        The model scored (:func:`compare_models`; ``None`` when its fit failed or for a summary over seeds).
    n_basis : int or None
        ``model.n_basis_`` when the model has one (dim psi of Table 3.1).
    normalized_error : float
        ``error`` over that of the zero response on the same samples (:func:`zero_response_error`); NaN
        when not computed.
    fit_time : float or None
        Seconds spent in ``fit`` (:func:`compare_models`).
    failure : str
        Why fitting failed, or "".
    seeds : tuple of int
        The seeds a summary score (:func:`mean_over_seeds`) averages; ``()`` for one fit.
    """

    name: str
    mode: str = ""
    history: int = 0
    n_windows: int = 0
    error: float = float("inf")
    window_errors: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    nrmse: np.ndarray = field(default_factory=lambda: np.zeros(0))
    nrmse_mean: float = float("nan")
    nrmse_std: float = float("nan")
    diverged: bool = False
    predictions: list = field(repr=False, default_factory=list)
    model: Any = field(repr=False, default=None)
    n_basis: int | None = None
    normalized_error: float = float("nan")
    fit_time: float | None = None
    failure: str = ""
    seeds: tuple = ()

    def row(self) -> dict:
        """Flat table row: name, mode, history, windows, error, NRMSE per output, mean, std."""
        out = {"model": self.name, "mode": self.mode, "history": self.history, "windows": self.n_windows,
               "error": self.error}
        out.update({f"nrmse_y{j + 1}": float(v) for j, v in enumerate(self.nrmse)})
        out.update({"nrmse_mean": self.nrmse_mean, "nrmse_std": self.nrmse_std, "diverged": self.diverged})
        return out


def mean_over_seeds(name: str, scores: Sequence[Score], seeds: Sequence[int]) -> Score:
    """One :class:`Score` summarising ``scores`` of the same model over ``seeds`` (same protocol each).

    ``error``, ``nrmse`` (per output), ``nrmse_mean`` and ``nrmse_std`` are the means over the seeds;
    ``diverged`` when any seed diverged. Raises ``ValueError`` when the scores differ in history or windows.
    """
    scores = list(scores)
    if not scores or len(scores) != len(seeds):
        raise ValueError(f"scores: expected one score per seed ({len(seeds)}), received {len(scores)}")
    if len({(s.history, s.n_windows) for s in scores}) != 1:
        raise ValueError("scores: expected the same history and windows for every seed, received "
                         f"{sorted({(s.history, s.n_windows) for s in scores})}")
    return Score(name=name, history=scores[0].history, n_windows=scores[0].n_windows,
                 error=float(np.mean([s.error for s in scores])),
                 nrmse=np.mean([s.nrmse for s in scores], axis=0),
                 nrmse_mean=float(np.mean([s.nrmse_mean for s in scores])),
                 nrmse_std=float(np.mean([s.nrmse_std for s in scores])),
                 diverged=any(s.diverged for s in scores), seeds=tuple(int(x) for x in seeds))

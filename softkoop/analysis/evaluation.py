"""One scoring protocol for every model, Koopman or baseline (issue 12).

The rules, applied identically to every compared model:

1. **Same history.** Every model is handed the same ``h`` past samples ``(y, u)`` before its start
   sample, ``h = max(1, largest n_delays of the compared models)`` unless the caller chooses a larger
   one (:func:`history_length`). A model uses the last ``n_delays`` of them; a state-space model
   (:class:`~softkoop.baselines.SubspaceModel`, :class:`~softkoop.baselines.HammersteinWiener`)
   estimates its initial state by least squares over all ``h`` samples (and asks for enough of them
   to make that state observable, ``ceil(order / n_outputs) - 1``).
2. **Same windows.** The windows (:func:`windows`) depend on ``h`` and the data only, never on a
   model's own delay count: window ``w`` starts at sample ``max(start, h) + w * stride``.
3. **Same metrics** on the predicted samples only (the ``h + 1`` given samples are not scored): the
   mean Euclidean error (4.18) pooled over all windows and per window, and the NRMSE (3.68) with the
   range over all trials, passed by the caller (``y_range``, see
   :func:`~softkoop.analysis.metrics.output_range`); its spread over the outputs uses ``ddof = 1``.

Lifted Koopman models can be scored in both rollout modes, labelled: :func:`rollout_modes` turns a
model into ``"<name>, lifted"`` and ``"<name>, re-lifted"`` (``simulate(..., relift=True)``)
candidates. :func:`score_models` returns one frozen :class:`Score` per candidate (``Score.row()`` is a
flat table row); :func:`compare_models` fits and scores in one call (the chapters' entry point) and
returns the same :class:`Score`, with the fitted model, its fit time and the normalized error filled in;
:func:`mean_over_seeds` summarises one model's scores over seeds;
:func:`softkoop.baselines.score_over_seeds` scores a randomly initialized model over several seeds.
"""
from __future__ import annotations

import dataclasses
import inspect
import logging
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from tqdm.auto import tqdm

from .._moved import moved_names
from .._validation import check_int
from ..data.trajectory import Trajectory, as_trajectories
from .metrics import mean_euclidean_error, nrmse, nrmse_summary, output_range
from .score import Score, mean_over_seeds

__all__ = ["Candidate", "Window", "Score", "mean_over_seeds", "history_length", "rollout_modes", "windows", "rollout",
           "score", "score_models", "compare_models", "zero_response_error"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Candidate:
    """A fitted model in one rollout mode.

    Attributes
    ----------
    name : str
        Label in tables.
    model : fitted model with ``simulate(y0, u, history=...)`` and ``n_delays``
    simulate_kw : dict
        Passed to ``simulate`` (e.g. ``{"relift": True}``).
    mode : str
        ``"lifted"``, ``"re-lifted"`` or ``""`` (a model with one rollout mode).
    """

    name: str
    model: Any
    simulate_kw: dict = field(default_factory=dict)
    mode: str = ""


@dataclass(frozen=True)
class Window:
    """Samples ``start - history .. start + length`` of trial ``trial``; ``start + 1 ..`` are scored."""

    trial: int
    start: int
    length: int


def _n_delays(model: Any) -> int:
    return int(getattr(model, "n_delays", 0))


def _needed(model: Any, n_outputs: int | None) -> int:
    """Past samples ``model`` needs (:meth:`softkoop.DynamicalModel.history_needed`; ``n_delays`` for
    another object)."""
    need = getattr(model, "history_needed", None)
    return max(_n_delays(model), int(need(n_outputs)) if callable(need) else 0)


def history_length(models: Sequence[Any] | Mapping[str, Any], minimum: int = 1, *,
                   n_outputs: int | None = None) -> int:
    """``h = max(minimum, the largest history any model needs)`` over fitted or unfitted ``models``
    (values of a mapping, :class:`Candidate`, ``(model, kw)`` pairs or models): ``n_delays``, and for the
    state-space baselines ``ceil(order / n_outputs) - 1`` (pass ``n_outputs`` for unfitted ones)."""
    items = list(models.values()) if isinstance(models, Mapping) else list(models)
    ds = [_needed(_unpack(m)[0], n_outputs) for m in items]
    return max([check_int("minimum", minimum, 0)] + ds)


def _unpack(entry: Any) -> tuple[Any, dict]:
    if isinstance(entry, Candidate):
        return entry.model, dict(entry.simulate_kw)
    if isinstance(entry, tuple) and len(entry) == 2 and isinstance(entry[1], Mapping):
        return entry[0], dict(entry[1])
    return entry, {}


def _has_relift(model: Any) -> bool:
    try:
        return "relift" in inspect.signature(model.simulate).parameters
    except (AttributeError, TypeError, ValueError):
        return False


def rollout_modes(name: str, model: Any) -> list[Candidate]:
    """Candidates for every rollout mode of ``model``: lifted and re-lifted for a model whose
    ``simulate`` takes ``relift``, otherwise the model alone."""
    if _has_relift(model):
        return [Candidate(f"{name}, lifted", model, {}, "lifted"),
                Candidate(f"{name}, re-lifted", model, {"relift": True}, "re-lifted")]
    return [Candidate(name, model)]


def _candidates(models: Mapping[str, Any], both_modes: bool) -> list[Candidate]:
    out = []
    for name, entry in models.items():
        model, kw = _unpack(entry)
        if isinstance(entry, Candidate):
            out.append(entry)
        elif both_modes and not kw:
            out += rollout_modes(str(name), model)
        else:
            mode = ("re-lifted" if kw.get("relift") else "lifted") if _has_relift(model) else ""
            out.append(Candidate(str(name), model, kw, mode))
    return out


def windows(trials: Sequence[Trajectory], history: int, *, length: int | None = None, start: int = 0,
            stride: int | None = None) -> list[Window]:
    """The windows every model is scored on; they depend on ``history`` and the data only.

    Parameters
    ----------
    trials : list of Trajectory
    history : int
        ``h``: a window needs ``h`` samples before its start.
    length : int, optional
        Predicted steps per window (default: one window per trial, from ``max(start, h)`` to the end).
    start : int, default 0
        Earliest start sample; window ``w`` starts at ``max(start, h) + w * stride``.
    stride : int, optional
        Default ``length`` (consecutive windows).

    Returns
    -------
    list of Window
        Windows running past a trial's end are left out.
    """
    h = check_int("history", history, 0)
    start = check_int("start", start, 0)
    out = []
    for i, tr in enumerate(trials):
        T = len(tr)
        if length is None:
            s = max(start, h)
            if T - 1 - s >= 1:
                out.append(Window(i, s, T - 1 - s))
            continue
        L = check_int("length", length, 1)
        step = L if stride is None else check_int("stride", stride, 1)
        s = max(start, h)
        while s + L <= T - 1:
            out.append(Window(i, s, L))
            s += step
    if not out:
        raise ValueError(f"trials: expected at least one window of {length or 'any'} steps after start={start} "
                         f"with history={h}, received trials of lengths {[len(t) for t in trials]}")
    return out


def rollout(model: Any, traj: Trajectory, window: Window, history: int, **simulate_kw: Any) -> np.ndarray:
    """Free run of ``model`` over ``window`` given the ``history`` samples before it, by the model's
    one :meth:`~softkoop._model.DynamicalModel.predict_trajectory`.

    Returns
    -------
    ndarray, shape (window.length + 1, n)
        Row 0 is the measured ``y[window.start]``; row ``k`` the ``k``-step prediction.
    """
    d, h, s, L = _n_delays(model), history, window.start, window.length
    if d > h:
        raise ValueError(f"history: expected at least the model's n_delays={d} past samples, received {h}; "
                         "give every compared model the same, larger history")
    if s < h:
        raise ValueError(f"window: expected a start >= history={h}, received start={s}")
    if not callable(getattr(model, "predict_trajectory", None)):
        raise TypeError(f"model: expected a softkoop model with predict_trajectory(traj, start, history, steps), "
                        f"received {type(model).__name__}")
    return np.asarray(model.predict_trajectory(traj, start=s, history=h, steps=L, **simulate_kw)[s:], dtype=float)


def score(candidate: Candidate, trials: Sequence[Trajectory], wins: Sequence[Window], *, history: int,
          y_range: Any) -> Score:
    """Score one candidate on ``wins`` of ``trials`` (see the module docstring)."""
    preds, errs, Ys, Ps = [], [], [], []
    for w in wins:
        tr = trials[w.trial]
        p = rollout(candidate.model, tr, w, history, **candidate.simulate_kw)
        y = tr.y[w.start:w.start + w.length + 1]
        if p.shape != y.shape:
            raise ValueError(f"{candidate.name}: expected a rollout of shape {y.shape}, received {p.shape}")
        preds.append(np.vstack([tr.y[w.start - history:w.start], p]))
        ok = np.all(np.isfinite(p[1:]))
        errs.append(mean_euclidean_error(y[1:], p[1:]) if ok else np.inf)
        Ys.append(y[1:])
        Ps.append(p[1:])
    errs = np.asarray(errs, dtype=float)
    diverged = not np.all(np.isfinite(errs))
    Y, P = np.vstack(Ys), np.vstack(Ps)
    per = np.full(Y.shape[1], np.inf) if diverged else nrmse(Y, P, y_range=y_range)
    mean, sd = nrmse_summary(per) if per.size > 1 else (float(per[0]), float("nan"))
    err = np.inf if diverged else mean_euclidean_error(Y, P)
    return Score(name=candidate.name, mode=candidate.mode, history=int(history), n_windows=len(wins), error=float(err),
                 window_errors=errs, nrmse=per, nrmse_mean=mean, nrmse_std=sd, diverged=diverged, predictions=preds)


def score_models(models: Mapping[str, Any], trials: Trajectory | Sequence[Trajectory], *, y_range: Any,
                 history: int | None = None, length: int | None = None, start: int = 0, stride: int | None = None,
                 both_modes: bool = False) -> list[Score]:
    """Score fitted models under one protocol: same history, same windows, same metrics.

    Parameters
    ----------
    models : mapping name -> fitted model, ``(model, simulate_kw)`` or :class:`Candidate`
    trials : Trajectory or list of Trajectory
        Test data (never used for fitting or tuning).
    y_range : array_like, shape (n,)
        Output range over all trials for the NRMSE (3.68).
    history : int, optional
        ``h``; default :func:`history_length` of ``models``. Must be at least every model's ``n_delays``.
    length, start, stride : int, optional
        See :func:`windows` (in samples).
    both_modes : bool, default False
        Score lifted models both lifted and re-lifted (:func:`rollout_modes`).
    """
    trials = as_trajectories("trials", trials)
    cands = _candidates(models, both_modes)
    need = history_length(cands, n_outputs=trials[0].n_outputs)
    h = need if history is None else check_int("history", history, need)
    wins = windows(trials, h, length=length, start=start, stride=stride)
    return [score(c, trials, wins, history=h, y_range=y_range) for c in cands]


def zero_response_error(val: Sequence[Trajectory], reference: np.ndarray) -> float:
    """Mean Euclidean error of the *zero response*: predicting the constant ``reference`` output.

    The thesis's code scales every output to [-1, 1] over the training data, so its zero response
    is the centre of the training range; pass that centre as ``reference`` to normalize the same way
    (Fig. 3.4).
    """
    Y = np.vstack([v.y for v in val])
    return mean_euclidean_error(Y, np.broadcast_to(reference, Y.shape))


def compare_models(models: Mapping[str, Any], train: Trajectory | Sequence[Trajectory],
                   val: Trajectory | Sequence[Trajectory], *, zero_reference: np.ndarray | None = None,
                   history: int | None = None, y_range: Any = None, both_modes: bool = False,
                   progress: bool = True) -> list[Score]:
    """Fit every estimator in ``models`` on ``train`` and score it on ``val`` under the one protocol.

    Each validation trial is one window: every model gets its first ``h`` samples as history and is
    predicted from sample ``h`` to the end. A model whose fit raises (e.g. a continuous realization
    without a real matrix logarithm) is reported with ``failure`` set and infinite error.

    Parameters
    ----------
    models : mapping name -> unfitted estimator (or ``(estimator, simulate_kw)``)
    train, val : Trajectory or list of Trajectory
    zero_reference : ndarray, shape (n,), optional
        Output predicted by the zero response; default the centre of the training outputs' range.
    history : int, optional
        ``h``; default :func:`history_length` of ``models``.
    y_range : array_like, shape (n,), optional
        Output range for the NRMSE (3.68); default over all trials, training and validation.
    both_modes : bool, default False
        Score lifted Koopman models both lifted and re-lifted.
    progress : bool
        Show a progress bar.
    """
    train = as_trajectories("train", train)
    val = as_trajectories("val", val)
    Yt = np.vstack([t.y for t in train])
    if zero_reference is None:
        zero_reference = (Yt.max(axis=0) + Yt.min(axis=0)) / 2
    if y_range is None:
        y_range = output_range(train + val)
    need = history_length(models, n_outputs=train[0].n_outputs)
    h = need if history is None else check_int("history", history, need)
    wins = windows(val, h)
    zero = zero_response_error([v.slice(w.start + 1, len(v)) for v, w in zip(val, wins)], zero_reference)
    out = []
    for name, entry in tqdm(list(models.items()), desc="fit + validate", disable=not progress):
        est, kw = _unpack(entry)
        t0 = time.perf_counter()
        try:
            est.fit(train)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            log.warning("%s: fit failed: %s", name, exc)
            n = train[0].n_outputs
            out.append(Score(name=name, history=h, n_windows=len(wins), nrmse=np.full(n, np.inf), diverged=True,
                             normalized_error=np.inf, fit_time=time.perf_counter() - t0, failure=str(exc)))
            continue
        fit_time = time.perf_counter() - t0
        for c in _candidates({name: (est, kw)}, both_modes):
            s = score(c, val, wins, history=h, y_range=y_range)
            out.append(dataclasses.replace(s, model=est, n_basis=getattr(est, "n_basis_", None),
                                           normalized_error=s.error / zero, fit_time=fit_time))
    return out


__getattr__ = moved_names(__name__, resolve=True)   # ModelScore is merged into Score

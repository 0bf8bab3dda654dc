"""From recordings to a validated model without writing Python: what ``softkoop fit`` and
``softkoop evaluate`` do.

Recordings are the loop's SQLite files or CSV/NPZ trajectory files, read by
:mod:`softkoop.data.files` (the one reader: its docstring gives the CSV naming, ``segment`` column,
``delimiter``, column mapping and ``time_unit``).

:func:`split` keeps the last ``validation`` fraction of the trajectories (by count; the last part in
time when there is only one) for validation; :func:`fit_recordings` fits one realization on the
rest and scores it on the validation part with :func:`softkoop.analysis.evaluation.compare_models`;
:func:`evaluate_model` scores a saved model on recordings with
:func:`softkoop.analysis.evaluation.score_models` (the fair protocol: same history, same windows),
beside baselines fitted on training recordings if given, and draws the rollouts.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Sequence

import numpy as np

from ..data.files import TrajectoryFileError, read_trajectory_files
from ..data.trajectory import Trajectory
from .config import ConfigError

__all__ = ["REALIZATIONS", "read_recordings", "split", "make_model", "fit_recordings",
           "evaluate_model", "plot_rollouts"]

log = logging.getLogger(__name__)

REALIZATIONS = ("linear", "bilinear", "nonlinear")


def read_recordings(paths: Sequence, **read_options) -> list[Trajectory]:
    """Every trajectory of the given recordings (``.sqlite``, ``.csv``, ``.npz``), in order;
    ``read_options`` (``delimiter``, ``columns``, ``time_unit``) go to
    :func:`softkoop.data.files.read_trajectories`. A bad file is a :class:`ConfigError` (exit 64)
    naming the file, row and column."""
    try:
        return read_trajectory_files(paths, **read_options)
    except TrajectoryFileError as exc:
        raise ConfigError(f"recording: {exc}") from exc


def split(trajs: list[Trajectory], validation: float = 0.2) -> tuple[list[Trajectory], list[Trajectory]]:
    """``(train, val)``: the last ``validation`` fraction of the trajectories (or of the only one)."""
    if not 0 < validation < 1:
        raise ConfigError(f"--validation: expected a fraction in (0, 1), received {validation!r}")
    if len(trajs) >= 2:
        n_val = min(len(trajs) - 1, max(1, int(round(validation * len(trajs)))))
        return trajs[:-n_val], trajs[-n_val:]
    (tr,) = trajs
    cut = int(round((1 - validation) * len(tr)))
    if cut < 10 or len(tr) - cut < 10:
        raise ConfigError(f"recording: expected at least 10 training and 10 validation samples, received "
                          f"{len(tr)} samples in one trajectory")
    return [tr.slice(0, cut)], [tr.slice(cut, len(tr))]


def make_model(realization: str, degree: int, delays: int, lam: float = 0.0, reduce=None):
    """An unfitted Koopman model of the named realization on a monomial basis of ``degree``."""
    from ..koopman import BilinearKoopman, LinearKoopman, NonlinearKoopman
    from ..koopman.lifting import Monomials

    cls = {"linear": LinearKoopman, "bilinear": BilinearKoopman, "nonlinear": NonlinearKoopman}.get(realization)
    if cls is None:
        raise ConfigError(f"--realization: expected one of {list(REALIZATIONS)}, received {realization!r}")
    return cls(Monomials(degree=degree), n_delays=delays, lam=lam, reduce=reduce)


def fit_recordings(paths, realization: str, degree: int, delays: int, *, lam: float = 0.0, reduce=None,
                   validation: float = 0.2, read_options: dict | None = None):
    """Fit on the training part of the recordings, score on the validation part.

    Returns
    -------
    model, Score, dict
        The fitted model, its :class:`~softkoop.analysis.evaluation.Score` and a summary.
    ``read_options`` go to :func:`read_recordings`.
    """
    from ..analysis.evaluation import compare_models

    train, val = split(read_recordings(paths, **(read_options or {})), validation)
    est = make_model(realization, degree, delays, lam, reduce)
    (res,) = compare_models({realization: est}, train, val, progress=False)[:1]
    if res.model is None:
        raise ConfigError(f"fit: the {realization} realization could not be fitted: {res.failure}")
    m = res.model
    summary = {"realization": realization, "degree": degree, "delays": delays, "lam": lam, "reduce": reduce,
               "train_trajectories": len(train), "train_samples": sum(len(t) for t in train),
               "val_trajectories": len(val), "val_samples": sum(len(t) for t in val),
               "n_basis": res.n_basis, "rank": getattr(m, "rank_", None), "null_dim": getattr(m, "null_dim_", None),
               "val_error": res.error, "val_normalized_error": res.normalized_error,
               "val_nrmse_mean": float(np.mean(res.nrmse)), "diverged": res.diverged, "history": res.history}
    return m, res, summary


def evaluate_model(model, paths, train_paths=(), read_options: dict | None = None, name: str = "model"):
    """Scores (:class:`~softkoop.analysis.evaluation.Score`) of ``model`` (labelled ``name``) on the
    recordings ``paths``, beside an order-4 state-space model and an ARX model fitted on
    ``train_paths`` (if given), all under the same history and windows. ``read_options`` go to
    :func:`read_recordings`."""
    from ..analysis.evaluation import score_models
    from ..analysis.metrics import output_range

    trials = read_recordings(paths, **(read_options or {}))
    for t in trials:
        if t.y.shape[1] != model.n_outputs_ or t.u.shape[1] != model.n_inputs_:
            raise ConfigError(f"recording: {t.meta.get('source', '?')} has {t.y.shape[1]} outputs and "
                              f"{t.u.shape[1]} inputs; the model {name} expects {model.n_outputs_} outputs and "
                              f"{model.n_inputs_} inputs")
    models = {name: model}
    if train_paths:
        from ..baselines import ARX, SubspaceModel

        train = read_recordings(train_paths, **(read_options or {}))
        d = max(1, int(model.n_delays))
        for label, est in (("state space (order 4)", SubspaceModel(order=4)),
                           (f"ARX ({d} delay{'' if d == 1 else 's'})", ARX(delays=d))):
            try:
                models[label] = est.fit(train)
            except Exception as exc:   # a baseline that cannot be fitted is reported, not fatal
                log.warning("%s: fit failed: %s", label, exc)
    return trials, score_models(models, trials, y_range=output_range(trials))


def plot_rollouts(trials, scores, path, Ts: float | None = None) -> Path:
    """Measured outputs of the first window and each model's rollout, one panel per output; saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from ..analysis.evaluation import windows

    first = scores[0]
    w = windows(trials, first.history)[0]               # the windows score_models used, by default
    y = trials[w.trial].y[w.start - first.history:w.start + w.length + 1]   # Score.predictions: history first
    n, L = y.shape[1], y.shape[0]
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.8 * n + 0.6), sharex=True, squeeze=False)
    t = np.arange(L) * (1.0 if Ts is None else Ts)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(t, y[:, j], "k", lw=1.5, label="measured")
        for s in scores:
            if s.predictions:
                ax.plot(t[:s.predictions[0].shape[0]], s.predictions[0][:, j], lw=1, label=s.name)
        ax.set_ylabel(f"y_{j}")
    axes[-1, 0].set_xlabel("t (s)" if Ts is not None else "step")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    from ..report.plotting import save_figure

    return save_figure(fig, path)

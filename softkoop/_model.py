"""The one base of every identified model (Koopman realizations and baselines).

Contract of :class:`DynamicalModel` (what a subclass provides, what it gets):

Provided by the subclass
    ``fit(data) -> self``
        Must set ``Ts_`` (sampling period in s, > 0), ``n_outputs_`` (n) and ``n_inputs_`` (m), and
        should call :meth:`DynamicalModel._record_range` with the training outputs and inputs so that
        rollouts can be checked for divergence.
    ``n_delays`` (int attribute or property)
        History length: the number of past samples ``(y, u)`` that :meth:`simulate` needs before
        ``y0`` (0 = none). Koopman models take it as a constructor argument; baselines may compute it.
    ``simulate(y0 (n,), u (T, m), history=None, **kw) -> y (T + 1, n)``
        Free run; row 0 is ``y0``. ``history = (y_past (h, n), u_past (h, m))`` oldest row first,
        ``h >= n_delays``; a model uses the last ``n_delays`` rows (a model that can use more, e.g. a
        state-space model estimating its initial state, may use all of them). Where a rollout
        diverges (:meth:`divergence_step`), the rows from that step on are ``inf`` and a WARNING is
        logged naming the step.
    ``_file_state() -> (config: dict, fitted: dict, arrays: dict)`` and classmethod
    ``_from_file(header: FileHeader, arrays: dict) -> model``
        Only for models that can be saved: JSON-able constructor arguments, JSON-able fitted scalars,
        and float/bool arrays. The base has already checked ``Ts_ > 0``, ``n_delays >= 0`` and the
        dimensions in ``header``; ``_from_file`` builds the model, validates every array's shape
        with :func:`file_array` and raises :class:`ModelFileError` on anything inconsistent. The
        base then sets ``Ts_``, ``n_outputs_``, ``n_inputs_`` and the ranges, and checks that the
        model's ``n_delays`` equals the header's.

Given by the base
    :meth:`history_needed` (how many past samples the model needs: ``n_delays`` unless a subclass
    needs more, e.g. a state-space model estimating its initial state),
    :meth:`predict_trajectory` (the only implementation in the package), :meth:`divergence_step`,
    :meth:`save` and :func:`load_model` (``.npz`` + JSON; never pickle), input-range checks. Saving is
    atomic (:mod:`softkoop._io`); the header names the class's module and the arrays' SHA-256; loading
    bounds the file before it reads an array (:mod:`softkoop._modelfile`) and imports only the
    model's own module of :data:`~softkoop._modelfile.MODEL_MODULES` (no registry filled by imports).

Learned attributes common to all models: ``Ts_``, ``n_outputs_``, ``n_inputs_``, ``y_range_`` and
``u_range_`` (``(2, n)`` / ``(2, m)``: min and max over the training data).
"""
from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._io import atomic_write
from ._modelfile import (FILE_FORMAT, FILE_VERSION, MAX_MODEL_BYTES, MAX_RANGE, MODEL_MODULES, ModelArchive,
                         ModelFileError, _meta_number, _notes, _training_range, arrays_digest, file_array,
                         read_header, resolve_class)
from ._validation import as_matrix, check_int

__all__ = ["DynamicalModel", "FileHeader", "ModelFileError", "ExtrapolationError", "load_model",
           "file_array", "arrays_digest", "FILE_FORMAT", "FILE_VERSION", "MAX_MODEL_BYTES", "MAX_RANGE"]

log = logging.getLogger(__name__)



class ExtrapolationError(ValueError):
    """Inputs given to ``simulate`` lie far outside the range the model was trained on."""


@dataclass(frozen=True)
class FileHeader:
    """The validated JSON header of a model file (what ``_from_file`` receives).

    Attributes
    ----------
    class_name : str
    Ts : float
        Sampling period in s (> 0).
    n_delays, n_outputs, n_inputs : int
        History length (>= 0), n (>= 1) and m (>= 0).
    config : dict
        Constructor arguments as saved.
    fitted : dict
        Fitted scalars as saved.
    """

    class_name: str
    Ts: float
    n_delays: int
    n_outputs: int
    n_inputs: int
    config: dict
    fitted: dict


def _range_bounds(rng: np.ndarray, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """``center -+ factor * span`` of a ``(2, k)`` min/max table; a zero span counts as 1 unit
    (or ``|center|`` when larger) so constant channels are not flagged by rounding."""
    lo, hi = rng
    center, span = (hi + lo) / 2, hi - lo
    span = np.where(span > 0, span, np.maximum(1.0, np.abs(center)))
    return center - factor * span, center + factor * span


class DynamicalModel:
    """Base of identified discrete-time models ``y[k+1] = f(history, y[k], u[k])``; see the module
    docstring for the contract.

    Class attributes
    ----------------
    n_delays : int
        History length (0 unless a subclass sets it).
    divergence_factor : float or None
        A rollout whose output leaves ``center -+ divergence_factor * span`` of the training outputs
        (``span = max - min`` per output) counts as diverged; ``None`` checks only for ``inf``/NaN.
        Inputs outside the same multiple of the training input range are refused by
        :meth:`_check_input_range`. Subclasses may make it a constructor argument.
    """

    n_delays: int = 0
    divergence_factor: float | None = 10.0

    def __repr__(self) -> str:
        name = type(self).__name__
        if not hasattr(self, "Ts_"):
            return f"{name}(unfitted)"
        lift = getattr(self, "lift_", None)
        extra = "" if lift is None else f", lift={lift!r}, n_features={lift.n_features}"
        return (f"{name}(n_outputs={self.n_outputs_}, n_inputs={self.n_inputs_}, n_delays={int(self.n_delays)}, "
                f"Ts={self.Ts_:.6g} s{extra})")

    def history_needed(self, n_outputs: int | None = None) -> int:
        """Past samples ``(y, u)`` before the current output that the model needs to predict from it.

        The delay embedding's ``n_delays`` here (pykoopman's ``n_consumed_samples``, pykoop's
        ``n_samples_in() - 1``); a subclass that needs more overrides it (the state-space baselines:
        the samples that make the initial state observable). ``n_outputs`` is used by such a
        subclass when it is not fitted yet; the base ignores it.

        Returns
        -------
        int
            ``>= 0``; a controller's :class:`softkoop.mpc.StateHistory` or a rollout's ``history``
            keeps that many samples.
        """
        return check_int("n_delays", int(self.n_delays), 0)

    # -- fitted state ---------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "Ts_"):
            raise RuntimeError(f"{type(self).__name__}: call fit(...) before using the model")

    def _record_range(self, y: np.ndarray, u: np.ndarray | None = None) -> None:
        """Store ``y_range_`` (and ``u_range_``): min and max of the training data per channel."""
        self.y_range_ = np.vstack([y.min(axis=0), y.max(axis=0)])
        if u is not None:
            self.u_range_ = np.vstack([u.min(axis=0), u.max(axis=0)])

    def _check_input_range(self, u: np.ndarray) -> None:
        """Refuse inputs beyond ``divergence_factor`` times the training input range
        (:class:`ExtrapolationError`, naming the input, the allowed and the received value)."""
        f, rng = self.divergence_factor, getattr(self, "u_range_", None)
        if f is None or rng is None or u.size == 0:
            return
        lo, hi = _range_bounds(rng, f)
        bad = (u < lo) | (u > hi)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            raise ExtrapolationError(
                f"u: expected inputs within {f:g} x the training range, u[:, {j}] in "
                f"[{lo[j]:.4g}, {hi[j]:.4g}] (trained on [{rng[0, j]:.4g}, {rng[1, j]:.4g}]), "
                f"received u[{k}, {j}] = {u[k, j]:.4g}; set divergence_factor=None to extrapolate anyway")

    def divergence_step(self, Y: Any) -> int | None:
        """First row of a rollout ``Y (T + 1, n)`` that is non-finite or outside
        ``divergence_factor`` times the training output range, or ``None`` if there is none."""
        Y = np.asarray(Y, dtype=float)
        bad = ~np.all(np.isfinite(Y), axis=1)
        rng = getattr(self, "y_range_", None)
        if self.divergence_factor is not None and rng is not None:
            lo, hi = _range_bounds(rng, self.divergence_factor)
            with np.errstate(invalid="ignore"):
                bad |= np.any((Y < lo) | (Y > hi), axis=1)
        hits = np.flatnonzero(bad)
        return int(hits[0]) if hits.size else None

    def _mark_divergence(self, Y: np.ndarray) -> np.ndarray:
        """Set the rows of ``Y`` from its divergence step (>= 1; row 0 is the given ``y0``) on to
        ``inf`` and log a WARNING naming the step."""
        k = self.divergence_step(Y[1:])  # row 0 is the given y0
        if k is not None:
            k += 1
            where = ("became non-finite" if not np.all(np.isfinite(Y[k])) else
                     f"left {self.divergence_factor:g} x the training output range")
            log.warning("%s.simulate: the rollout diverged at step %d of %d (the output %s); rows from "
                        "that step on are inf", type(self).__name__, k, Y.shape[0] - 1, where)
            Y[k:] = np.inf
        return Y

    # -- prediction -----------------------------------------------------------------------------
    def simulate(self, y0: Any, u: Any, history: tuple[Any, Any] | None = None, **kw: Any) -> np.ndarray:
        """Free run from ``y0 (n,)`` under ``u (T, m)``; returns ``y (T + 1, n)`` (subclasses)."""
        raise NotImplementedError(f"{type(self).__name__}.simulate")

    def predict_trajectory(self, traj: Any, start: int | None = None, history: int | None = None,
                           steps: int | None = None, **simulate_kw: Any) -> np.ndarray:
        """Free-run prediction of a recorded trajectory, aligned with its rows.

        Parameters
        ----------
        traj : Trajectory
            Recorded outputs ``y (T, n)`` and inputs ``u (T, m)``.
        start : int, optional
            Sample the free run starts from (default: the history length). The model gets
            ``y[start]`` and the ``history`` samples before it.
        history : int, optional
            Past samples handed to :meth:`simulate` (default ``n_delays``; at least ``n_delays``).
            Give every compared model the same value for a fair comparison.
        steps : int, optional
            Predicted steps (default: to the end of ``traj``).
        **simulate_kw
            Passed to :meth:`simulate` (e.g. ``relift=True``).

        Returns
        -------
        ndarray, shape (start + steps + 1, n)
            Rows ``0..start`` are the recorded outputs; row ``start + k`` is the ``k``-step prediction.
        """
        self._check_fitted()
        d = check_int("n_delays", int(self.n_delays), 0)
        h = d if history is None else check_int("history", history, d)
        s = h if start is None else check_int("start", start, h)
        T = len(traj)
        L = T - 1 - s if steps is None else check_int("steps", steps, 1)
        if L < 1 or s + L > T - 1:
            raise ValueError(f"traj: expected at least start + steps + 1 = {s + max(L, 1) + 1} samples "
                             f"(start={s}, history={h}), received {T}")
        hist = (traj.y[s - h:s], traj.u[s - h:s]) if h else None
        y_hat = self.simulate(traj.y[s], traj.u[s:s + L], history=hist, **simulate_kw)
        return np.vstack([traj.y[:s], y_hat])

    def _history_arrays(self, history: Any, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """``history = (y_past (h, n), u_past (h, m))`` checked, ``h >= rows``; the last ``rows`` rows."""
        n, m = self.n_outputs_, self.n_inputs_
        if history is None:
            raise ValueError(f"history: this model has n_delays={rows}; pass history=(y_past ({rows}, {n}), "
                             f"u_past ({rows}, {m})), oldest row first")
        if not isinstance(history, (tuple, list)) or len(history) != 2:
            raise TypeError(f"history: expected a pair (y_past, u_past), received {type(history).__name__}")
        y_past = as_matrix("history[0] (y_past)", history[0], cols=n)
        if y_past.shape[0] < rows:
            raise ValueError(f"history[0] (y_past): expected at least {rows} rows, "
                             f"received {y_past.shape[0]}")
        u_past = as_matrix("history[1] (u_past)", history[1], cols=m, rows=y_past.shape[0])
        return y_past[y_past.shape[0] - rows:], u_past[u_past.shape[0] - rows:]

    # -- persistence ----------------------------------------------------------------------------
    def _file_state(self) -> tuple[dict, dict, dict]:
        raise NotImplementedError(f"{type(self).__name__} cannot be saved")

    @classmethod
    def _from_file(cls, header: FileHeader, arrays: dict) -> "DynamicalModel":
        raise ModelFileError(f"class: {cls.__name__} cannot be loaded from a file")

    def save(self, path: str | Path) -> Path:
        """Write the model to ``path`` (``.npz``: a JSON header plus plain float arrays, no pickle).

        Returns
        -------
        Path
            The file written (``.npz`` appended when missing).
        """
        self._check_fitted()
        config, fitted, arrays = self._file_state()
        cls = type(self)
        if cls.__module__ not in MODEL_MODULES:
            raise TypeError(f"{cls.__name__}: only the model classes of {list(MODEL_MODULES)} can be saved "
                            f"(load_model imports nothing else), received a class of {cls.__module__}")
        arrays = {k: v for k, v in arrays.items() if v is not None}
        arrays.update({k: getattr(self, k) for k in ("y_range_", "u_range_") if getattr(self, k, None) is not None})
        meta = {"format": FILE_FORMAT, "version": FILE_VERSION, "module": cls.__module__, "class": cls.__name__,
                "Ts_": float(self.Ts_), "n_delays": int(self.n_delays), "n_outputs_": int(self.n_outputs_),
                "n_inputs_": int(self.n_inputs_), "config": config, "fitted": fitted,
                "notes": _notes(getattr(self, "notes_", None) or {}, ValueError), "arrays_sha256": arrays_digest(arrays)}
        path = Path(path)
        path = path if path.suffix == ".npz" else path.with_name(path.name + ".npz")
        with atomic_write(path) as fh:        # a kill or a full disk never costs the previous file
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
        return path


# -- loading --------------------------------------------------------------------------------------
def load_model(path: str | Path, *, max_bytes: int = MAX_MODEL_BYTES) -> DynamicalModel:
    """Load a model written by :meth:`DynamicalModel.save`, validating everything first.

    Parameters
    ----------
    path : str or path
        A regular file (a FIFO, folder or device is refused without blocking).
    max_bytes : int
        Most bytes the file's arrays may declare in total (default :data:`MAX_MODEL_BYTES`, 1 GiB);
        checked on the archive's headers before any array is read.

    Raises
    ------
    ModelFileError
        The only exception: not a regular file; an unreadable, truncated or oversized archive; a
        symlinked, extra or inconsistent member; bad JSON, a missing key, a module outside
        :data:`~softkoop._modelfile.MODEL_MODULES` or an unknown class; ``Ts_ <= 0``,
        ``n_delays < 0``; a non-finite or inconsistently shaped array; a lift larger than the size
        limit (checked before it is built); arrays whose SHA-256 differs from the header's; a
        training range that is not finite, larger than :data:`MAX_RANGE` or inverted. Nothing is
        unpickled, and only the model's own ``softkoop`` module is imported.
    """
    max_bytes = check_int("max_bytes", max_bytes, 1)
    try:
        with ModelArchive(path) as archive:
            return _load(archive, max_bytes)
    except ModelFileError:
        raise
    except Exception as exc:     # the contract: a file that cannot be loaded is a ModelFileError, cause chained
        raise ModelFileError(f"path: inconsistent model file {str(path)!r} ({type(exc).__name__}: {exc})") from exc


def _load(archive: ModelArchive, max_bytes: int) -> DynamicalModel:
    meta = read_header(archive)
    cls = resolve_class(meta.get("module"), meta["class"], DynamicalModel)
    allowed = ("meta", "y_range_", "u_range_") + tuple(getattr(cls, "_array_attrs", ()))
    archive.check_members(allowed, cls.__name__, max_bytes)
    if not isinstance(meta["config"], dict) or not isinstance(meta["fitted"], dict):
        raise ModelFileError("config/fitted: expected JSON objects in the header")
    Ts = _meta_number(meta, "Ts_", float, 0.0, True)
    d = _meta_number(meta, "n_delays", int, 0, False)
    n = _meta_number(meta, "n_outputs_", int, 1, False)
    m = _meta_number(meta, "n_inputs_", int, 0, False)
    header = FileHeader(meta["class"], Ts, d, n, m, meta["config"], meta["fitted"])
    try:
        model = cls._from_file(header, archive)
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ModelFileError(f"{meta['class']}: inconsistent model file ({type(exc).__name__}: {exc})") from exc
    if int(model.n_delays) != d:
        raise ModelFileError(f"n_delays: expected the model's history length {int(model.n_delays)} to equal "
                             f"the header's, received n_delays={d}")
    if meta["version"] >= 3 and arrays_digest(archive) != meta["arrays_sha256"]:
        raise ModelFileError("arrays_sha256: expected the checksum saved in the header, received arrays with "
                             "another checksum (edited or corrupted)")
    model.Ts_, model.n_outputs_, model.n_inputs_ = Ts, n, m
    model.y_range_ = _training_range(archive, "y_range_", n)
    model.u_range_ = _training_range(archive, "u_range_", m)
    model.notes_ = _notes(meta.get("notes", {}), ModelFileError)
    return model

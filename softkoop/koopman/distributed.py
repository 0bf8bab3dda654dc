"""Koopman fits and parameter sweeps on a ``dask.distributed`` cluster (optional: ``pip install softkoop[distributed]``).

A fit on more snapshots than one process lifts in reasonable time (days of recordings, 10^7-10^8 pairs,
9-input bilinear lifts) runs in two passes over the trajectory files, each file read on a worker:

1. a summary pass: number of pairs, sampling period, per-column minima and maxima and the rows of
   largest magnitude (what the model's lift normalization and overflow checks read);
2. an accumulation pass: every worker lifts its files chunk by chunk and returns one partial
   :class:`~softkoop.koopman.regression.GramAccumulator`; the partial sums are merged exactly
   (:meth:`~softkoop.koopman.regression.GramAccumulator.merge`) and solved once on the client.

The model is then the one a single-process ``model.fit(trajectories)`` gives, up to floating-point
summation order (about ``cond(G) * 1e-16`` relative). Memory per worker is one Gram matrix plus two
chunks of lifted rows, whatever the number of files. The PCA reduction (``reduce=``) needs all
snapshots at once and is not available here.

Files are read by :mod:`softkoop.data.files` (``.npz``, ``.csv`` in its naming, ``.sqlite`` hardware
recordings, several trajectories per file possible); every reading error is a
:class:`~softkoop.data.files.TrajectoryFileError` naming the file. The summary pass records each
file's SHA-256 and the accumulation pass refuses a file whose bytes changed in between (the ranges
and the data would come from different contents).

When to use it: below about 10^6 pairs or a few hundred lifted functions a single-process fit takes
seconds to a minute and a cluster only adds its start-up and transfer time; it pays off when the
lifting and the Gram products of all files take longer than shipping one Gram matrix per worker
(``8 N^2`` bytes) and there are more cores than on one machine.
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..data.files import TrajectoryFileError, read_hashed, read_trajectories, save_trajectory
from ..data.snapshots import SnapshotPairs, snapshot_pairs
from ..data.trajectory import Trajectory
from .regression import GramAccumulator

__all__ = ["fit", "map_sweep", "save_trajectory", "load_trajectories"]

log = logging.getLogger(__name__)

_INSTALL = "pip install softkoop[distributed]"


def _require_dask() -> Any:
    try:
        import dask.distributed as dd
    except ImportError as exc:
        raise ImportError(f"softkoop.koopman.distributed needs dask.distributed, which is not installed: "
                          f"{_INSTALL}") from exc
    return dd


# -- files --------------------------------------------------------------------------------------
def load_trajectories(path: str | os.PathLike) -> list[Trajectory]:
    """The trajectories in one file (:func:`softkoop.data.files.read_trajectories`)."""
    return read_trajectories(path)


def _file_pairs(file: str, n_delays: int, digest: str | None = None) -> tuple[SnapshotPairs | None, str]:
    """Snapshot pairs of one file and the SHA-256 of the bytes read; with ``digest`` (from the first
    pass) a file whose bytes changed since is refused."""
    trajs, got = read_hashed(file)
    if digest is not None and got != digest:
        raise TrajectoryFileError(file, f"the file changed between the two passes of the distributed fit "
                                        f"(SHA-256 {digest[:12]}... then {got[:12]}...); nothing was fitted, "
                                        "fit again once the files stay put")
    trajs = [t for t in trajs if len(t) >= n_delays + 2]
    try:
        return (snapshot_pairs(trajs, n_delays) if trajs else None), got
    except ValueError as exc:                  # e.g. trajectories of one file with different Ts
        raise TrajectoryFileError(file, str(exc)) from exc


# -- worker tasks -------------------------------------------------------------------------------
def _summary(files: Sequence[str], model: Any) -> list[dict]:
    """What fit_pairs reads from the data besides the regression, per file of one batch (one file in
    memory at a time); a file without pairs gives ``{"file", "digest"}`` only."""
    return [_file_summary(f, model) for f in files]


def _file_summary(file: str, model: Any) -> dict:
    P, digest = _file_pairs(file, model.n_delays)
    if P is None:
        return {"file": file, "digest": digest}
    V = model._lift_data(P)
    extreme = np.unique(np.abs(V).argmax(axis=0))

    def ext(a: np.ndarray | None) -> tuple | None:
        return None if a is None else (a.min(axis=0), a.max(axis=0), a[extreme])

    return {"file": file, "digest": digest, "K": len(P), "Ts": P.Ts, "n_outputs": P.n_outputs, "n_delays": P.n_delays,
            "x": ext(P.x), "u": ext(P.u), "w": ext(P.w), "last_next": P.x_next[-1].copy()}


def _partial_gram(files: Sequence[tuple[str, str]], n_delays: int, accumulate: Callable,
                  chunk: int) -> GramAccumulator | None:
    """The model's realization hook over the files of one batch, merged (None: no usable file); each
    file is refused when its bytes differ from the first pass's ``digest``."""
    acc = None
    for f, digest in files:                    # one file in memory at a time
        P, _ = _file_pairs(f, n_delays, digest)
        if P is not None:
            part = accumulate(P, chunk)
            acc = part if acc is None else acc.merge(part)
    return acc


# -- the sharded pairs that fit_pairs sees ------------------------------------------------------------
@dataclass(frozen=True)
class _ShardedPairs(SnapshotPairs):
    """A few representative rows (extremes) standing for all pairs in the files; the regression is
    accumulated on the cluster through :meth:`accumulate` (the model's realization hook run on the workers)."""

    n_total: int = 0
    batches: tuple = ()
    run: Any = None

    def __len__(self) -> int:
        return self.n_total

    def accumulate(self, accumulate: Callable, chunk: int) -> GramAccumulator:
        """``accumulate(pairs, chunk)`` (the model's realization hook) on every batch of files, on the
        cluster; the parts merged in file order (the result does not depend on timing)."""
        parts = [p for p in self.run(_partial_gram, self.batches, self.n_delays, accumulate, chunk)
                 if p is not None]
        if not parts:
            raise ValueError("files: expected at least one trajectory of n_delays + 2 samples, received none")
        acc = parts[0]
        for part in parts[1:]:
            acc.merge(part)
        return acc


def _proxy(summaries: list[dict], batches: tuple, run: Callable) -> _ShardedPairs:
    s0 = summaries[0]
    for s in summaries[1:]:
        if not np.isclose(s["Ts"], s0["Ts"], rtol=1e-9):
            raise ValueError(f"files: expected one sampling period, received Ts = {s0['Ts']:.6g} s in {s0['file']} "
                             f"and {s['Ts']:.6g} s in {s['file']}")
        for k, name in (("x", "snapshot state"), ("u", "inputs")):
            if s[k][0].shape != s0[k][0].shape:
                raise ValueError(f"files: expected the same {name} width in every file, received "
                                 f"{s0[k][0].shape[0]} columns in {s0['file']} and {s[k][0].shape[0]} in {s['file']}")
        if (s["w"] is None) != (s0["w"] is None):
            with_w = s0["file"] if s0["w"] is not None else s["file"]
            without = s["file"] if with_w == s0["file"] else s0["file"]
            raise ValueError(f"files: expected loads w in every file or in none, received w in {with_w} "
                             f"but not in {without}")

    def rows(key: str) -> np.ndarray | None:
        if s0[key] is None:
            return None
        # genuine extreme rows first (np.argmax picks them on ties), then the columnwise min and max
        return np.vstack([s[key][2] for s in summaries] + [np.min([s[key][0] for s in summaries], axis=0),
                                                          np.max([s[key][1] for s in summaries], axis=0)])

    x = rows("x")
    x_next = x.copy()
    x_next[-1] = summaries[-1]["last_next"]        # fit_pairs reads the last x_next row (output range)
    return _ShardedPairs(x=x, u=rows("u"), x_next=x_next, w=rows("w"), Ts=s0["Ts"], n_outputs=s0["n_outputs"],
                         n_delays=s0["n_delays"], n_total=int(sum(s["K"] for s in summaries)),
                         batches=batches, run=run)


def _runner(client: Any) -> Callable:
    """``run(fn, batches, *args) -> list`` in batch order: on the client's workers, or here (None)."""
    if client is None:
        return lambda fn, batches, *args: [fn(b, *args) for b in batches]
    dd = _require_dask()
    if not isinstance(client, dd.Client):
        raise TypeError(f"client: expected a dask.distributed.Client or None, received {type(client).__name__}")

    def run(fn: Callable, batches: tuple, *args: Any) -> list:
        # one task per batch; large arguments (the model, the lift) are shipped once per task
        futures = [client.submit(fn, b, *args, pure=False) for b in batches]
        out = []
        for f in futures:
            out.append(f.result())
            f.release()
        return out

    return run


def fit(files: Iterable[str | os.PathLike], model: Any, client: Any = None, *, n_batches: int | None = None) -> Any:
    """Fit ``model`` on the trajectories stored in ``files``, lifting them on the workers of ``client``.

    Parameters
    ----------
    files : iterable of path
        Trajectory files (see the module docstring for the formats), in the order that
        ``model.fit([trajectories of file 0, file 1, ...])`` would see them.
    model : KoopmanModel
        An unfitted (or to be re-fitted) realization, e.g. ``BilinearKoopman(Monomials(2), n_delays=1)``;
        ``reduce`` must be None.
    client : dask.distributed.Client, optional
        Where the files are read and lifted. None runs both passes in this process (no dask needed).
    n_batches : int, optional
        Tasks per pass (each reads consecutive files and returns one partial Gram matrix); default
        twice the number of workers (at most the number of files).

    Returns
    -------
    model
        Fitted, the same as a single-process fit on the same trajectories up to summation order.
    """
    from .._validation import check_int
    from .base import KoopmanModel

    if not isinstance(model, KoopmanModel):
        raise TypeError(f"model: expected a softkoop Koopman model, received {type(model).__name__}")
    if getattr(model, "reduce", None) is not None:
        raise ValueError(f"reduce: the PCA reduction needs all snapshots at once; distributed.fit supports "
                         f"reduce=None only, received reduce={model.reduce!r}")
    check_int("n_delays", model.n_delays, 0)
    paths = [str(f) for f in files]
    if not paths:
        raise ValueError("files: expected at least one trajectory file, received none")
    missing = [p for p in paths if not Path(p).is_file()]
    if missing:
        raise FileNotFoundError(f"files: expected existing trajectory files, missing {missing[:3]}"
                                f"{' ...' if len(missing) > 3 else ''}")
    run = _runner(client)
    if n_batches is None:
        n_workers = 1 if client is None else max(1, len(client.scheduler_info().get("workers", {})))
        n_batches = 2 * n_workers
    n_batches = min(check_int("n_batches", n_batches, 1), len(paths))
    batches = tuple(tuple(b) for b in np.array_split(np.array(paths, dtype=object), n_batches) if len(b))
    found = run(_summary, batches, model)
    summaries = [s for part in found for s in part if "K" in s]
    if not summaries:
        raise ValueError(f"files: expected trajectories of at least n_delays + 2 = {model.n_delays + 2} samples, "
                         "received none")
    # the second pass reads every file again and refuses one whose bytes changed since the first
    keep = tuple(tuple((s["file"], s["digest"]) for s in part) for part in found)
    log.info("distributed.fit: %d pairs in %d files, %d batches", sum(s["K"] for s in summaries), len(paths),
             len(keep))
    return model.fit_pairs(_proxy(summaries, keep, run))


def map_sweep(client: Any, fn: Callable, grid: Iterable[Any], **kwargs: Any) -> list:
    """``[fn(p, **kwargs) for p in grid]`` evaluated on the client's workers (in grid order).

    For parameter sweeps (Fig. 3.4's realization x degree grid, Fig. 4.5's lambda sweep, Monte-Carlo
    closed-loop runs): ``fn`` must be importable or picklable by cloudpickle and should return small
    results (errors, densities), not models with large arrays. ``client=None`` runs here.
    """
    grid = list(grid)
    if client is None:
        return [fn(p, **kwargs) for p in grid]
    dd = _require_dask()
    if not isinstance(client, dd.Client):
        raise TypeError(f"client: expected a dask.distributed.Client or None, received {type(client).__name__}")
    return client.gather(client.map(fn, grid, pure=False, **kwargs))

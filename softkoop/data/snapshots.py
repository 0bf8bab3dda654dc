"""Trajectories -> snapshot pairs, delay embedding (3.18, 4.15), filtering and data splits.

With ``d`` delays the *snapshot state* at step k is (3.18/4.15)::

    x[k] = [y[k], y[k-1], ..., y[k-d], u[k-1], ..., u[k-d]]        (n_x = n + (n + m) d)

and a snapshot pair is ``(x[k], u[k], x[k+1])``. With ``d = 0``, ``x = y``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .._validation import as_matrix, check_int, check_positive
from .timing import sample_time
from .trajectory import Trajectory, as_trajectories

__all__ = ["SnapshotPairs", "snapshot_pairs", "delay_states", "embed", "shift_state", "state_dim",
           "state_names", "moving_average", "split_trajectory", "add_measurement_noise"]


def state_dim(n: int, m: int, d: int) -> int:
    """Dimension ``n + (n + m) d`` of the delay-embedded snapshot state."""
    return n + (n + m) * d


def state_names(n: int, m: int, d: int) -> list[str]:
    """Names of the snapshot-state entries, e.g. ``['y1', 'y2', 'y1[-1]', ..., 'u1[-1]']``."""
    names = [f"y{i + 1}" for i in range(n)]
    for lag in range(1, d + 1):
        names += [f"y{i + 1}[-{lag}]" for i in range(n)]
    for lag in range(1, d + 1):
        names += [f"u{j + 1}[-{lag}]" for j in range(m)]
    return names


def delay_states(y: np.ndarray, u: np.ndarray, d: int) -> np.ndarray:
    """Snapshot states for k = d .. T-1 of one trajectory: ``(T - d, n_x)``."""
    T = y.shape[0]
    cols = [y[d - lag: T - lag] for lag in range(d + 1)]
    cols += [u[d - lag: T - lag] for lag in range(1, d + 1)]
    return np.concatenate(cols, axis=1)


def embed(y_hist: np.ndarray, u_hist: np.ndarray, d: int) -> np.ndarray:
    """Snapshot state from a history, oldest row first.

    Parameters
    ----------
    y_hist : array_like, shape (d + 1, n)
        Outputs y[k-d] .. y[k].
    u_hist : array_like, shape (d, m)
        Inputs u[k-d] .. u[k-1].
    d : int
        Number of delays.

    Returns
    -------
    ndarray, shape (n_x,)
    """
    y_hist = as_matrix("y_hist", y_hist, rows=d + 1)
    if d == 0:
        return y_hist[0].copy()
    u_hist = as_matrix("u_hist", u_hist, rows=d)
    return np.concatenate([y_hist[::-1].ravel(), u_hist[::-1].ravel()])


def shift_state(x: np.ndarray, y_next: np.ndarray, u: np.ndarray, n: int, m: int, d: int) -> np.ndarray:
    """Advance a snapshot state: ``x[k+1]`` from ``x[k]``, the new output and the applied ``u[k]``."""
    if d == 0:
        return np.asarray(y_next, dtype=float).copy()
    ys = x[: n * (d + 1)]
    us = x[n * (d + 1):]
    return np.concatenate([y_next, ys[: n * d], u, us[: m * (d - 1)]])


@dataclass(frozen=True)
class SnapshotPairs:
    """Snapshot pairs ``(x, u, x_next)`` stacked as rows.

    Attributes
    ----------
    x, x_next : ndarray, shape (K, n_x)
    u : ndarray, shape (K, m)
    w : ndarray, shape (K, p) or None
        Load during each pair (Ch. 5), if the trajectories carry one.
    Ts : float
        Sampling period in s.
    n_outputs, n_delays : int
    """

    x: np.ndarray
    u: np.ndarray
    x_next: np.ndarray
    w: np.ndarray | None
    Ts: float
    n_outputs: int
    n_delays: int

    def __len__(self) -> int:
        return self.x.shape[0]

    @property
    def n_inputs(self) -> int:
        """Number of inputs m."""
        return self.u.shape[1]


def snapshot_pairs(data: Trajectory | Sequence[Trajectory], n_delays: int = 0) -> SnapshotPairs:
    """Build the snapshot pairs (3.14-3.18) of one or several trajectories.

    Pairs never straddle two trajectories. A trajectory shorter than ``n_delays + 2`` samples
    contributes no pair.
    """
    trajs = as_trajectories("data", data)
    d = check_int("n_delays", n_delays, 0)
    xs, us, xn, ws = [], [], [], []
    times = []
    for tr in trajs:
        if len(tr) < d + 2:
            continue
        X = delay_states(tr.y, tr.u, d)
        xs.append(X[:-1]), xn.append(X[1:]), us.append(tr.u[d:-1])
        if tr.w is not None:
            ws.append(tr.w[d:-1])
        times.append(tr.t)
    if not xs:
        raise ValueError(f"data: expected trajectories of at least n_delays + 2 = {d + 2} samples, "
                         "received none that long")
    if ws and len(ws) != len(xs):
        raise ValueError("data: expected every trajectory or none to carry a load w, received a mix")
    Ts = sample_time(times, name="data")
    return SnapshotPairs(np.concatenate(xs), np.concatenate(us), np.concatenate(xn),
                         np.concatenate(ws) if ws else None, Ts, trajs[0].n_outputs, d)


def moving_average(traj: Trajectory, window: float) -> Trajectory:
    """Centered moving average of the outputs over ``window`` seconds (Ch. 3.3 uses 1 s).

    The ends use the samples available (a shrinking window), so the length is unchanged.
    """
    window = check_positive("window", window)
    k = max(1, int(round(window / traj.Ts)))
    kernel = np.ones(k)
    num = np.apply_along_axis(lambda c: np.convolve(c, kernel, mode="same"), 0, traj.y)
    den = np.convolve(np.ones(len(traj)), kernel, mode="same")[:, None]
    return Trajectory(traj.t, num / den, traj.u, traj.w, dict(traj.meta))


def split_trajectory(traj: Trajectory, lengths: Sequence[float]) -> list[Trajectory]:
    """Cut ``traj`` into consecutive pieces of the given durations in s (the rest is dropped)."""
    out, start = [], 0
    for L in lengths:
        k = int(round(check_positive("lengths", L) / traj.Ts))
        if start + k > len(traj):
            raise ValueError(f"lengths: expected pieces totalling at most {traj.t[-1] - traj.t[0]:.4g} s, "
                             f"received {sum(lengths):.4g} s")
        out.append(traj.slice(start, start + k))
        start += k
    return out


def add_measurement_noise(data: Trajectory | Sequence[Trajectory], std: float | Sequence[float],
                          seed: "int | np.random.Generator | None" = None) -> list[Trajectory]:
    """Copies of the trajectories with zero-mean Gaussian noise of standard deviation ``std`` on y.

    ``std`` is in output units (a scalar or one value per output); ``seed`` fixes the draw.
    """
    trajs = as_trajectories("data", data)
    std = np.broadcast_to(np.asarray(std, dtype=float), (trajs[0].n_outputs,))
    if np.any(std < 0) or not np.all(np.isfinite(std)):
        raise ValueError(f"std: expected finite values >= 0, received {std.tolist()}")
    rng = np.random.default_rng(seed)
    return [Trajectory(tr.t, tr.y + rng.normal(size=tr.y.shape) * std, tr.u, tr.w, dict(tr.meta)) for tr in trajs]

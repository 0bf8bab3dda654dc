"""The one data convention of the package.

Samples are rows. A :class:`Trajectory` holds times ``t (T,)``, outputs ``y (T, n)``, inputs
``u (T, m)`` and optionally a load ``w (T, p)``. ``u[k]`` is held constant between ``t[k]`` and
``t[k+1]`` (zero-order hold), so ``y[k+1]`` is the response to ``u[k]``; the last row of ``u`` is not
used by snapshot pairs. Several trajectories are a plain ``list``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .._validation import as_array
from .timing import sample_time

__all__ = ["Trajectory", "as_trajectories"]


@dataclass(frozen=True)
class Trajectory:
    """One sampled trajectory.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times in s, strictly increasing.
    y : array_like, shape (T, n)
        Outputs (SI units).
    u : array_like, shape (T, m)
        Inputs held from ``t[k]`` to ``t[k+1]``.
    w : array_like, shape (T, p), optional
        Load or other exogenous parameter (Ch. 5), e.g. payload mass in kg.

    Raises
    ------
    TypeError
        Complex or non-numeric arrays.
    ValueError
        No samples, mismatched lengths, non-finite values or times that do not increase.
    """

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    w: np.ndarray | None = None
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        for name in ("t", "y", "u", "w"):
            if np.iscomplexobj(getattr(self, name)):
                raise TypeError(f"{name}: expected real values, received a complex array "
                                "(take .real or abs() explicitly if that is meant)")
        t = as_array("t", self.t, (None,))
        if t.shape[0] == 0:
            raise ValueError("t: expected at least 1 sample, received an empty trajectory (0 samples)")
        y = as_array("y", self.y, (t.shape[0], None))
        u = as_array("u", self.u, (t.shape[0], None))
        if t.shape[0] >= 2 and not np.all(np.diff(t) > 0):
            raise ValueError("t: expected strictly increasing times, received a non-increasing sequence")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "u", u)
        if self.w is not None:
            object.__setattr__(self, "w", as_array("w", self.w, (t.shape[0], None)))

    def __len__(self) -> int:
        return self.t.shape[0]

    @property
    def n_outputs(self) -> int:
        """Number of outputs n."""
        return self.y.shape[1]

    @property
    def n_inputs(self) -> int:
        """Number of inputs m."""
        return self.u.shape[1]

    @property
    def Ts(self) -> float:
        """Median sampling period in s (:func:`softkoop.data.timing.sample_time`, which warns on jitter)."""
        if len(self) < 2:
            raise ValueError("Ts: a trajectory needs at least 2 samples to have a sampling period")
        return sample_time(self.t)

    def slice(self, start: int, stop: int) -> "Trajectory":
        """Rows ``start:stop`` as a new trajectory."""
        w = None if self.w is None else self.w[start:stop]
        return Trajectory(self.t[start:stop], self.y[start:stop], self.u[start:stop], w, dict(self.meta))


def as_trajectories(name: str, data: "Trajectory | Sequence[Trajectory]") -> list[Trajectory]:
    """Accept one trajectory or a list of them; check that they agree in dimensions."""
    trajs = [data] if isinstance(data, Trajectory) else list(data)
    if not trajs:
        raise ValueError(f"{name}: expected at least one Trajectory, received an empty sequence")
    for i, tr in enumerate(trajs):
        if not isinstance(tr, Trajectory):
            raise TypeError(f"{name}[{i}]: expected a softkoop.Trajectory, received {type(tr).__name__}")
    n, m = trajs[0].n_outputs, trajs[0].n_inputs
    for i, tr in enumerate(trajs):
        if (tr.n_outputs, tr.n_inputs) != (n, m):
            raise ValueError(f"{name}[{i}]: expected n={n} outputs and m={m} inputs like {name}[0], "
                             f"received n={tr.n_outputs}, m={tr.n_inputs}")
    return trajs

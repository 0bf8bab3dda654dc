"""The interface every simulated (and, through :mod:`softkoop.hardware`, real) plant shares.

A plant has a sampling period ``Ts`` in s, ``n_outputs``, ``n_inputs``, input bounds
``u_bounds = (lo (m,), hi (m,))``, ``reset(...) -> y (n,)`` and ``step(u (m,)) -> y (n,)`` which holds
``u`` for one period ``Ts`` and returns the next measured output.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Plant"]


@runtime_checkable
class Plant(Protocol):
    """Structural type of a plant; see the module docstring."""

    Ts: float
    n_outputs: int
    n_inputs: int

    @property
    def u_bounds(self) -> tuple[np.ndarray, np.ndarray]: ...

    def reset(self, *args, **kwargs) -> np.ndarray: ...

    def step(self, u: np.ndarray) -> np.ndarray: ...

"""Load-aware lifting (thesis 5.1 and 5.13): the lifted state is affine in the load.

With a base basis ``g`` (or ``psi`` for nonlinear realizations) of dimension ``N`` and a load
``w`` in R^p, the load-aware lift stacks ``g`` and its products with every load component::

    gamma(x, w) = [g(x); g(x) w_1; ...; g(x) w_p] = Gamma(x) [1; w]          (5.1, 5.13)

where ``Gamma(x)`` is the ``(N (p + 1), p + 1)`` block-diagonal matrix with ``g(x)`` repeated
``p + 1`` times. Any load dimension ``p >= 1`` is allowed.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import as_matrix

__all__ = ["LoadDimensionError", "augment_load", "check_load", "load_lift", "gamma_matrix"]


class LoadDimensionError(ValueError):
    """A load ``w`` whose length differs from the load dimension ``p`` a model was built for."""


def check_load(name: str, w: Any, p: int | None = None, rows: int | None = None) -> np.ndarray:
    """Validate loads as a ``(k, p)`` array (a 1-D ``w`` of length p is one row).

    Raises
    ------
    LoadDimensionError
        When the number of load components is not ``p``.
    ValueError
        On non-finite values or a wrong number of rows.
    """
    arr = np.asarray(w, dtype=float)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise LoadDimensionError(f"{name}: expected a load of shape (p,) or (k, p), received shape {arr.shape}")
    if p is not None and arr.shape[1] != p:
        raise LoadDimensionError(f"{name}: expected a load with p={p} components, received {arr.shape[1]} "
                                 f"(shape {np.shape(w)})")
    if rows is not None and arr.shape[0] != rows:
        raise ValueError(f"{name}: expected {rows} rows, received {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, received NaN or infinite entries")
    return arr


def augment_load(w: np.ndarray) -> np.ndarray:
    """``[1, w]`` row by row: ``(k, p) -> (k, p + 1)``."""
    return np.hstack([np.ones((w.shape[0], 1)), w])


def load_lift(features: Any, w: Any) -> np.ndarray:
    """``gamma = [g; g w_1; ...; g w_p]`` row by row (5.1, 5.13).

    Parameters
    ----------
    features : array_like, shape (k, N)
        Base lifted rows ``g(x)`` (or ``psi(x, u)``).
    w : array_like, shape (k, p) or (p,)
        Load per row (a single load applies to every row).

    Returns
    -------
    ndarray, shape (k, N (p + 1))
    """
    G = as_matrix("features", features)
    W = check_load("w", w)
    if W.shape[0] == 1 and G.shape[0] != 1:
        W = np.broadcast_to(W, (G.shape[0], W.shape[1]))
    if W.shape[0] != G.shape[0]:
        raise ValueError(f"w: expected {G.shape[0]} rows (one per feature row) or one load, "
                         f"received {W.shape[0]}")
    Wt = augment_load(W)
    return (Wt[:, :, None] * G[:, None, :]).reshape(G.shape[0], -1)


def gamma_matrix(features: Any, p: int) -> np.ndarray:
    """The block-diagonal ``Gamma (N (p + 1), p + 1)`` of (5.1) for one feature vector ``g (N,)``,
    so that ``Gamma @ [1; w] == load_lift(g, w)``."""
    g = np.asarray(features, dtype=float).ravel()
    N = g.size
    out = np.zeros((N * (p + 1), p + 1))
    for i in range(p + 1):
        out[i * N:(i + 1) * N, i] = g
    return out

"""A single-sample evaluator of a lift for use inside a control loop.

``Monomials.__call__`` is built for batches (one vectorized multiply per feature); on one sample
per control step its Python loop dominates the step time. For a lift with a documented exponent
table (``exponents``, optional ``center``/``scale`` normalization for degrees >= 2, identity
features raw) this evaluates all monomials at once from a table of powers. The result is checked
against the lift itself at build time; any other lift is used as is.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["single_sample_lift"]


def single_sample_lift(lift: Callable, n_vars: int, seed: int = 0) -> Callable:
    """A fast ``x (n_vars,) -> z (N,)`` equal to ``lift`` (checked on random points), or ``lift``."""
    E = getattr(lift, "exponents", None)
    if not isinstance(E, np.ndarray) or E.ndim != 2 or E.shape[1] != n_vars:
        return lift
    center = getattr(lift, "center", None)
    scale = getattr(lift, "scale", None)
    deg = int(E.max())
    rows = np.broadcast_to(np.arange(n_vars), E.shape)
    ident = np.arange(n_vars)
    pw = np.ones((n_vars, deg + 1))

    def fast(x: np.ndarray) -> np.ndarray:
        xn = x if center is None else (x - center) / scale
        for k in range(1, deg + 1):
            pw[:, k] = pw[:, k - 1] * xn
        z = pw[rows, E].prod(axis=1)
        z[ident] = x
        return z

    rng = np.random.default_rng(seed)
    for _ in range(3):
        x = rng.uniform(-1.0, 1.0, n_vars)
        ref = np.asarray(lift(x), dtype=float)
        if ref.shape != (E.shape[0],) or not np.allclose(fast(x), ref, rtol=1e-12, atol=1e-12):
            return lift
    return fast

"""Argument checks shared by every module.

Each helper raises ``ValueError`` (or ``TypeError``) whose message names the argument, the expected
shape or value and the received one, so that bad input never becomes a NaN model or a traceback
from deep inside numpy.
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["as_array", "as_matrix", "as_samples", "as_vector", "check_positive", "check_int", "check_members"]


def _shape_text(shape: tuple) -> str:
    return "(" + ", ".join("?" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def as_array(name: str, value: Any, shape: tuple | None = None, *, finite: bool = True,
             dtype: type = float) -> np.ndarray:
    """Convert ``value`` to an array and check its shape and finiteness.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    value : array_like
        The value to check.
    shape : tuple of int or None, optional
        Expected shape; ``None`` entries match any length.
    finite : bool, default True
        Reject NaN and infinite entries.

    Complex input is refused (numpy would drop the imaginary part with only a warning).
    """
    try:
        raw = np.asarray(value)
        complex_input = raw.dtype.kind == "c"
        arr = None if complex_input else np.asarray(raw, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: expected a numeric array, received {type(value).__name__}") from exc
    if complex_input:
        raise TypeError(f"{name}: expected real numbers, received a complex array")
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
        if not ok:
            raise ValueError(f"{name}: expected shape {_shape_text(shape)}, received {arr.shape}")
    if finite and arr.size and not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name}: expected finite values, received {bad} NaN or infinite entries")
    return arr


def as_matrix(name: str, value: Any, cols: int | None = None, rows: int | None = None, *,
              finite: bool = True) -> np.ndarray:
    """A 2-D float array ``(rows, cols)``; a 1-D input is *not* promoted silently."""
    return as_array(name, value, (rows, cols), finite=finite)


def as_samples(name: str, X: Any, n_vars: int) -> tuple[np.ndarray, bool]:
    """Samples of ``n_vars`` variables as rows ``(k, n_vars)`` (a 1-D ``X`` is one row), finite and real,
    and whether ``X`` was 1-D. A float64 vector of the right length passes without conversion (the
    per-step path of a controller)."""
    if isinstance(X, np.ndarray) and X.shape == (n_vars,) and X.dtype == np.float64:
        if not np.isfinite(X).all():
            raise ValueError(f"{name}: expected finite values, received {int(np.sum(~np.isfinite(X)))} "
                             "NaN or infinite entries")
        return X[None, :], True  # the per-step path of a controller: no conversion needed
    if np.iscomplexobj(X):
        raise TypeError(f"{name}: expected real values, received a complex array")
    arr = np.asarray(X, dtype=float)
    single = arr.ndim == 1
    arr = as_matrix(name, arr[None, :] if single else arr, cols=n_vars)
    return arr, single


def as_vector(name: str, value: Any, length: int | None = None, *, finite: bool = True) -> np.ndarray:
    """A 1-D float array of the given length."""
    return as_array(name, value, (length,), finite=finite)


def check_positive(name: str, value: Any, *, strict: bool = True) -> float:
    """A finite real number > 0 (or >= 0 when ``strict`` is False); bools are rejected."""
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: expected a real number, received {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: expected a real number, received {value!r}") from exc
    if not np.isfinite(v) or (v <= 0 if strict else v < 0):
        raise ValueError(f"{name}: expected a finite number {'>' if strict else '>='} 0, received {value!r}")
    return v


def check_int(name: str, value: Any, minimum: int = 0) -> int:
    """An integer >= ``minimum`` (bools are rejected)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected an integer >= {minimum}, received {value!r}")
    if value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, received {value}")
    return int(value)


def check_members(name: str, value: Any, kind: str, required: tuple[str, ...]) -> Any:
    """``value`` if it has every attribute in ``required``, else a TypeError naming ``kind`` (the
    protocol, e.g. ``"softkoop.systems.Plant"``), its members and the ones missing."""
    missing = [a for a in required if not hasattr(value, a)]
    if missing:
        raise TypeError(f"{name}: expected a {kind} ({', '.join(required)}); {type(value).__name__} lacks "
                        f"{', '.join(missing)}")
    return value

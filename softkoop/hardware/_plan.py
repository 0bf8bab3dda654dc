"""What the control loop accepts from a controller: result validation and the shifted-plan fallback.

:func:`check_result` is applied to every controller answer before any of it is used: ``None``,
a missing, non-numeric, complex, wrong-shape or non-finite ``u`` (the one command check,
:func:`softkoop.mpc.protocol.check_command`, that :func:`~softkoop.mpc.run_closed_loop` applies too) and a ``solve_time`` that is not
a finite number >= 0 make the whole answer invalid (the loop then applies zero and records
``CMD_INVALID``). :class:`Plan` keeps the last valid plan so that an overrun or a controller error
can fall back to it, shifted to the current period.
"""
from __future__ import annotations

import numbers

import numpy as np

from ..mpc.protocol import check_command

__all__ = ["check_result", "real_array", "Plan"]


def real_array(value, shape_tail: int | None = None) -> np.ndarray | None:
    """``value`` as a finite real float array (last axis ``shape_tail`` if given), else ``None``.

    Complex, string, object and boolean arrays are refused (never silently converted).
    """
    try:
        a = np.asarray(value)
    except Exception:
        return None
    if a.dtype.kind not in "iuf" or a.size == 0:
        return None
    a = a.astype(float)
    if not np.all(np.isfinite(a)):
        return None
    if shape_tail is not None:
        if a.ndim == 0 or a.shape[-1] != shape_tail:
            return None
    return a


def check_result(result, m: int) -> tuple[np.ndarray | None, float | None, str, str | None]:
    """Validate one controller answer.

    Parameters
    ----------
    result : object
        What ``controller.step`` returned.
    m : int
        Number of inputs.

    Returns
    -------
    u : ndarray (m,) or None
        The command, ``None`` if the answer is invalid.
    solve_time : float or None
        The controller's own solve time in s (``None`` if it reports none).
    status : str
        The controller's status name (``""`` if none).
    problem : str or None
        Why the answer is invalid, ``None`` if it is valid.
    """
    if result is None:
        return None, None, "", "controller returned None"
    status = getattr(result, "status", None)
    status = "" if status is None else str(getattr(status, "name", status))
    u, problem = check_command(getattr(result, "u", None), m)
    if problem is not None:
        return None, None, status, problem
    if not hasattr(result, "solve_time"):
        return u, None, status, None
    st = result.solve_time
    if isinstance(st, bool) or not isinstance(st, numbers.Real) or not np.isfinite(st) or st < 0:
        return None, None, status, f"result.solve_time: expected a finite number >= 0 (s), received {st!r}"
    return u, float(st), status, None


class Plan:
    """The last valid plan ``(Nh, m)`` and the period it was computed for.

    Parameters
    ----------
    m : int
        Number of inputs.

    Attributes
    ----------
    last : ndarray (m,)
        The command applied at the previous tick (the fallback when no plan is held).
    """

    def __init__(self, m: int):
        self.m = m
        self.u: np.ndarray | None = None
        self.k0 = 0
        self.last = np.zeros(m)

    def adopt(self, result, k: int) -> None:
        """Keep ``result.u_plan`` (or ``result.u``) as the plan of period ``k``; a malformed one is dropped."""
        plan = getattr(result, "u_plan", None)
        p = real_array(getattr(result, "u", None) if plan is None else plan, self.m)
        self.u, self.k0 = (None if p is None else p.reshape(-1, self.m)), k

    def drop(self) -> None:
        """Forget the plan (after an invalid answer: fall back to ``last``, not to a stale plan)."""
        self.u = None

    def at(self, k: int) -> np.ndarray:
        """The plan's row for period ``k`` (its last row after the end; ``last`` without a plan)."""
        if self.u is None:
            return self.last
        return self.u[min(max(k - self.k0, 0), self.u.shape[0] - 1)]

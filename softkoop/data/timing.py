"""The one owner of the sample time: ``Ts`` from time stamps, and the check that everyone agrees on it.

:func:`sample_time` is the only place in the package that turns time stamps into a sampling period
(a trajectory's ``Ts``, the snapshot pairs' ``Ts`` and so every model's ``Ts_``).
:func:`loop_rate` is how a loop picks its rate: the one given, or the one its controller's ``Ts`` implies. It takes the median
step and logs one WARNING when steps stray from it by more than ``rtol`` (5 % by default), the same
way wherever it is called.

:func:`common_sample_time` is the door every consumer of a model's ``Ts_`` goes through: a
controller built on a model (``controller.Ts``), the hardware :class:`~softkoop.hardware.ControlLoop`
(its ``rate``) and :func:`~softkoop.mpc.run_closed_loop` (the plant's ``Ts``). Periods that differ by
more than 1 % raise :class:`SampleTimeError` naming each source and its value, the way
python-control's ``common_timebase`` refuses to connect systems with different time bases.
"""
from __future__ import annotations

import logging
from typing import Any

import numpy as np

from .._validation import check_positive

__all__ = ["SampleTimeError", "sample_time", "common_sample_time", "loop_rate", "SAMPLE_TIME_RTOL", "JITTER_RTOL"]

log = logging.getLogger(__name__)

#: Largest relative disagreement between two sample times that still counts as the same (1 %).
SAMPLE_TIME_RTOL = 0.01
#: Largest relative deviation of one time step from the median before :func:`sample_time` warns (5 %).
JITTER_RTOL = 0.05


class SampleTimeError(ValueError):
    """Two parts of one pipeline disagree on the sampling period (model, controller, loop, plant)."""


def _steps(name: str, t: Any) -> np.ndarray:
    try:
        a = np.asarray(t, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: expected numeric time stamps in s, received {type(t).__name__}") from exc
    if a.ndim != 1:
        raise ValueError(f"{name}: expected time stamps of shape (T,), received shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite time stamps, received NaN or infinite entries")
    dt = np.diff(a)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise ValueError(f"{name}: expected strictly increasing times, received t[{k}] = {a[k]:g} s followed by "
                         f"t[{k + 1}] = {a[k + 1]:g} s")
    return dt


def sample_time(t: Any, *, name: str = "t", rtol: float = JITTER_RTOL) -> float:
    """The sampling period ``Ts`` (s) of one or several sequences of time stamps.

    Parameters
    ----------
    t : array_like, shape (T,), or sequence of them
        Time stamps in s, strictly increasing within each sequence. Steps are never taken across
        two sequences (several trajectories), and a sequence of one sample contributes none.
    name : str
        Argument name used in messages.
    rtol : float
        A WARNING is logged when some step differs from the median by more than ``rtol`` times it.

    Returns
    -------
    float
        The median time step, s.

    Raises
    ------
    ValueError
        Fewer than two samples in every sequence, or times that do not increase.
    """
    several = isinstance(t, (list, tuple)) and any(not np.isscalar(s) for s in t)
    seqs = list(t) if several else [t]
    steps = [_steps(name if len(seqs) == 1 else f"{name}[{i}]", s) for i, s in enumerate(seqs)]
    dt = np.concatenate(steps) if steps else np.zeros(0)
    if dt.size == 0:
        raise ValueError(f"{name}: expected at least 2 samples to have a sampling period, received "
                         f"{sum(np.size(s) for s in seqs)} in {len(seqs)} sequence(s)")
    Ts = float(np.median(dt))
    spread = float(np.max(np.abs(dt - Ts)) / Ts)
    if spread > rtol:
        log.warning("%s: sampling periods vary by up to %.0f%% around Ts = %.4g s", name, 100 * spread, Ts)
    return Ts


def _describe(label: str, Ts: float) -> str:
    return f"{label} = {Ts:.6g} s ({1.0 / Ts:.6g} Hz)"


def common_sample_time(*sources: tuple[str, Any], rtol: float = SAMPLE_TIME_RTOL) -> float | None:
    """The sampling period that every named source agrees on, or :class:`SampleTimeError`.

    Parameters
    ----------
    *sources : (str, float or None)
        ``(who said it, Ts in s)``, e.g. ``("model.Ts_", 0.083)``, ``("ControlLoop rate", 1 / 24)``.
        ``None`` means "no opinion" and is skipped.
    rtol : float
        Largest accepted relative difference from the first given period (default 1 %).

    Returns
    -------
    float or None
        The first given period (the sources' order is their precedence), ``None`` if none is given.

    Raises
    ------
    SampleTimeError
        When two periods differ by more than ``rtol``; the message lists every source with its value.
    ValueError
        A period that is not a finite number > 0.
    """
    given = []
    for label, Ts in sources:
        if Ts is None:
            continue
        try:
            v = float(Ts)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{label}: expected a sampling period in s, received {Ts!r}") from exc
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{label}: expected a sampling period > 0 s, received {Ts!r}")
        given.append((label, v))
    if not given:
        return None
    ref = given[0][1]
    if any(abs(v - ref) > rtol * ref for _, v in given[1:]):
        text = "; ".join(_describe(label, v) for label, v in given)
        raise SampleTimeError(f"sample times disagree by more than {100 * rtol:g} %: {text}")
    return ref


def loop_rate(rate: Any, *sources: tuple[str, Any]) -> float:
    """A loop's rate in Hz: ``rate``, or ``1 / Ts`` of the ``(label, Ts)`` sources when ``rate`` is None.

    ``rate`` and every given source must agree within 1 % (:func:`common_sample_time`).

    Raises
    ------
    SampleTimeError
        On a disagreement (each source named with its value).
    ValueError
        ``rate`` is None and no source gives a period, or ``rate`` is not a finite number > 0.
    """
    period = None if rate is None else 1.0 / check_positive("rate", rate)
    Ts = common_sample_time((f"ControlLoop(rate={rate!r})", period), *sources)
    if Ts is None:
        known = ", ".join(f"{label} = None" for label, _ in sources) or "no other source"
        raise ValueError(f"rate: expected a loop rate in Hz or a sampling period to take it from, received "
                         f"rate=None and {known}")
    return 1.0 / Ts if rate is None else float(rate)

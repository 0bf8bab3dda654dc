"""The contract every controller of softkoop meets, written once.

:func:`softkoop.mpc.run_closed_loop` (simulation) and :class:`softkoop.hardware.ControlLoop` (a rig)
both drive a :class:`Controller`; :func:`check_controller` is what they call at the door, so a
controller missing part of the contract is refused before any plant or rig is touched, and
:func:`check_command` is what they apply to every ``u`` a controller returns.

:class:`ControllerBase` gives the contract's data members their defaults (a controller of one's own
subclasses it and sets what it knows); :class:`ControllerWrapper` is the one way a controller wraps
another (the adaptive controller, the load-aware KL-MPC, test and fault-staging wrappers): every member
the wrapper does not set itself is the inner controller's.
"""
from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._validation import check_members
from .result import MPCResult

__all__ = ["Controller", "ControllerBase", "ControllerWrapper", "check_controller", "check_command"]


@runtime_checkable
class Controller(Protocol):
    """Structural type of a receding-horizon controller.

    Attributes
    ----------
    horizon : int
        Number of reference rows the controller wants per step (``Nh``).
    n_inputs : int
        Number of inputs ``m`` of the plan.
    n_ref : int or None
        Number of reference columns per row (the tracked outputs); ``None`` when not fixed.
    output_selection : ndarray (n_ref, n) or None
        ``C_ref``, the tracked outputs ``C_ref y``; ``None`` means all outputs.
    Ts : float or None
        Sampling period in s the controller was built for (its model's ``Ts_``); ``None`` when unknown.
        Loops refuse a rate or a plant that disagrees by more than 1 %
        (:class:`softkoop.data.SampleTimeError`).
    """

    horizon: int
    n_inputs: int
    n_ref: int | None
    output_selection: np.ndarray | None
    Ts: float | None

    def step(self, y: np.ndarray, reference: np.ndarray | None) -> MPCResult:
        """One control step.

        Parameters
        ----------
        y : ndarray, shape (n,)
            The latest measured output.
        reference : ndarray, shape (Nh, n_ref), or None
            Reference rows for the next ``Nh`` sampling instants.

        Returns
        -------
        MPCResult
        """
        ...

    def observe_applied(self, u: np.ndarray) -> None:
        """Record the input the plant actually received after the latest step, shape (m,)."""
        ...

    def reset(self, u_init: np.ndarray | None = None) -> None:
        """Forget plans, warm starts and histories; ``u_init`` (m,) is the input before the first step."""
        ...


_REQUIRED = ("horizon", "n_inputs", "n_ref", "output_selection", "Ts", "step", "observe_applied", "reset")


class ControllerBase:
    """Defaults of the :class:`Controller` data members: ``n_ref``, ``output_selection`` and ``Ts`` None.

    A subclass sets ``horizon`` and ``n_inputs`` and implements ``step``, ``observe_applied`` and ``reset``.
    """

    n_ref: int | None = None
    output_selection: np.ndarray | None = None
    Ts: float | None = None


class ControllerWrapper:
    """Base of a controller that wraps another (``inner``, checked against :class:`Controller`).

    Every attribute the wrapper does not set itself is read from ``inner`` (``horizon``, ``n_inputs``,
    ``n_ref``, ``output_selection``, ``Ts``, ``u_bounds``, ``last_result``, ...), so a wrapper meets the
    contract without forwarding members one by one. ``step``, ``observe_applied`` and ``reset`` pass
    through to ``inner``; a subclass overrides those it changes.

    Parameters
    ----------
    inner : Controller
    name : str
        Argument name used in the message when ``inner`` lacks part of the contract.
    """

    inner: Any

    def __init__(self, inner: Any, name: str = "controller") -> None:
        self.inner = check_controller(inner, name)

    def __getattr__(self, name: str) -> Any:
        if name == "inner" or (name.startswith("__") and name.endswith("__")):
            raise AttributeError(name)
        try:
            return getattr(self.inner, name)
        except AttributeError:
            raise AttributeError(f"{type(self).__name__} (wrapping {type(self.inner).__name__}) has no "
                                 f"attribute {name!r}") from None

    def step(self, y: Any, reference: Any) -> MPCResult:
        """The inner controller's step."""
        return self.inner.step(y, reference)

    def observe_applied(self, u: Any) -> None:
        """Pass the applied input ``u (m,)`` on to the inner controller."""
        self.inner.observe_applied(u)

    def reset(self, u_init: Any = None) -> None:
        """Reset the inner controller (``u_init (m,)``, optional)."""
        self.inner.reset(u_init)


def check_controller(controller: Any, name: str = "controller") -> Controller:
    """Return ``controller`` if it meets the :class:`Controller` contract, else raise a TypeError
    naming every missing member.

    Parameters
    ----------
    controller : object
    name : str
        Argument name used in the message.
    """
    return check_members(name, controller, "softkoop.mpc.Controller", _REQUIRED)


def check_command(u: Any, m: int) -> tuple[np.ndarray | None, str | None]:
    """A controller's returned ``u`` as a finite real float array of shape (m,), or why it is not one.

    Both loops apply it to every answer: :func:`~softkoop.mpc.run_closed_loop` raises a ValueError
    with the reason, the hardware loop applies zero and records ``CMD_INVALID``. Complex, boolean,
    string and object values are refused, never converted.

    Returns
    -------
    u : ndarray (m,) or None
        ``None`` when the command is refused.
    problem : str or None
        ``"result.u: expected m finite real values, received ..."``, or ``None`` for a valid command.
    """
    if type(u) is np.ndarray and u.dtype == np.float64 and u.shape == (m,) and np.isfinite(u.sum()):
        return u, None
    try:
        raw = None if u is None else np.asarray(u)
    except Exception:                       # an object numpy cannot even wrap
        raw = None
    if raw is None or raw.dtype.kind not in "iuf":
        why = "None" if u is None else f"{type(u).__name__} of dtype {getattr(raw, 'dtype', None)}"
    elif raw.shape != (m,):
        why = f"shape {raw.shape}"
    elif not np.all(np.isfinite(raw)):
        why = f"{raw.size - int(np.count_nonzero(np.isfinite(raw)))} NaN or infinite entries"
    else:
        return raw.astype(float), None
    return None, f"result.u: expected {m} finite real values, received {why}"

"""Closed-loop runs: a plant, a receding-horizon controller and a reference (thesis Secs. 4.2, 4.3).

At step ``k`` the controller sees the measured output ``y[k]`` and the reference window
``ref[k+1 .. k+Nh]`` (:func:`softkoop.data.tracking.window`), returns ``u[k]``, and the plant holds it
for one period. The tracking error (4.18) at each step is the Euclidean distance between the
tracked outputs ``C_ref y[k]`` and ``ref[k]`` (:func:`softkoop.data.tracking.tracking_error`,
re-exported here).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from .._validation import as_array, check_int
from ..data.tracking import tracking_error, window
from ..data.timing import common_sample_time
from ..data.trajectory import Trajectory
from ..systems.base import check_plant
from .protocol import check_command, check_controller

__all__ = ["ClosedLoopResult", "run_closed_loop", "tracking_error"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClosedLoopResult:
    """One closed-loop run.

    Parameters
    ----------
    trajectory : Trajectory
        The plant's ``t (T,)`` s, ``y (T, n)`` and ``u (T, m)`` (``u[k]`` applied after ``y[k]``; the
        last row repeats the last applied input).
    reference : ndarray, shape (T, n_ref)
        Target of the tracked outputs at each step.
    tracked : ndarray, shape (T, n_ref)
        ``C_ref y``.
    errors : ndarray, shape (T,)
        Tracking error (4.18) at each step, in output units.
    solve_times : ndarray, shape (T - 1,)
        The controller's reported time per step, s.
    statuses : tuple of SolveStatus, length T - 1
    controller : str
        Name of the controller class.
    """

    trajectory: Trajectory
    reference: np.ndarray
    tracked: np.ndarray
    errors: np.ndarray
    solve_times: np.ndarray
    statuses: tuple
    controller: str = ""
    meta: dict = field(default_factory=dict, compare=False)

    @property
    def mean_error(self) -> float:
        """Mean tracking error (4.18) over all steps."""
        return float(np.mean(self.errors))

    @property
    def mean_solve_time(self) -> float:
        """Mean solve time per step, s."""
        return float(np.mean(self.solve_times))

    def status_counts(self) -> dict:
        """Number of steps per status name."""
        out: dict = {}
        for s in self.statuses:
            key = getattr(s, "name", str(s))
            out[key] = out.get(key, 0) + 1
        return out


def run_closed_loop(plant: Any, controller: Any, reference: Any, *, reset_kwargs: dict | None = None,
                    output_selection: Any = None, n_steps: int | None = None, u_init: Any = None,
                    progress: bool = True) -> ClosedLoopResult:
    """Run ``controller`` on ``plant`` along ``reference``.

    Parameters
    ----------
    plant : Plant
        A :class:`softkoop.systems.Plant`: ``reset(**reset_kwargs) -> y``, ``step(u) -> y``, ``Ts``,
        ``n_outputs``, ``n_inputs``, ``u_bounds`` (checked before the plant is reset).
    controller : Controller
        A :class:`softkoop.mpc.Controller` (checked before the plant is reset); its ``n_inputs``
        must equal the plant's, and its ``Ts`` (if not None) the plant's ``Ts`` within 1 %. After each step the input sent to the plant is reported back
        through ``controller.observe_applied(u)``.
    reference : Reference or array_like, shape (T, n_ref)
        Targets at the plant's sampling times (row ``k`` at ``t = k Ts``).
    reset_kwargs : dict, optional
        Passed to ``plant.reset`` (default: its rest state).
    output_selection : array_like (n_ref, n), optional
        ``C_ref`` for the tracking error; default the controller's ``output_selection``.
    n_steps : int, optional
        Number of control steps; default ``T - 1`` (the whole reference).
    u_init : array_like, shape (m,), optional
        Input applied before the run (controller history and rate penalty); default zeros.
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    TypeError
        When the plant or the controller lacks part of its contract (every missing member named).
    ValueError
        On a bad reference, a controller whose ``n_inputs`` differs from the plant's, or a
        controller result ``u`` that is not a finite (m,) vector.
    softkoop.data.SampleTimeError
        When the controller's ``Ts`` (its model's ``Ts_``) and the plant's ``Ts`` differ by more than 1 %.
    """
    check_controller(controller)
    check_plant(plant)
    m = check_int("controller.n_inputs", controller.n_inputs, 1)
    if int(plant.n_inputs) != m:
        raise ValueError(f"controller: expected n_inputs equal to the plant's n_inputs={plant.n_inputs}, "
                         f"received n_inputs={m}")
    horizon = check_int("controller.horizon", controller.horizon, 1)
    common_sample_time((f"controller.Ts of the {type(controller).__name__}", controller.Ts),
                       (f"plant.Ts of the {type(plant).__name__}", plant.Ts))
    ref = as_array("reference", getattr(reference, "y", reference), (None, None))
    T = ref.shape[0]
    steps = T - 1 if n_steps is None else check_int("n_steps", n_steps, 1)
    if steps < 1:
        raise ValueError(f"reference: expected at least 2 rows, received {T}")
    C_ref = controller.output_selection if output_selection is None else output_selection
    y0 = np.asarray(plant.reset(**(reset_kwargs or {})), dtype=float)
    C_ref = np.eye(y0.size) if C_ref is None else as_array("output_selection", C_ref, (ref.shape[1], y0.size))
    controller.reset(u_init)
    Y = np.empty((steps + 1, y0.size))
    U = np.empty((steps + 1, m))
    times = np.empty(steps)
    statuses = []
    Y[0] = y0
    ref_full = ref[np.minimum(np.arange(steps + 1), T - 1)]
    for k in tqdm(range(steps), disable=not progress, desc=type(controller).__name__):
        res = controller.step(Y[k], window(ref, k, horizon))
        u, problem = check_command(getattr(res, "u", None), m)
        if problem is not None:
            raise ValueError(f"controller: step {k}: {problem}")
        U[k] = u
        times[k] = res.solve_time
        statuses.append(res.status)
        Y[k + 1] = plant.step(u)
        controller.observe_applied(u)
    U[steps] = U[steps - 1]
    tracked = Y @ C_ref.T
    traj = Trajectory(plant.Ts * np.arange(steps + 1), Y, U)
    return ClosedLoopResult(traj, ref_full, tracked, tracking_error(tracked, ref_full), times,
                            tuple(statuses), type(controller).__name__)


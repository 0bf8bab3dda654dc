"""How far a bilinear MPC plan is from the optimum: the cost gap to an NLP solve of the same bilinear
problem (thesis Sec. 6.2.1; K-BMPC's 4.8-4.10 freeze against the exact problem).

:class:`PlanRecorder` runs a K-BMPC-like controller (:class:`~softkoop.mpc.KBMPC`,
:class:`~softkoop.mpc.IteratedKBMPC`), or any wrapper of one (found through the wrappers'
``controller`` or ``inner`` attribute, e.g. :class:`~softkoop.koopman.AdaptiveKoopman` or the
load-aware ``softkoop.loads`` controllers), and records at every step what the bilinear controller
itself used: its lifted state, previous input, the reference window, its plan and its model.
:func:`nlp_cost_gaps` solves the exact bilinear problem from the same data with
:func:`bilinear_nlp` (a CasADi/IPOPT :class:`~softkoop.mpc.KNMPC`) and returns the relative cost
gaps; :func:`run_with_nlp_gaps` does both for a set of controllers in closed loop.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .cost import reference_window
from .kbmpc import KBMPC
from .protocol import ControllerWrapper
from .result import MPCResult

__all__ = ["bilinear_cost", "bilinear_nlp", "bilinear_inside", "PlanRecorder", "nlp_cost_gaps", "run_with_nlp_gaps",
           "GapSummary", "summarize_gaps"]

_MAX_DEPTH = 8            # wrappers followed to the bilinear controller


def bilinear_inside(controller: Any) -> KBMPC:
    """The K-BMPC-like controller ``controller`` is or wraps (followed through the ``inner`` of each
    :class:`~softkoop.mpc.ControllerWrapper`); TypeError naming the outer controller when there is none."""
    c = controller
    for _ in range(_MAX_DEPTH):
        if isinstance(c, KBMPC):
            return c
        c = c.inner if isinstance(c, ControllerWrapper) else None
        if c is None:
            break
    raise TypeError(f"controller: expected a K-BMPC-like controller (KBMPC, IteratedKBMPC) or a wrapper of one "
                    f"(a softkoop.mpc.ControllerWrapper), received {type(controller).__name__}")


def _model(ctrl: KBMPC) -> tuple:
    """``(A, B, H)`` of a bilinear controller (set_model replaces these arrays, never changes them)."""
    return ctrl.A, ctrl.B, ctrl._Hbil


def bilinear_cost(controller: Any, z0: Any, U: Any, reference: Any, u_prev: Any, model: tuple | None = None) -> float:
    """Exact cost of plan ``U (Nh, m)`` under the bilinear model of a K-BMPC-like ``controller`` (or
    ``model = (A, B, H)``; its ``Cr`` and weights either way), from lifted state ``z0 (N,)`` with the
    previous input ``u_prev (m,)``; no re-lifting."""
    ctrl = bilinear_inside(controller)
    A, B, H = _model(ctrl) if model is None else model
    U = np.asarray(U, dtype=float).reshape(ctrl.horizon, ctrl.n_inputs)
    z = np.asarray(z0, dtype=float)
    Y = []
    for u in U:
        z = A @ z + B @ u + np.tensordot(u, H, axes=1) @ z
        Y.append(ctrl.Cr @ z)
    r = reference_window(reference, ctrl.horizon, ctrl.n_ref).ravel()
    return ctrl.qp.cost(U.ravel(), np.ravel(Y), r, np.asarray(u_prev, dtype=float))


def bilinear_nlp(controller: Any, model: tuple | None = None, **knmpc_kw: Any) -> Any:
    """A :class:`~softkoop.mpc.KNMPC` (CasADi, default IPOPT) solving the exact bilinear MPC problem
    of a K-BMPC-like ``controller`` (or a wrapper of one): same model (or ``model = (A, B, H)``),
    horizon, weights, tracked outputs and input bounds; its ``step`` takes the lifted state ``z0``.
    The model it was built on is its ``bilinear_model_`` attribute."""
    import casadi as ca

    from .knmpc import KNMPC

    ctrl = bilinear_inside(controller)
    A, B, H = _model(ctrl) if model is None else model
    N, m = B.shape
    z, u = ca.SX.sym("z", N), ca.SX.sym("u", m)
    zn = ca.mtimes(ca.DM(A), z) + ca.mtimes(ca.DM(B), u)
    for j in range(m):
        zn += u[j] * ca.mtimes(ca.DM(H[j]), z)
    F = ca.Function("bilinear_step", [z, u], [zn])
    kw = {"solver": "ipopt", "max_iter": 200, **knmpc_kw}
    nlp = KNMPC.from_function(F, N, ctrl.horizon, ctrl.weights, output_selection=ctrl.Cr, u_bounds=ctrl.u_bounds, **kw)
    nlp.bilinear_model_ = (A, B, H)
    return nlp


class PlanRecorder(ControllerWrapper):
    """Controller wrapper (of ``inner``, see :class:`~softkoop.mpc.ControllerWrapper`) that records, at every step, what the bilinear controller inside used: its
    lifted state, previous input, the reference window, its plan and its model.

    Parameters
    ----------
    controller : KBMPC-like, or a wrapper of one
        Run as given (the wrapper's own behaviour is kept); the records come from the bilinear
        controller found by :func:`bilinear_inside` (a TypeError when there is none).

    Attributes
    ----------
    inner : Controller
        The wrapped controller, as given.
    bilinear : KBMPC
        The bilinear controller the records come from.
    records : list of (z0 (N,), u_prev (m,), reference (Nh, n_ref), u_plan (Nh, m), (A, B, H))
    """

    def __init__(self, controller: Any) -> None:
        self.bilinear = bilinear_inside(controller)
        super().__init__(controller)
        self.records: list[tuple] = []

    def step(self, y: Any, reference: Any) -> MPCResult:
        inner = self.bilinear
        u_prev = np.array(inner._u_prev, dtype=float)
        res = self.inner.step(y, reference)
        r = reference_window(reference, inner.horizon, inner.n_ref)
        self.records.append((np.array(inner._z_last, dtype=float), u_prev, r, np.array(inner.u_plan), _model(inner)))
        return res


def nlp_cost_gaps(recorder: PlanRecorder, nlp: Any, steps: Any) -> np.ndarray:
    """Relative gaps ``(J_plan - J_nlp) / J_nlp`` (shape (k,)) of the exact bilinear cost of the plans
    recorded at ``steps`` (indices into ``recorder.records``) over the NLP's optimum from the same
    lifted state, previous input, reference and model (the NLP is reset at each, so cold-started).

    ``nlp`` is a :func:`bilinear_nlp`; ``None`` builds one per model the controller used (a
    wrapper may change it through ``set_model``). A given ``nlp`` built on another model than a
    recorded step's is a ValueError (its gap would compare different problems).
    """
    ctrl = recorder.bilinear
    built: dict = {}
    gaps = []
    for k in steps:
        z0, u_prev, r, U, model = recorder.records[k]
        solver = nlp
        if solver is None:
            key = tuple(id(a) for a in model)
            solver = built.get(key) or built.setdefault(key, bilinear_nlp(ctrl, model))
        else:
            src = getattr(solver, "bilinear_model_", None)
            if src is not None and not all(a is b or np.array_equal(a, b) for a, b in zip(src, model)):
                raise ValueError(f"nlp: built on another bilinear model than the one the controller used at step {k} "
                                 f"(changed by set_model); pass nlp=None to build one per model")
        solver.reset(u_prev)
        plan = solver.step(z0, r).u_plan
        J_nlp = bilinear_cost(ctrl, z0, plan, r, u_prev, model)
        gaps.append((bilinear_cost(ctrl, z0, U, r, u_prev, model) - J_nlp) / max(J_nlp, 1e-300))
    return np.array(gaps)


def run_with_nlp_gaps(plant: Any, controllers: dict, reference: Any, nlp: Any, steps: Any,
                      **run_kw: Any) -> tuple[dict, dict]:
    """Run each controller in closed loop (:func:`~softkoop.mpc.run_closed_loop`); for K-BMPC-like
    controllers without re-lifting, and wrappers of them, also the gaps of their plans to ``nlp`` at
    ``steps`` (:func:`nlp_cost_gaps`; ``nlp=None`` builds one per model). Re-lifted controllers
    solve another (re-lifted) problem and other controllers no bilinear one: their gaps are None.
    Returns ``(results by name, gaps by name)``."""
    from .closed_loop import run_closed_loop

    runs, gaps = {}, {}
    for name, ctrl in controllers.items():
        try:
            inner = bilinear_inside(ctrl)
        except TypeError:
            inner = None
        bilinear = inner is not None and not getattr(inner, "relift", False)
        loop = PlanRecorder(ctrl) if bilinear else ctrl
        runs[name] = run_closed_loop(plant, loop, reference, progress=False, **run_kw)
        gaps[name] = nlp_cost_gaps(loop, nlp, steps) if bilinear else None
    return runs, gaps


@dataclass(frozen=True)
class GapSummary:
    """The distribution of relative cost gaps over sampled steps (:func:`summarize_gaps`).

    Parameters
    ----------
    n : int
        Sampled steps.
    within : float
        The tolerance of ``share_within`` (relative, 0.01 = 1 %).
    share_within : float
        Fraction of the steps whose gap is at most ``within``.
    percentiles : dict of int to float
        Relative gaps at the 5th, 25th, 50th, 75th and 95th percentile and the largest (100).
    """

    n: int
    within: float
    share_within: float
    percentiles: dict


def summarize_gaps(gaps: Any, within: float = 0.01) -> GapSummary:
    """Summarize relative gaps ``(k,)`` (:func:`nlp_cost_gaps`): the share within ``within`` and percentiles."""
    g = np.asarray(gaps, dtype=float).ravel()
    if g.size == 0 or not np.all(np.isfinite(g)):
        raise ValueError(f"gaps: expected at least one finite gap, received {g.size} values "
                         f"({int(np.sum(~np.isfinite(g)))} not finite)")
    return GapSummary(int(g.size), float(within), float(np.mean(g <= within)),
                      {q: float(np.percentile(g, q)) for q in (5, 25, 50, 75, 95, 100)})

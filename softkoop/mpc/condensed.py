"""The condensed ("dense") tracking QP of Korda and Mezic: states eliminated, inputs only.

When the tracked outputs are affine in the stacked inputs ``U = [u[0]; ...; u[Nh-1]]`` (Nh*m,),
``Yr = y_free + Gamma U`` with ``Yr = [C_ref y[1]; ...; C_ref y[Nh]]``, the cost of
:mod:`softkoop.mpc.cost` is the QP ``0.5 U^T H U + f^T U + const`` with

    H = 2 (Gamma^T Qbar Gamma + Rbar + D^T Sbar D)
    f = 2 Gamma^T Qbar (y_free - r) + 2 Rbar u_off + 2 D^T Sbar (D u_off - e_0 u_prev)

where ``Qbar = blkdiag(Q, ..., Q, Q_f)``, ``Rbar``/``Sbar`` repeat ``R``/``S``, ``D`` differences
consecutive inputs (``e_0`` puts the previously applied input in block 0) and ``u_off`` is an
optional fixed input offset (the open-loop plan of K-NMPC+LL, whose QP variable is the
correction). The QP has ``m Nh`` variables whatever the dimension of the lifted state. It is solved
by DAQP (a dual active-set solver) kept in one ``daqp.Model`` so that its active set carries over
from one step to the next.

For a linear model ``z+ = A z + B u`` the prediction matrices come from the stack
``S = [Cr; Cr A; ...; Cr A^Nh]`` (``Cr = C_ref C``): ``y_free = S[p:] z0`` and ``Gamma`` is block
Toeplitz in the Markov parameters ``S[:Nh p] B`` (:func:`output_power_stack`,
:func:`block_toeplitz`). A bilinear model re-linearized at each step (4.9) only changes ``B``, so
the stack is built once.
"""
from __future__ import annotations

from typing import Sequence

import daqp
import numpy as np
import scipy.linalg

from .cost import MPCWeights

__all__ = ["output_power_stack", "toeplitz_index", "block_toeplitz", "ltv_prediction",
           "CondensedQP", "DaqpQP", "check_gains", "check_conditioning"]


def output_power_stack(A: np.ndarray, Cr: np.ndarray, k: int) -> np.ndarray:
    """``[Cr; Cr A; ...; Cr A^k]``, shape ((k+1) p, N), built by repeated right-multiplication."""
    p = Cr.shape[0]
    S = np.empty(((k + 1) * p, A.shape[0]))
    S[:p] = Cr
    for i in range(1, k + 1):
        S[i * p:(i + 1) * p] = S[(i - 1) * p:i * p] @ A
    return S


def toeplitz_index(horizon: int, p: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices mapping the stack ``[0; M_0; ...; M_{Nh-1}]`` ((Nh+1) p, m) to the block
    lower-triangular Toeplitz matrix (Nh p, Nh m) with block (r, j) = ``M_{r-j}`` for r >= j."""
    r = np.arange(horizon)[:, None]
    j = np.arange(horizon)[None, :]
    blk = np.where(r >= j, r - j + 1, 0)                       # block 0 of the stack is zero
    rows = blk[:, None, :, None] * p + np.arange(p)[None, :, None, None]
    shape = (horizon, p, horizon, m)
    rows = np.broadcast_to(rows, shape).reshape(horizon * p, horizon * m)
    cols = np.broadcast_to(np.arange(m)[None, None, None, :], shape).reshape(horizon * p, horizon * m)
    return np.ascontiguousarray(rows), np.ascontiguousarray(cols)


def block_toeplitz(markov: np.ndarray, p: int, index: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Block lower-triangular Toeplitz matrix from Markov blocks ``markov`` (Nh p, m), block ``k``
    in rows ``k p .. (k+1) p``; ``index`` from :func:`toeplitz_index`."""
    padded = np.concatenate([np.zeros((p, markov.shape[1])), markov])
    return padded[index]


def ltv_prediction(A_seq: Sequence[np.ndarray], B_seq: Sequence[np.ndarray],
                   Cr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Condensed prediction of a time-varying linear system ``d[i+1] = A_i d[i] + B_i v[i]``.

    Parameters
    ----------
    A_seq, B_seq : sequences of Nh arrays, shapes (nx, nx) and (nx, m)
    Cr : ndarray, shape (p, nx)

    Returns
    -------
    Phi : ndarray, shape (Nh p, nx)
    Gamma : ndarray, shape (Nh p, Nh m)
        ``[Cr d[1]; ...; Cr d[Nh]] = Phi d[0] + Gamma [v[0]; ...; v[Nh-1]]``.
    """
    Nh = len(A_seq)
    nx, m = B_seq[0].shape
    p = Cr.shape[0]
    Phi = np.empty((Nh * p, nx))
    Gamma = np.zeros((Nh * p, Nh * m))
    T = np.zeros((Nh, nx, m))          # T[j] = A_{i} ... A_{j+1} B_j after the update at step i
    P = np.eye(nx)
    for i in range(Nh):
        T[:i] = np.einsum("ab,jbc->jac", A_seq[i], T[:i])
        T[i] = B_seq[i]
        P = A_seq[i] @ P
        Phi[i * p:(i + 1) * p] = Cr @ P
        Gamma[i * p:(i + 1) * p, :(i + 1) * m] = np.einsum("ab,jbc->ajc", Cr, T[:i + 1]).reshape(p, -1)
    return Phi, Gamma


def check_gains(limit: float, **matrices: np.ndarray | None) -> None:
    """Raise ValueError naming the first of ``matrices`` (name=array, None skipped) that is not
    finite or has an entry above ``limit`` in magnitude."""
    for name, M in matrices.items():
        if M is None or M.size == 0:
            continue
        if not np.isfinite(M).all():
            raise ValueError(f"its {name} is not finite")
        g = float(np.abs(M).max())
        if g > limit:
            raise ValueError(f"its {name} reaches {g:.3g}, above max_prediction_gain = {limit:g}")


def check_conditioning(H: np.ndarray, limit: float) -> None:
    """Raise ValueError unless the symmetric ``H`` is finite and positive definite with a condition
    number of at most ``limit``."""
    if not np.isfinite(H).all():
        raise ValueError("its condensed Hessian is not finite")
    ev = np.linalg.eigvalsh(H)
    if not ev[0] > 0:
        raise ValueError(f"its condensed Hessian is not positive definite (smallest eigenvalue {ev[0]:.3g})")
    if ev[-1] > limit * ev[0]:
        raise ValueError(f"its condensed Hessian has a condition number of {ev[-1] / ev[0]:.3g}, above "
                         f"max_condition = {limit:g}")


class CondensedQP:
    """Weights, bounds and the cost algebra of the condensed tracking QP (module docstring).

    Parameters
    ----------
    horizon : int
        ``Nh``.
    n_ref, m : int
        Number of tracked outputs and of inputs.
    weights : MPCWeights
    u_bounds : (ndarray (m,), ndarray (m,)) or None
        Validated input bounds (see :func:`softkoop.mpc.cost.check_u_bounds`).
    """

    def __init__(self, horizon: int, n_ref: int, m: int, weights: MPCWeights,
                 u_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        Q, Qf, R, S = weights.matrices(n_ref, m)
        self.horizon, self.n_ref, self.m = horizon, n_ref, m
        self.Qbar = scipy.linalg.block_diag(*([Q] * (horizon - 1) + [Qf]))
        d = np.diag(self.Qbar)
        self._qdiag = d.copy() if np.array_equal(self.Qbar, np.diag(d)) else None
        self.Rbar = np.kron(np.eye(horizon), R)
        self.Sbar = np.kron(np.eye(horizon), S)
        nU = horizon * m
        self.D = np.eye(nU) - np.eye(nU, k=-m)
        self.E0 = np.zeros((nU, m))
        self.E0[:m] = np.eye(m)
        DtS = self.D.T @ self.Sbar
        self.H_u = 2.0 * (self.Rbar + DtS @ self.D)          # input part of the Hessian
        self.L_prev = 2.0 * DtS @ self.E0                     # f gets -L_prev u_prev
        self.L_off = self.H_u                                 # f gets +H_u u_off
        self.has_rate = bool(np.any(S))
        if u_bounds is None:
            self.lo = np.full(nU, -np.inf)
            self.hi = np.full(nU, np.inf)
            self.has_box = False
        else:
            self.lo = np.tile(u_bounds[0], horizon)
            self.hi = np.tile(u_bounds[1], horizon)
            self.has_box = bool(np.isfinite(self.lo).any() or np.isfinite(self.hi).any())

    def hessian(self, GtQ2: np.ndarray, Gamma: np.ndarray) -> np.ndarray:
        """``H`` from ``GtQ2 = 2 Gamma^T Qbar`` and ``Gamma``."""
        return GtQ2 @ Gamma + self.H_u

    def check_hessian(self, H: np.ndarray) -> None:
        """Raise ``ValueError`` if ``H`` is not positive definite (DAQP needs it)."""
        try:
            np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            raise ValueError(
                "weights: the condensed Hessian is singular (fewer tracked outputs than inputs over the "
                "horizon, or zero output weights); add a positive definite weights.input or weights.rate"
            ) from None

    def cost(self, U: np.ndarray, Yr: np.ndarray, r: np.ndarray, u_prev: np.ndarray) -> float:
        """Cost of inputs ``U`` (Nh m,) with tracked outputs ``Yr`` (Nh p,) and targets ``r``
        (evaluated directly; after a successful solve :meth:`cost_from_fval` is cheaper)."""
        e = Yr - r
        dU = self.D @ U - self.E0 @ u_prev
        return float(e @ self.Qbar @ e + U @ self.Rbar @ U + dU @ self.Sbar @ dU)


    def cost_from_fval(self, fval: float, e_free: np.ndarray, u_prev: np.ndarray,
                       S: np.ndarray | None = None) -> float:
        """The cost from the QP value ``0.5 U^T H U + f^T U`` (no input offset): adds the constant
        ``e_free^T Qbar e_free + u_prev^T S u_prev`` with ``e_free = y_free - r``."""
        c = e_free @ (self._qdiag * e_free) if self._qdiag is not None else e_free @ (self.Qbar @ e_free)
        if self.has_rate:
            c += u_prev @ self.Sbar[:self.m, :self.m] @ u_prev
        return float(fval + c)


class DaqpQP:
    """One ``daqp.Model`` reused across steps: set up once, then only updated.

    Parameters
    ----------
    settings : dict or None
        DAQP settings (e.g. ``{"iter_limit": 1000}``), see https://darnstrom.github.io/daqp/parameters.
    """

    def __init__(self, settings: dict | None = None) -> None:
        self.settings = dict(settings or {})
        self._model: daqp.Model | None = None
        self._A: np.ndarray | None = None
        self._bu: np.ndarray | None = None
        self._bl: np.ndarray | None = None

    def reset(self) -> None:
        """Drop the workspace (and so the warm start)."""
        self._model = None
        self._A = self._bu = self._bl = None

    @property
    def needs_setup(self) -> bool:
        """True before the first solve and after a failure: the next call must pass ``H``."""
        return self._model is None

    def solve(self, H: np.ndarray | None, f: np.ndarray, A: np.ndarray, bupper: np.ndarray,
              blower: np.ndarray) -> tuple[np.ndarray | None, int, float]:
        """Solve ``min 0.5 x^T H x + f^T x`` s.t. ``blower <= [x_box; A x] <= bupper``.

        ``H=None`` keeps the Hessian of the previous call; ``A``, ``bupper`` and ``blower`` are
        passed on to ``daqp.Model.update`` only when they are different objects from the previous
        call's (a caller with fixed bounds passes the same arrays each step and DAQP keeps them).
        Returns ``(x, exitflag, fval)``; ``x`` is ``None`` when DAQP fails (exitflag <= 0), and the
        workspace is then rebuilt on the next call. ``fval = 0.5 x^T H x + f^T x``.
        """
        model = self._model
        if model is None:
            if H is None:
                raise ValueError("H: the first solve needs the Hessian, received None")
            model = daqp.Model()
            flag, _ = model.setup(H, f, A, bupper, blower)
            if self.settings:
                model.settings = self.settings
            if flag < 0:
                return None, int(flag), np.nan
            self._model, self._A, self._bu, self._bl = model, A, bupper, blower
        else:
            A_new = None if (A is self._A or A.shape[0] == 0) else A
            if (bupper is self._bu and blower is self._bl) or bupper.size == 0:
                flag = model.update(H=H, f=f, A=A_new)
            else:
                flag = model.update(H=H, f=f, A=A_new, bupper=bupper, blower=blower)
                self._bu, self._bl = bupper, blower
            self._A = A
            if flag < 0:
                self.reset()
                return None, int(flag), np.nan
        x, fval, exitflag, _ = model.solve()
        if exitflag <= 0:
            self.reset()
            return None, int(exitflag), np.nan
        return x, int(exitflag), fval

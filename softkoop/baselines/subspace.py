"""Linear state-space model by subspace identification, the thesis's "State Space" baseline.

Thesis Ch. 3.3.3 (6 states) and Ch. 4.3.3 (4 states, the L-MPC model) identify it with MATLAB's
``n4sid``. Here: the PO-MOESP subspace method (Verhaegen & Verdult, *Filtering and System
Identification*, 2007, ch. 9; same family as N4SID) for ``A`` and ``C`` from block-Hankel matrices of
all trajectories at once, then ``B`` and one initial state per trajectory by linear least squares on
the free-run output error (the usual MOESP second step). There is no direct feedthrough (``D = 0``):
a pressure command cannot move the robot within the same sample, and it keeps ``simulate``'s rows
``y[k] = C x[k] + ybar`` independent of ``u[k]``.

The model works on deviations: ``x+ = A x + B (u - ubar)``, ``y = C x + ybar`` with ``ubar`` the
training mean of ``u`` and the offset ``ybar`` identified with the model. ``nfoursid`` (pinned) gives the same ``A`` on small problems but takes a full SVD
of an ``(s n) x N`` matrix, which needs ``N^2`` memory (16 GB at the laser arm's 45,000 samples) and
takes one trajectory only, so it is not used.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import scipy.signal

from .._moved import renamed_attribute
from .._validation import check_int
from ..data.trajectory import Trajectory
from ._common import BaselineModel

__all__ = ["SubspaceModel"]


def _hankel(x: np.ndarray, start: int, rows: int, cols: int) -> np.ndarray:
    """Block Hankel matrix with ``rows`` block rows of ``x[start + i + j]``, shape (rows*dim, cols)."""
    return np.vstack([x[start + i:start + i + cols].T for i in range(rows)])


def _forced_regressors(A: np.ndarray, C: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``Phi (T, n, m*nx)`` with ``y_forced[k] = Phi[k] @ vec(B)`` (B column by column), ``x[0] = 0``."""
    nx, m = A.shape[0], u.shape[1]
    X = np.zeros((m, nx, nx))
    out = np.empty((u.shape[0], C.shape[0], m * nx))
    eye = np.eye(nx)
    for k in range(u.shape[0]):
        out[k] = np.concatenate(list(C @ X), axis=1)
        X = A @ X + u[k][:, None, None] * eye
    return out


def _observability(A: np.ndarray, C: np.ndarray, T: int) -> np.ndarray:
    """``O (T, n, nx)`` with ``O[k] = C A^k``."""
    O = np.empty((T, C.shape[0], A.shape[0]))
    M = C.copy()
    for k in range(T):
        O[k] = M
        M = M @ A
    return O


class SubspaceModel(BaselineModel):
    """Discrete linear state-space model ``x+ = A x + B (u - ubar), y = C x + ybar``.

    Parameters
    ----------
    order : int, default 4
        State dimension (thesis: 4 for the laser arm, Ch. 4.3.3; 6 for the Ch. 3.3 arm).
    block_rows : int, default 10
        Block rows ``s`` of the past and future Hankel matrices; needs ``(s - 1) n >= order``.
    center : bool, default True
        Work on deviations from the training means ``ubar`` and an output offset ``ybar`` (else both
        are 0). The offset is identified with the model (a constant input during identification,
        folded into ``ybar`` afterwards), so affine systems are recovered exactly.

    Attributes
    ----------
    A_, B_, C_, D_ : ndarray
        ``(nx, nx)``, ``(nx, m)``, ``(n, nx)``, ``(n, m)`` (D is zero), in the data's units.
    y_offset_, u_offset_ : ndarray, shape (n,), (m,)
        ``ybar`` (identified) and ``ubar`` (the training mean).
    singular_values_ : ndarray
        Singular values of the projected future outputs; a gap after ``order`` supports the order.
    initial_states_ : list of ndarray (nx,)
        Least-squares initial state of each training trajectory.
    Ts_ : float
        Median sampling period of the training data, s.
    """

    def __getattr__(self, name: str) -> Any:
        # only reached for a missing attribute: a renamed one (n_history -> n_delays) says so
        raise renamed_attribute("softkoop.baselines.SubspaceModel", name)

    def __init__(self, order: int = 4, block_rows: int = 10, center: bool = True) -> None:
        self.order = order
        self.block_rows = block_rows
        self.center = center

    # -- identification ----------------------------------------------------------------------
    def _fit(self, trajs: list[Trajectory]) -> None:
        nx, s = check_int("order", self.order, 1), check_int("block_rows", self.block_rows, 2)
        n, m = self.n_outputs_, self.n_inputs_
        if (s - 1) * n < nx:
            raise ValueError(f"block_rows: expected (block_rows - 1) * n_outputs >= order = {nx}, "
                             f"received block_rows={s} with n_outputs={n}")
        Y = np.vstack([tr.y for tr in trajs])
        U = np.vstack([tr.u for tr in trajs])
        self.y_offset_ = Y.mean(axis=0) if self.center else np.zeros(n)
        self.u_offset_ = U.mean(axis=0) if self.center else np.zeros(m)
        ys = np.where(Y.std(axis=0) > 0, Y.std(axis=0), 1.0)
        us = np.where(U.std(axis=0) > 0, U.std(axis=0), 1.0)
        ysc = [(tr.y - self.y_offset_) / ys for tr in trajs]
        usc = [(tr.u - self.u_offset_) / us for tr in trajs]
        A, C = self._moesp(ysc, usc, s, nx)
        if self.center:   # a constant input absorbs what the means do not explain exactly
            usc = [np.column_stack([u, np.ones(len(u))]) for u in usc]
        B, x0s = self._fit_b_x0(A, C, ysc, usc)
        if self.center:   # move the constant into the output offset: x = x' + delta, (I - A) delta = b
            delta = np.linalg.lstsq(np.eye(nx) - A, B[:, -1], rcond=None)[0]
            B, x0s = B[:, :-1], [x0 - delta for x0 in x0s]
            self.y_offset_ = self.y_offset_ + ys * (C @ delta)
        self.A_ = A
        self.B_ = B / us                       # back to physical input units
        self.C_ = C * ys[:, None]              # and output units
        self.D_ = np.zeros((n, m))
        self.initial_states_ = x0s

    def _moesp(self, ysc: list[np.ndarray], usc: list[np.ndarray], s: int, nx: int) -> tuple:
        blocks = []
        for y, u in zip(ysc, usc):
            cols = y.shape[0] - 2 * s + 1
            if cols < 1:
                continue
            future_u = _hankel(u, s, s, cols)
            if self.center:  # a row of ones projects out constant offsets left by the means
                future_u = np.vstack([future_u, np.ones((1, cols))])
            blocks.append(np.vstack([future_u, _hankel(u, 0, s, cols),
                                     _hankel(y, 0, s, cols), _hankel(y, s, s, cols)]))
        if not blocks:
            raise ValueError(f"data: expected a trajectory with at least 2 * block_rows = {2 * s} samples, "
                             f"received lengths {[y.shape[0] for y in ysc]}")
        H = np.hstack(blocks)
        n, m = ysc[0].shape[1], usc[0].shape[1]
        if H.shape[1] < H.shape[0]:
            raise ValueError(f"data: expected at least {H.shape[0]} Hankel columns for block_rows={s}, "
                             f"received {H.shape[1]}; give more samples or fewer block_rows")
        L = np.linalg.qr(H.T, mode="r").T                # H = L Q^T, L lower triangular
        r_u, r_w = s * m + int(self.center), s * (m + n)
        L32 = L[r_u + r_w:, r_u:r_u + r_w]
        U_, sv, _ = np.linalg.svd(L32, full_matrices=False)
        self.singular_values_ = sv
        G = U_[:, :nx] * np.sqrt(sv[:nx])                # extended observability matrix
        C = G[:n]
        A = np.linalg.lstsq(G[:-n], G[n:], rcond=None)[0]
        return A, C

    def _fit_b_x0(self, A: np.ndarray, C: np.ndarray, ysc: list, usc: list) -> tuple:
        """Least squares of the free-run output error for B (shared) and x0 (one per trajectory).

        Each trajectory's x0 is projected out first (the columns ``C A^k`` only touch its rows), so
        the shared problem has just ``m * nx`` unknowns.
        """
        nx, m = A.shape[0], usc[0].shape[1]
        parts = []
        for y, u in zip(ysc, usc):
            O = _observability(A, C, y.shape[0]).reshape(-1, nx)
            Phi = _forced_regressors(A, C, u).reshape(O.shape[0], -1)
            Q = np.linalg.qr(O)[0]
            M = np.column_stack([Phi, y.reshape(-1)])
            parts.append((O, Phi, y.reshape(-1), M - Q @ (Q.T @ M)))
        P = np.vstack([p[3] for p in parts])
        vec_b = np.linalg.lstsq(P[:, :-1], P[:, -1], rcond=None)[0]
        x0s = [np.linalg.lstsq(O, y - Phi @ vec_b, rcond=None)[0] for O, Phi, y, _ in parts]
        return vec_b.reshape(m, nx).T, x0s

    def history_needed(self, n_outputs: int | None = None) -> int:
        """Past samples that make the initial state observable by least squares, ``ceil(order / n) - 1``
        (``n`` the fitted output count, else ``n_outputs``; 0 when neither is known)."""
        n = getattr(self, "n_outputs_", n_outputs)
        return max(0, -(-check_int("order", self.order, 1) // n) - 1) if n else 0

    # -- use ---------------------------------------------------------------------------------
    def steady_state(self, u: Any) -> np.ndarray:
        """State ``x`` with ``x = A x + B (u - ubar)`` (least squares if ``I - A`` is singular)."""
        self._check_fitted()
        u = np.asarray(u, float)
        M = np.eye(self.A_.shape[0]) - self.A_
        return np.linalg.lstsq(M, self.B_ @ (u - self.u_offset_), rcond=None)[0]

    def initial_state(self, y0: Any, u0: Any, history: tuple[Any, Any] | None = None) -> np.ndarray:
        """State at ``y0``.

        Without ``history``: the state closest to the steady state for ``u0`` that reproduces ``y0``
        (``x = x_ss + pinv(C) (y0 - ybar - C x_ss)``; a robot starting at rest under ``u0``).
        With ``history=(y_past (L, n), u_past (L, m))``: least squares over the ``L + 1`` outputs
        ``y_past, y0`` given the ``L`` inputs ``u_past`` (the state is observable for ``L + 1 >= nx/n``).
        """
        self._check_fitted()
        y0 = np.asarray(y0, float)
        hist = self._check_history(history, 1, optional=True)
        if hist is None:
            xss = self.steady_state(u0)
            return xss + np.linalg.pinv(self.C_) @ (y0 - self.y_offset_ - self.C_ @ xss)
        y_all = np.vstack([hist[0], y0]) - self.y_offset_
        du = hist[1] - self.u_offset_
        L = du.shape[0]
        O = _observability(self.A_, self.C_, L + 1).reshape((L + 1) * y0.size, -1)
        Phi = _forced_regressors(self.A_, self.C_, np.vstack([du, du[-1:]]))
        forced = Phi @ self.B_.T.reshape(-1)
        x_first = np.linalg.lstsq(O, (y_all - forced).reshape(-1), rcond=None)[0]
        x = x_first
        for k in range(L):
            x = self.A_ @ x + self.B_ @ du[k]
        return x

    def _simulate(self, y0: np.ndarray, u: np.ndarray, history: Any) -> np.ndarray:
        x0 = self.initial_state(y0, u[0] if len(u) else self.u_offset_, history)
        if len(u) == 0:
            return y0[None, :].copy()
        du = np.vstack([u, u[-1:]]) - self.u_offset_
        _, yout, _ = scipy.signal.dlsim((self.A_, self.B_, self.C_, self.D_, self.Ts_), du, x0=x0)
        y = np.asarray(yout).reshape(len(du), -1) + self.y_offset_
        y[0] = y0
        return y

    def to_statespace(self) -> Any:
        """The deviation model as ``control.StateSpace(A, B, C, D, dt=Ts)``.

        Its inputs are ``u - u_offset_`` and its outputs ``y - y_offset_``.
        """
        import control

        self._check_fitted()
        return control.ss(self.A_, self.B_, self.C_, self.D_, dt=self.Ts_)

"""K-BMPC (Algorithm 7, 4.8-4.10): bilinear Koopman MPC, suboptimal by re-linearizing the input
matrix at the current lifted state."""
from __future__ import annotations

import warnings
from typing import Any, Callable

import numpy as np

from .._validation import as_array
from .condensed import check_conditioning, check_gains
from .cost import MPCWeights
from ._models import check_model
from .kmpc import KMPC
from .result import UnstableModelWarning

__all__ = ["KBMPC"]


class KBMPC(KMPC):
    """Koopman suboptimal bilinear MPC on ``z+ = A z + B u + sum_j H_j z u_j``.

    At each step the bilinear terms are frozen at the current lifted state ``z[0]`` (4.8), giving
    the linear model ``z+ = A z + (B + [H_1 z[0] ... H_m z[0]]) u`` (4.9), and the condensed QP of
    :class:`KMPC` is rebuilt for that input matrix: its Markov parameters are the precomputed stack
    ``[Cr; Cr A; ...; Cr A^(Nh-1)]`` times the new input matrix (no powers of ``A`` at run time).
    The predictions ``y_pred`` are those of the linearized model (4.9).

    The lifted rollout ``z+ = A z + ...`` is checked at construction: when the spectral radius of
    ``A`` exceeds 1 (+1e-6, for the constant basis function's eigenvalue 1) an
    :class:`~softkoop.mpc.UnstableModelWarning` is issued. On such a model K-BMPC's predictions
    over the horizon diverge although the model is accurate one step ahead (re-lifted each step);
    a plant was tracked 8x worse by K-BMPC (4.2 cm) than by K-MPC (0.56 cm) that way. Re-lift the
    predictions (:class:`~softkoop.mpc.IteratedKBMPC` with ``relift=True``, its default on such a
    model), or use :class:`~softkoop.mpc.KNMPC`. :meth:`set_model`
    does not repeat the check (it would cost an eigen-decomposition per load change); it checks
    the new QP as :meth:`KMPC.set_model` does, with the Hessian at the latest lifted state.

    Parameters
    ----------
    model : BilinearKoopman-like
        A fitted bilinear model (a linear, nonlinear or unfitted one is refused with a named
        TypeError / ValueError). Needs ``A_``, ``B_``, ``H_ (m, N, N)``, ``C_``, ``lift_state``, ``n_delays``, ``Ts``.
    horizon, weights, output_selection, u_bounds, constraints, solver_settings, Ts
        As :class:`KMPC`.

    Warns
    -----
    UnstableModelWarning
        When the spectral radius of ``A`` is above 1.
    """

    _model_kind = "bilinear"

    def __init__(self, model: Any, horizon: int, weights: MPCWeights = MPCWeights(), *,
                 output_selection: Any = None, u_bounds: Any = None, constraints: Any = None,
                 solver_settings: dict | None = None, Ts: float | None = None) -> None:
        check_model(model, type(self).__name__, self._model_kind)
        self._Hbil = self._check_H(model.H_, model.A_, model.B_)
        super().__init__(model, horizon, weights, output_selection=output_selection, u_bounds=u_bounds,
                         constraints=constraints, solver_settings=solver_settings, Ts=Ts)

    @classmethod
    def from_matrices(cls, A: Any, B: Any, C: Any, horizon: int, weights: MPCWeights = MPCWeights(), *,
                      H: Any = None, lift: Callable | None = None, n_delays: int = 0,
                      embed: Callable | None = None, Ts: float | None = None, output_selection: Any = None,
                      u_bounds: Any = None, constraints: Any = None,
                      solver_settings: dict | None = None) -> "KBMPC":
        """Build from plain matrices; ``H (m, N, N)`` holds the bilinear terms (required)."""
        if H is None:
            raise ValueError("H: expected the bilinear matrices of shape (m, N, N), received None")
        obj = cls.__new__(cls)
        obj._Hbil = cls._check_H(H, A, B)
        obj._setup(A, B, C, horizon, weights, lift=lift, n_delays=n_delays, embed=embed, Ts=Ts,
                   output_selection=output_selection, u_bounds=u_bounds, constraints=constraints,
                   solver_settings=solver_settings)
        return obj

    def _setup(self, A, B, C, horizon, weights, **kw) -> None:
        super()._setup(A, B, C, horizon, weights, **kw)
        self.spectral_radius_ = float(np.max(np.abs(np.linalg.eigvals(self.A))))
        if self.spectral_radius_ > 1.0 + 1e-6:
            self._on_unstable()

    def _on_unstable(self) -> None:
        """Called at construction when the spectral radius of ``A`` is above 1: warns."""
        warnings.warn(f"{type(self).__name__}: the bilinear model's lifted rollout is unstable (spectral radius of "
                      f"A = {self.spectral_radius_:.4g} > 1); its predictions over the horizon diverge and K-BMPC may "
                      f"track much worse than K-MPC; re-lift the predictions: IteratedKBMPC(model, relift=True) "
                      f"(max_iter=1 for one QP per step), or use KNMPC", UnstableModelWarning, stacklevel=5)

    @staticmethod
    def _check_H(H: Any, A: Any, B: Any) -> np.ndarray:
        N, m = np.shape(B)
        H = as_array("H", H, (m, N, N))
        return np.ascontiguousarray(H)

    def set_model(self, A: Any, B: Any, H: Any = None) -> None:
        """Replace ``A (N, N)``, ``B (N, m)`` and the bilinear terms ``H (m, N, N)`` (required), keeping
        the DAQP workspace; see :meth:`softkoop.mpc.KMPC.set_model`."""
        if H is None:
            raise ValueError("H: expected the bilinear matrices of shape (m, N, N), received None")
        self._set_AB(A, B, _Hbil=self._check_H(H, A, self.B))   # the shapes (m, N, N) of the current model

    def _check_qp(self) -> None:
        # the Hessian depends on the lifted state: checked at the latest one (z = 0 before a step)
        check_gains(self.max_prediction_gain, markov=self._SB, bilinear_markov=self._SH)
        z = getattr(self, "_z_last", None)
        z = np.zeros(self.state_dim) if z is None else z
        _, H, _ = self._qp_data(np.concatenate([z, np.zeros(self.horizon * self.n_ref)]))
        check_conditioning(H, self.max_condition)

    def input_matrix(self, z0: np.ndarray) -> np.ndarray:
        """``B + [H_1 z0 ... H_m z0]`` (4.9), shape (N, m)."""
        return self.B + (self._Hbil @ z0).T

    def _build_fixed(self) -> None:
        self._A_qp = np.zeros((0, self.horizon * self.n_inputs))
        self._H = None
        # Markov parameters of the linearized model without forming B + [H_j z0]:
        # S1 (B + [H_j z0]) = S1 B + [(S1 H_j) z0]_j, with S1 = [Cr; Cr A; ...; Cr A^(Nh-1)]
        Nh, p, m, N = self.horizon, self.n_ref, self.n_inputs, self.state_dim
        S1 = self._S[:Nh * p]
        self._SB = S1 @ self.B
        # rows ordered (k, j) so that (SH @ z0).reshape(Nh p, m) is the bilinear part of the Markov stack
        self._SH = np.ascontiguousarray(np.einsum("ab,jbc->ajc", S1, self._Hbil).reshape(Nh * p * m, N))
        self._markov = np.zeros(((Nh + 1) * p, m))            # [0; Markov stack], rows p.. rewritten
        rows, cols = self._idx
        self._flat_idx = rows * m + cols
        self._q2 = None if self.qp._qdiag is None else (2.0 * self.qp._qdiag)[:, None]
        self._eval_consts = (self._Phi, self.Cr, self.qp, N, (Nh + 1, p))

    def _qp_data(self, zr: np.ndarray):
        N = self.state_dim
        z0 = self._z_last = zr[:N]
        if self.constraints is None:
            mk = self._markov
            np.add(self._SB, (self._SH @ z0).reshape(self._SB.shape), out=mk[self.n_ref:])
            Gamma, GammaE = mk.ravel().take(self._flat_idx), None        # block Toeplitz (a copy)
        else:
            Gamma, GammaE = self._gamma(self.input_matrix(z0))
        QG = Gamma * self._q2 if self._q2 is not None else self._Qbar2 @ Gamma
        self._Gamma = Gamma
        f = QG.T @ (self._Phi @ z0 - zr[N:])
        return f, QG.T @ Gamma + self.qp.H_u, GammaE if GammaE is not None else self._A_qp

    def _evaluator(self, zr: np.ndarray, U: np.ndarray, fval: float, u_prev: np.ndarray):
        return _evaluate_bilinear, (self._eval_consts, self._Gamma, zr, U, fval, u_prev)

    def _predict(self, z0: np.ndarray, U: np.ndarray) -> np.ndarray:
        Yr = self._Phi @ z0 + self._Gamma @ U
        return np.concatenate([self.Cr @ z0, Yr]).reshape(self.horizon + 1, self.n_ref)


def _evaluate_bilinear(consts, Gamma: np.ndarray, zr: np.ndarray, U: np.ndarray, fval: float,
                       u_prev: np.ndarray):
    """``(y_pred, cost)`` of K-BMPC plan ``U`` with this step's input map ``Gamma`` (4.9)."""
    Phi, Cr, qp, N, shape = consts
    z0, r = zr[:N], zr[N:]
    e_free = Phi @ z0 - r
    y_pred = np.concatenate([Cr @ z0, e_free + r + Gamma @ U]).reshape(shape)
    return y_pred, qp.cost_from_fval(fval, e_free, u_prev)

"""Elastomer stiffness regression (thesis 2.12-2.13) and synthetic FREE test data for it.

The thesis identified a linear elastomer (2.11) from encoder measurements of a FREE's deformation
under a sweep of pressures with no external load: at each static equilibrium the elastomer balances
the fibers' active force. Its measurements are not public in a readable form, so
:func:`synthetic_free_test` generates equivalent data from a stated "true" elastomer with stated
measurement noise; results on it measure the method, not the thesis's hardware.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softkoop._validation import as_matrix, as_vector, check_positive
from softkoop.fluid.elastomer import Elastomer, LinearElastomer, equilibrium_path
from softkoop.fluid.free import Free

__all__ = ["StiffnessRegression", "MeasurementNoise", "synthetic_free_test"]


class StiffnessRegression:
    """Least-squares fit of a linear elastomer ``tau_elast = -K q`` (2.12-2.13).

    Parameters
    ----------
    free : Free
        The FREE whose fluid Jacobian gives the active force ``J_q(q)^T p`` at each sample.

    Attributes
    ----------
    K_ : ndarray (2, 2)
        Fitted stiffness ``[[K11, K12], [K12, K22]]`` (N/m, N/rad, N m/rad); the thesis's
        ``K_elast`` (2.11) is ``-K_``.
    elastomer_ : LinearElastomer
    residual_ : ndarray (2 K,)
        ``Q K_vec - T`` (N and N m rows interleaved, 2.12).
    """

    def __init__(self, free: Free) -> None:
        self.free = free

    def fit(self, q, p, load=None) -> "StiffnessRegression":
        """Fit ``K`` from static samples.

        Parameters
        ----------
        q : array_like (K, 2)
            Measured deformations ``[dl (m), dphi (rad)]``.
        p : array_like (K,)
            Gauge pressures, Pa.
        load : array_like (2,) or (K, 2), optional
            External load ``[F (N), M (N m)]`` at each sample; the thesis's procedure has none.

        Returns
        -------
        self
        """
        if not isinstance(self.free, Free):
            raise TypeError(f"free: expected a softkoop.fluid.Free, received {type(self.free).__name__}")
        q = as_matrix("q", q, cols=2)
        p = as_vector("p", p, q.shape[0])
        if q.shape[0] < 2:
            raise ValueError(f"q: expected at least 2 samples to fit 3 stiffness entries, received {q.shape[0]}")
        if load is None:
            tau_load = np.zeros_like(q)
        else:
            tau_load = as_matrix("load", np.atleast_2d(load), cols=2)
            if tau_load.shape[0] not in (1, q.shape[0]):
                raise ValueError(f"load: expected shape (2,) or ({q.shape[0]}, 2), received {np.shape(load)}")
            tau_load = np.broadcast_to(tau_load, q.shape)
        # At equilibrium tau_q + tau_elast + tau_load = 0 with tau_elast = -K q, so K q = tau_q + tau_load.
        T = (self.free.generalized_force(q, p) + tau_load).reshape(-1)            # (2.12) T
        Q = np.zeros((2 * q.shape[0], 3))                                          # (2.12) Q
        Q[0::2, 0], Q[0::2, 1] = q[:, 0], q[:, 1]
        Q[1::2, 1], Q[1::2, 2] = q[:, 0], q[:, 1]
        k, *_ = np.linalg.lstsq(Q, T, rcond=None)                                  # (2.13) Q^+ T
        self.elastomer_ = LinearElastomer(*map(float, k))
        self.K_ = self.elastomer_.K
        self.residual_ = Q @ k - T
        return self


@dataclass(frozen=True)
class MeasurementNoise:
    """Gaussian noise of the Fig. 2.6 test rig (standard deviations).

    Parameters
    ----------
    dl : float
        Linear encoder, m.
    dphi : float
        Rotary encoder, rad.
    p : float
        Pressure regulator, Pa (the applied pressure differs from the recorded one).
    """

    dl: float = 0.0
    dphi: float = 0.0
    p: float = 0.0

    def __post_init__(self) -> None:
        for name in ("dl", "dphi", "p"):
            check_positive(name, getattr(self, name), strict=False)


def synthetic_free_test(free: Free, elastomer: Elastomer, pressures, load=None,
                        noise: MeasurementNoise = MeasurementNoise(),
                        seed: int | np.random.Generator = 0) -> np.ndarray:
    """Simulated encoder readings of a FREE swept through ``pressures`` (the Fig. 2.6 protocol).

    The applied pressure is the recorded one plus regulator noise (clipped at 0); the FREE settles
    at the static equilibrium of ``elastomer`` under the constant ``load``; the encoders add noise.

    Parameters
    ----------
    free : Free
    elastomer : Elastomer
        The stated true elastomer, e.g. :class:`~softkoop.fluid.elastomer.CubicElastomer`.
    pressures : array_like (K,)
        Recorded (commanded) gauge pressures, Pa, in sweep order.
    load : array_like (2,), optional
        External load ``[F (N), M (N m)]``.
    noise : MeasurementNoise
    seed : int or numpy.random.Generator

    Returns
    -------
    ndarray (K, 2)
        Measured ``[dl (m), dphi (rad)]``.
    """
    rng = np.random.default_rng(seed)
    pressures = as_vector("pressures", pressures)
    applied = np.clip(pressures + noise.p * rng.standard_normal(pressures.size), 0.0, None)
    q = equilibrium_path(free, elastomer, applied, load)
    return q + rng.standard_normal(q.shape) * np.array([noise.dl, noise.dphi])

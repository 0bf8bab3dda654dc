"""A bank of decoupled first-order lags: the smallest plant behind a simulated or emulated rig.

``y[k+1] = pole * y[k] + gain * u[k]`` per channel, so the steady-state gain is
``gain / (1 - pole)`` (0.1 m/V with the defaults). It has no physics of a soft robot; it exists to
try the hardware stack (``rig.plant = "FirstOrderLag"`` in a ``softkoop`` configuration), and it is
the plant of the hardware tests and benchmarks.
"""
from __future__ import annotations

import numpy as np

from .._validation import check_int, check_positive

__all__ = ["FirstOrderLag"]


class FirstOrderLag:
    """``n_channels`` decoupled first-order lags with inputs in ``[0, u_max]``.

    Parameters
    ----------
    n_channels : int, default 2
        Inputs and outputs.
    Ts : float, default 0.05
        Sampling period, s.
    pole : float, default 0.8
        Discrete pole, in [0, 1).
    gain : float, default 0.02
        Input gain per step, output units per input unit (m/V).
    u_max : float, default 10.0
        Upper input bound (V); the lower bound is 0.
    """

    def __init__(self, n_channels: int = 2, Ts: float = 0.05, pole: float = 0.8, gain: float = 0.02,
                 u_max: float = 10.0) -> None:
        self.n_outputs = self.n_inputs = check_int("n_channels", n_channels, 1)
        self.Ts = check_positive("Ts", Ts)
        pole = check_positive("pole", pole, strict=False)
        if pole >= 1.0:
            raise ValueError(f"pole: expected a value in [0, 1), received {pole!r}")
        self.pole, self.gain = pole, check_positive("gain", gain)
        self.u_bounds = (np.zeros(self.n_inputs), np.full(self.n_inputs, check_positive("u_max", u_max)))
        self.y = np.zeros(self.n_outputs)

    def reset(self) -> np.ndarray:
        """Outputs back to zero; returns ``y (n,)``."""
        self.y = np.zeros(self.n_outputs)
        return self.y.copy()

    def step(self, u) -> np.ndarray:
        """Hold ``u (m,)`` for one period; returns the next output ``y (n,)``."""
        self.y = self.pole * self.y + self.gain * np.asarray(u, float)
        return self.y.copy()

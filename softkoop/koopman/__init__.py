"""The four Koopman realizations of Chapter 3 behind one estimator API.

- :class:`LinearKoopman`: ``z+ = A z + B u``, ``y = C z`` (Algorithm 1)
- :class:`BilinearKoopman`: ``z+ = A z + B u + sum_j H_j z u_j`` (Algorithm 2)
- :class:`NonlinearKoopman`: ``y+ = T(y, u)`` (Algorithm 3)
- :class:`ContinuousKoopman`: ``ydot = F(y, u)`` (Algorithm 4)
"""
from .base import KoopmanModel, load_model
from .lifted import BilinearKoopman, LinearKoopman
from .nonlinear import ContinuousKoopman, LogarithmError, NonlinearKoopman, generator

__all__ = ["KoopmanModel", "LinearKoopman", "BilinearKoopman", "NonlinearKoopman", "ContinuousKoopman",
           "LogarithmError", "generator", "load_model"]

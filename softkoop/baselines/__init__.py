"""The thesis's comparison models (Ch. 3.3.3, 4.3.3), with the fit/simulate shape of the Koopman models.

* :class:`SubspaceModel` -- linear state space by subspace identification (the "State Space" and
  L-MPC model).
* :class:`NARX` -- feed-forward neural network on delayed outputs and inputs ("Neural Net").
* :class:`NLARX` -- polynomial nonlinear ARX by ridge regression.
* :class:`HammersteinWiener` -- static input polynomial, linear state space, static output polynomial.

All take ``fit(data: Trajectory | list[Trajectory]) -> self`` and
``simulate(y0 (n,), u (T, m), history=None) -> y (T + 1, n)`` (free run, row 0 is ``y0``); models with
delays need ``history=(y_past (d, n), u_past (d, m))`` and raise :class:`MissingHistoryError`
without it.
"""
from ._common import BaselineModel, MissingHistoryError
from .arx import NARX, NLARX, lagged_regressors
from .hammerstein_wiener import HammersteinWiener
from .subspace import SubspaceModel

__all__ = ["BaselineModel", "MissingHistoryError", "SubspaceModel", "NARX", "NLARX", "HammersteinWiener",
           "lagged_regressors"]

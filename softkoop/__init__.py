"""softkoop: Koopman-operator modeling and control of soft robots (after Bruder, 2020).

Subpackages and modules: :mod:`softkoop.lifting`, :mod:`softkoop.snapshots`,
:mod:`softkoop.regression`, :mod:`softkoop.koopman`, :mod:`softkoop.metrics`,
:mod:`softkoop.results`, :mod:`softkoop.systems` and the others listed in the API reference.
"""
import logging

from .koopman import BilinearKoopman, ContinuousKoopman, LinearKoopman, NonlinearKoopman, load_model
from .lifting import Monomials, svd_reduce
from .trajectory import Trajectory

__version__ = "0.1.0"

__all__ = ["Trajectory", "Monomials", "svd_reduce", "LinearKoopman", "BilinearKoopman", "NonlinearKoopman",
           "ContinuousKoopman", "load_model", "__version__"]

logging.getLogger(__name__).addHandler(logging.NullHandler())

"""softkoop: Koopman-operator modeling and control of soft robots (after Bruder, 2020).

The estimators and the data type are re-exported here; every subpackage is reachable as an attribute
(``softkoop.mpc``, ``softkoop.systems``, ...) and imported on first use, so ``import softkoop`` stays
light (MuJoCo, CasADi and the hardware drivers load only when asked for).
"""
from __future__ import annotations

import importlib
import logging
from typing import Any

from .koopman import BilinearKoopman, ContinuousKoopman, LinearKoopman, NonlinearKoopman, load_model
from .lifting import Monomials, svd_reduce
from .trajectory import Trajectory

__version__ = "0.1.0"

_SUBMODULES = ("baselines", "closed_loop", "collect", "datasets", "evaluation", "fluid", "hardware", "inputs",
               "koopman", "lifting", "loads", "metrics", "mpc", "references", "regression", "results",
               "snapshots", "systems", "trajectory")

__all__ = ["Trajectory", "Monomials", "svd_reduce", "LinearKoopman", "BilinearKoopman", "NonlinearKoopman",
           "ContinuousKoopman", "load_model", "__version__", *_SUBMODULES]

logging.getLogger(__name__).addHandler(logging.NullHandler())


def __getattr__(name: str) -> Any:
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'softkoop' has no attribute {name!r}")

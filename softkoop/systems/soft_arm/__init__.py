"""Pneumatic soft arm simulated in MuJoCo (thesis Ch. 3.3, 4.3 and 5.3).

``SoftArm(preset)`` with ``preset`` one of ``"laser"``, ``"tip6"``, ``"manipulator"``; physical
parameters in the frozen dataclass :class:`SoftArmParams`; the MJCF builder in :mod:`.mjcf`.
"""
from .params import PRESETS, SoftArmParams
from .plant import InputOutOfBoundsError, NonFiniteInputError, SimulationUnstableError, SoftArm

__all__ = ["SoftArm", "SoftArmParams", "PRESETS", "InputOutOfBoundsError", "NonFiniteInputError",
           "SimulationUnstableError"]

"""The thesis's Chapter 2 actuator designs, its reported errors, and this project's stated synthetic models.

Everything here is data: geometries from Sec. 2.2.2 and 2.4 (SI units), Tables 2.1 and 2.2 as
printed, the pressure set (2.33), and the models this project states where the thesis's are not
available (the Fig. 2.9 geometry, which the thesis only shows in a drawing, and the "true" elastomer
behind the synthetic Fig. 2.7 data).
"""
from __future__ import annotations

import itertools

import numpy as np

from softkoop._validation import as_vector
from softkoop.fluid.elastomer import CubicElastomer
from softkoop.fluid.free import Free
from softkoop.fluid.parallel import ParallelFrees
from softkoop.fluid.stiffness import MeasurementNoise

__all__ = ["P_MAX_PLATFORM", "PLATFORM_CONFIGURATIONS", "TABLE_2_1", "TABLE_2_2", "single_free",
           "thesis_platform", "four_free_example", "pressure_set", "synthetic_truth", "SYNTHETIC_NOISE"]

P_MAX_PLATFORM = 103.4e3
"""Maximum pressure of the three-FREE platform, Pa (Sec. 2.4.3)."""

PLATFORM_CONFIGURATIONS = ((0.0, 0.0), (5e-3, 0.0), (0.0, np.radians(20.0)), (5e-3, np.radians(20.0)))
"""Table 2.2's end-effector states ``x = [dz (m), dtheta (rad)]``: neutral, extended, twisted, both."""

TABLE_2_1 = {
    # L (m): ((torsional load (N m), mean rotation error (deg), std (deg)), ...)
    0.080: ((0.0, 13.5, 8.2), (10e-3, 18.9, 10.8), (19e-3, 19.4, 11.3), (40e-3, 10.6, 7.3)),
    0.144: ((0.0, 18.3, 16.3), (10e-3, 24.2, 20.9), (19e-3, 11.4, 8.4), (30e-3, 13.1, 13.4)),
}
"""Table 2.1: rotation prediction error of the single FREEs (Gamma = 40 deg, R = 5 mm)."""

TABLE_2_2 = {
    # trial: ((dz (m), dtheta (rad), RMSE F (N), RMSE M (N m), max F (N), max M (N m)), ...)
    1: ((0.0, 0.0, 1.13, 3.8e-3, 2.96, 7.8e-3), (5e-3, 0.0, 0.74, 3.2e-3, 2.31, 7.4e-3),
        (0.0, np.radians(20), 1.47, 6.3e-3, 2.52, 15.6e-3), (5e-3, np.radians(20), 1.18, 4.6e-3, 2.85, 12.4e-3)),
    2: ((0.0, 0.0, 0.93, 6.0e-3, 1.90, 13.3e-3), (5e-3, 0.0, 1.00, 7.7e-3, 2.97, 19.0e-3),
        (0.0, np.radians(20), 0.77, 6.9e-3, 2.89, 15.7e-3), (5e-3, np.radians(20), 0.95, 5.3e-3, 2.22, 13.3e-3)),
}
"""Table 2.2: measured-vs-predicted force errors of the three-FREE platform (the measurements are not public)."""


def single_free(L: float = 0.080) -> Free:
    """The Sec. 2.2.2 test FREE: ``Gamma = 40 deg``, ``R = 5 mm``, length ``L`` (0.080 or 0.144 m)."""
    return Free.from_degrees(L, 5e-3, 40.0)


def thesis_platform(gammas_deg=(48.0, -48.0, -85.0), p_max: float = P_MAX_PLATFORM) -> ParallelFrees:
    """The three-FREE platform of Sec. 2.4 / Fig. 2.10.

    ``R = 5 mm``, ``L = 100 mm``, attachments (2.24-2.26), every axis along ``z`` (2.27),
    ``p_max = 103.4 kPa``; ``gammas_deg`` may be changed to explore other designs.
    """
    g = as_vector("gammas_deg", gammas_deg, 3)
    frees = tuple(Free.from_degrees(0.100, 5e-3, gi) for gi in g)
    d = [[0.013, 0.0, 0.0], [-0.006, 0.011, 0.0], [-0.006, -0.011, 0.0]]
    return ParallelFrees(frees, d, [[0.0, 0.0, 1.0]] * 3, p_max)


def four_free_example(gamma_a_deg: float = 30.0, gamma_b_deg: float = 65.0,
                      p_max: float = P_MAX_PLATFORM) -> ParallelFrees:
    """A poorly designed four-FREE arrangement in the spirit of Fig. 2.9 (geometry stated by this project).

    Two opposite-chirality pairs on the two sides of the end effector, all along ``z``:
    FREEs 1, 2 (``+-gamma_a``, contracting) at ``x = +15 mm`` and FREEs 3, 4 (``+-gamma_b``, extending)
    at ``x = -15 mm``; ``R = 5 mm``, ``L = 100 mm``. With the defaults the first three FREEs cannot
    produce every ``(F_z, M_z)`` direction; all four can.
    """
    g = (gamma_a_deg, -gamma_a_deg, gamma_b_deg, -gamma_b_deg)
    frees = tuple(Free.from_degrees(0.100, 5e-3, gi) for gi in g)
    d = [[0.015, 0.006, 0.0], [0.015, -0.006, 0.0], [-0.015, 0.006, 0.0], [-0.015, -0.006, 0.0]]
    return ParallelFrees(frees, d, [[0.0, 0.0, 1.0]] * 4, p_max)


def pressure_set(p_max: float = P_MAX_PLATFORM, n: int = 3,
                 levels=(0.0, 0.25, 0.5, 0.75, 1.0)) -> np.ndarray:
    """The pressure set (2.33): every combination of ``levels * p_max``, shape (len(levels)^n, n), Pa."""
    lv = as_vector("levels", levels)
    return np.array(list(itertools.product(lv, repeat=n))) * float(p_max)


def synthetic_truth(L: float) -> CubicElastomer:
    """The stated "true" elastomer behind the synthetic Fig. 2.7 data (not from the thesis).

    A stiffening spring whose stiffness scales with ``0.080 / L`` (a longer tube is softer):
    ``K11 = 2e4 N/m``, ``K12 = 2 N/rad``, ``K22 = 0.06 N m/rad``, ``c_l = 0``, ``c_phi = 0.01 N m/rad^3`` at
    ``L = 80 mm``. Chosen to give rotations of order 100 deg at 100 kPa and an equilibrium over the
    whole 0-300 kPa identification sweep of Sec. 2.2.2 (with ``c_phi = 0.003`` the model FREE twists
    without bound above 170 kPa, since its moment grows as the fibers unwind); not tuned to
    reproduce Table 2.1.
    """
    s = 0.080 / float(L)
    return CubicElastomer(K11=2e4 * s, K12=2.0 * s, K22=0.06 * s, c_l=0.0, c_phi=0.01 * s)


SYNTHETIC_NOISE = MeasurementNoise(dl=0.1e-3, dphi=np.radians(2.0), p=1.0e3)
"""Stated encoder and regulator noise of the synthetic Fig. 2.7 data (0.1 mm, 2 deg, 1 kPa)."""

"""Physics-based statics of fluid-driven soft actuators (thesis Chapter 2).

- :mod:`~softkoop.fluid.free`: one FREE's geometry and fluid Jacobian (2.5-2.10), ``tau = J^T p`` (2.3).
- :mod:`~softkoop.fluid.elastomer`: elastomer models (2.11) and the static equilibrium under load.
- :mod:`~softkoop.fluid.stiffness`: the stiffness regression (2.12-2.13) and synthetic test data.
- :mod:`~softkoop.fluid.parallel`: parallel combinations, ``D_i`` and ``J_x`` (2.14-2.22).
- :mod:`~softkoop.fluid.zonotope`: the force zonotope (2.23), its measure and control authority.
- :mod:`~softkoop.fluid.designs`: the thesis's designs and tables, and this project's stated models.
"""
from softkoop.fluid.free import Free, FreeGeometryError, relaxed_force_ratio
from softkoop.fluid.elastomer import (CubicElastomer, Elastomer, Equilibrium, EquilibriumError,
                                      EquilibriumStatus, LinearElastomer, equilibrium_path,
                                      solve_equilibrium)
from softkoop.fluid.stiffness import MeasurementNoise, StiffnessRegression, synthetic_free_test
from softkoop.fluid.parallel import WRENCH_LABELS, ParallelFrees, cross_matrix, transmission
from softkoop.fluid.zonotope import ForceZonotope, crossing_state, force_zonotope, vertex_pressures
from softkoop.fluid import designs

__all__ = ["Free", "FreeGeometryError", "relaxed_force_ratio",
           "Elastomer", "LinearElastomer", "CubicElastomer", "Equilibrium", "EquilibriumError",
           "EquilibriumStatus", "solve_equilibrium", "equilibrium_path",
           "StiffnessRegression", "MeasurementNoise", "synthetic_free_test",
           "WRENCH_LABELS", "ParallelFrees", "cross_matrix", "transmission",
           "ForceZonotope", "force_zonotope", "vertex_pressures", "crossing_state", "designs"]

"""Where each part of the thesis lives in softkoop: equations, algorithms, tables and figures.

:data:`THESIS_INDEX` maps every numbered equation block, algorithm, table and figure that the package
implements to the object that implements it and to the book chapter that shows it. It is rendered in
the package docstring and as the book's "Thesis index" page; ``tests/test_thesis_index.py`` checks that
every entry names an importable object and an existing chapter.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

__all__ = ["IndexEntry", "THESIS_INDEX", "resolve", "as_rst_table", "as_markdown_table"]


@dataclass(frozen=True)
class IndexEntry:
    """One thesis item: ``ref`` (e.g. ``"Algorithm 8"``, ``"(3.28-3.35)"``), what it is, the dotted path
    of the implementing object, and the book chapter (notebook stem) that shows it."""

    ref: str
    what: str
    target: str
    chapter: str


_E = IndexEntry
THESIS_INDEX: tuple[IndexEntry, ...] = (
    # Chapter 2: physics-based statics
    _E("(2.1-2.4)", "static equilibrium of a fluid-driven actuator", "softkoop.fluid.solve_equilibrium", "ch2_statics"),
    _E("(2.5-2.9), Fig. 2.4-2.5", "fluid Jacobian of an ideal cylindrical FREE", "softkoop.fluid.Free", "ch2_statics"),
    _E("(2.10), Fig. 2.3", "force/moment ratio set by the fiber angle", "softkoop.fluid.relaxed_force_ratio", "ch2_statics"),
    _E("(2.11)", "elastomer stiffness model (linear, cubic)", "softkoop.fluid.CubicElastomer", "ch2_statics"),
    _E("(2.12-2.13), Fig. 2.6", "stiffness regression from displacement tests", "softkoop.fluid.StiffnessRegression", "ch2_statics"),
    _E("Fig. 2.7, Table 2.1", "predicted vs. measured single-FREE rotation", "softkoop.fluid.designs", "ch2_statics"),
    _E("(2.17)", "cross-product matrix of an attachment point", "softkoop.fluid.cross_matrix", "ch2_statics"),
    _E("(2.18-2.19), Fig. 2.8", "actuator-to-end-effector transmission", "softkoop.fluid.transmission", "ch2_statics"),
    _E("(2.20-2.22)", "parallel combination of FREEs", "softkoop.fluid.ParallelFrees", "ch2_statics"),
    _E("(2.23), Fig. 2.9-2.10", "force zonotope (control authority)", "softkoop.fluid.force_zonotope", "ch2_statics"),
    _E("Fig. 2.12, Table 2.2", "zonotope vertices and their pressures", "softkoop.fluid.vertex_pressures", "ch2_statics"),
    _E("Fig. 2.14", "state at which the zonotope collapses", "softkoop.fluid.crossing_state", "ch2_statics"),
    # Chapter 3: Koopman system identification
    _E("(3.13-3.18)", "snapshot pairs with delays", "softkoop.data.snapshots.snapshot_pairs", "ch3_2_three_link"),
    _E("(3.18)", "delay embedding of the state", "softkoop.data.snapshots.delay_states", "ch3_2_three_link"),
    _E("(3.17)", "least squares from accumulated Gram matrices", "softkoop.koopman.regression.solve_normal", "ch3_2_three_link"),
    _E("(3.26-3.27), Table 3.1", "monomial basis and its size", "softkoop.koopman.lifting.Monomials", "ch3_2_three_link"),
    _E("(3.20-3.27), Algorithm 1", "linear realization", "softkoop.koopman.LinearKoopman", "ch3_2_three_link"),
    _E("(3.28-3.35), Algorithm 2", "bilinear realization", "softkoop.koopman.BilinearKoopman", "ch3_2_three_link"),
    _E("(3.36-3.40), Algorithm 3", "discrete nonlinear realization", "softkoop.koopman.NonlinearKoopman", "ch3_2_three_link"),
    _E("(3.41-3.47), Algorithm 4", "continuous nonlinear realization", "softkoop.koopman.ContinuousKoopman", "ch3_3_soft_arm"),
    _E("(3.44)", "generator from the matrix logarithm", "softkoop.koopman.generator", "ch3_3_soft_arm"),
    _E("(3.48), Fig. 4.5", "LASSO on the lifted regression", "softkoop.koopman.regression.lasso_gram", "ch4_3_soft_arm_mpc"),
    _E("(3.49-3.51), Fig. 3.2", "projection operator P", "softkoop.koopman.LinearKoopman", "ch4_3_soft_arm_mpc"),
    _E("(3.56-3.58)", "SVD reduction of the basis", "softkoop.koopman.reduction.svd_reduce", "ch5_2_loads_three_link"),
    _E("(3.64), Fig. 3.5", "pneumatic soft arm (MuJoCo model)", "softkoop.systems.SoftArm", "ch3_3_soft_arm"),
    _E("(3.66)", "ramp-and-hold excitation", "softkoop.data.inputs.RampAndHold", "ch3_3_soft_arm"),
    _E("(3.67-3.68), Table 3.3", "normalized root-mean-square error", "softkoop.analysis.metrics.nrmse", "ch3_3_soft_arm"),
    _E("Fig. 3.3", "planar 3-link arm", "softkoop.systems.ThreeLinkArm", "ch3_2_three_link"),
    _E("Fig. 3.4", "prediction error against basis size", "softkoop.analysis.evaluation.compare_models", "ch3_2_three_link"),
    _E("Table 3.3, Fig. 3.7", "comparison models", "softkoop.baselines", "ch3_3_soft_arm"),
    # Chapter 4: Koopman MPC
    _E("(4.1), Algorithm 5", "K-MPC (condensed convex QP)", "softkoop.mpc.KMPC", "ch4_2_mpc_three_link"),
    _E("(4.2), (4.6), Algorithm 6", "K-NMPC (discrete and continuous)", "softkoop.mpc.KNMPC", "ch4_2_mpc_three_link"),
    _E("(4.3-4.5)", "K-NMPC with local-linearization feedback", "softkoop.mpc.KNMPCLL", "ch4_3_soft_arm_mpc"),
    _E("(4.7-4.9), Algorithm 7", "suboptimal bilinear K-BMPC", "softkoop.mpc.KBMPC", "ch4_2_mpc_three_link"),
    _E("(4.11)", "MPC cost weights", "softkoop.mpc.MPCWeights", "ch4_2_mpc_three_link"),
    _E("Fig. 4.1-4.2", "closed-loop tracking and timing", "softkoop.mpc.run_closed_loop", "ch4_2_mpc_three_link"),
    _E("(4.13)", "sinusoidal inputs", "softkoop.data.inputs.Sinusoids", "ch4_3_soft_arm_mpc"),
    _E("(4.14)", "randomized ramp-and-hold inputs of the soft arm", "softkoop.data.inputs.RampAndHold", "ch4_3_soft_arm_mpc"),
    _E("Fig. 4.4", "stochastic behaviour: period scatter", "softkoop.analysis.repeatability.period_scatter", "ch4_3_soft_arm_mpc"),
    _E("(4.18), Table 4.1", "windowed prediction error", "softkoop.analysis.characterization.window_errors", "ch4_3_soft_arm_mpc"),
    _E("Table 4.2, Fig. 4.7", "L-MPC baseline", "softkoop.mpc.lmpc.subspace_mpc", "ch4_3_soft_arm_mpc"),
    _E("Ch. 4.3.5 tasks", "reference shapes (block M, pacman, star)", "softkoop.data.references.from_mat", "ch4_3_soft_arm_mpc"),
    # Chapter 5: control under load
    _E("(5.1), (5.13)", "load-aware lifting", "softkoop.loads.load_lift", "ch5_2_loads_three_link"),
    _E("(5.1-5.3)", "linear model with loading", "softkoop.loads.LoadedLinearKoopman", "ch5_3_payload"),
    _E("(5.4-5.7)", "least-squares load estimate", "softkoop.loads.estimate_load", "ch5_3_payload"),
    _E("(5.8-5.12)", "bilinear model with loading", "softkoop.loads.LoadedBilinearKoopman", "ch5_2_loads_three_link"),
    _E("(5.13-5.19)", "nonlinear model with loading", "softkoop.loads.LoadedNonlinearKoopman", "ch5_2_loads_three_link"),
    _E("Algorithm 8", "MPC with the online load observer", "softkoop.loads.LoadObserver", "ch5_2_loads_three_link"),
    _E("Table 5.1, Fig. 5.2", "KL-BMPC under load", "softkoop.loads.KLBMPC", "ch5_2_loads_three_link"),
    _E("Table 5.2, Fig. 5.5-5.7", "KL-MPC with payload estimation", "softkoop.loads.KLMPC", "ch5_3_payload"),
    # Hardware (Ch. 4.3.1, 5.3.1)
    _E("Fig. 4.3, Fig. 5.3", "pressure regulators + motion capture at a fixed rate", "softkoop.hardware.ControlLoop",
       "hw_running_on_hardware"),
)


def resolve(target: str) -> Any:
    """Import the object named by a dotted path (``package.module.attr`` or a module)."""
    try:
        return importlib.import_module(target)
    except ImportError:
        module, _, attr = target.rpartition(".")
        return getattr(resolve(module), attr)


def as_rst_table() -> str:
    """The index as an RST list table (for docstrings)."""
    lines = [".. list-table::", "   :header-rows: 1", "", "   * - thesis", "     - what", "     - softkoop",
             "     - chapter"]
    for e in THESIS_INDEX:
        lines += [f"   * - {e.ref}", f"     - {e.what}", f"     - :obj:`{e.target}`", f"     - {e.chapter}"]
    return "\n".join(lines) + "\n"


def as_markdown_table(link=lambda target: f"`{target}`", chapter_link=lambda stem: stem) -> str:
    """The index as a Markdown table; ``link``/``chapter_link`` format the object and chapter cells."""
    rows = ["| thesis | what | softkoop | chapter |", "|---|---|---|---|"]
    rows += [f"| {e.ref} | {e.what} | {link(e.target)} | {chapter_link(e.chapter)} |" for e in THESIS_INDEX]
    return "\n".join(rows) + "\n"

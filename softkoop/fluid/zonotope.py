"""The force zonotope of a parallel combination of actuators (thesis Definition 2.3.1, 2.23).

``Z(x) = {J_x(x)^T p : 0 <= p_i <= p_i^max}`` is a zonotope: the Minkowski sum of the segments
``[0, g_i]`` with generators ``g_i = p_i^max J_x,i(x)^T``. It is the convex hull of the ``2^n``
forces at the vertex pressures ``p_i in {0, p_i^max}``, computed here with ``scipy.spatial.ConvexHull``
on a chosen subset of the wrench components (e.g. ``F_z, M_z`` for the z-slide/twist platform).

Because the pressures are non-negative, the origin (all pressures zero) is always a point of ``Z``.
The arrangement has *control authority* over the chosen components when the origin is an interior
point, i.e. small forces can be produced in every direction of that space; this needs at least
``d + 1`` actuators for ``d`` components (Sec. 2.3).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import brentq
from scipy.spatial import ConvexHull, QhullError

from softkoop._validation import as_matrix, as_vector
from softkoop.fluid.parallel import WRENCH_LABELS, ParallelFrees

__all__ = ["ForceZonotope", "force_zonotope", "vertex_pressures", "crossing_state"]


def vertex_pressures(p_max) -> np.ndarray:
    """All ``2^n`` pressure vectors with ``p_i in {0, p_i^max}``, shape (2^n, n), Pa."""
    p_max = as_vector("p_max", p_max)
    return np.array(list(itertools.product((0.0, 1.0), repeat=p_max.size))) * p_max


@dataclass(frozen=True)
class ForceZonotope:
    """A force zonotope in ``d`` chosen wrench components.

    Parameters
    ----------
    generators : ndarray (n, d)
        ``g_i = p_i^max J_x,i^T`` restricted to the components (N or N m).
    labels : tuple of str
        Names of the ``d`` components, e.g. ``("F_z", "M_z")``.
    scale : ndarray (d,)
        Units used for the authority margin: each component is divided by its scale, so the margin
        is the radius of the largest origin-centred ball inside ``Z`` in these units. Default: the
        largest ``|g_i|`` per component.
    """

    generators: np.ndarray
    labels: tuple
    scale: np.ndarray | None = None

    def __post_init__(self) -> None:
        G = as_matrix("generators", self.generators)
        if len(self.labels) != G.shape[1]:
            raise ValueError(f"labels: expected {G.shape[1]} names, received {len(self.labels)}")
        if self.scale is None:
            s = np.max(np.abs(G), axis=0)
            s = np.where(s > 0, s, 1.0)
        else:
            s = as_vector("scale", self.scale, G.shape[1])
            if np.any(s <= 0):
                raise ValueError(f"scale: expected positive entries, received {s}")
        G.setflags(write=False)
        object.__setattr__(self, "generators", G)
        object.__setattr__(self, "scale", s)
        object.__setattr__(self, "labels", tuple(self.labels))

    @property
    def dim(self) -> int:
        """Number of components ``d``."""
        return self.generators.shape[1]

    @property
    def points(self) -> np.ndarray:
        """Forces at the ``2^n`` vertex pressures, shape (2^n, d)."""
        n = self.generators.shape[0]
        return np.array(list(itertools.product((0.0, 1.0), repeat=n))) @ self.generators

    @property
    def rank(self) -> int:
        """Dimension of the space the generators span (``< dim`` means a flat zonotope)."""
        G = self.generators / self.scale
        return int(np.linalg.matrix_rank(G, tol=1e-9 * max(1.0, np.abs(G).max())))

    def _hull(self) -> ConvexHull | None:
        if self.rank < self.dim:
            return None
        try:
            return ConvexHull(self.points / self.scale)
        except QhullError:
            return None

    @property
    def vertices(self) -> np.ndarray:
        """Hull vertices (m, d); for ``d = 2`` in counter-clockwise order. Flat zonotopes return the
        extreme points of their lower-dimensional hull (for a segment its two ends)."""
        hull = self._hull()
        pts = self.points
        if hull is not None:
            return pts[hull.vertices]
        if self.rank == 0:
            return np.zeros((1, self.dim))
        # flat: project onto the spanned subspace and hull there
        G = self.generators / self.scale
        _, _, vt = np.linalg.svd(G, full_matrices=False)
        basis = vt[: self.rank]
        low = (pts / self.scale) @ basis.T
        if self.rank == 1:
            idx = [int(np.argmin(low[:, 0])), int(np.argmax(low[:, 0]))]
        else:
            idx = list(ConvexHull(low).vertices)
        return pts[idx]

    @property
    def measure(self) -> float:
        """Area (``d = 2``, N . N m) or volume (``d = 3``) of ``Z`` in the raw units; 0 if flat."""
        hull = self._hull()
        return 0.0 if hull is None else float(hull.volume * np.prod(self.scale))

    @property
    def margin(self) -> float:
        """Signed radius of the largest origin-centred ball inside ``Z``, in ``scale`` units.

        Positive when the origin is interior (authority); 0 when it lies on the boundary.
        """
        hull = self._hull()
        if hull is None:
            return 0.0
        # qhull facets: unit normal n and offset c with n . y + c <= 0 inside; distance from 0 is -c
        return float(np.min(-hull.equations[:, -1]))

    def has_authority(self, tol: float = 1e-9) -> bool:
        """Whether forces of every direction in the chosen components can be produced (origin interior)."""
        return self.margin > tol

    def contains(self, forces, tol: float = 1e-9) -> np.ndarray:
        """Whether each wanted force (K, d) lies in ``Z``; ``tol`` in ``scale`` units."""
        f = as_matrix("forces", np.atleast_2d(forces), cols=self.dim) / self.scale
        hull = self._hull()
        if hull is None:
            return np.zeros(f.shape[0], dtype=bool)
        return np.all(f @ hull.equations[:, :-1].T + hull.equations[:, -1] <= tol, axis=1)

    def support(self, direction) -> float:
        """``max_{t in Z} direction . t = sum_i max(0, direction . g_i)`` (exact, no hull needed)."""
        u = as_vector("direction", direction, self.dim)
        return float(np.sum(np.clip(self.generators @ u, 0.0, None)))

    def extent(self, label: str) -> tuple[float, float]:
        """``(min, max)`` of one component over ``Z``; e.g. ``min F_z < 0`` means contracting force exists."""
        if label not in self.labels:
            raise ValueError(f"label: expected one of {self.labels}, received {label!r}")
        g = self.generators[:, self.labels.index(label)]
        return float(np.sum(np.clip(g, None, 0.0))), float(np.sum(np.clip(g, 0.0, None)))


def _component_index(components: Sequence[str | int]) -> list[int]:
    idx = []
    for c in components:
        if isinstance(c, str):
            if c not in WRENCH_LABELS:
                raise ValueError(f"components: expected names from {WRENCH_LABELS} or indices 0-5, received {c!r}")
            idx.append(WRENCH_LABELS.index(c))
        elif isinstance(c, (int, np.integer)) and 0 <= c < 6:
            idx.append(int(c))
        else:
            raise ValueError(f"components: expected names from {WRENCH_LABELS} or indices 0-5, received {c!r}")
    if len(set(idx)) != len(idx) or not idx:
        raise ValueError(f"components: expected distinct components, received {components!r}")
    return idx


def force_zonotope(arrangement: ParallelFrees, x, components: Sequence[str | int] = ("F_z", "M_z"),
                   scale=None) -> ForceZonotope:
    """The force zonotope (2.23) of ``arrangement`` at end-effector state ``x``.

    Parameters
    ----------
    arrangement : ParallelFrees
    x : array_like
        End-effector state (for the default kinematics ``[dz (m), dtheta (rad)]``).
    components : sequence of str or int
        Wrench components to keep (names in ``WRENCH_LABELS``).
    scale : array_like (d,), optional
        See :class:`ForceZonotope`.
    """
    idx = _component_index(components)
    G = arrangement.jacobian(x)[:, idx] * arrangement.p_max[:, None]
    return ForceZonotope(G, tuple(WRENCH_LABELS[i] for i in idx), scale)


def crossing_state(fun: Callable[[float], float], bracket: tuple[float, float], xtol: float = 1e-9) -> float:
    """The scalar state ``s`` in ``bracket`` where ``fun(s)`` changes sign (``scipy.optimize.brentq``).

    E.g. ``fun = lambda dz: force_zonotope(arr, [dz, 0]).generators[:, 0].min()`` gives the
    compression where the last contracting generator (and so every contracting ``F_z``) vanishes
    (Fig. 2.14). ``fun`` must be continuous with strictly opposite signs at the bracket's ends.
    """
    a, b = map(float, bracket)
    fa, fb = fun(a), fun(b)
    if not fa * fb < 0:
        raise ValueError(f"bracket: expected fun to have strictly opposite signs at [{a}, {b}], "
                         f"received {fa:.3g} and {fb:.3g}")
    return float(brentq(fun, a, b, xtol=xtol))

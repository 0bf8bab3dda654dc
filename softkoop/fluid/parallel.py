"""Parallel combinations of fluid-driven actuators (thesis 2.14-2.22).

Each actuator ``i`` is a :class:`~softkoop.fluid.free.Free` attached to the end effector at ``d_i``
(m, end-effector frame) with axis ``a_i`` (unit vector). Its active force ``[F_i, M_i]`` maps to a
6-D end-effector wrench ``[Fx, Fy, Fz, Mx, My, Mz]`` (N, N m) through ``D_i`` (2.19); summed over
actuators this gives ``tau_x = J_x(x)^T p`` (2.21).

The end-effector state ``x`` enters through an inverse kinematics ``q_i(x)``. The default is the
thesis's test platform (Sec. 2.4): the end effector only slides along and turns about its z-axis,
``x = [dz (m), dtheta (rad)]``, every actuator axis is ``+-z``, and each actuator sees
``q_i = (a_i . z) [dz, dtheta]``. This neglects the small lateral shift of an off-axis attachment
point under twist (13 mm x sin 20 deg = 4.4 mm over a 100 mm FREE in Table 2.2's configurations).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from softkoop._validation import as_matrix, as_vector
from softkoop.fluid.free import Free

__all__ = ["WRENCH_LABELS", "cross_matrix", "transmission", "ParallelFrees"]

WRENCH_LABELS = ("F_x", "F_y", "F_z", "M_x", "M_y", "M_z")
"""Names of the 6 end-effector wrench components (2.14); units N and N m."""


def cross_matrix(d) -> np.ndarray:
    """The cross-product matrix ``[d x]`` (2.17), shape (3, 3), with ``[d x] a = d x a``."""
    d = as_vector("d", d, 3)
    return np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])


def transmission(d, a) -> np.ndarray:
    """``D_i`` (2.19), shape (6, 2): maps an actuator's ``[F, M]`` to the end-effector wrench (2.18).

    Parameters
    ----------
    d : array_like (3,)
        Attachment point, m, in end-effector coordinates.
    a : array_like (3,)
        Actuator axis, unit vector (normalised here; a zero vector is rejected).
    """
    a = as_vector("a", a, 3)
    n = np.linalg.norm(a)
    if n < 1e-12:
        raise ValueError("a: expected a non-zero axis direction, received the zero vector")
    a = a / n
    D = np.zeros((6, 2))
    D[:3, 0] = a
    D[3:, 0] = cross_matrix(d) @ a
    D[3:, 1] = a
    return D


def _axial_kinematics(arr: "ParallelFrees", x: np.ndarray) -> np.ndarray:
    return np.outer(arr.axes[:, 2], x)


@dataclass(frozen=True)
class ParallelFrees:
    """Actuators mounted in parallel between ground and one end effector (Fig. 2.8).

    Parameters
    ----------
    frees : sequence of Free
        The ``n`` actuators.
    attachments : array_like (n, 3)
        ``d_i``, m, end-effector frame (2.24-2.26 for the thesis's platform).
    axes : array_like (n, 3)
        ``a_i``, unit vectors (normalised on construction).
    p_max : float or array_like (n,)
        Maximum gauge pressure of each actuator, Pa (2.23).
    kinematics : callable, optional
        ``kinematics(self, x) -> q (n, 2)``: each actuator's ``[dl (m), dphi (rad)]`` at end-effector
        state ``x``. Default: the z-slide/twist platform (module docstring), which needs every axis
        along ``+-z`` and ``x = [dz (m), dtheta (rad)]``.
    """

    frees: tuple
    attachments: np.ndarray
    axes: np.ndarray
    p_max: np.ndarray
    kinematics: Callable | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        frees = tuple(self.frees)
        if not frees or not all(isinstance(f, Free) for f in frees):
            raise TypeError("frees: expected a non-empty sequence of softkoop.fluid.Free")
        n = len(frees)
        d = as_matrix("attachments", self.attachments, cols=3, rows=n)
        a = as_matrix("axes", self.axes, cols=3, rows=n)
        na = np.linalg.norm(a, axis=1)
        if np.any(na < 1e-12):
            raise ValueError(f"axes: expected non-zero directions, received a zero row at {np.flatnonzero(na < 1e-12)}")
        a = a / na[:, None]
        pm = np.broadcast_to(np.asarray(self.p_max, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(pm)) or np.any(pm <= 0):
            raise ValueError(f"p_max: expected {n} finite pressures > 0 Pa, received {pm}")
        if self.kinematics is None and not np.allclose(np.abs(a[:, 2]), 1.0):
            raise ValueError("axes: the default kinematics needs every axis along +-z; "
                             f"received z-components {a[:, 2]} (pass kinematics= for other layouts)")
        for k, v in (("frees", frees), ("attachments", d), ("axes", a), ("p_max", pm)):
            if isinstance(v, np.ndarray):
                v.setflags(write=False)
            object.__setattr__(self, k, v)

    @property
    def n(self) -> int:
        """Number of actuators."""
        return len(self.frees)

    def subset(self, indices: Sequence[int]) -> "ParallelFrees":
        """The arrangement made of the actuators ``indices`` only (e.g. to build Fig. 2.9 one at a time)."""
        idx = list(indices)
        return ParallelFrees(tuple(self.frees[i] for i in idx), self.attachments[idx], self.axes[idx],
                             self.p_max[idx], self.kinematics)

    def transmissions(self) -> np.ndarray:
        """``D_i`` (2.19) stacked, shape (n, 6, 2)."""
        return np.stack([transmission(d, a) for d, a in zip(self.attachments, self.axes)])

    def actuator_states(self, x) -> np.ndarray:
        """``q_i(x)``, shape (n, 2) = [dl (m), dphi (rad)] per actuator."""
        x = as_vector("x", x)
        kin = self.kinematics or _axial_kinematics
        if self.kinematics is None and x.size != 2:
            raise ValueError(f"x: expected [dz (m), dtheta (rad)] (shape (2,)) for the default kinematics, "
                             f"received shape {x.shape}")
        return as_matrix("kinematics(x)", kin(self, x), cols=2, rows=self.n)

    def jacobian(self, x) -> np.ndarray:
        """Overall fluid Jacobian ``J_x(x)`` (2.20-2.22), shape (n, 6); row ``i`` is ``J_q,i D_i^T``."""
        q = self.actuator_states(x)
        Jq = np.stack([f.jacobian(qi) for f, qi in zip(self.frees, q)])          # (n, 2)
        return np.einsum("ij,ikj->ik", Jq, self.transmissions())

    def wrench(self, x, p) -> np.ndarray:
        """``tau_x = J_x(x)^T p`` (2.21): shape (6,) for ``p`` (n,), (K, 6) for ``p`` (K, n); N, N m."""
        p = np.asarray(p, dtype=float)
        if p.shape[-1:] != (self.n,):
            raise ValueError(f"p: expected shape (n,) or (K, n) with n = {self.n}, received {p.shape}")
        if np.any(p < 0) or not np.all(np.isfinite(p)):
            raise ValueError("p: expected finite gauge pressures >= 0 Pa")
        return p @ self.jacobian(x)

"""A single fiber-reinforced elastomeric enclosure (FREE) and its fluid Jacobian (thesis 2.1-2.10).

An ideal cylindrical FREE with one family of inextensible fibers is described in its relaxed state
by its length ``L``, radius ``R`` and fiber angle ``Gamma`` (:class:`Free`). Its deformation is
``q = [dl, dphi]`` (m, rad): a change in length and a twist about its axis. The fibers couple
length, radius and twist through the right triangle of an unwound fiber, so the cavity volume is a
function of ``q`` alone (2.9), and the active generalized force of the fibers is
``tau_q = [F, M] = J_q(q)^T p`` (2.3) with ``J_q = dv/dq`` (2.10).

Sign conventions follow the thesis: ``Gamma > 0`` gives ``N < 0`` (2.6) and a positive
(counter-clockwise) twisting moment; ``F > 0`` extends the FREE.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softkoop._validation import as_array, check_positive

__all__ = ["FreeGeometryError", "Free", "relaxed_force_ratio"]


class FreeGeometryError(ValueError):
    """A FREE's parameters or deformation are outside the ideal-cylinder model's domain.

    Raised for fiber angles with ``|Gamma| >= 90 deg`` or ``Gamma = 0``, non-positive ``L`` or ``R``,
    lengths ``L + dl`` outside ``(0, B)`` (``B`` the fiber length, 2.5), and twists that fully
    unwind the fiber (``2 pi N + dphi = 0``).
    """


@dataclass(frozen=True)
class Free:
    """Relaxed geometry of an ideal cylindrical FREE (thesis Fig. 2.4).

    Parameters
    ----------
    L : float
        Relaxed length, m (> 0).
    R : float
        Relaxed radius, m (> 0).
    Gamma : float
        Relaxed fiber angle from the FREE axis, rad, with ``0 < |Gamma| < pi/2``. The sign sets the
        chirality: ``Gamma > 0`` twists counter-clockwise under pressure.

    Raises
    ------
    FreeGeometryError
        If a parameter is outside the model's domain.
    """

    L: float
    R: float
    Gamma: float

    def __post_init__(self) -> None:
        for name in ("L", "R"):
            try:
                check_positive(name, getattr(self, name))
            except (TypeError, ValueError) as exc:
                raise FreeGeometryError(str(exc)) from None
        g = float(self.Gamma)
        if not np.isfinite(g) or g == 0.0 or abs(g) >= np.pi / 2 - 1e-9:
            raise FreeGeometryError(
                f"Gamma: expected a fiber angle with 0 < |Gamma| < pi/2 rad (90 deg), received {self.Gamma!r} rad "
                f"({np.degrees(g):.6g} deg); at 90 deg the fibers are hoops and the length is unconstrained, "
                f"at 0 deg they are axial and the radius is unconstrained")
        object.__setattr__(self, "L", float(self.L))
        object.__setattr__(self, "R", float(self.R))
        object.__setattr__(self, "Gamma", g)

    @classmethod
    def from_degrees(cls, L: float, R: float, Gamma_deg: float) -> "Free":
        """Construct from a fiber angle in degrees (``L``, ``R`` in m)."""
        return cls(L=L, R=R, Gamma=np.radians(Gamma_deg))

    # ---- constants (2.5-2.6) ------------------------------------------------------------------
    @property
    def B(self) -> float:
        """Fiber length ``B = |L / cos Gamma|`` (2.5), m."""
        return abs(self.L / np.cos(self.Gamma))

    @property
    def N(self) -> float:
        """Fiber revolutions in the relaxed state ``N = -L tan(Gamma) / (2 pi R)`` (2.6)."""
        return -self.L * np.tan(self.Gamma) / (2 * np.pi * self.R)

    @property
    def axial_reversal_length(self) -> float:
        """Length ``l = B / sqrt(3)`` (m) where ``dv/d dl`` of (2.10) changes sign, for every twist.

        Shorter than this the FREE can only push (extend); longer, only pull. For ``|Gamma|`` above
        ``arctan(sqrt 2)`` = 54.7 deg it is above ``L``, so the relaxed FREE extends.
        """
        return self.B / np.sqrt(3.0)

    # ---- deformation-dependent geometry (2.7-2.10) --------------------------------------------
    def _split(self, q) -> tuple[np.ndarray, np.ndarray]:
        q = as_array("q", q)
        if q.ndim == 0 or q.shape[-1] != 2:
            raise ValueError(f"q: expected shape (2,) or (K, 2) = [dl (m), dphi (rad)], received {q.shape}")
        l = self.L + q[..., 0]
        s = 2 * np.pi * self.N + q[..., 1]
        B = self.B
        bad_l = (l <= 0) | (l >= B)
        if np.any(bad_l):
            worst = np.asarray(l)[bad_l].ravel()[0]
            raise FreeGeometryError(
                f"q: expected a length L + dl in (0, B) = (0, {B:.6g}) m (B the fiber length, 2.5), "
                f"received L + dl = {worst:.6g} m")
        if np.any(np.abs(s) < 1e-12 * max(1.0, abs(2 * np.pi * self.N))):
            raise FreeGeometryError(
                f"q: expected a twist with 2 pi N + dphi != 0 (2 pi N = {2 * np.pi * self.N:.6g} rad), "
                "received a twist that fully unwinds the fibers")
        return l, s

    def length(self, q) -> np.ndarray:
        """Deformed length ``l = L + dl`` (2.7), m; ``q`` of shape (2,) or (K, 2)."""
        l, _ = self._split(q)
        return l

    def radius(self, q) -> np.ndarray:
        """Deformed radius (2.8), m; ``q`` of shape (2,) or (K, 2)."""
        l, s = self._split(q)
        B = self.B
        return B / np.abs(s) * np.sqrt(1.0 - (l / B) ** 2)

    def volume(self, q) -> np.ndarray:
        """Cavity volume ``v(q) = pi r^2 l`` (2.9), m^3; ``q`` of shape (2,) or (K, 2)."""
        l, s = self._split(q)
        return np.pi * l * (self.B ** 2 - l ** 2) / s ** 2

    def jacobian(self, q) -> np.ndarray:
        """Fluid Jacobian ``J_q = dv/dq`` (2.10): shape (2,) for ``q`` (2,), (K, 2) for ``q`` (K, 2).

        Units: m^2 (``dv/d dl``) and m^3/rad (``dv/d dphi``).
        """
        l, s = self._split(q)
        B2 = self.B ** 2
        return np.stack([np.pi * (B2 - 3 * l ** 2) / s ** 2,
                         2 * np.pi * l * (l ** 2 - B2) / s ** 3], axis=-1)

    def volume_hessian(self, q) -> np.ndarray:
        """Second derivative ``d^2 v / dq^2``: shape (2, 2) or (K, 2, 2).

        Used for the tangent stiffness of the equilibrium solver: ``d(J^T p)/dq = p * hessian``.
        """
        l, s = self._split(q)
        B2 = self.B ** 2
        h_ll = -6 * np.pi * l / s ** 2
        h_lp = -2 * np.pi * (B2 - 3 * l ** 2) / s ** 3
        h_pp = 6 * np.pi * l * (B2 - l ** 2) / s ** 4
        return np.stack([np.stack([h_ll, h_lp], -1), np.stack([h_lp, h_pp], -1)], -2)

    def generalized_force(self, q, p) -> np.ndarray:
        """Active generalized force ``tau_q = J_q(q)^T p = [F (N), M (N m)]`` (2.3).

        Parameters
        ----------
        q : array_like, shape (2,) or (K, 2)
            Deformation ``[dl (m), dphi (rad)]``.
        p : float or array_like, shape () or (K,)
            Gauge pressure, Pa (>= 0; the cavity collapses under negative gauge pressure).
        """
        p = as_array("p", p)
        if np.any(p < 0):
            raise ValueError(f"p: expected gauge pressures >= 0 Pa, received min {p.min():.6g} Pa")
        return self.jacobian(q) * p[..., None]


def relaxed_force_ratio(Gamma, R: float = 1.0) -> np.ndarray:
    """Axial force over twisting moment ``F / M`` of a relaxed FREE (``q = 0``), 1/m (Fig. 2.3d).

    At ``q = 0`` (2.10) reduces to ``F = p pi R^2 (1 - 2 cot^2 Gamma)`` and
    ``M = p 2 pi R^3 cot Gamma``, so ``F R / M = (tan Gamma - 2 cot Gamma) / 2`` depends on the fiber
    angle alone. The ratio is independent of ``L``.

    Parameters
    ----------
    Gamma : float or array_like
        Fiber angle(s), rad, with ``0 < |Gamma| < pi/2``.
    R : float, default 1.0
        Radius, m; with the default the result is the dimensionless ``F R / M``.
    """
    R = check_positive("R", R)
    g = as_array("Gamma", Gamma)
    if np.any((g == 0) | (np.abs(g) >= np.pi / 2)):
        raise FreeGeometryError("Gamma: expected 0 < |Gamma| < pi/2 rad for every entry")
    return (np.tan(g) - 2.0 / np.tan(g)) / (2.0 * R)

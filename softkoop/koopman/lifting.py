"""Lifting functions: the :class:`Lift` protocol and monomial bases from an exponent table.

A *lift* maps samples ``X (k, n_vars)`` to features ``(k, n_features)``. Every lift here puts the
identity coordinates first, so the first ``n_vars`` features of a monomial basis are the variables
themselves (3.26) and ``C = [I 0]`` reads the output back (3.27). Reduced bases (SVD of the lifted
data, 3.56-3.58; PCA of the state before lifting) live in :mod:`.reduction`. All lifts share one
small API, the :class:`Lift` protocol:

``lift.bind(n_vars, names=None, *, data=None)``
    the lift for ``n_vars`` variables; ``data (k, n_vars)`` lets a lift adapt to the training data
    (:class:`Monomials` normalizes its higher-degree terms to it); models call this in ``fit``;

``lift(X)``
    vectorized evaluation, ``(k, n_vars) -> (k, n_features)``;
``lift.jacobian(X)``
    analytic Jacobian, ``(n_vars,) -> (n_features, n_vars)`` or ``(k, n_vars) -> (k, n_features, n_vars)``;
``lift.symbolic(x)``
    the same features as a CasADi column, for optimal control;
``lift.to_dict()`` / :func:`lift_from_dict`
    a JSON-able definition for saving models without pickle.
"""
from __future__ import annotations

import functools
import importlib
from itertools import combinations_with_replacement
from math import comb
from typing import Any, Protocol, Sequence, runtime_checkable

import numpy as np

from .._moved import moved_names
from .._validation import as_array, as_matrix, as_samples, check_int

__all__ = ["Lift", "LiftSizeError", "MAX_FEATURES", "Monomials", "n_monomials", "chunk_rows", "lift_from_dict",
           "register_lift", "LIFT_MODULES"]

#: Largest number of features a lift may have (checked before any table is built): about
#: 100 MB of exponent table at 100 variables; the thesis's largest basis has 1,008 (5.21).
MAX_FEATURES = 200_000


class LiftSizeError(ValueError):
    """A lift whose number of features exceeds :data:`MAX_FEATURES` (refused before it is built)."""


@runtime_checkable
class Lift(Protocol):
    """What every lift offers (see the module docstring); lifts need not inherit from it.

    ``n_vars`` and ``n_features`` are valid once bound; ``__call__`` maps ``(k, n_vars) ->
    (k, n_features)`` (1-D in, 1-D out) and rejects non-finite input with a named ``ValueError``;
    ``jacobian`` maps ``(n_vars,) -> (n_features, n_vars)``; ``to_dict`` gives a JSON-able
    definition that :func:`lift_from_dict` rebuilds.
    """

    n_vars: int | None

    @property
    def n_features(self) -> int:
        """Number of features N (valid once bound)."""
        ...

    def bind(self, n_vars: int, names: Sequence[str] | None = None, *, data: Any = None) -> "Lift":
        """The lift for ``n_vars`` variables (``names`` for feature names, ``data (k, n_vars)`` to adapt to)."""
        ...

    def __call__(self, X: Any) -> np.ndarray:
        """Features: ``(k, n_vars) -> (k, N)``, 1-D in, 1-D out."""
        ...

    def jacobian(self, X: Any) -> np.ndarray:
        """``d features / d x``: ``(n_vars,) -> (N, n_vars)`` or batched ``(k, N, n_vars)``."""
        ...

    def to_dict(self) -> dict:
        """A JSON-able definition that :func:`lift_from_dict` rebuilds."""
        ...


_LIFT_TYPES: dict[str, Any] = {}


#: Modules whose registered lifts a saved definition may name; :func:`lift_from_dict` imports only these.
LIFT_MODULES = ("softkoop.koopman.lifting", "softkoop.koopman.reduction", "softkoop.loads.lifting")


def register_lift(cls: type) -> type:
    """Class decorator: make ``cls`` rebuildable by :func:`lift_from_dict`; ``to_dict`` names its module."""
    _LIFT_TYPES[cls.__name__] = cls
    to_dict = cls.to_dict
    cls.to_dict = functools.wraps(to_dict)(lambda self: {**to_dict(self), "module": cls.__module__})
    return cls


def check_lift_size(n_features: int, what: str) -> int:
    """Raise :class:`LiftSizeError` when ``n_features`` exceeds :data:`MAX_FEATURES`."""
    if n_features > MAX_FEATURES:
        raise LiftSizeError(f"lift: expected at most MAX_FEATURES={MAX_FEATURES:,} features, received "
                            f"{what} with {n_features:,} features; lower the degree or the number of variables")
    return n_features


def chunk_rows(n_features: int, budget_bytes: int = 1 << 25) -> int:
    """Samples to lift at a time so that one chunk of lifted rows takes about ``budget_bytes``
    (32 MB by default, at least 256 rows): memory stays independent of the number of samples."""
    return max(256, budget_bytes // (8 * n_features))


def n_monomials(n_vars: int, degree: int) -> int:
    """Number of monomials in ``n_vars`` variables of total degree <= ``degree``: (n+rho)!/(n! rho!)."""
    return comb(n_vars + degree, degree)


@register_lift
class Monomials:
    """All monomials of ``n_vars`` variables up to total degree ``degree``, constant included.

    Features are ordered: the ``n_vars`` degree-1 monomials (identity), the constant, then
    degrees 2..``degree`` in graded lexicographic order. The exponent table is ``exponents``.

    Parameters
    ----------
    degree : int
        Maximum total degree rho >= 1.
    n_vars : int, optional
        Number of variables. May be left ``None`` and bound later with :meth:`bind` (models do this
        in ``fit``).
    names : sequence of str, optional
        Variable names used by :attr:`feature_names`.
    constant : bool, default True
        Include the constant monomial.
    center, scale : array_like, shape (n_vars,), optional
        Monomials of degree >= 2 are formed from the normalized variables ``(x - center) / scale``
        (the thesis's code scales data to [-1, 1] for the same reason: conditioning). The identity
        features stay raw, so ``C = [I 0]`` still reads the output; the span equals that of the raw
        monomials.

    Examples
    --------
    >>> Monomials(3, n_vars=6).n_features      # Table 3.1, linear rho = 3, without the m inputs
    84
    """

    def __init__(self, degree: int, n_vars: int | None = None, names: Sequence[str] | None = None,
                 constant: bool = True, center: Any = None, scale: Any = None) -> None:
        self.degree = check_int("degree", degree, 1)
        if not isinstance(constant, (bool, np.bool_)):
            raise TypeError(f"constant: expected a bool, received {constant!r}")
        self.n_vars = None if n_vars is None else check_int("n_vars", n_vars, 1)
        self.constant = bool(constant)
        if names is not None and self.n_vars is not None and len(names) != self.n_vars:
            raise ValueError(f"names: expected {self.n_vars} names, received {len(names)}")
        self.names = None if names is None else list(names)
        self.center = self.scale = None
        if center is not None or scale is not None:
            if self.n_vars is None:
                raise ValueError("center/scale: expected n_vars to be set with them, received n_vars=None")
            self.center = as_array("center", np.zeros(self.n_vars) if center is None else center, (self.n_vars,))
            self.scale = as_array("scale", np.ones(self.n_vars) if scale is None else scale, (self.n_vars,))
            if np.any(self.scale <= 0):
                raise ValueError(f"scale: expected positive entries, received {self.scale.tolist()}")
        if self.n_vars is not None:
            check_lift_size(n_monomials(self.n_vars, self.degree), f"Monomials(degree={self.degree}, "
                            f"n_vars={self.n_vars})")
            self._build()

    # -- construction -----------------------------------------------------------------------
    def bind(self, n_vars: int, names: Sequence[str] | None = None, center: Any = None,
             scale: Any = None, *, data: Any = None) -> "Monomials":
        """A copy with ``n_vars`` (and the normalization, unless already set) filled in.

        Parameters
        ----------
        n_vars : int
        names : sequence of str, optional
        center, scale : array_like (n_vars,), optional
            An explicit normalization (a shortcut for the constructor's arguments).
        data : array_like, shape (k, n_vars), optional
            Training samples: the normalization maps their range to [-1, 1] per variable
            (``center = (max + min) / 2``, ``scale = (max - min) / 2``, 1 for a constant variable).
            Ignored when a normalization is already set or given.
        """
        if self.n_vars is not None and self.n_vars != n_vars:
            raise ValueError(f"n_vars: this lift was built for {self.n_vars} variables, received {n_vars}")
        if self.center is not None:
            center, scale = self.center, self.scale
        elif center is None and scale is None and data is not None:
            V = as_matrix("data", data, cols=n_vars)
            lo, hi = V.min(axis=0), V.max(axis=0)
            center, scale = (hi + lo) / 2, np.where(hi > lo, (hi - lo) / 2, 1.0)
        return Monomials(self.degree, n_vars, names if names is not None else self.names, self.constant,
                         center, scale)

    @classmethod
    def from_dict(cls, d: dict) -> "Monomials":
        """Rebuild from :meth:`to_dict` output (checked by the constructor: sizes, finite values)."""
        return cls(d["degree"], d["n_vars"], d.get("names"), d.get("constant", True), d.get("center"),
                   d.get("scale"))

    def _build(self) -> None:
        n = self.n_vars
        exps: list[tuple[int, ...]] = [tuple(int(i == j) for j in range(n)) for i in range(n)]
        if self.constant:
            exps.append((0,) * n)
        for d in range(2, self.degree + 1):
            for combo in combinations_with_replacement(range(n), d):
                e = [0] * n
                for i in combo:
                    e[i] += 1
                exps.append(tuple(e))
        self.exponents = np.array(exps, dtype=np.int64)
        self._var_index = np.broadcast_to(np.arange(n), self.exponents.shape)
        index = {e: k for k, e in enumerate(exps)}
        # Each monomial of degree >= 2 is (parent monomial) * x[var]: one multiply per feature.
        self._steps = []  # per degree: (target idx, parent idx, var idx)
        for d in range(2, self.degree + 1):
            tgt, par, var = [], [], []
            for k, e in enumerate(exps):
                if sum(e) != d:
                    continue
                v = max(i for i in range(n) if e[i] > 0)
                p = list(e)
                p[v] -= 1
                tgt.append(k), par.append(index[tuple(p)]), var.append(v)
            self._steps.append((np.array(tgt), np.array(par), np.array(var)))
        # Jacobian table: d/dx_v x^e = e_v x^(e - 1_v); lowered monomials are in the table.
        rows, cols, low, coef = [], [], [], []
        for k, e in enumerate(exps):
            for v in range(n):
                if e[v] > 0:
                    p = list(e)
                    p[v] -= 1
                    p = tuple(p)
                    if sum(p) == 0 and not self.constant:
                        low.append(-1)
                    else:
                        low.append(index[p])
                    rows.append(k), cols.append(v), coef.append(e[v])
        self._jac = (np.array(rows), np.array(cols), np.array(low), np.array(coef, dtype=float))

    def _require_bound(self) -> None:
        if self.n_vars is None:
            raise RuntimeError("Monomials: n_vars is not set; call bind(n_vars) or pass n_vars=")

    # -- API ----------------------------------------------------------------------------------
    @property
    def n_features(self) -> int:
        """Number of features; equals :func:`n_monomials` (minus 1 without the constant)."""
        self._require_bound()
        return self.exponents.shape[0]

    @property
    def feature_names(self) -> list[str]:
        """Human-readable monomials, e.g. ``'y1^2*u3'``."""
        self._require_bound()
        names = self.names or [f"x{i + 1}" for i in range(self.n_vars)]
        out = []
        for e in self.exponents:
            terms = [names[i] + (f"^{p}" if p > 1 else "") for i, p in enumerate(e) if p > 0]
            out.append("*".join(terms) if terms else "1")
        return out

    def __call__(self, X: Any) -> np.ndarray:
        """Evaluate the basis: ``(k, n_vars) -> (k, n_features)`` (or 1-D in, 1-D out)."""
        self._require_bound()
        X, single = as_samples("X", X, self.n_vars)
        if single:
            return self._one_sample(X[0])
        Zt = self._normalized_features(X)
        Zt[: self.n_vars] = X.T
        Z = Zt.T
        return Z[0].copy() if single else Z

    def features_into(self, X: Any, out: np.ndarray) -> np.ndarray:
        """Evaluate the basis feature-major into ``out``: ``X (k, n_vars)`` -> ``out (n_features, k)``,
        the transpose of ``self(X)``, with no temporary of that size (each feature row is written by
        one contiguous multiply). ``out`` needs unit-stride rows (a row slice of a larger buffer
        will do). Returns ``out``."""
        self._require_bound()
        X, _ = as_samples("X", X, self.n_vars)
        if out.shape != (self.n_features, X.shape[0]) or out.strides[1] != out.itemsize:
            raise ValueError(f"out: expected a float array of shape ({self.n_features}, {X.shape[0]}) with "
                             f"unit-stride rows, received shape {out.shape}, strides {out.strides}")
        self._normalized_features(X, out)
        out[: self.n_vars] = X.T
        return out

    def _one_sample(self, x: np.ndarray) -> np.ndarray:
        """One sample from a table of powers: a few array operations instead of one per feature
        (what a controller calls every step)."""
        xn = x if self.center is None else (x - self.center) / self.scale
        powers = np.ones((self.n_vars, self.degree + 1))
        for k in range(1, self.degree + 1):
            powers[:, k] = powers[:, k - 1] * xn
        z = powers[self._var_index, self.exponents].prod(axis=1)
        z[: self.n_vars] = x
        return z

    def _normalized_features(self, X: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Feature-major ``(N, k)`` monomials of the normalized variables (identity rows normalized too),
        written into ``out`` if given."""
        n = self.n_vars
        Xt = X.T if self.center is None else (X - self.center).T / self.scale[:, None]
        Xt = np.ascontiguousarray(Xt)
        # one contiguous multiply per feature: no gather temporaries
        Zt = np.empty((self.n_features, X.shape[0])) if out is None else out
        Zt[:n] = Xt
        if self.constant:
            Zt[n] = 1.0
        for tgt, par, var in self._steps:
            for t, p, v in zip(tgt, par, var):
                np.multiply(Zt[p], Xt[v], out=Zt[t])
        return Zt

    def jacobian(self, X: Any) -> np.ndarray:
        """Analytic d(psi)/dx: ``(n_vars,) -> (n_features, n_vars)`` or batched ``(k, N, n_vars)``."""
        self._require_bound()
        X, single = as_samples("X", X, self.n_vars)
        Zn = self._normalized_features(X).T
        rows, cols, low, coef = self._jac
        J = np.zeros((X.shape[0], self.n_features, self.n_vars))
        vals = np.where(low >= 0, Zn[:, np.maximum(low, 0)], 1.0) * coef
        if self.scale is not None:
            # chain rule through the normalization, except for the raw identity features
            vals = vals / np.where(rows < self.n_vars, 1.0, self.scale[cols])
        J[:, rows, cols] = vals
        return J[0] if single else J

    def symbolic(self, x: Any) -> Any:
        """The features as a CasADi column vector for a CasADi column ``x`` of length ``n_vars``."""
        import casadi as ca

        self._require_bound()
        n = self.n_vars
        xn = x if self.center is None else (x - ca.DM(self.center)) / ca.DM(self.scale)
        feats: list[Any] = [xn[i] for i in range(n)]
        if self.constant:
            feats.append(ca.DM(1.0))
        feats += [None] * (self.n_features - len(feats))
        for tgt, par, var in self._steps:
            for t, p, v in zip(tgt, par, var):
                feats[t] = feats[p] * xn[int(v)]
        feats[:n] = [x[i] for i in range(n)]
        return ca.vertcat(*feats)

    def to_dict(self) -> dict:
        """A JSON-able definition (degree, n_vars, names, constant, normalization)."""
        return {"type": "Monomials", "degree": self.degree, "n_vars": self.n_vars, "names": self.names,
                "constant": self.constant,
                "center": None if self.center is None else self.center.tolist(),
                "scale": None if self.scale is None else self.scale.tolist()}

    def __repr__(self) -> str:
        return f"Monomials(degree={self.degree}, n_vars={self.n_vars})"


def lift_from_dict(d: dict) -> Any:
    """Rebuild a lift from :meth:`to_dict` output (any class registered with :func:`register_lift`).

    Sizes are checked against :data:`MAX_FEATURES` before any table is built, and every number is
    validated by the class's constructor (finite, shapes), so a tampered definition raises a named
    ``ValueError``/``TypeError`` instead of exhausting memory.
    """
    if not isinstance(d, dict):
        raise TypeError(f"d: expected a lift definition (dict), received {type(d).__name__}")
    kind, module = d.get("type"), d.get("module")
    cls = _LIFT_TYPES.get(kind) if isinstance(kind, str) else None
    if isinstance(kind, str) and (cls is None or module not in (None, cls.__module__)):
        if module is not None and module not in LIFT_MODULES:
            raise ValueError(f"d['module']: expected one of {list(LIFT_MODULES)}, received {module!r}")
        for name in (module,) if module is not None else LIFT_MODULES:
            importlib.import_module(name)
            cls = _LIFT_TYPES.get(kind)
            if cls is not None and cls.__module__ == name:
                break
        else:
            cls = None
    if cls is None:
        raise ValueError(f"d['type']: expected one of {sorted(_LIFT_TYPES)}, received {kind!r}")
    try:
        return cls.from_dict(d)
    except KeyError as exc:
        raise ValueError(f"d: expected the key {exc.args[0]!r} in a {kind} definition, received keys {sorted(d)}") from exc


__getattr__ = moved_names(__name__)  # svd_reduce & co. moved to .reduction: the error names it

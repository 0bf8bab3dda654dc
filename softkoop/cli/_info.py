"""``softkoop info model.npz``: what a saved model is, in one screen."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..hardware.config import ConfigError

__all__ = ["add_parser", "main", "describe", "REALIZATION_NAMES", "realization_of"]

#: the ``fit --realization`` name of each saved Koopman class
REALIZATION_NAMES = {"LinearKoopman": "linear", "BilinearKoopman": "bilinear", "NonlinearKoopman": "nonlinear"}


def add_parser(sub) -> None:
    p = sub.add_parser("info", help="describe a saved model: realization, lift, delays, Ts, rank, validation error",
                       description="Print what a saved model is: realization, lift and degree, delays, sample "
                                   "time, inputs and outputs, rank and null-space dimension, spectral radius "
                                   "of the lifted A, and the validation error and training-data hash when the "
                                   "file holds them.")
    p.add_argument("model", help="model file (.npz)")


def realization_of(model) -> str:
    """``"linear"``, ``"bilinear"``, ``"nonlinear"`` or the class name."""
    name = type(model).__name__
    return REALIZATION_NAMES.get(name, name)


def _lift(model) -> str:
    lift = getattr(model, "lift_", None)
    if lift is None:
        return "none"
    base = getattr(lift, "base", lift)
    text = f"{type(base).__name__}"
    if getattr(base, "degree", None) is not None:
        text += f", degree {base.degree}"
    text += f", {lift.n_features} features"
    if base is not lift:
        text += f" (PCA-reduced from {base.n_features})"
    return text


def _spectral_radius(model) -> str:
    A = getattr(model, "A_", None)
    if A is None or np.ndim(A) != 2 or A.shape[0] != A.shape[1]:
        return "n/a (no square lifted A)"
    return f"{float(np.max(np.abs(np.linalg.eigvals(A)))):.4f}"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def describe(model, path=None) -> dict[str, str]:
    """Label -> text of what :func:`main` prints (units in the text)."""
    rows = {"file": str(path) if path is not None else "-", "realization": realization_of(model),
            "class": type(model).__name__, "lift": _lift(model), "delays": str(int(model.n_delays)),
            "Ts": f"{model.Ts_:.6g} s ({1.0 / model.Ts_:.4g} Hz)",
            "inputs": _plural(int(model.n_inputs_), "input"), "outputs": _plural(int(model.n_outputs_), "output")}
    for label, attr in (("rank", "rank_"), ("null-space dimension", "null_dim_")):
        v = getattr(model, attr, None)
        rows[label] = "n/a" if v is None else str(v)
    rows["spectral radius of A"] = _spectral_radius(model)
    notes = getattr(model, "notes_", None) or {}
    rows["validation error"] = (f"{notes['val_error']:.4g} m (mean Euclidean, eq. 4.18)"
                                if isinstance(notes.get("val_error"), (int, float)) else "not stored")
    rows["training data"] = str(notes["data_sha256"]) if notes.get("data_sha256") else "not stored"
    return rows


def main(args) -> int:
    from ..koopman import load_model

    p = Path(args.model)
    if not p.is_file():
        raise ConfigError(f"model: expected a saved model file (.npz), received {str(p)!r} (no such file)")
    try:
        model = load_model(p)
    except Exception as exc:
        raise ConfigError(f"model: cannot load {str(p)!r}: {exc}") from exc
    rows = describe(model, p)
    width = max(len(k) for k in rows)
    sys.stdout.write("".join(f"{k:{width}}  {v}\n" for k, v in rows.items()))
    return 0

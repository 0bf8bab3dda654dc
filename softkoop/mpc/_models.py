"""Which kind of model a controller drives, checked when the controller is built.

=============  ==========================================  ==========================================
controller     model it accepts                           refused with
=============  ==========================================  ==========================================
K-MPC          linear (``A_, B_, C_``)                     TypeError for bilinear / nonlinear models
K-BMPC         bilinear (``A_, B_, H_, C_``)               TypeError for linear / nonlinear models
K-NMPC         nonlinear (``casadi_step`` or               TypeError for lifted (linear/bilinear)
               ``casadi_vector_field``)                    models
=============  ==========================================  ==========================================

Any controller given an unfitted model raises a ValueError that says to call ``fit`` first.

K-MPC refuses a bilinear model although it has ``A_`` and ``B_``: dropping the bilinear terms
``H_`` silently would control a different model than the one fitted. Whoever wants exactly that
(as an ablation) says so with ``KMPC.from_matrices(model.A_, model.B_, model.C_, ...,
lift=model.lift_, n_delays=model.n_delays)``.
"""
from __future__ import annotations

from typing import Any

from ..data.timing import common_sample_time
from ..koopman import BilinearKoopman, ContinuousKoopman, KoopmanModel, LinearKoopman, NonlinearKoopman

__all__ = ["model_kind", "check_model", "model_sample_time"]

_ADVICE = {"linear": "softkoop.mpc.KMPC", "bilinear": "softkoop.mpc.KBMPC", "nonlinear": "softkoop.mpc.KNMPC"}


def model_kind(model: Any) -> str | None:
    """``"linear"``, ``"bilinear"``, ``"nonlinear"`` or ``None`` (not a model a controller knows).

    softkoop's realizations are recognized by class (the load-aware ones by their base class); any
    other object by its attributes: ``H_`` -> bilinear, ``A_`` -> linear, ``casadi_step`` /
    ``casadi_vector_field`` -> nonlinear.
    """
    if isinstance(model, BilinearKoopman):
        return "bilinear"
    if isinstance(model, LinearKoopman):
        return "linear"
    if isinstance(model, (NonlinearKoopman, ContinuousKoopman)):
        return "nonlinear"
    if hasattr(model, "H_"):
        return "bilinear"
    if hasattr(model, "A_"):
        return "linear"
    if hasattr(model, "casadi_step") or hasattr(model, "casadi_vector_field"):
        return "nonlinear"
    return None


def _learned(model: Any, kind: str) -> tuple[str, ...]:
    if kind == "linear":
        return ("A_", "B_", "C_")
    if kind == "bilinear":
        return ("A_", "B_", "H_", "C_")
    if isinstance(model, NonlinearKoopman):
        return ("W_", "n_outputs_")
    if isinstance(model, ContinuousKoopman):
        return ("G_", "n_outputs_")
    return ("n_outputs_",)


def check_model(model: Any, controller: str, kind: str) -> None:
    """Raise unless ``model`` is a fitted model of ``kind`` (see the module docstring).

    Parameters
    ----------
    model : object
    controller : str
        Name used in the message (e.g. ``"KMPC"``).
    kind : {"linear", "bilinear", "nonlinear"}

    Raises
    ------
    TypeError
        When the model is of another kind, or not a model at all.
    ValueError
        When the model is of the right kind but not fitted.
    """
    actual = model_kind(model)
    name = type(model).__name__
    if actual is None:
        if isinstance(model, KoopmanModel):
            actual = kind                     # an unknown realization: judged by its attributes below
        else:
            raise TypeError(f"model: {controller} expects a fitted {kind} Koopman model, received {name}")
    if actual != kind:
        raise TypeError(f"model: {controller} expects a {kind} model, received {name}, a {actual} model; "
                        f"use {_ADVICE[actual]}")
    missing = [a for a in _learned(model, kind) if not hasattr(model, a)]
    if missing and isinstance(model, KoopmanModel):
        raise ValueError(f"model: {controller} needs a fitted model, received an unfitted {name} "
                         f"(call fit(...) first)")
    if missing:
        raise TypeError(f"model: {controller} expects a fitted {kind} model; {name} lacks {', '.join(missing)}")


def model_sample_time(model: Any, Ts: Any, controller: str) -> float | None:
    """A controller's ``Ts`` (s): the model's ``Ts_``, which a given ``Ts`` must match within 1 %.

    Raises
    ------
    softkoop.data.SampleTimeError
        When ``Ts`` and ``model.Ts_`` differ by more than 1 % (both named with their values).
    """
    return common_sample_time((f"model.Ts_ of the {type(model).__name__}", getattr(model, "Ts_", None)),
                              (f"{controller}(Ts=...)", Ts))

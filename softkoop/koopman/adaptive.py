"""Moved to :mod:`softkoop.mpc.adaptive` (the adaptive controller is a controller wrapper; the recursive
fit it drives stays in :mod:`softkoop.koopman.recursive`). This module re-exports its names for one
release with a DeprecationWarning."""
import warnings

warnings.warn("softkoop.koopman.adaptive moved to softkoop.mpc.adaptive (AdaptiveKoopman, UpdateDecision: "
              "from softkoop.mpc import AdaptiveKoopman)", DeprecationWarning, stacklevel=2)

from ..mpc.adaptive import AdaptiveKoopman, UpdateDecision  # noqa: E402

__all__ = ["AdaptiveKoopman", "UpdateDecision"]

"""Moved: :mod:`softkoop.report.plotting` (presentation lives in :mod:`softkoop.report`). Importing this name warns."""
import warnings

from ._moved import moved_module

warnings.warn(moved_module(__name__), DeprecationWarning, stacklevel=2)

from softkoop.report.plotting import *  # noqa: E402,F401,F403
from softkoop.report.plotting import __all__  # noqa: E402,F401

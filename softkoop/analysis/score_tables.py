"""Moved: :mod:`softkoop.report.score_tables` (presentation lives in :mod:`softkoop.report`). Importing this name warns."""
import warnings

from ._moved import moved_module

warnings.warn(moved_module(__name__), DeprecationWarning, stacklevel=2)

from softkoop.report.score_tables import *  # noqa: E402,F401,F403
from softkoop.report.score_tables import __all__  # noqa: E402,F401
